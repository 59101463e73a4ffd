//! What the control loop shares with everyone else, and what it publishes: its state, its
//! timing and its records, the setpoint arbiter, and the requests it takes (the e-stop, a
//! reset, a stop), each behind a method.

use super::observer;
use super::setpoints::SetpointArbiter;
use super::stats::Histogram;
use super::supervisor::{ActiveFault, FaultCode, MAX_FAULTS};
use crossbeam_queue::ArrayQueue;
use crossbeam_utils::atomic::AtomicCell;
use softarm_hardware::rig::Chamber;
use softarm_hardware::rig::ValveCommand;
use softarm_hardware::seqlock::SeqLock;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Manual,
    Servo,
    Estop,
    Fault,
}

/// The loop's state, published every cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlState {
    pub time_s: f64,
    pub mode: Mode,
    pub pressure_pa: [f64; 4],
    pub valid: [bool; 4],
    pub setpoint_pa: [f64; 4],
    pub valves: [ValveCommand; 4],
    pub faults: [Option<ActiveFault>; MAX_FAULTS],
    /// The model's tip and shape at the measured pressures.
    pub tip_m: [f64; 3],
    pub bend: [f64; 2],
    pub length_m: f64,
    pub vacuum: bool,
    pub holding: Option<bool>,
    pub cycles: u64,
}

impl ControlState {
    /// The e-stop, or a latched fault that vents. A stale setpoint source is neither: the loop
    /// holds the pressures and resumes by itself once the source beats again, so a servo run
    /// (whose writes are beats) rides through it.
    pub fn halted(&self) -> bool {
        match self.mode {
            Mode::Estop => true,
            Mode::Fault => self.faults.iter().flatten().any(|f| f.code != FaultCode::SetpointStale),
            _ => false,
        }
    }
}

/// One cycle's record for the recorder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub time_s: f64,
    pub measured_pa: [f64; 4],
    pub setpoint_pa: [f64; 4],
    pub valves: [ValveCommand; 4],
}

/// Loop timing, published every few cycles.
#[derive(Debug, Clone, Copy, Default)]
pub struct LoopStats {
    pub lateness_us: Histogram,
    pub compute_us: Histogram,
    pub overruns: u64,
    pub cycles: u64,
    pub started_s: f64,
    pub last_s: f64,
}

/// The answer to an identification request: the curves and what the run took, s, or why it
/// failed or was stopped.
pub type IdentifyAnswer = Result<(observer::curves::ObserverCurves, f64), String>;

/// The answer to a reset request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResetOutcome {
    Pending,
    Done,
    Refused(FaultCode),
}

/// What the control thread shares with everyone else.
#[derive(Debug)]
pub struct LoopHandle {
    pub setpoints: SetpointArbiter,
    /// Bumped by the setpoint source to show it is alive.
    heartbeat: AtomicU64,
    pub state: SeqLock<Option<ControlState>>,
    pub stats: SeqLock<LoopStats>,
    /// The pneumatic observer's models and residuals, published with the stats.
    pub observer: SeqLock<[observer::ChamberModel; 4]>,
    estop: AtomicBool,
    reset_request: AtomicU64,
    reset_answer: SeqLock<(u64, ResetOutcome)>,
    /// The gripper's vacuum command (lock-free).
    vacuum: AtomicCell<bool>,
    pub samples: ArrayQueue<Sample>,
    dropped_samples: AtomicU64,
    /// Whether a recorder drains `samples` (without one, the loop does not queue them).
    recording: AtomicBool,
    stop: AtomicBool,
    /// Requests for the observer's identification run (numbered as resets are), where the run
    /// is (0: none asked for; 1: asked for, or between chambers; else the chamber's index plus
    /// two), and its answer. The answer is written once, after a run, off the cycle path: a
    /// mutex is no hazard there.
    identify_request: AtomicU64,
    identifying: AtomicUsize,
    identify_answer: Mutex<Option<(u64, IdentifyAnswer)>>,
}

impl LoopHandle {
    pub fn new(queue: usize) -> Arc<Self> {
        Arc::new(Self {
            setpoints: SetpointArbiter::default(),
            heartbeat: AtomicU64::new(0),
            state: SeqLock::new(None),
            stats: SeqLock::new(LoopStats::default()),
            observer: SeqLock::new([observer::ChamberModel::default(); 4]),
            estop: AtomicBool::new(false),
            reset_request: AtomicU64::new(0),
            reset_answer: SeqLock::new((0, ResetOutcome::Done)),
            vacuum: AtomicCell::new(false),
            samples: ArrayQueue::new(queue.max(1)),
            dropped_samples: AtomicU64::new(0),
            recording: AtomicBool::new(true),
            stop: AtomicBool::new(false),
            identify_request: AtomicU64::new(0),
            identifying: AtomicUsize::new(0),
            identify_answer: Mutex::new(None),
        })
    }

    pub fn beat(&self) {
        self.heartbeat.fetch_add(1, Ordering::Relaxed);
    }

