//! The control law delta p = -lambda(|e|) J+ e, frame by frame: the least-pressure shift, the
//! guarded Broyden update, rest detection for re-anchoring, and the settle and lost verdicts.

use super::body::BodyModel;
use super::jacobian::pseudo_inverse;
use super::{schedule, ImageJacobian, ServoConfig};
use nalgebra::{Matrix2x3, Vector2, Vector3};

/// How far (relative Frobenius norm) Broyden may take J from the calibrated one.
pub const MAX_BROYDEN_DRIFT: f64 = 0.5;

/// Each reversal of the image error beyond the settling band scales the gain by this...
pub const OVERSHOOT_GAIN_FACTOR: f64 = 0.7;
/// ...down to this fraction of the configured gain.
pub const MIN_GAIN_SCALE: f64 = 0.2;

/// At rest: over this many frames the feature stays within [`REST_PX`] of its mean, and the
/// chambers are within the deadband plus [`REST_PRESSURE_PA`] of the command.
pub const REST_FRAMES: usize = 6;
pub const REST_PX: f64 = 0.4;
pub const REST_PRESSURE_PA: f64 = 250.0;

/// The servo's verdict on the current frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum ServoState {
    Idle,
    Tracking,
    Settled,
    Lost,
}

/// One control-law step's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawStep {
    pub pressures_pa: [f64; 3],
    pub error_px: [f64; 2],
    pub state: ServoState,
    /// The image error is within the settling band this frame (the settled verdict needs
    /// `servo.settle_frames` of these in a row).
    pub in_band: bool,
    /// Set when the Jacobian was corrected this step.
    pub broyden_update: bool,
}

/// The control law's memory between frames.
#[derive(Debug, Clone)]
pub struct ServoLaw {
    /// The J the last step used.
    pub jacobian: ImageJacobian,
    /// The calibrated J, which the schedule starts from.
    calibrated: ImageJacobian,
    /// J at other pressures, from the paper's model; None: the calibrated J everywhere.
    schedule: Option<schedule::JacobianSchedule>,
    /// What Broyden has learned on top, bounded relative to the calibrated J.
    correction: Matrix2x3<f64>,
    pub desired_px: [f64; 2],
    pressures: Vector3<f64>,
    /// The last step's setpoints: under the planning law's move, its drive, not the target.
    commanded: Vector3<f64>,
    initial_error: Option<f64>,
    settled_frames: u32,
    /// The feature and the measured pressures over the last [`REST_FRAMES`] frames.
    recent: std::collections::VecDeque<(Vector2<f64>, Vector3<f64>)>,
    /// Where the arm last was at rest: feature and pressures, averaged over the rest frames.
    rest_anchor: Option<(Vector2<f64>, Vector3<f64>)>,
    max_pa: f64,
    pub broyden_updates: u32,
    /// The measured sPAM pressures, low-pass filtered against sensor noise.
    filtered_pa: Option<Vector3<f64>>,
    /// The body as calibration identified it (None: the image shows the pressure at once),
    /// and the model's stiffening at the pose where it was identified.
    body_model: Option<(BodyModel, f64)>,
    /// The body model's state: the pressure expressed in the image, and its rate.
    body: Option<(Vector3<f64>, Vector3<f64>)>,
    /// The filtered pressures of the last frames, newest last: the body's input `delay_s` ago.
    delayed: std::collections::VecDeque<Vector3<f64>>,
    frame_period_s: f64,
    /// The pressure loop's deadband: a chamber may settle this far from its setpoint.
    deadband_pa: f64,
    /// Shrinks each time the error crosses the desired point: the loop overshot, so it is
    /// faster than this pose allows (the image Jacobian and the arm's dynamics change from pose
    /// to pose).
    gain_scale: f64,
    /// The error when the servo started or last crossed over.
    last_error: Option<Vector2<f64>>,
    /// The paper's law and nothing more (see [`Self::paper`]).
    paper: bool,
    /// The planning law's planner (see [`super::plan`]); it plans once the body is known.
    pub planner: Option<super::plan::Planner>,
    /// Under the planning law, once the target has settled: the level along the null space
    /// that "ibvs" holds, Pa above `servo.min_pressure_pa` (None before).
    level_pa: Option<f64>,
}

