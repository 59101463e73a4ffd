//! The wire: the typed messages and responses that REST and the websocket share, each with its
//! OpenAPI schema (`docs/interface.md` is their reference). A key the interface shows as `null`
//! is an `Option` here and stays present as `null`; `server/tests/golden/wire.json` holds each
//! message's keys and value types as they were before these types replaced the hand-built JSON.

use crate::control::Mode;
use crate::servo::body::BodyModel;
use crate::servo::ServoState;
use serde::Serialize;
use utoipa::ToSchema;

mod settings;
mod sim;
pub use settings::{LiveSettings, SavedSettings};
pub use sim::{FaultInjected, SceneReset, SimCleared, SimObject, SimTruth, TrackerReading, TruePressures};

/// A message the console sends on the websocket (its video frames apart: they are binary), as
/// `{"type": ..., ...}` with the variant's keys.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage {
    /// The first message.
    Hello(Hello),
    /// At 20 Hz.
    State(Box<State>),
    /// On connecting, whenever the lease changes hands, and as the answer to a lease command.
    Control(Control),
    /// The answer to a `target` command: the new target's number.
    Target { target_id: u64 },
    /// The answer to a `ping`.
    Pong { id: u64 },
    /// A refused command; the connection stays open.
    Error { code: &'static str, message: String },
}

impl ServerMessage {
    /// The message's JSON text.
    pub fn text(&self) -> String {
        // Plain structs of numbers, strings and options always serialize.
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// The state object: what `GET /api/state` answers and the websocket's `state` message
/// carries (20 Hz).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct State {
    /// The loop's clock, s.
    pub time_s: f64,
    pub mode: Mode,
    /// The measured chamber pressures, Pa: `null` for a reading that is not a number (a
    /// sensor gone bad).
    pub pressure_pa: Readings,
    /// The loop's setpoints, Pa.
    pub setpoint_pa: Chambers,
    /// The model's tip position, m.
    pub tip_m: [f64; 3],
    /// The model's arc, for the page's 3D view.
    pub arm: ArmArc,
    pub servo: Servo,
    pub gripper: Gripper,
    /// The latched faults, then the recorder's, the camera's and the link's.
    pub faults: Vec<Fault>,
    pub camera: Camera,
}

/// Four chambers' values: the backbone's and the three sPAMs'.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Chambers {
    pub backbone: f64,
    pub spam: [f64; 3],
}

impl Chambers {
    /// From the loop's order: the backbone, then sPAMs 1-3.
    pub fn from_loop(values: &[f64; 4]) -> Self {
        Self {
            backbone: values[0],
            spam: softarm_hardware::rig::spams(values),
        }
    }
}

/// Four chambers' readings, as [`Chambers`]: `null` where a reading is not a number.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Readings {
    pub backbone: Option<f64>,
    pub spam: [Option<f64>; 3],
}

impl Readings {
    /// From the loop's order: the backbone, then sPAMs 1-3.
    pub fn from_loop(values: &[f64; 4]) -> Self {
        let reading = |p: f64| p.is_finite().then_some(p);
        Self {
            backbone: reading(values[0]),
            spam: softarm_hardware::rig::spams(values).map(reading),
        }
    }
}

/// The model's arc: Eq. 8's bend vector and the arc length.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct ArmArc {
    pub bend_rad: [f64; 2],
    pub length_m: f64,
}

/// The servo's status, with the overlay extras the page draws.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Servo {
    pub state: ServoState,
    /// Where the tracked feature is in the image, px.
    pub target_px: Option<[f64; 2]>,
    /// The feature less the image centre, px.
    pub error_px: Option<[f64; 2]>,
    /// The newest target's number (0 before any).
    pub target_id: u64,
    /// The tracker's box: left, top, width, height, px.
    pub box_px: Option<[f64; 4]>,
    /// The calibrated image Jacobian, px/Pa (2 rows of 3).
    pub jacobian_px_per_pa: Option<[[f64; 3]; 2]>,
    /// The body the calibration identified.
    pub body: Option<BodyModel>,
    pub calibrating: bool,
    pub jogging: bool,
}

impl From<&crate::servo::service::ServoStatus> for Servo {
    fn from(s: &crate::servo::service::ServoStatus) -> Self {
        Self {
            state: s.state,
            target_px: s.target_px,
            error_px: s.error_px,
            target_id: s.target_id,
            box_px: s.box_px,
            jacobian_px_per_pa: s.jacobian_px_per_pa,
            body: s.body,
            calibrating: s.calibrating,
            jogging: s.jogging,
        }
    }
}

/// The gripper: the vacuum, the switch's answer, the payload limit at the measured backbone
/// pressure, the declared load and whether it exceeds the limit.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Gripper {
    pub vacuum: bool,
    /// The vacuum switch: `null` on a rig without one.
    pub holding: Option<bool>,
    pub payload_limit_kg: f64,
    pub load_kg: Option<f64>,
    pub overloaded: bool,
}

