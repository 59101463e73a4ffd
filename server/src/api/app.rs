//! What every handler shares: the console's state ([`AppState`]), and what `serve` needs to
//! start ([`ServeOptions`]).

use super::{access, edges, payload, poses, recordings, settings, sim, watch};
use crate::control::LoopHandle;
use crate::record::RecorderInputs;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

/// What `serve` needs to start.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub addr: SocketAddr,
    /// Where the operator token was written, when `serve` generated it.
    pub token_file: Option<PathBuf>,
    /// Serve the page from this directory instead of the embedded copy.
    pub web_dir: Option<PathBuf>,
    pub backend: &'static str,
    /// The server's edges: body and message caps, viewers, origins, timeouts.
    pub edges: edges::Edges,
}

/// Everything the handlers share.
#[derive(Debug, Clone)]
pub struct AppState {
    pub shared: Arc<LoopHandle>,
    pub recorder: Option<RecorderInputs>,
    /// The operator's and the viewer's tokens.
    pub tokens: access::Tokens,
    /// Who holds control.
    pub lease: Arc<access::Lease>,
    /// The page's login codes and sessions.
    pub sessions: Arc<access::session::Sessions>,
    /// The caps a websocket checks (origins, message size, viewers).
    pub edges: edges::Edges,
    pub backend: &'static str,
    pub camera: Arc<crate::camera::CameraHandle>,
    /// The simulated world, with the sim backend: its routes exist only then.
    pub sim: Option<Arc<dyn sim::Simulator>>,
    /// The DAQ link, with the Modbus backend.
    pub link: Option<softarm_modbus::LinkMonitor>,
    /// Where the observer's curves came from (at start, or an identification asked for since).
    pub observer_curves: Arc<super::observer::ObserverCurvesState>,
    pub servo: Arc<crate::servo::service::ServoHandle>,
    /// The loop's state and reset answers, to await (`serve` runs its pump).
    pub loop_watch: watch::LoopWatch,
    /// Connected websocket viewers.
    pub clients: Arc<std::sync::atomic::AtomicUsize>,
    /// Events for the viewers, as finished JSON text.
    pub events: crate::events::Events,
    /// Per frame and viewer: capture to sent, microseconds.
    pub video_latency_us: Arc<std::sync::Mutex<crate::control::stats::Histogram>>,
    /// The live settings (`[servo]` and `[console]`).
    pub settings: Arc<settings::Settings>,
    /// The recordings directory and its viewer links.
    pub recordings: Arc<recordings::Recordings>,
    /// The payload limit and the declared load.
    pub payload: Arc<payload::Payload>,
    /// The paper's model: the pressure limits, and the IK of `POST /api/goto`.
    pub model: Arc<softarm_hardware::model::RobotModel>,
    /// The named poses, kept in `server.data_dir`.
    pub poses: Arc<poses::Poses>,
    /// The costly routes' rate limits, per token and per connection.
    pub rate: Arc<access::rate::RateLimits>,
}

impl AppState {
    /// Tells every viewer, the recording and the log ([`crate::events::Events`]).
    pub fn event(&self, level: crate::events::Level, message: impl Into<String>) {
        self.events.send(level, message);
    }
}
