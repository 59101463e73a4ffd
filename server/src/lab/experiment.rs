//! The step-response experiment (paper Fig. 11c-d), in lockstep on the simulator: settle on a
//! target, step the desired image point by a fixed offset, and log the pixel error and the
//! pressures. The baselines start from the same state (a copy of the robot): the time-optimal
//! open-loop input to the servo's final pressures ([`super::optimum`]), those pressures
//! commanded at once (one pressure-loop step), and the paper's own law.

use super::lockstep::LockstepRobot;
use crate::config::Config;
use crate::control::Source;
use crate::servo::calibrate::{calibrate, calibrate_at, Calibration, CalibrationRig as _};
use crate::servo::session::ServoSession;
use crate::servo::ServoState;

/// One run after the step, frame by frame (time from the step, s).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct StepTrace {
    pub time_s: Vec<f64>,
    pub error_px: Vec<[f64; 2]>,
    pub command_pa: Vec<[f64; 3]>,
    pub measured_pa: Vec<[f64; 3]>,
}

impl StepTrace {
    fn norms(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.time_s
            .iter()
            .zip(&self.error_px)
            .map(|(t, e)| (*t, e[0].hypot(e[1])))
    }

    /// The first time the error falls to `fraction` of `step_px`.
    pub fn rise_s(&self, step_px: f64, fraction: f64) -> Option<f64> {
        self.norms().find(|(_, e)| *e <= fraction * step_px).map(|(t, _)| t)
    }

    /// The time after which the error stays within `fraction` of `step_px` to the end.
    pub fn settle_s(&self, step_px: f64, fraction: f64) -> Option<f64> {
        let mut settled_at = None;
        for (t, e) in self.norms() {
            if e > fraction * step_px || !e.is_finite() {
                settled_at = None;
            } else if settled_at.is_none() {
                settled_at = Some(t);
            }
        }
        settled_at
    }
}

/// Both runs and their figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StepExperiment {
    pub target: String,
    pub offset_px: [f64; 2],
    pub jacobian_px_per_pa: [[f64; 3]; 2],
    pub final_pa: [f64; 3],
    pub servo: StepTrace,
    /// The time-optimal open-loop input, found by search and replayed with the tracker.
    pub optimum: StepTrace,
    pub optimum_search: super::optimum::Optimum,
    /// The final pressures commanded at once (one pressure-loop setpoint step).
    pub pi_step: StepTrace,
    /// The paper's law (constant J calibrated at zero pressure, fixed gain) from the same start;
    /// it ends early if the law loses the target.
    pub paper_law: StepTrace,
    /// The fixed gain that did best for the paper's law.
    pub paper_law_gain: f64,
}

impl StepExperiment {
    pub fn step_px(&self) -> f64 {
        self.offset_px[0].hypot(self.offset_px[1])
    }
}

/// The shared prefix: inflate the backbone, calibrate J, servo `target` to the centre and hold;
/// with `calibrate_at_pose`, then calibrate J around that pose and track the target afresh.
fn prefix(
    config: &Config,
    target: &str,
    calibrate_at_pose: bool,
) -> anyhow::Result<(LockstepRobot, Calibration, ServoSession)> {
    let mut r = LockstepRobot::new(config)?;
    r.identify_observer_as_at_start()?;
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    let j = calibrate(&mut r, &config.servo)?;
    let [u, v] = r
        .pixel_of(target)
        .ok_or_else(|| anyhow::anyhow!("{target} is not in view from straight"))?;
    let mut session = r.session(j, u, v, config.servo.tracker)?;
    let run = r.run_session(&mut session, 10.0, |_, _| {})?;
    if run.outcome != ServoState::Settled {
        anyhow::bail!("the servo did not settle on {target} before the step: {run:?}");
    }
    // Hold a second so that the step starts from rest.
    r.run_session(&mut session, 1.0, |_, _| {})?;
    if !calibrate_at_pose {
        return Ok((r, j, session));
    }
    let local = calibrate_at(&mut r, &config.servo, session.pressures_pa())?;
    let [u, v] = r
        .pixel_of(target)
        .ok_or_else(|| anyhow::anyhow!("{target} left the view while calibrating"))?;
    let mut session = r.session(local, u, v, config.servo.tracker)?;
    r.run_session(&mut session, 2.0, |_, _| {})?;
    Ok((r, local, session))
}