impl ServoLaw {
    /// Starts from the pressures the arm has now, driving features to `desired_px` (the centre).
    pub fn new(jacobian: ImageJacobian, desired_px: [f64; 2], pressures_pa: [f64; 3], max_pa: f64) -> Self {
        Self {
            jacobian,
            calibrated: jacobian,
            schedule: None,
            correction: Matrix2x3::zeros(),
            desired_px,
            pressures: Vector3::from(pressures_pa),
            commanded: Vector3::from(pressures_pa),
            initial_error: None,
            settled_frames: 0,
            recent: std::collections::VecDeque::with_capacity(REST_FRAMES + 1),
            rest_anchor: None,
            max_pa,
            broyden_updates: 0,
            filtered_pa: None,
            body_model: None,
            body: None,
            delayed: std::collections::VecDeque::new(),
            frame_period_s: 1.0 / 30.0,
            deadband_pa: 0.0,
            gain_scale: 1.0,
            last_error: None,
            paper: false,
            planner: None,
            level_pa: None,
        }
    }

    /// The paper's law, for a baseline: delta p = -lambda J+ e with the calibrated J held
    /// constant and a fixed gain (`gain_at_infinity`); no schedule, no predictor, no Broyden,
    /// no motion gate, no overshoot back-off, and the smallest pressure kept at zero.
    pub fn paper(jacobian: ImageJacobian, desired_px: [f64; 2], pressures_pa: [f64; 3], max_pa: f64) -> Self {
        Self {
            paper: true,
            ..Self::new(jacobian, desired_px, pressures_pa, max_pa)
        }
    }

    /// A new move to `desired_px` from where the arm is: the settling band, the settled count
    /// and the overshoot back-off start afresh, as for a new target; J and the predictor's
    /// state carry over.
    pub fn retarget(&mut self, desired_px: [f64; 2]) {
        if let Some(p) = &mut self.planner {
            p.restart();
        }
        self.desired_px = desired_px;
        self.initial_error = None;
        self.settled_frames = 0;
        self.gain_scale = 1.0;
        self.last_error = None;
        self.level_pa = None;
    }

    /// Schedules J with the sPAM pressures by the paper's model at these parameters (see
    /// [`schedule`]); without it the calibrated J is used everywhere.
    #[must_use]
    pub fn with_model(mut self, params: softarm_hardware::model::ArmParams) -> Self {
        self.schedule = schedule::JacobianSchedule::new(params, self.calibrated);
        self
    }

    /// Gives the predictor the body calibration identified (see [`super::body`]). Call after
    /// [`Self::with_model`]: the body's frequency is scaled from the calibration pose's
    /// stiffness to the stiffness where the arm is.
    #[must_use]
    pub fn with_body(mut self, body: Option<BodyModel>) -> Self {
        let at = self
            .schedule
            .as_ref()
            .map_or(1.0, |s| s.stiffening(self.calibrated.at_pa));
        self.body_model = body.map(|b| (b, at));
        self
    }

    /// The planning law (`servo.law = "plan"`, see [`super::plan`]) with these valve curves: it
    /// plans each move with them and the body [`Self::with_body`] gives.
    #[must_use]
    pub fn with_planner(
        mut self,
        valves: [super::plan::ValveCurves; 3],
        pressure_loop: super::plan::PressureLoop,
    ) -> Self {
        self.planner = Some(super::plan::Planner::new(valves, pressure_loop));
        self
    }

    /// Tells the predictor that the pressure loop stops within `deadband_pa` of a setpoint, so
    /// that the last part of a gap is not counted on to close by itself.
    #[must_use]
    pub fn with_deadband(mut self, deadband_pa: f64) -> Self {
        self.deadband_pa = deadband_pa.max(0.0);
        self
    }