/// One raised fault.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Fault {
    /// snake_case, stable: scripts may match on it.
    pub code: String,
    pub message: String,
    /// When it was raised, on the loop's clock, s.
    pub since_s: f64,
}

/// The camera's size and its measured rate.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fps: f64,
}

/// The websocket's first message: the limits, the camera, the arm's geometry, the backend and
/// the connection's role.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Hello {
    pub limits: Limits,
    pub camera: CameraSize,
    pub arm: ArmGeometry,
    /// `sim`, `daq` or `rig`.
    pub backend: String,
    /// `operator` or `viewer`.
    pub role: String,
}

/// The setpoints' upper limits, Pa.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Limits {
    pub backbone_pa: f64,
    pub spam_pa: f64,
}

#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct CameraSize {
    pub width: u32,
    pub height: u32,
}

/// The arm's geometry, for the 3D view.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct ArmGeometry {
    /// The sPAMs' axes from the backbone's, m.
    pub spam_offset_m: f64,
    pub spam_angles_rad: [f64; 3],
    pub backbone_diameter_m: f64,
    pub spam_diameter_m: f64,
}

/// Who holds the control lease: the websocket's `control` message, and `GET /api/control`'s
/// `holder`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Holder {
    /// The name the holder gave.
    pub client: String,
    /// Since when, on the loop's clock, s.
    pub since_s: f64,
}

impl From<&super::access::HolderInfo> for Holder {
    fn from(h: &super::access::HolderInfo) -> Self {
        Self {
            client: h.client.clone(),
            since_s: h.since_s,
        }
    }
}

/// `GET /api/control`'s answer: who holds the lease (`null` when it is free).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct LeaseHolder {
    pub holder: Option<Holder>,
}

/// The websocket's `control` message: the holder (`null` when the lease is free), whether it is
/// this connection, and for the holder alone how long the lease lasts without a renewal and the
/// lease to present in `X-Softarm-Lease`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Control {
    pub holder: Option<Holder>,
    pub yours: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lease_timeout_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lease: Option<String>,
}

/// `GET /api/diagnostics`: the loop's, the camera's, the servo's and the video's timing, the
/// clients, the recorder, the pneumatic observer and its curves, and the DAQ link.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Diagnostics {
    #[serde(rename = "loop")]
    pub control_loop: LoopTiming,
    pub camera: CameraClock,
    pub servo: ServoTiming,
    /// Open websocket viewers.
    pub clients: usize,
    /// `null` when the console does not record (`--no-record`).
    pub recorder: Option<RecorderStatus>,
    pub video: VideoTiming,
    /// Each chamber's observer model, by the chamber's name (`backbone`, `spam1`..`spam3`).
    pub observer: std::collections::BTreeMap<String, ChamberObserver>,
    /// Where the observer's fill and vent curves came from.
    pub observer_curves: crate::control::identify::CurvesOrigin,
    /// While an identification run (`POST /api/observer/identify`) is under way: the chamber it
    /// is on (`backbone`, `spam1`..`spam3`, or `between chambers`); else `null`.
    pub observer_identifying: Option<String>,
    /// The DAQ link: `null` on a backend without one (the simulator).
    pub rig: Option<RigLink>,
}

/// The recorder: samples written, samples and messages dropped (the loop's full queue and the
/// recorder's full channels), the file's size on disk, and its flushes.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RecorderStatus {
    pub samples: u64,
    pub dropped: u64,
    pub bytes: u64,
    pub path: String,
    /// Why the recording stopped early, if it did.
    pub stopped: Option<String>,
    pub flushes: u64,
    pub flush_us: crate::control::stats::Summary,
}

/// The 500 Hz loop's timing.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct LoopTiming {
    /// Cycles per second, measured over the run.
    pub rate_hz: f64,
    pub lateness_us: crate::control::stats::Summary,
    pub compute_us: crate::control::stats::Summary,
    pub overruns: u64,
    pub cycles: u64,
    /// Samples the recorder's queue had no room for.
    pub dropped_samples: u64,
}

/// The camera's measured rate, and what a frame's capture stamp is (the glass-to-valve latency
/// starts from it).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct CameraClock {
    pub fps: f64,
    pub stamp: String,
}

/// Quantiles of a latency, ms: `null` before the first sample.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Quantiles {
    pub p50: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
}

/// The servo's latencies: from a frame's arrival, and from its capture stamp, to the setpoint
/// written because of it.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct ServoTiming {
    pub latency_ms: Quantiles,
    pub glass_to_valve_ms: Quantiles,
    pub frames: u64,
}

/// The video's latency, from capture to the websocket's send.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct VideoTiming {
    pub latency_ms: Quantiles,
    pub frames_sent: u64,
}

/// One chamber's pneumatic observer: its fill and vent curves as `[pressure Pa, rate at full
/// opening Pa/s]` over the bins it has learned, and its residual now.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ChamberObserver {
    pub fill: Vec<[f64; 2]>,
    pub vent: Vec<[f64; 2]>,
    pub residual_pa: f64,
    pub tolerance_pa: f64,
    pub ratio: f64,
    pub judged: bool,
    /// Its sensor's stuck rule: `learning` (its noise, over its first 2 s at rest), `on`, or
    /// `off` (it repeats itself more than half the time: quieter than its converter's step, or
    /// noise-free; then only the air balance catches it frozen).
    pub stuck_rule: String,
    /// With the rule on: the run of identical fresh readings it calls frozen.
    pub stuck_after_repeats: Option<u32>,
}