/// Runs the experiment: a step of `offset_px` on `target`, observed for `window_s`, with the
/// rest-pose J (scheduled by the model) or (`calibrate_at_pose`) one calibrated around the settled pose.
///
/// Every run starts from one state: the prefix's, copied ([`LockstepRobot::fork`]) before the
/// servo moves. The servo runs on the original; the baselines on copies, each with a tracker
/// started on the copy's first frame.
pub fn step_response(
    config: &Config,
    target: &str,
    offset_px: [f64; 2],
    window_s: f64,
    calibrate_at_pose: bool,
) -> anyhow::Result<StepExperiment> {
    let center = [320.0, 240.0];
    let desired = [center[0] + offset_px[0], center[1] + offset_px[1]];
    let cfg = config.servo.clone();

    // The servo: move the desired point and let the law bring the feature there.
    let (mut r, j, mut session) = prefix(config, target, calibrate_at_pose)?;
    let start = r.fork()?;
    session.set_desired(desired);
    let backbone = r.shared.setpoints.load().0.backbone_pa;
    let servo = run_step(&mut r, &mut session, &cfg, backbone, desired, window_s)?;
    if servo.lost {
        anyhow::bail!("the servo lost {target} during the step");
    }
    let servo = servo.trace;
    // The final pressures: the servo's command, averaged over the last 1.5 s (sensor noise
    // and friction make single frames scatter).
    let tail: Vec<&[f64; 3]> = servo.command_pa.iter().rev().take(45).collect();
    let final_pa: [f64; 3] = std::array::from_fn(|i| tail.iter().map(|p| p[i]).sum::<f64>() / tail.len().max(1) as f64);

    // The baselines: the final pressures at once (one pressure-loop step), and the
    // time-optimal bang-bang input to them.
    let step_px = offset_px[0].hypot(offset_px[1]);
    let judge = super::optimum::Step {
        target,
        desired,
        step_px,
        backbone_pa: backbone,
        window_s,
        jacobian: j.jacobian,
    };
    let mut optimum = super::optimum::search(&start, &judge, final_pa)?;
    let pi_step = open_loop(&start, j, target, &cfg, &judge, |_| final_pa)?;
    let input = optimum.input;
    let mut optimum_trace = open_loop(&start, j, target, &cfg, &judge, |t| input.setpoint(t))?;
    // The search scored the projection; the figure is measured with the tracker. Where the
    // plain step (one of the search's starts) measures faster there, it is the optimum.
    let tracked = |t: &StepTrace| t.settle_s(step_px, 0.05).unwrap_or(f64::INFINITY);
    if tracked(&pi_step) < tracked(&optimum_trace) {
        optimum_trace = pi_step.clone();
        optimum.input = super::optimum::BangBang::step(final_pa);
        optimum.null_shift_pa = 0.0;
    }

    // The paper's law: J calibrated at zero pressure (where the paper calibrates), held.
    let j0 = {
        let mut r = LockstepRobot::new(config)?;
        r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
        r.wait_s(7.0);
        calibrate_at(&mut r, &config.servo, [0.0; 3])?.jacobian
    };
    // Its fixed gain is the best of a few (the paper's own was tuned for its rig, not this
    // one): the earliest to settle, else the one that ends nearest the desired point.
    let mut paper_law: Option<(f64, StepTrace)> = None;
    for gain in PAPER_GAINS {
        let trace = paper_run(&start, target, j0, gain, desired, window_s)?;
        let score = |t: &StepTrace| {
            let whole = t.time_s.last().is_some_and(|&last| last >= window_s - 0.1);
            let settle = if whole { t.settle_s(step_px, 0.05) } else { None };
            let last = t.error_px.last().map_or(f64::INFINITY, |e| e[0].hypot(e[1]));
            (
                settle.unwrap_or(f64::INFINITY),
                if whole && last.is_finite() { last } else { f64::INFINITY },
            )
        };
        if paper_law.as_ref().is_none_or(|(_, best)| score(&trace) < score(best)) {
            paper_law = Some((gain, trace));
        }
    }
    let (paper_law_gain, paper_law) = paper_law.unwrap_or_default();
    Ok(StepExperiment {
        target: target.to_string(),
        offset_px,
        jacobian_px_per_pa: j.jacobian.rows(),
        final_pa,
        servo,
        optimum: optimum_trace,
        optimum_search: optimum,
        pi_step,
        paper_law,
        paper_law_gain,
    })
}

/// The fixed gains the paper's law is tried with.
const PAPER_GAINS: [f64; 3] = [0.05, 0.1, 0.2];

/// A copy of `start` at its first frame, and the target's pixel there.
fn fork_at_target(start: &LockstepRobot, target: &str) -> anyhow::Result<(LockstepRobot, [f64; 2])> {
    let mut r = start.fork()?;
    r.next_frame();
    let px = r
        .pixel_of(target)
        .ok_or_else(|| anyhow::anyhow!("{target} left the view"))?;
    Ok((r, px))
}