    /// One frame: the feature is at `feature_px` (None: lost, hold the pressures). `measured_pa`
    /// are the sPAM pressures the arm has now; Broyden learns from those, not from commands the
    /// valves have not yet delivered.
    pub fn step(&mut self, cfg: &ServoConfig, feature_px: Option<[f64; 2]>, measured_pa: Option<[f64; 3]>) -> LawStep {
        let Some(s) = feature_px else {
            self.recent.clear();
            self.last_error = None;
            // Hold what was commanded: the planned move's target at once would open the valves
            // fully while the image is not watched.
            return LawStep {
                pressures_pa: self.commanded.into(),
                error_px: [f64::NAN; 2],
                state: ServoState::Lost,
                in_band: false,
                broyden_update: false,
            };
        };
        let s = Vector2::from(s);
        let e = s - Vector2::from(self.desired_px);
        let norm = e.norm();
        let e0 = *self.initial_error.get_or_insert(norm);

        // J for this step: scheduled at the middle of the move under way, from the pressure
        // the image shows now to the command, so that it is the secant of the gap the
        // predictor counts on; plus what Broyden has learned.
        let shown = self.body.map(|(x, _)| x).or(self.filtered_pa).unwrap_or(self.pressures);
        let middle: [f64; 3] = (0.5 * (shown + self.pressures)).into();
        let base = self.schedule.as_ref().map_or(self.calibrated, |s| s.at(middle));
        let mut j = base.px_per_pa + self.correction;

        // Guarded Broyden: learn from what the pressure change between two rests did to the
        // feature. Secants taken while the arm moves are biased by its lag (the image answers
        // the pressure a few frames late), and per-frame updates from them wound J up until
        // the servo rang; between rests, the secant is the plant's.
        let mut updated = false;
        let now_p = measured_pa.map_or(self.pressures, Vector3::from);
        // The first frame is taken as a rest: a servo starts from a still arm (a click on a
        // still image). If it was not, the guards below bound the harm.
        if self.rest_anchor.is_none() && self.recent.is_empty() && self.broyden_updates == 0 {
            self.rest_anchor = Some((s, now_p));
        }
        self.recent.push_back((s, now_p));
        if self.recent.len() > REST_FRAMES {
            self.recent.pop_front();
        }
        if let Some((s1, p1)) = self.at_rest() {
            match self.rest_anchor {
                None => self.rest_anchor = Some((s1, p1)),
                Some((s0, p0)) if cfg.broyden_rate > 0.0 && (p1 - p0).norm() >= cfg.broyden_min_step_pa => {
                    self.rest_anchor = Some((s1, p1));
                    let (ds, dp) = (s1 - s0, p1 - p0);
                    // The J that secant belongs to: the one at the middle of the move.
                    let secant_middle: [f64; 3] = (0.5 * (p0 + p1)).into();
                    let j_move = self
                        .schedule
                        .as_ref()
                        .map_or(self.calibrated, |s| s.at(secant_middle))
                        .px_per_pa
                        + self.correction;
                    let step = (ds - j_move * dp) * dp.transpose() / dp.norm_squared() * cfg.broyden_rate;
                    // Guard: small corrections only, never a J that loses rank, and a bounded
                    // total change from the calibrated (or scheduled) J.
                    let candidate = j + step;
                    let relative = step.norm() / j.norm().max(1e-12);
                    let well_posed = (candidate * candidate.transpose()).determinant().abs()
                        > 1e-3 * (j * j.transpose()).determinant().abs();
                    let drift = (self.correction + step).norm() / self.calibrated.px_per_pa.norm().max(1e-12);
                    if relative < 0.3 && well_posed && drift <= MAX_BROYDEN_DRIFT {
                        self.correction += step;
                        j = candidate;
                        self.broyden_updates += 1;
                        updated = true;
                    }
                }
                Some(_) => {}
            }
        }
        self.jacobian = ImageJacobian {
            px_per_pa: j,
            at_pa: middle,
        };

        let band = (cfg.settle_fraction * e0).max(cfg.settle_floor_px);
        // Overshoot: the error has crossed to the other side of the desired point from where it
        // was when last checked (the start, or the last crossing).
        if norm > band {
            match self.last_error {
                Some(reference) if e.dot(&reference) < 0.0 => {
                    self.gain_scale = (self.gain_scale * OVERSHOOT_GAIN_FACTOR).max(MIN_GAIN_SCALE);
                    self.last_error = Some(e);
                }
                None => self.last_error = Some(e),
                Some(_) => {}
            }
        }
        let settled_now = norm <= band;
        self.settled_frames = if settled_now { self.settled_frames + 1 } else { 0 };
        let state = if self.settled_frames >= cfg.settle_frames {
            ServoState::Settled
        } else {
            ServoState::Tracking
        };

        // The body model runs every frame the arm is measured, whichever law steps.
        let expressed = match measured_pa {
            Some(m) if !self.paper => {
                let m = Vector3::from(m);
                let f = self.filtered_pa.map_or(m, |f| f + cfg.pressure_filter * (m - f));
                self.filtered_pa = Some(f);
                let stiffening = self.schedule.as_ref().map_or(1.0, |s| s.stiffening(middle));
                Some(self.express(f, stiffening))
            }
            _ => None,
        };
        // The planning law's frames: its move is planned at the target's first frame and driven
        // until every chamber has switched; then the ibvs step below corrects what is left.
        let driven = self.plan_frame(cfg, e, norm > band, measured_pa);
        if driven.is_some() {
            // The planner drives the valves; the command the image corrects from is its target.
        } else if self.paper {
            if let Some(pinv) = pseudo_inverse(&self.calibrated.px_per_pa) {
                let mut p = self.pressures - cfg.gain_at_infinity * pinv * e;
                let lowest = p.min();
                p.add_scalar_mut(-lowest);
                self.pressures = p.map(|v| v.clamp(0.0, self.max_pa));
            }
        } else if let Some(pinv) = pseudo_inverse(&j) {
            // Predict the error the commanded pressures will give once the valves have
            // delivered them (a Smith predictor): the valves are the slowest part of the loop,
            // and an integrator blind to them winds past the target and cycles.
            let predicted = match expressed {
                Some(f) => e + j * self.beyond_deadband(self.pressures - f),
                None => e,
            };
            let mut dp = -cfg.gain(norm) * self.gain_scale * self.motion_gate(cfg) * pinv * predicted;
            // Under the planning law the level along the null space is the plan's and the
            // floor's (below), not the corrections': J's null space is not quite equal pressures,
            // so J+ puts some of them in each step, and they piled up on the level.
            if self.planner.as_ref().is_some_and(super::plan::Planner::handed_over) {
                dp.add_scalar_mut(-dp.mean());
            }
            // Rate limit, shrinking the whole step to keep its direction.
            let biggest = dp.abs().max();
            if biggest > cfg.max_step_pa {
                dp *= cfg.max_step_pa / biggest;
            }
            let mut p = self.pressures + dp;
            // Anti-windup: the command may lead what a slow chamber has reached by at most
            // `lead_pa`, so that it cannot run away while the valves catch up.
            if let Some(m) = measured_pa {
                for i in 0..3 {
                    let reached = m[i].max(0.0);
                    p[i] = p[i].clamp(reached - cfg.lead_pa, reached + cfg.lead_pa);
                }
            }
            // The null space (equal pressures) keeps the smallest at min_pressure_pa. Under the
            // planning law, at least there until the target first settles; from then on the
            // level is held both ways, and returns to the floor at a bounded rate while the
            // target stays settled. J's null space is not quite equal pressures, so each
            // correction has some of them in it, and a level that could only rise took them all:
            // over a pick and place's approach (the servo holding the lid while the backbone
            // softens) it rose 350-500 Pa, and the shorter arm held the cup 6 mm above the lid.
            let lowest = p.min();
            let lift = cfg.min_pressure_pa - lowest;
            if state == ServoState::Settled && self.level_pa.is_none() {
                self.level_pa = Some((self.pressures.min() - cfg.min_pressure_pa).max(0.0));
            }
            p.add_scalar_mut(match (&self.planner, &mut self.level_pa) {
                (None, _) => lift,
                (Some(planner), Some(level)) if planner.handed_over() => {
                    if state == ServoState::Settled {
                        *level = (*level - super::plan::LEVEL_RETURN_PA_PER_FRAME).max(0.0);
                    }
                    lift + *level
                }
                (Some(_), _) => lift.max(0.0),
            });
            self.pressures = p.map(|v| v.clamp(0.0, self.max_pa));
        }
        self.commanded = driven.unwrap_or(self.pressures);
        LawStep {
            pressures_pa: self.commanded.into(),
            error_px: [e[0], e[1]],
            state,
            in_band: settled_now,
            broyden_update: updated,
        }
    }
}

