//! What the servo thread shares with the API: the request queue in, the status out, the
//! latencies, and the newest jog command and settings.

use super::super::body::BodyModel;
use super::super::jog::JogCommand;
use super::super::{ServoConfig, ServoError, ServoState};
use super::Calibration;
use crate::control::stats::Histogram;
use crate::vision::ImagePoint;
use crossbeam_queue::ArrayQueue;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

/// Something asked of the servo thread.
#[derive(Debug)]
pub enum Request {
    Target {
        id: u64,
        at: ImagePoint,
    },
    Calibrate {
        around: Around,
        reply: tokio::sync::oneshot::Sender<Result<Calibration, ServoError>>,
        /// Whether its caller may still have the arm moved for it, asked when it starts (it
        /// may have queued behind another): the control lease still where it was when asked.
        allowed: StillAllowed,
    },
}

/// A check made when a queued request starts, not only when it was asked.
pub struct StillAllowed(pub Box<dyn Fn() -> bool + Send>);

impl StillAllowed {
    /// No check: a caller with no lease to lose (a benchmark's own console).
    pub fn always() -> Self {
        Self(Box::new(|| true))
    }
}

impl std::fmt::Debug for StillAllowed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("StillAllowed(..)")
    }
}

/// Where to calibrate the image Jacobian.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Around {
    /// The servo's rest pose: straight, every sPAM at `servo.min_pressure_pa` (the paper's
    /// zero-pressure calibration when that is 0).
    Rest,
    /// These sPAM pressures, Pa.
    Pressures([f64; 3]),
    /// The pose held now: the sPAM setpoints in force, each at least the servo's minimum (so a
    /// straight arm calibrates at the rest pose) and with room for the perturbation on top.
    Current,
}

/// What the servo is doing, for the state object and the page's overlays.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ServoStatus {
    pub state: ServoState,
    /// The target request this status is about (0: none yet).
    pub target_id: u64,
    /// The tracked feature's pixel, and its error from the image centre.
    pub target_px: Option<[f64; 2]>,
    pub error_px: Option<[f64; 2]>,
    /// The track box: left, top, width, height, pixels.
    pub box_px: Option<[f64; 4]>,
    pub jacobian_px_per_pa: Option<[[f64; 3]; 2]>,
    /// The body the last calibration identified.
    pub body: Option<BodyModel>,
    pub calibrating: bool,
    /// Control-clock time the current target was set, and when it first settled.
    pub started_s: Option<f64>,
    pub settled_s: Option<f64>,
    /// Control-clock time of the frame the error entered the settling band, while it stays
    /// there (None outside it): "settled" is this moment, the verdict comes
    /// `servo.settle_frames` later.
    pub in_band_s: Option<f64>,
    pub broyden_updates: u32,
    /// A jog is steering the view (see [`super::jog`]).
    pub jogging: bool,
}

impl Default for ServoStatus {
    fn default() -> Self {
        Self {
            state: ServoState::Idle,
            target_id: 0,
            target_px: None,
            error_px: None,
            box_px: None,
            jacobian_px_per_pa: None,
            body: None,
            calibrating: false,
            started_s: None,
            settled_s: None,
            in_band_s: None,
            broyden_updates: 0,
            jogging: false,
        }
    }
}

/// The status's transitions, each by name: what a change keeps of the status before it.
impl ServoStatus {
    /// A run ended (cleared, stopped, its camera failed): `state`, with the target's number and
    /// the calibration kept.
    pub fn ended(&self, state: ServoState) -> Self {
        Self {
            state,
            target_id: self.target_id,
            jacobian_px_per_pa: self.jacobian_px_per_pa,
            body: self.body,
            ..Self::default()
        }
    }

    /// A jog steers the view: any run's status ends, the calibration stays.
    pub fn jogging(&self) -> Self {
        Self {
            jogging: true,
            ..self.ended(ServoState::Idle)
        }
    }

