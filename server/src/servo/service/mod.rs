//! The live visual servo: its own thread, woken by each camera frame. It tracks the clicked
//! feature, runs the control law and writes the sPAM setpoints; the backbone stays the
//! operator's. Requests (target, clear, calibrate) arrive through a queue; the status and the
//! frame-to-setpoint latency are published for the API.
//!
//! The servo writes the sPAM setpoints through the control side's arbiter
//! ([`crate::control::SetpointArbiter`]): each run claims them, and a manual write, a clear or
//! an e-stop ends the claim; the run notices at its next frame and ends without writing again.

use super::body::BodyModel;
use super::calibrate::{calibrate_at, rest_pose, Calibration, CalibrationRig};
use super::jog::JogRun;
use super::session::{ArmLimits, KnownRobot, ServoSession};
use super::{ServoConfig, ServoError, ServoState};
use crate::camera::CameraHandle;
use crate::control::{Claim, LoopHandle};
use crate::events::Level;
use crate::record::{RecorderInputs, ServoSample};
use crate::vision::tracker::TrackerKind;
use softarm_hardware::rig::Frame;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

mod calibration;
mod shared;
use calibration::{run_calibration, wait_for_backbone};
use shared::lock;
pub use shared::{Around, QueueFull, Request, ServoHandle, ServoStatus, StillAllowed};

/// Everything the servo thread needs.
#[derive(Debug, Clone)]
pub struct ServoContext {
    pub servo: Arc<ServoHandle>,
    pub control: Arc<LoopHandle>,
    pub camera: Arc<CameraHandle>,
    pub cfg: ServoConfig,
    pub kind: TrackerKind,
    /// The arm's limits, its model and the camera's principal point.
    pub arm: ArmLimits,
    pub recorder: Option<RecorderInputs>,
    /// Events for websocket viewers (JSON text).
    pub events: Option<crate::events::Events>,
    /// Calibrate once the backbone is up, before the first target (the simulator's default).
    pub calibrate_at_start: bool,
    /// A calibration made in advance (benchmarks), instead of one at start.
    pub calibration: Option<Calibration>,
}

impl ServoContext {
    fn now_s(&self) -> f64 {
        self.control.state.load().map_or(0.0, |s| s.time_s)
    }

    /// Tells the operator, through the console's one event path (or the log alone, in a
    /// lockstep run that has none).
    fn event(&self, level: Level, message: String) {
        match &self.events {
            Some(events) => events.send(level, message),
            None => tracing::info!("servo: {message}"),
        }
    }

    fn measured_spam(&self) -> [f64; 3] {
        self.view().spam_pa
    }

    fn halted(&self) -> bool {
        self.view().halted
    }

    /// What a frame needs of the loop, read once so that it all comes from one cycle.
    fn view(&self) -> LoopView {
        let state = self.control.state.load();
        LoopView {
            time_s: state.map_or(0.0, |s| s.time_s),
            spam_pa: state.map_or([0.0; 3], |s| softarm_hardware::rig::measured_spams(&s.pressure_pa)),
            halted: state.is_some_and(|s| s.halted()),
        }
    }

    /// Writes the sPAM setpoints while `claim` stands. The servo is the setpoint source then,
    /// so its writes are also its signs of life to the loop's watchdog.
    fn write(&self, claim: Claim, spam_pa: [f64; 3]) -> bool {
        if !spam_pa.iter().all(|p| p.is_finite()) {
            // Never a setpoint the loop cannot regulate to: the arm holds what it had.
            self.hand_back(claim);
            self.event(
                Level::Error,
                format!("the servo computed sPAM setpoints {spam_pa:?}; it stops, and the arm holds"),
            );
            return false;
        }
        let written = self.control.setpoints.write_claimed(claim, spam_pa);
        if written {
            self.control.beat();
        }
        written
    }

    /// Hands the sPAM setpoints back to manual control, holding them, if `claim` still stands.
    fn hand_back(&self, claim: Claim) {
        if self.control.setpoints.holds(claim) {
            self.control.setpoints.release();
        }
    }