impl ServoLaw {
    /// The planning law's part of a frame (see [`super::plan`]): at a target's first frame,
    /// plans its move with J's schedule, the body and the valves' curves; while the move runs,
    /// the setpoints that drive it. None when the planner has nothing to drive this frame (no
    /// planner, no body, no measurement, or the move has run): the ibvs step runs.
    fn plan_frame(
        &mut self,
        cfg: &ServoConfig,
        e: Vector2<f64>,
        outside_band: bool,
        measured_pa: Option<[f64; 3]>,
    ) -> Option<Vector3<f64>> {
        let (model, identified_at) = self.body_model?;
        let measured = Vector3::from(measured_pa?);
        let mut planner = self.planner.take()?;
        if planner.settling_now() {
            // At rest by the body model: what the command and the body's motion still have to
            // move the image is within a pixel or a fifth of the error.
            let j = self.jacobian.px_per_pa;
            let w = body_rad_s(
                &model,
                identified_at,
                self.schedule
                    .as_ref()
                    .map_or(1.0, |s| s.stiffening(self.pressures.into())),
            );
            let at_rest = self.body.is_some_and(|(x, v)| {
                (j * self.beyond_deadband(self.pressures - x)).norm() + (j * v).norm() / w.max(1e-3)
                    <= (0.2 * e.norm()).max(1.0)
            });
            let holds = planner.settling(at_rest, self.frame_period_s);
            self.planner = Some(planner);
            return holds.then_some(self.pressures);
        }
        if planner.looking() {
            if outside_band {
                let (schedule, calibrated, correction) = (self.schedule.as_ref(), self.calibrated, self.correction);
                let jacobian_at =
                    |p: Vector3<f64>| schedule.map_or(calibrated, |s| s.at(p.into())).px_per_pa + correction;
                let frequency_at = |p: Vector3<f64>| {
                    body_rad_s(&model, identified_at, schedule.map_or(1.0, |s| s.stiffening(p.into())))
                };
                let id = super::plan::Identified {
                    jacobian_at: &jacobian_at,
                    frequency_at: &frequency_at,
                    body: &model,
                    min_pa: cfg.min_pressure_pa,
                    max_pa: self.max_pa,
                };
                match planner.plan(measured, e, &id) {
                    Some(plan) => self.pressures = Vector3::from(plan.target_pa),
                    None => planner.skip(),
                }
            } else {
                planner.skip();
            }
        }
        let mut driven = planner.drive(
            measured,
            self.frame_period_s,
            self.max_pa,
            cfg.max_step_pa,
            &self.jacobian.px_per_pa,
        );
        if driven.is_none() && planner.settling_now() {
            driven = Some(self.pressures);
        }
        self.planner = Some(planner);
        driven
    }