/// A copy of `start` with a tracker on the target of its first frame.
fn tracked_fork(
    start: &LockstepRobot,
    j: Calibration,
    target: &str,
    kind: crate::vision::tracker::TrackerKind,
) -> anyhow::Result<(LockstepRobot, ServoSession)> {
    let (r, [u, v]) = fork_at_target(start, target)?;
    let session = r.session(j, u, v, kind)?;
    Ok((r, session))
}

/// An open-loop input (sPAM setpoints against time since the step, applied every control
/// period) from a copy of `start`, with the image error tracked frame by frame.
fn open_loop(
    start: &LockstepRobot,
    j: Calibration,
    target: &str,
    cfg: &crate::servo::ServoConfig,
    step: &super::optimum::Step,
    input: impl Fn(f64) -> [f64; 3],
) -> anyhow::Result<StepTrace> {
    let (mut r, mut session) = tracked_fork(start, j, target, cfg.tracker)?;
    let t0 = r.clock_now();
    let mut trace = StepTrace::default();
    while r.clock_now() - t0 < step.window_s {
        let command = input(r.clock_now() - t0);
        r.set(step.backbone_pa, command, Source::Manual);
        if r.cycle() {
            // The session only tracks here; its law's output is not applied.
            let out = session.on_frame(cfg, &r.frame, r.spam_pa())?;
            trace.time_s.push(r.clock_now() - t0);
            trace.error_px.push(out.track.map_or([f64::NAN; 2], |t| {
                [t.center[0] - step.desired[0], t.center[1] - step.desired[1]]
            }));
            trace.command_pa.push(command);
            trace.measured_pa.push(r.spam_pa());
        }
    }
    // Judged against where it ends: an open-loop input reaches its own pressures' pose, which
    // friction and the pressure loop's deadband leave a pixel or two from the servo's.
    let tail: Vec<[f64; 2]> = trace
        .error_px
        .iter()
        .rev()
        .take(OWN_END_FRAMES)
        .filter(|e| e[0].is_finite())
        .copied()
        .collect();
    if !tail.is_empty() {
        let n = tail.len() as f64;
        let end = [
            tail.iter().map(|e| e[0]).sum::<f64>() / n,
            tail.iter().map(|e| e[1]).sum::<f64>() / n,
        ];
        for e in &mut trace.error_px {
            *e = [e[0] - end[0], e[1] - end[1]];
        }
    }
    Ok(trace)
}

/// Frames at the end of an open-loop run that say where it came to rest.
const OWN_END_FRAMES: usize = 15;

/// The paper's law with fixed gain `gain` from a copy of `start`.
fn paper_run(
    start: &LockstepRobot,
    target: &str,
    j0: crate::servo::ImageJacobian,
    gain: f64,
    desired: [f64; 2],
    window_s: f64,
) -> anyhow::Result<StepTrace> {
    let mut cfg = start.config.servo.clone();
    cfg.gain_at_infinity = gain;
    let (mut r, [u, v]) = fork_at_target(start, target)?;
    let backbone = r.shared.setpoints.load().0.backbone_pa;
    let mut paper = r.paper_session(j0, u, v, cfg.tracker)?;
    paper.set_desired(desired);
    Ok(run_step(&mut r, &mut paper, &cfg, backbone, desired, window_s)?.trace)
}

/// A session's run after the step.
struct StepRun {
    trace: StepTrace,
    /// It ended early: the session lost the target.
    lost: bool,
}

/// Runs `session` frame by frame for `window_s`, applying its pressures, and logs each frame;
/// stops early if it loses the target.
fn run_step(
    r: &mut LockstepRobot,
    session: &mut ServoSession,
    cfg: &crate::servo::ServoConfig,
    backbone: f64,
    desired: [f64; 2],
    window_s: f64,
) -> anyhow::Result<StepRun> {
    let t0 = r.clock_now();
    let mut trace = StepTrace::default();
    while r.clock_now() - t0 < window_s {
        r.next_frame();
        let out = session.on_frame(cfg, &r.frame, r.spam_pa())?;
        if out.step.state == ServoState::Lost {
            return Ok(StepRun { trace, lost: true });
        }
        r.set(backbone, out.step.pressures_pa, Source::Servo);
        trace.time_s.push(r.clock_now() - t0);
        trace.error_px.push(
            out.track
                .map_or([f64::NAN; 2], |t| [t.center[0] - desired[0], t.center[1] - desired[1]]),
        );
        trace.command_pa.push(out.step.pressures_pa);
        trace.measured_pa.push(r.spam_pa());
    }
    Ok(StepRun { trace, lost: false })
}