    /// What [`Around`] means now.
    fn resolve(&self, around: Around) -> [f64; 3] {
        match around {
            Around::Rest => rest_pose(&self.cfg),
            Around::Pressures(p) => p,
            Around::Current => {
                let held = self.control.setpoints.load().0.spam_pa;
                let top = (self.arm.max_spam_pa - self.cfg.calibration_step_pa).max(self.cfg.min_pressure_pa);
                held.map(|p| p.clamp(self.cfg.min_pressure_pa, top))
            }
        }
    }
}

/// One control cycle's state, as the servo uses it.
#[derive(Debug, Clone, Copy)]
struct LoopView {
    time_s: f64,
    /// The measured sPAM pressures (NaN and negative readings as 0).
    spam_pa: [f64; 3],
    halted: bool,
}

/// An active servo run.
struct Active {
    session: ServoSession,
    claim: Claim,
    id: u64,
}

/// The servo thread's body: runs until `servo.stop`.
pub fn run(ctx: &ServoContext) {
    let mut ctx = ctx.clone();
    let mut jog: Option<JogRun> = None;
    let mut last_seq = 0;
    let mut calibration: Option<Calibration> = ctx.calibration;
    let mut active: Option<Active> = None;
    if let Some(c) = calibration {
        ctx.servo.update(|s| {
            s.jacobian_px_per_pa = Some(c.jacobian.rows());
            s.body = c.body;
        });
    }
    if ctx.calibrate_at_start {
        loop {
            wait_for_backbone(&ctx);
            if ctx.servo.stop.load(Ordering::Acquire) {
                break;
            }
            let result = run_calibration(&ctx, &mut last_seq, rest_pose(&ctx.cfg));
            // An identification run asked for meanwhile took the chambers: calibrate after it.
            if result.is_err() && ctx.control.identify_running() {
                continue;
            }
            calibration = result.ok();
            break;
        }
    }
    while !ctx.servo.stop.load(Ordering::Acquire) {
        if let Some(cfg) = lock(&ctx.servo.config).take() {
            ctx.kind = cfg.tracker;
            ctx.cfg = cfg;
        }
        let ctx = &ctx;
        let Some((frame, published)) = ctx.camera.wait_frame(last_seq, Duration::from_millis(100)) else {
            // A camera that delivers nothing stops the servo: it would steer blind.
            if let (Some(run), Some((why, _))) = (&active, ctx.camera.fault()) {
                ctx.hand_back(run.claim);
                ctx.servo.update(|s| *s = s.ended(ServoState::Lost));
                ctx.event(
                    Level::Warn,
                    format!(
                        "target {}: camera fault ({why}): servo stopped, holding the pressures",
                        run.id
                    ),
                );
                active = None;
            }
            continue;
        };
        last_seq = frame.seq;
        while let Some(request) = ctx.servo.requests.pop() {
            match request {
                Request::Target { id, at } => {
                    // A target ends a jog: the jog's run goes at the check below.
                    ctx.servo.stop_jog();
                    let (u, v) = (at.u(), at.v());
                    let Some(cal) = calibration else {
                        ctx.servo.update(|s| *s = s.uncalibrated(id));
                        ctx.event(
                            Level::Warn,
                            "target refused: the image Jacobian is not calibrated".into(),
                        );
                        continue;
                    };
                    let view = ctx.view();
                    match ServoSession::start(
                        &ctx.cfg,
                        ctx.kind,
                        cal,
                        &frame,
                        at,
                        view.spam_pa,
                        KnownRobot {
                            arm: ctx.arm,
                            valves: KnownRobot::valves_from(&ctx.control.observer.load()),
                        },
                    ) {
                        Ok(session) => {
                            if let Some(why) = session.fallback {
                                ctx.event(Level::Warn, format!("target {id}: {why}"));
                            }
                            let claim = ctx.control.setpoints.claim();
                            active = Some(Active { session, claim, id });
                            let t = view.time_s;
                            ctx.servo.update(|s| {
                                *s = ServoStatus::tracking(id, [u, v], t, cal.jacobian.rows(), cal.body);
                            });
                            ctx.event(
                                Level::Info,
                                format!("target {id}: servoing the feature at ({u:.1}, {v:.1}) px to the image centre"),
                            );
                        }
                        Err(e) => {
                            ctx.servo
                                .update(|s| *s = ServoStatus::refused(id, cal.jacobian.rows(), cal.body));
                            ctx.event(Level::Warn, format!("target {id} refused: {e}"));
                        }
                    }
                }
                // Its caller gave up (its connection closed, or its 180 s passed) while it
                // queued: nobody waits for it, so it does not move the arm (#29).
                Request::Calibrate { reply, .. } if reply.is_closed() => {
                    ctx.event(Level::Note, "a calibration whose caller has gone is dropped".into());
                }
                // The control lease changed hands while it queued: its caller no longer commands.
                Request::Calibrate { reply, allowed, .. } if !(allowed.0)() => {
                    ctx.event(
                        Level::Note,
                        "a calibration asked before the control lease changed hands is dropped".into(),
                    );
                    let _ = reply.send(Err(ServoError::Dropped(
                        "the control lease changed hands while it queued",
                    )));
                }
                Request::Calibrate { around, reply, .. } => {
                    active = None;
                    let result = run_calibration(ctx, &mut last_seq, ctx.resolve(around));
                    if let Ok(c) = result {
                        calibration = Some(c);
                    }
                    let _ = reply.send(result);
                }
            }
        }
        jog = step_jog(ctx, jog, &mut active, calibration, &frame);
        if let Some(run) = &mut active {
            if !step_active(ctx, run, &frame, published) {
                active = None;
            }
        }
    }
}