/// The DAQ link's health and speed.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RigLink {
    pub connected: bool,
    /// Complete poll cycles per second, recently.
    pub io_hz: f64,
    pub round_trip_ms: RoundTrip,
    pub transactions: u64,
    pub errors: u64,
    pub last_error: Option<String>,
}

/// A Modbus transaction's round trip, ms.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct RoundTrip {
    pub p50: f64,
    pub p99: f64,
}

/// The setpoints in force (`PUT /api/setpoints`), or those a pose or a goto set, Pa.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Setpoints {
    pub backbone_pa: f64,
    pub spam_pa: [f64; 3],
}

impl From<crate::control::Setpoints> for Setpoints {
    fn from(sp: crate::control::Setpoints) -> Self {
        Self {
            backbone_pa: sp.backbone_pa,
            spam_pa: sp.spam_pa,
        }
    }
}

/// A named pose, or the setpoints going to it set (`/api/poses`).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct NamedPose {
    pub name: String,
    pub backbone_pa: f64,
    pub spam_pa: [f64; 3],
}

/// `DELETE /api/poses/{name}`: the pose removed.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PoseRemoved {
    pub removed: String,
}

/// `POST /api/goto`: the setpoints set and the model's tip there, m.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct GotoAnswer {
    pub backbone_pa: f64,
    pub spam_pa: [f64; 3],
    pub tip_m: [f64; 3],
}

/// `POST /api/observer/identify`: the run is announced and under way.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct IdentifyStarted {
    /// How long it takes at most, s (a few minutes in practice).
    pub longest_s: f64,
    /// The announcement, as the events said it.
    pub message: String,
}

/// The loop's mode after an e-stop or a reset.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct ModeNow {
    pub mode: Mode,
}

/// `PUT /api/gripper`: the vacuum command and the load declared with it, kg.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct VacuumCommand {
    pub vacuum: bool,
    pub load_kg: Option<f64>,
}

/// `POST /api/control`: the lease id to present in `X-Softarm-Lease`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct LeaseGranted {
    pub lease: String,
}

/// `POST /api/target` without `wait_s` (202): the new target's number.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct TargetAccepted {
    pub target_id: u64,
}

/// How a target waited for with `wait_s` ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    Settled,
    /// Lost, refused, cleared, stopped by an e-stop or a manual command, or replaced.
    Lost,
    /// `wait_s` passed first.
    Timeout,
}

/// `POST /api/target?wait_s=`: how the move ended, after how long, and the error then, px.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct TargetOutcome {
    pub target_id: u64,
    pub outcome: Outcome,
    pub elapsed_s: f64,
    pub error_px: Option<[f64; 2]>,
}

/// `DELETE /api/target`: the servo is idle; the pressures hold.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ServoCleared {
    /// `idle`.
    pub servo: String,
}

/// `POST /api/calibrate`: the image Jacobian, px/Pa, the sPAM pressures it holds around, Pa,
/// and the body identified from its steps.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Calibrated {
    pub jacobian_px_per_pa: [[f64; 3]; 2],
    pub at_pa: [f64; 3],
    pub body: Option<BodyModel>,
}

/// `POST /api/jog`: the view's velocity set, px/s, and for how long it holds, s (0 when stopped).
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Jogging {
    pub velocity_px_s: [f64; 2],
    pub for_s: f64,
}

/// A recording in `GET /api/recordings`: its size, how long it runs (from the name's start
/// stamp to its last write; `null` for a name without a stamp), and whether it is being written.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Recording {
    pub name: String,
    pub bytes: u64,
    pub duration_s: Option<f64>,
    pub live: bool,
}

/// `POST /api/recordings/{name}/link`: a link the web viewer fetches without a token.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RecordingLink {
    /// `/files/{ticket}/{name}`.
    pub url: String,
    pub expires_s: u64,
}

/// `POST /api/recordings/marker`: when the note went into the live recording (the loop's
/// clock, s), and the recording's name.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Marked {
    pub time_s: f64,
    pub recording: String,
}

/// `POST /api/login` (with the session cookie) and `GET /api/session`: the role, and for the
/// session whether a cookie carried it (`false`: a bearer token).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Session {
    /// `operator` or `viewer`.
    pub role: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cookie: Option<bool>,
}

/// `POST /api/logout`: whether a session ended (`false`: the request carried none).
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct LoggedOut {
    pub logged_out: bool,
}

/// `GET /api/health`, without a token: the console is up.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Health {
    /// Always `ok`.
    pub status: &'static str,
    /// `sim` or `modbus`.
    pub backend: &'static str,
    /// The server's version.
    pub version: &'static str,
}
