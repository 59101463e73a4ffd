//! Calibration on the live robot: the loop's setpoints and the camera's frames behind
//! [`CalibrationRig`], waiting for the backbone first.

use super::*;
use crate::events::Level;

/// Waits, at most 15 s, for the backbone to reach its setpoint, and then a settling time.
/// Why a calibration does not run: the chambers are the identification run's.
const IDENTIFYING: &str = "the observer's identification run has the chambers";

/// Waits for the start-up calibration's moment: no identification run under way (one asked
/// before it has the chambers first), then the backbone at its setpoint, then the settle time.
pub(super) fn wait_for_backbone(ctx: &ServoContext) {
    while ctx.control.identify_running() && !ctx.servo.stop.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let start = Instant::now();
    while !ctx.servo.stop.load(Ordering::Acquire) && start.elapsed() < Duration::from_secs(15) {
        if let Some(s) = ctx.control.state.load() {
            let target = s.setpoint_pa[0];
            if (s.pressure_pa[0] - target).abs() <= 0.05 * target.max(1000.0) {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    sleep_unless_stopped(ctx, ctx.cfg.calibration_settle_s);
}

fn sleep_unless_stopped(ctx: &ServoContext, seconds: f64) {
    let end = Instant::now() + softarm_hardware::rig::wait(seconds);
    while Instant::now() < end && !ctx.servo.stop.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(10));
    }
}

pub(super) fn run_calibration(
    ctx: &ServoContext,
    last_seq: &mut u64,
    around_pa: [f64; 3],
) -> Result<Calibration, ServoError> {
    if ctx.halted() {
        return Err(ServoError::Halted);
    }
    if ctx.control.identify_running() {
        return Err(ServoError::Interrupted(IDENTIFYING));
    }
    ctx.servo.update(|s| *s = s.calibrating());
    ctx.event(
        Level::Info,
        format!("calibrating the image Jacobian around sPAM pressures {around_pa:.0?} Pa"),
    );
    let mut rig = LiveRig {
        ctx,
        claim: ctx.control.setpoints.claim(),
        last_seq: *last_seq,
        interrupted: None,
    };
    let result = calibrate_at(&mut rig, &ctx.cfg, around_pa);
    if result.is_ok() {
        // The chambers are back at the pose, and the arm still swings back from the last step.
        // Say "calibrated" once it has settled there: a click read from a frame mid-swing landed
        // beside its feature by the time the servo took it (tens of px when starved), and the
        // tracker then followed the table, or nothing.
        rig.wait_s(ctx.cfg.calibration_settle_s);
    }
    *last_seq = rig.last_seq;
    let result = match rig.interrupted {
        Some(why) => Err(ServoError::Interrupted(why)),
        None => result,
    };
    // Hand the sPAM setpoints (back where calibration started) to manual control.
    ctx.hand_back(rig.claim);
    let (rows, body) = result
        .as_ref()
        .ok()
        .map_or((None, None), |c| (Some(c.jacobian.rows()), c.body));
    ctx.servo.update(|s| *s = s.calibrated(rows, body));
    match &result {
        Ok(c) => ctx.event(
            Level::Info,
            format!("calibrated J = {:?} px/Pa; {}", c.jacobian.rows(), describe(c.body)),
        ),
        Err(e) => ctx.event(Level::Warn, format!("calibration failed: {e}")),
    }
    result
}

/// The live robot, for calibration: real time, real frames, and an operator who may interrupt.
struct LiveRig<'a> {
    ctx: &'a ServoContext,
    claim: Claim,
    last_seq: u64,
    interrupted: Option<&'static str>,
}

impl LiveRig<'_> {
    fn check(&mut self) {
        if self.interrupted.is_some() {
            return;
        }
        if self.ctx.servo.stop.load(Ordering::Acquire) {
            self.interrupted = Some("the console is stopping");
        } else if self.ctx.halted() {
            self.interrupted = Some("e-stop or fault");
        } else if self.ctx.control.identify_running() {
            self.interrupted = Some(IDENTIFYING);
        } else if !self.ctx.control.setpoints.holds(self.claim) {
            self.interrupted = Some("a manual command took over");
        }
    }
}

impl CalibrationRig for LiveRig<'_> {
    fn set_spam_pa(&mut self, pressures: [f64; 3]) {
        self.check();
        if self.interrupted.is_none() && !self.ctx.write(self.claim, pressures) {
            self.interrupted = Some("a manual command took over");
        }
    }

    fn measured_spam_pa(&mut self) -> [f64; 3] {
        self.ctx.measured_spam()
    }

    fn now_s(&mut self) -> f64 {
        self.ctx.now_s()
    }

    fn wait_s(&mut self, seconds: f64) {
        let end = Instant::now() + softarm_hardware::rig::wait(seconds);
        while Instant::now() < end {
            self.check();
            if self.interrupted.is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn frame(&mut self) -> Result<Frame, ServoError> {
        self.check();
        if let Some(why) = self.interrupted {
            return Err(ServoError::Interrupted(why));
        }
        let (frame, _) = self
            .ctx
            .camera
            .wait_frame(self.last_seq, Duration::from_secs(2))
            .ok_or_else(|| ServoError::Camera("none for 2 s".into()))?;
        self.last_seq = frame.seq;
        Ok((*frame).clone())
    }
}

/// The identified body, in words for the event log.
fn describe(body: Option<BodyModel>) -> String {
    match body {
        Some(b) => format!(
            "body {:.2} Hz, damping {:.2}, delay {:.0} ms (fit rms {:.3})",
            b.frequency_hz,
            b.damping,
            1e3 * b.delay_s,
            b.fit_rms
        ),
        None => "no body model identified (the predictor takes the image as current)".into(),
    }
}