/// One frame of jogging: starts, steps or ends the jog by the newest command; answers the run
/// that goes on.
fn step_jog(
    ctx: &ServoContext,
    run: Option<JogRun>,
    active: &mut Option<Active>,
    calibration: Option<Calibration>,
    frame: &Frame,
) -> Option<JogRun> {
    let command = (*lock(&ctx.servo.jog)).filter(|c| c.active(Instant::now()));
    let end = |run: Option<JogRun>, why: Option<String>| {
        if let Some(r) = run {
            ctx.hand_back(r.claim);
            ctx.servo.update(|s| s.jogging = false);
            ctx.event(
                Level::Info,
                why.unwrap_or_else(|| "jog: released; holding the pose".into()),
            );
        }
        None
    };
    let Some(command) = command else {
        return end(run, None);
    };
    if ctx.halted() {
        ctx.servo.stop_jog();
        return end(run, Some("jog: stopped by the e-stop or a fault".into()));
    }
    let mut run = match run {
        Some(r) => r,
        None => {
            let Some(cal) = calibration else {
                ctx.servo.stop_jog();
                ctx.event(Level::Warn, "jog refused: the image Jacobian is not calibrated".into());
                return None;
            };
            if let Some(a) = active.take() {
                ctx.event(Level::Info, format!("target {}: the jog takes over", a.id));
            }
            let claim = ctx.control.setpoints.claim();
            let held = ctx.control.setpoints.load().0.spam_pa;
            ctx.servo.update(|s| *s = s.jogging());
            ctx.event(Level::Info, "jog: steering the view".into());
            JogRun::new(claim, held, cal.jacobian, ctx.arm.model, ctx.arm.max_spam_pa)
        }
    };
    let pressures = run.step(&ctx.cfg, command.velocity_px_s, frame.time_s);
    if !ctx.write(run.claim, pressures) {
        // A manual command, a calibration or the e-stop took the setpoints.
        ctx.servo.stop_jog();
        ctx.servo.update(|s| s.jogging = false);
        return None;
    }
    Some(run)
}