    /// Target `id` refused for want of a calibration: the rest stays as it was.
    pub fn uncalibrated(&self, id: u64) -> Self {
        Self {
            state: ServoState::Lost,
            target_id: id,
            ..self.clone()
        }
    }

    /// Target `id` refused as its session started, with the calibration it would have used.
    pub fn refused(id: u64, jacobian_px_per_pa: [[f64; 3]; 2], body: Option<BodyModel>) -> Self {
        Self {
            state: ServoState::Lost,
            target_id: id,
            jacobian_px_per_pa: Some(jacobian_px_per_pa),
            body,
            ..Self::default()
        }
    }

    /// Target `id` tracked, from the feature at `target_px`, set at `started_s` (control clock).
    pub fn tracking(
        id: u64,
        target_px: [f64; 2],
        started_s: f64,
        jacobian_px_per_pa: [[f64; 3]; 2],
        body: Option<BodyModel>,
    ) -> Self {
        Self {
            state: ServoState::Tracking,
            target_id: id,
            target_px: Some(target_px),
            started_s: Some(started_s),
            jacobian_px_per_pa: Some(jacobian_px_per_pa),
            body,
            ..Self::default()
        }
    }

    /// A calibration starts: only the target's number stays.
    pub fn calibrating(&self) -> Self {
        Self {
            target_id: self.target_id,
            calibrating: true,
            ..Self::default()
        }
    }

    /// A calibration ended, with what it found (None: it failed, and nothing is calibrated).
    pub fn calibrated(&self, jacobian_px_per_pa: Option<[[f64; 3]; 2]>, body: Option<BodyModel>) -> Self {
        Self {
            target_id: self.target_id,
            jacobian_px_per_pa,
            body,
            ..Self::default()
        }
    }
}

/// The servo's request queue is full: the thread has not taken the last requests yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("too many servo requests queued")]
pub struct QueueFull;

/// What the servo thread shares with the API: a request queue in, the status out as a watch
/// channel (the thread is not the real-time loop, so it may take the channel's short lock).
#[derive(Debug)]
pub struct ServoHandle {
    pub(super) requests: ArrayQueue<Request>,
    status: tokio::sync::watch::Sender<ServoStatus>,
    pub(super) latency_us: Mutex<Histogram>,
    /// From each frame's capture stamp to the setpoint written because of it, microseconds.
    pub(super) glass_to_valve_us: Mutex<Histogram>,
    next_id: AtomicU64,
    /// The newest jog command; the thread reads it each frame.
    pub(super) jog: Mutex<Option<JogCommand>>,
    /// A new `[servo]` from the live settings, for the thread to take at its next frame.
    pub(super) config: Mutex<Option<ServoConfig>>,
    pub stop: AtomicBool,
}