    /// The part of a gap between command and pressure that the pressure loop closes: it stops
    /// within its deadband of a setpoint.
    fn beyond_deadband(&self, gap: Vector3<f64>) -> Vector3<f64> {
        gap.map(|g| g.signum() * (g.abs() - self.deadband_pa).max(0.0))
    }

    /// The motion gate, 1 / (1 + (v / v0)^2) for the image speed v (the fastest of the last
    /// three frames) and v0 = `motion_gate_px_s`. While the arm swings, the body model's guess
    /// of where it will stop is at its worst (friction makes the real arm's swing die faster
    /// than the model's, and its creep slower), and acting on it pushed the wrong way or pulled
    /// the command back; so the command mostly holds until the image slows down. The first
    /// push, from rest, is not gated.
    fn motion_gate(&self, cfg: &ServoConfig) -> f64 {
        if cfg.motion_gate_px_s <= 0.0 {
            return 1.0;
        }
        let per_frame = self
            .recent
            .iter()
            .zip(self.recent.iter().skip(1))
            .rev()
            .take(3)
            .map(|(a, b)| (b.0 - a.0).norm())
            .fold(0.0, f64::max);
        let speed = per_frame / self.frame_period_s;
        1.0 / (1.0 + (speed / cfg.motion_gate_px_s).powi(2))
    }