/// One frame of an active run; false when the run has ended.
fn step_active(ctx: &ServoContext, run: &mut Active, frame: &Frame, published: Instant) -> bool {
    if !ctx.control.setpoints.holds(run.claim) {
        // A manual command, a clear or the e-stop took the setpoints back (and said so).
        ctx.servo.clear_status();
        return false;
    }
    let view = ctx.view();
    if view.halted {
        ctx.hand_back(run.claim);
        ctx.servo.clear_status();
        ctx.event(Level::Warn, format!("target {}: servo stopped by a fault", run.id));
        return false;
    }
    let out = match run.session.on_frame(&ctx.cfg, frame, view.spam_pa) {
        Ok(out) => out,
        Err(e) => {
            ctx.event(Level::Warn, format!("target {}: tracking failed: {e}", run.id));
            return true;
        }
    };
    match run.session.take_plan_news() {
        Some(crate::servo::plan::PlanNews::Planned(plan)) => ctx.event(
            Level::Info,
            format!(
                "target {}: planned the move to {:.0?} Pa, full open {:.2?} s, settling in {:.2} s by the plan",
                run.id,
                plan.target_pa,
                plan.full_open_s,
                plan.predicted_s()
            ),
        ),
        Some(crate::servo::plan::PlanNews::NoPlan(why)) => {
            ctx.event(Level::Warn, format!("target {}: {why}; ibvs steps instead", run.id))
        }
        None => {}
    }
    let state = out.step.state;
    if !out.step.pressures_pa.iter().all(|p| p.is_finite()) {
        // Said with what the law had, so that the cause can be found; the arm holds.
        ctx.hand_back(run.claim);
        ctx.servo.clear_status();
        ctx.event(
            Level::Error,
            format!(
                "target {}: the law computed {:?} from the frame at {:.3} s (sPAMs at {:?} Pa, track {:?}); the servo stops, and the arm holds",
                run.id, out.step, frame.time_s, view.spam_pa, out.track
            ),
        );
        return false;
    }
    let still_owner = state == ServoState::Lost || ctx.write(run.claim, out.step.pressures_pa);
    let latency_us = published.elapsed().as_secs_f64() * 1e6;
    lock(&ctx.servo.latency_us).record(latency_us);
    if still_owner && state != ServoState::Lost {
        // The rig's clock as the loop last published it (at most one cycle old).
        let glass_us = (ctx.now_s() - frame.time_s) * 1e6;
        if glass_us.is_finite() && glass_us >= 0.0 {
            lock(&ctx.servo.glass_to_valve_us).record(glass_us);
        }
    }
    if !still_owner {
        return false;
    }
    let t = view.time_s;
    let error = out.track.map(|_| out.step.error_px);
    let box_px = out.track.map(|tr| {
        [
            tr.center[0] - 0.5 * tr.size,
            tr.center[1] - 0.5 * tr.size,
            tr.size,
            tr.size,
        ]
    });
    if out.step.broyden_update {
        ctx.event(
            Level::Info,
            format!("Broyden update of J: {:?} px/Pa", run.session.jacobian().rows()),
        );
    }
    let mut first_settle = false;
    ctx.servo.update(|s| {
        s.state = state;
        s.target_px = out.track.map(|tr| tr.center).or(s.target_px);
        s.error_px = error.or(s.error_px);
        s.box_px = box_px;
        s.jacobian_px_per_pa = Some(run.session.jacobian().rows());
        s.broyden_updates = run.session.broyden_updates();
        s.in_band_s = if out.step.in_band {
            s.in_band_s.or(Some(t))
        } else {
            None
        };
        if state == ServoState::Settled && s.settled_s.is_none() {
            s.settled_s = Some(t);
            first_settle = true;
        }
    });
    if let Some(r) = &ctx.recorder {
        r.servo(ServoSample {
            time_s: frame.time_s,
            error_px: error,
            box_px,
        });
    }
    if first_settle {
        ctx.event(
            Level::Info,
            format!(
                "target {}: settled, error ({:.1}, {:.1}) px",
                run.id, out.step.error_px[0], out.step.error_px[1]
            ),
        );
    }
    if state == ServoState::Lost {
        // Hold: the last servo setpoints become the manual ones.
        ctx.hand_back(run.claim);
        ctx.event(
            Level::Warn,
            format!("target {}: the feature is lost; holding the pressures", run.id),
        );
        return false;
    }
    true
}

/// Starts the servo thread.
pub fn spawn(ctx: ServoContext) -> anyhow::Result<std::thread::JoinHandle<()>> {
    use anyhow::Context as _;
    std::thread::Builder::new()
        .name("servo".into())
        .spawn(move || run(&ctx))
        .context("cannot start the servo thread")
}