    /// Latches the e-stop (the loop vents every chamber at its next cycle) and ends any claim
    /// on the setpoints, so a servo run stops writing at once. True if this press latched it.
    pub fn estop(&self) -> bool {
        let newly = !self.estop.swap(true, Ordering::AcqRel);
        self.setpoints.release();
        newly
    }

    /// The loop's side of the e-stop: whether it was pressed since the loop last looked.
    pub(super) fn take_estop(&self) -> bool {
        self.estop.swap(false, Ordering::AcqRel)
    }

    /// Whether the e-stop is pressed and not yet taken by the loop (the identification run
    /// stops on it; the loop's next cycle then latches it).
    pub(super) fn estop_pressed(&self) -> bool {
        self.estop.load(Ordering::Acquire)
    }

    /// Asks the loop to run the observer's identification (between two cycles: it hands the
    /// rig to the run, and takes it back vented); the request's number, or none while a run is
    /// asked for or under way already.
    pub fn request_identify(&self) -> Option<u64> {
        self.identifying
            .compare_exchange(0, 1, Ordering::AcqRel, Ordering::Acquire)
            .ok()?;
        Some(self.identify_request.fetch_add(1, Ordering::AcqRel) + 1)
    }

    pub(super) fn identify_requested(&self) -> u64 {
        self.identify_request.load(Ordering::Acquire)
    }

    /// The run is on `chamber` (none: between chambers, or resting before the first).
    pub(super) fn set_identifying(&self, chamber: Option<Chamber>) {
        self.identifying
            .store(chamber.map_or(1, |c| c.index() + 2), Ordering::Release);
    }

    /// Whether an identification run is asked for or under way.
    pub fn identify_running(&self) -> bool {
        self.identifying.load(Ordering::Acquire) != 0
    }

    /// The chamber the identification run is on, while it is on one.
    pub fn identifying_chamber(&self) -> Option<Chamber> {
        let at = self.identifying.load(Ordering::Acquire);
        at.checked_sub(2).and_then(|i| Chamber::ALL.get(i).copied())
    }

    /// The run's end: its answer, and no run under way.
    pub(super) fn answer_identify(&self, request: u64, answer: IdentifyAnswer) {
        *self.identify_answer.lock().unwrap_or_else(PoisonError::into_inner) = Some((request, answer));
        self.identifying.store(0, Ordering::Release);
    }

    /// The answer to identification request `request`, once the run has ended (taken: it is
    /// given once).
    pub fn take_identify_answer(&self, request: u64) -> Option<IdentifyAnswer> {
        let mut answer = self.identify_answer.lock().unwrap_or_else(PoisonError::into_inner);
        match answer.take() {
            Some((n, a)) if n == request => Some(a),
            other => {
                *answer = other;
                None
            }
        }
    }

    /// Asks the loop to release its latches; returns the request's number, which its answer
    /// ([`Self::reset_answer`]) carries.
    pub fn request_reset(&self) -> u64 {
        self.reset_request.fetch_add(1, Ordering::AcqRel) + 1
    }

    /// The newest reset request's number (the loop's side).
    pub(super) fn reset_requested(&self) -> u64 {
        self.reset_request.load(Ordering::Acquire)
    }

    pub(super) fn answer_reset(&self, request: u64, outcome: ResetOutcome) {
        self.reset_answer.store((request, outcome));
    }

    /// The loop's answer to the newest reset it has taken: its number, and the outcome.
    pub fn reset_answer(&self) -> (u64, ResetOutcome) {
        self.reset_answer.load()
    }

    /// How many beats the setpoint source has given.
    pub(super) fn heartbeat(&self) -> u64 {
        self.heartbeat.load(Ordering::Relaxed)
    }

    /// Queues a cycle's record for the recorder, while one drains the queue; a full queue drops
    /// it, counted.
    pub(super) fn record(&self, sample: Sample) {
        if self.recording() && self.samples.push(sample).is_err() {
            self.dropped_samples.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// The records the queue dropped, full.
    pub fn dropped_samples(&self) -> u64 {
        self.dropped_samples.load(Ordering::Relaxed)
    }

    /// Whether the loop queues its records: a recorder that stops says so, and the queue is left
    /// alone.
    pub fn recording(&self) -> bool {
        self.recording.load(Ordering::Relaxed)
    }

    pub fn stop_recording(&self) {
        self.recording.store(false, Ordering::Relaxed);
    }

    /// Commands the gripper's vacuum on or off (the loop applies it at its next cycle).
    pub fn command_vacuum(&self, on: bool) {
        self.vacuum.store(on);
    }

    pub(super) fn vacuum(&self) -> bool {
        self.vacuum.load()
    }

    /// Asks the loop (and every thread that watches this) to stop.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
    }

    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }
}

/// Faults as the state object lists them.
pub fn fault_list(state: &ControlState) -> impl Iterator<Item = &ActiveFault> {
    state.faults.iter().flatten()
}