pub(super) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl ServoHandle {
    pub fn new() -> Arc<Self> {
        Arc::new(Self {
            requests: ArrayQueue::new(32),
            status: tokio::sync::watch::Sender::new(ServoStatus::default()),
            latency_us: Mutex::new(Histogram::default()),
            glass_to_valve_us: Mutex::new(Histogram::default()),
            next_id: AtomicU64::new(1),
            jog: Mutex::new(None),
            config: Mutex::new(None),
            stop: AtomicBool::new(false),
        })
    }

    pub fn status(&self) -> ServoStatus {
        self.status.borrow().clone()
    }

    /// The status as it changes, to await instead of polling.
    pub fn watch_status(&self) -> tokio::sync::watch::Receiver<ServoStatus> {
        self.status.subscribe()
    }

    /// Frame-to-setpoint latency so far, microseconds.
    pub fn latency(&self) -> Histogram {
        *lock(&self.latency_us)
    }

    /// Glass-to-valve latency so far, microseconds: from each frame's capture stamp (on the
    /// simulator, mid-exposure; from a capture device, the driver's timestamp) to the setpoint
    /// written because of it, both on the rig's clock. It holds `latency` and everything before
    /// the frame reached the servo: exposure, transfer, encoding and the wait for the thread.
    pub fn glass_to_valve(&self) -> Histogram {
        *lock(&self.glass_to_valve_us)
    }

    /// Queues a target; returns its id.
    pub fn request_target(&self, at: ImagePoint) -> Result<u64, QueueFull> {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        self.requests.push(Request::Target { id, at }).map_err(|_| QueueFull)?;
        Ok(id)
    }

    pub fn request(&self, request: Request) -> Result<(), QueueFull> {
        self.requests.push(request).map_err(|_| QueueFull)
    }

    /// Jogs (or, with a zero velocity, stops jogging) from the next frame on.
    pub fn jog(&self, command: JogCommand) {
        *lock(&self.jog) = Some(command);
    }

    /// Ends any jog at the next frame (a clear, an e-stop, a target).
    pub fn stop_jog(&self) {
        *lock(&self.jog) = None;
    }

    /// The servo's settings from the next frame on: a run under way takes the gains and limits
    /// at once; the tracker choice applies from the next target.
    pub fn set_config(&self, cfg: ServoConfig) {
        *lock(&self.config) = Some(cfg);
    }

    /// Ends the status of a run that a clear or an e-stop stopped (the run itself notices the
    /// lapsed claim at its next frame), or of a lost target.
    pub fn clear_status(&self) {
        self.update(|s| *s = s.ended(ServoState::Idle));
    }

    pub(super) fn update(&self, change: impl FnOnce(&mut ServoStatus)) {
        self.status.send_modify(change);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_transition_keeps_what_it_names_and_nothing_else() {
        let j = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let running = ServoStatus {
            state: ServoState::Settled,
            target_id: 7,
            target_px: Some([10.0, 20.0]),
            error_px: Some([1.0, -1.0]),
            box_px: Some([0.0, 0.0, 30.0, 30.0]),
            jacobian_px_per_pa: Some(j),
            started_s: Some(1.0),
            settled_s: Some(2.0),
            in_band_s: Some(1.9),
            broyden_updates: 3,
            ..ServoStatus::default()
        };
        let calibration = |s: &ServoStatus| (s.target_id, s.jacobian_px_per_pa, s.body);
        let ended = running.ended(ServoState::Lost);
        assert_eq!(
            (ended.state, calibration(&ended)),
            (ServoState::Lost, (7, Some(j), None))
        );
        assert_eq!(
            ServoStatus {
                state: ServoState::Lost,
                ..ServoStatus::default()
            },
            ServoStatus {
                target_id: 0,
                jacobian_px_per_pa: None,
                ..ended.clone()
            },
            "a run's status outlived its end"
        );
        let jog = running.jogging();
        assert!(jog.jogging && jog.state == ServoState::Idle && jog.target_px.is_none());
        assert_eq!(calibration(&jog), (7, Some(j), None));
        let refused = running.uncalibrated(8);
        assert_eq!((refused.state, refused.target_id), (ServoState::Lost, 8));
        assert_eq!(
            refused.error_px, running.error_px,
            "an uncalibrated refusal keeps the rest"
        );
        let tracking = ServoStatus::tracking(9, [5.0, 6.0], 3.0, j, None);
        assert_eq!(
            (
                tracking.state,
                tracking.target_px,
                tracking.started_s,
                tracking.error_px
            ),
            (ServoState::Tracking, Some([5.0, 6.0]), Some(3.0), None)
        );
        let calibrating = running.calibrating();
        assert!(calibrating.calibrating && calibrating.jacobian_px_per_pa.is_none());
        assert_eq!(calibrating.target_id, 7);
        let failed = calibrating.calibrated(None, None);
        assert!(!failed.calibrating && failed.jacobian_px_per_pa.is_none() && failed.target_id == 7);
        assert_eq!(ServoStatus::refused(10, j, None).jacobian_px_per_pa, Some(j));
    }
}