    /// The feature's and the pressures' means over the last frames, when the arm is at rest
    /// there (see [`REST_FRAMES`]).
    fn at_rest(&self) -> Option<(Vector2<f64>, Vector3<f64>)> {
        if self.recent.len() < REST_FRAMES {
            return None;
        }
        let n = self.recent.len() as f64;
        let s = self.recent.iter().map(|r| r.0).sum::<Vector2<f64>>() / n;
        let p = self.recent.iter().map(|r| r.1).sum::<Vector3<f64>>() / n;
        let still = self.recent.iter().all(|r| (r.0 - s).norm() <= REST_PX);
        let there = (p - self.pressures).abs().max() <= self.deadband_pa + REST_PRESSURE_PA;
        (still && there).then_some((s, p))
    }

    /// The time between frames, s (the session measures it from the frames' timestamps).
    pub fn set_frame_period(&mut self, seconds: f64) {
        if seconds.is_finite() && seconds > 0.0 && seconds < 1.0 {
            self.frame_period_s = seconds;
        }
    }

    /// Advances the body model by one frame toward the filtered pressure `f` of `delay_s` ago,
    /// and returns the pressure it says the image shows. `stiffening` is the model's bending
    /// stiffness here, relative to the straight arm's.
    fn express(&mut self, f: Vector3<f64>, stiffening: f64) -> Vector3<f64> {
        let Some((model, identified_at)) = self.body_model else {
            return f;
        };
        // The input delay_s ago, between the two frames around it.
        let back = model.delay_s / self.frame_period_s;
        self.delayed.push_back(f);
        while self.delayed.len() > back.ceil() as usize + 1 {
            self.delayed.pop_front();
        }
        let newest = self.delayed.len() - 1;
        let (i, frac) = (back.floor() as usize, back.fract());
        let at = |k: usize| self.delayed[newest.saturating_sub(k)];
        let input = at(i) * (1.0 - frac) + at(i + 1) * frac;
        let w = body_rad_s(&model, identified_at, stiffening);
        let (mut x, mut v) = self.body.unwrap_or((input, Vector3::zeros()));
        (x, v) = body_step(x, v, input, w, model.damping, self.frame_period_s);
        self.body = Some((x, v));
        x
    }

    pub fn pressures_pa(&self) -> [f64; 3] {
        self.pressures.into()
    }
}

/// The body model `x'' = w^2 (u - x) - 2 zeta w x'` advanced by `dt` s toward the input `u`, in
/// substeps of backward Euler, which is stable at any step. The forward step that it replaces
/// diverged for a stiff identified body between frames far apart: 9.8 Hz at damping 2 (a fit
/// beside a loaded machine) and a frame 0.3 s after the last put its fast pole's step past 2, and
/// within a few frames the setpoints were NaN (the servo stopped a pick and place, CI).
fn body_step(
    mut x: Vector3<f64>,
    mut v: Vector3<f64>,
    u: Vector3<f64>,
    w: f64,
    damping: f64,
    dt: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    const SUBSTEPS: u32 = 20;
    let h = dt / f64::from(SUBSTEPS);
    let (k, c) = (w * w, 2.0 * damping * w);
    let den = 1.0 + c * h + k * h * h;
    for _ in 0..SUBSTEPS {
        v = (v + (u - x) * (k * h)) / den;
        x += v * h;
    }
    (x, v)
}

/// The body's natural frequency where the model's bending stiffness is `stiffening` (relative to
/// the straight arm's), rad/s: the identified one, scaled from the stiffness where calibration
/// identified it.
fn body_rad_s(model: &BodyModel, identified_at: f64, stiffening: f64) -> f64 {
    2.0 * std::f64::consts::PI * model.frequency_hz * (stiffening.max(1e-3) / identified_at.max(1e-3)).sqrt()
}

#[cfg(test)]
mod tests;
