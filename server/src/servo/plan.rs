//! The planning law (`servo.law = "plan"`): plan the move with what the console identified, then
//! let the image correct what is left. At a target's first frame it
//! - chooses the pressures to go to: those that J (scheduled with the paper's model at the
//!   middle of the move) says bring the feature to the desired point, at the level along J's
//!   null space (about all three sPAMs together) that the identified robot reaches and settles
//!   at soonest: each chamber's transit through its valve's fill or vent curve (the pneumatic
//!   observer's, at full opening), then the body's settling into the paper's 5 % band at the
//!   stiffness there (its frequency, damping and delay from calibration). Low in the range the
//!   valves are slow (an sPAM vents at a few hundred Pa/s near 1.5 kPa, and at 20 kPa/s near
//!   5 kPa), so a move that would vent a chamber down there may be faster raised;
//! - plans each chamber's full-open phase from its curve before the move starts, and drives it:
//!   each frame, a chamber whose planned transit from its measured pressure is longer than the
//!   rest of the frame (and the valve's lag) gets a setpoint that saturates the pressure loop
//!   toward its target; the others get the target itself. The pressure loop alone would take
//!   the last kilopascal proportionally, its slowest part.
//!
//! When every chamber has switched, the command holds until the body model says the arm is at
//! rest (what the command and the body's motion still have to move the image is within a pixel
//! or a fifth of the error); then "ibvs" corrects from the image what is left (J's error,
//! friction, the pressure loop's deadband), from the planned pressures and at their level. Its
//! corrections made mid-swing, from a prediction at its worst, cost more than they gained
//! (`softarm bench servo`, lockstep from a vented arm: handing over at the switch 1.67 s,
//! holding to rest 1.47 s, planning two more corrections the same way 1.75 s; ibvs 1.67 s). A
//! robot with slower valves gets a longer full-open phase, planned before the move.

use super::body::BodyModel;
use nalgebra::{Matrix2x3, Vector2, Vector3};

/// One chamber's valve curves at full opening: bin centres, Pa, and the fill and vent rates
/// there, Pa/s (the observer's model, bins it has not learned left out).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ValveCurves {
    pub fill: Vec<(f64, f64)>,
    pub vent: Vec<(f64, f64)>,
}

impl ValveCurves {
    /// From the observer's model of a chamber.
    pub fn from_model(m: &crate::control::observer::ChamberModel) -> Self {
        let known = |rates: &[Option<f64>]| -> Vec<(f64, f64)> {
            m.centre_pa
                .iter()
                .zip(rates)
                .filter_map(|(p, r)| r.filter(|r| r.is_finite() && *r > 0.0).map(|r| (*p, r)))
                .collect()
        };
        Self {
            fill: known(&m.fill),
            vent: known(&m.vent),
        }
    }

    /// How long the valve takes to bring the chamber from `from_pa` to `to_pa` at full opening,
    /// s: the integral of dp / rate(p) along the curve (linear between bins, flat past the
    /// ends). None when the curve it needs is unknown.
    pub fn transit_s(&self, from_pa: f64, to_pa: f64) -> Option<f64> {
        let fill = to_pa >= from_pa;
        if (if fill { &self.fill } else { &self.vent }).is_empty() {
            return None;
        }
        const STEPS: usize = 40;
        let h = (to_pa - from_pa) / STEPS as f64;
        let t: f64 = (0..STEPS)
            .map(|k| h.abs() / self.rate(from_pa + (k as f64 + 0.5) * h, fill).unwrap_or(1.0).max(1.0))
            .sum();
        Some(t)
    }

    /// The rate at full opening at `p_pa`, Pa/s, filling or venting: linear between bins, flat
    /// past the ends; None when that curve is unknown.
    pub fn rate(&self, p_pa: f64, fill: bool) -> Option<f64> {
        let curve = if fill { &self.fill } else { &self.vent };
        let last = curve.last()?;
        Some(match curve.iter().position(|&(c, _)| c >= p_pa) {
            None => last.1,
            Some(0) => curve[0].1,
            Some(i) => {
                let ((c0, r0), (c1, r1)) = (curve[i - 1], curve[i]);
                r0 + (r1 - r0) * (p_pa - c0) / (c1 - c0).max(1e-9)
            }
        })
    }
}

/// What the plan for one move came to, for the events, the page and the tests.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Plan {
    /// The pressures the move goes to, Pa.
    pub target_pa: [f64; 3],
    /// Where along J's null space that is: the smallest target less `servo.min_pressure_pa`, Pa.
    pub level_pa: f64,
    /// Each chamber's planned full-open phase, from its valve's curve, s.
    pub full_open_s: [f64; 3],
    /// The slowest chamber's transit through its valve, s.
    pub transit_s: f64,
    /// The body's settling into the band once the pressure is there, s.
    pub settle_s: f64,
    /// The image delay, s.
    pub delay_s: f64,
}

impl Plan {
    /// The settling time the plan predicts: transit, then the body's settling, behind the delay.
    pub fn predicted_s(&self) -> f64 {
        self.transit_s + self.settle_s + self.delay_s
    }
}

/// Where a target's move stands.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// The next frame plans the move.
    Look,
    /// The planned move is under way: the chambers still in their full-open phase are driven.
    Move {
        target: Vector3<f64>,
        frames: u32,
        /// The last frame's setpoints (at the look, the measured pressures).
        last: Vector3<f64>,
    },
    /// Every chamber has switched: the command holds while the body comes to rest.
    Settle { frames: u32 },
    /// The move has run: "ibvs" corrects what is left from the image.
    Done,
}

/// What the planner knows of the pressure loop it drives through (the console's own
/// `[control]`, not the robot's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureLoop {
    /// The loop's proportional gain, 1/Pa: a setpoint 1 / kp past the chamber opens its valve
    /// fully.
    pub kp_per_pa: f64,
    /// The longest a valve command takes to show in the reading, s (`control.observer_lag_s`).
    pub lag_s: f64,
}

impl PressureLoop {
    /// The console's own pressure loop.
    pub fn of(control: &crate::control::ControlConfig) -> Self {
        Self {
            kp_per_pa: control.kp_per_pa,
            lag_s: control.observer_lag_s,
        }
    }
}

/// The planner's memory between frames.
#[derive(Debug, Clone)]
pub struct Planner {
    valves: [ValveCurves; 3],
    pressure_loop: PressureLoop,
    phase: Phase,
    /// The last plan made.
    pub last: Option<Plan>,
    /// What the last look came to, for the events: its plan, or why there was none. Taken by
    /// [`Self::take_news`].
    news: Option<PlanNews>,
}

/// What a look came to, for the events.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlanNews {
    Planned(Plan),
    /// No plan: the pressures held, and "ibvs" steps from them.
    NoPlan(&'static str),
}

/// A move is planned to settle within this fraction of its step (the paper's band).
const BAND: f64 = 0.05;
/// A planned move drives its chambers for at most this long, s.
const MAX_MOVE_S: f64 = 1.5;
/// The levels along J's null space tried, Pa above the lowest allowed.
const LEVEL_STEP_PA: f64 = 250.0;
const LEVEL_MAX_PA: f64 = 8000.0;
/// A chamber moved less than this is left to the pressure loop, Pa.
const MIN_DRIVE_PA: f64 = 150.0;
/// After the move, the body is given at most this long to come to rest before "ibvs" takes
/// over, s.
const MAX_SETTLE_S: f64 = 1.0;
/// The fastest the planned move may move the image by J, px a frame. Fully open from a vented
/// arm, the first fast sPAM moved green's image out of the tracker's hold; at 10 px a frame the
/// ablation's moves took 0.03 s longer (`bench servo --ablate`), and none was lost.
const MAX_IMAGE_PX_PER_FRAME: f64 = 10.0;
/// Once "ibvs" has settled the target (the servo's verdict), how fast the level a plan chose
/// returns to the floor (`servo.min_pressure_pa`), Pa a frame. The level is a means to a fast
/// move, and the rest of the console (a pick and place's approach, the jog) works from the
/// floor: at a raised level the arm is shorter, and the cup did not reach the lid. Equal
/// pressures barely move the image, and "ibvs" corrects what they do; returning from the
/// handover instead, at 100 Pa a frame, doubled the median move between targets in `bench servo`
/// (0.9 to 1.6 s), and 60 Pa a frame after the verdict left one of three unsettled.
pub const LEVEL_RETURN_PA_PER_FRAME: f64 = 30.0;

/// How long a second-order body of this frequency (rad/s) and damping takes to stay within
/// `BAND` of a step: the envelope of its slowest mode.
pub fn settle_s(w: f64, damping: f64) -> f64 {
    let z = damping.max(1e-3);
    let decay = if z < 1.0 { z * w } else { w * (z - (z * z - 1.0).sqrt()) };
    let scale = if z < 1.0 { 1.0 / (1.0 - z * z).sqrt() } else { 1.0 };
    (scale / BAND).ln() / decay.max(1e-6)
}

/// What the planner needs of the law at the look: J and the body's frequency (rad/s) at given
/// pressures, and the pressure limits.
#[allow(missing_debug_implementations, reason = "closures")]
pub struct Identified<'a> {
    pub jacobian_at: &'a dyn Fn(Vector3<f64>) -> Matrix2x3<f64>,
    pub frequency_at: &'a dyn Fn(Vector3<f64>) -> f64,
    pub body: &'a BodyModel,
    pub min_pa: f64,
    pub max_pa: f64,
}

impl Planner {
    pub fn new(valves: [ValveCurves; 3], pressure_loop: PressureLoop) -> Self {
        Self {
            valves,
            pressure_loop,
            phase: Phase::Look,
            last: None,
            news: None,
        }
    }

    /// Whether this target's move is still to be planned.
    pub fn looking(&self) -> bool {
        self.phase == Phase::Look
    }

    /// Whether "ibvs" has this target: the planned move has run and the body has come to rest
    /// (or there was no move to plan).
    pub fn handed_over(&self) -> bool {
        self.phase == Phase::Done
    }

    /// Nothing to plan for this target (already in the band, or no J to plan with).
    pub fn skip(&mut self) {
        self.phase = Phase::Done;
    }

    /// Plans the move from the measured pressures `from` for the image error `e`, px, and
    /// starts it. None when some chamber's curve is unknown or J cannot be inverted anywhere
    /// along the null space within the limits: the law then steps as "ibvs" does.
    pub fn plan(&mut self, from: Vector3<f64>, e: Vector2<f64>, id: &Identified) -> Option<Plan> {
        if self.valves.iter().any(|v| v.fill.is_empty() || v.vent.is_empty()) {
            self.news = Some(PlanNews::NoPlan("no plan: some sPAM's fill or vent curve is unknown"));
            return None;
        }
        let from = from.map(|p| p.max(0.0));
        let mut best: Option<(f64, Plan)> = None;
        let mut level = 0.0;
        while level <= LEVEL_MAX_PA {
            if let Some(plan) = self.at_level(from, e, id, level) {
                let score = plan.predicted_s();
                if best.as_ref().is_none_or(|(b, _)| score < *b) {
                    best = Some((score, plan));
                }
            }
            level += LEVEL_STEP_PA;
        }
        let Some((_, plan)) = best else {
            self.news = Some(PlanNews::NoPlan(
                "no plan: no level along J's null space within the sPAMs' limits takes the feature there (or J cannot be inverted)",
            ));
            return None;
        };
        self.news = Some(PlanNews::Planned(plan));
        self.phase = Phase::Move {
            target: Vector3::from(plan.target_pa),
            frames: 0,
            last: from,
        };
        self.last = Some(plan);
        Some(plan)
    }

    /// The move to the pressures at `level_pa` along the null space: the target through J
    /// scheduled at the middle of the move (three fixed-point passes), and its timing.
    fn at_level(&self, from: Vector3<f64>, e: Vector2<f64>, id: &Identified, level_pa: f64) -> Option<Plan> {
        let mut p = from;
        for _ in 0..3 {
            let j = (id.jacobian_at)(0.5 * (from + p));
            let pinv = super::jacobian::pseudo_inverse(&j)?;
            p = from - pinv * e;
            p.add_scalar_mut(id.min_pa + level_pa - p.min());
        }
        if !p.iter().all(|v| v.is_finite()) || p.max() > id.max_pa {
            return None;
        }
        let mut full_open_s = [0.0; 3];
        for i in 0..3 {
            if (p[i] - from[i]).abs() >= MIN_DRIVE_PA {
                full_open_s[i] = self.valves[i].transit_s(from[i], p[i])?;
            }
        }
        let transit_s = full_open_s.iter().copied().fold(0.0, f64::max);
        Some(Plan {
            target_pa: p.into(),
            level_pa,
            full_open_s,
            transit_s,
            settle_s: settle_s((id.frequency_at)(p), id.body.damping),
            delay_s: id.body.delay_s,
        })
    }

    /// This frame's setpoints for the move under way, from the measured pressures: a chamber
    /// whose transit from where it is, by its curve, outlasts the rest of this frame and the
    /// valve's lag is driven open (a setpoint past it by 1 / kp and a frame's worth of its rate,
    /// scaled by `opening` so that J moves the image at most `MAX_IMAGE_PX_PER_FRAME`);
    /// the others go to the target. Either setpoint moves at most `max_step_pa` a frame
    /// (`servo.max_step_pa`) from the last one, so that the image moves no faster than the
    /// tracker follows. None once every chamber has reached its target (or the move has run
    /// [`MAX_MOVE_S`]): the body then settles.
    pub fn drive(
        &mut self,
        measured: Vector3<f64>,
        frame_period_s: f64,
        max_pa: f64,
        max_step_pa: f64,
        jacobian: &Matrix2x3<f64>,
    ) -> Option<Vector3<f64>> {
        let Phase::Move { target, frames, last } = self.phase else {
            return None;
        };
        let t = frame_period_s.max(1e-3);
        let mut driving = false;
        let mut out = target;
        let step = max_step_pa.max(1.0);
        let opening = self.opening(measured, target, t, jacobian);
        for i in 0..3 {
            let (p, to) = (measured[i].max(0.0), target[i]);
            let fill = to > p;
            let left_s = self.valves[i].transit_s(p, to).unwrap_or(0.0);
            if (to - p).abs() < MIN_DRIVE_PA || left_s <= 0.5 * t + self.pressure_loop.lag_s {
                // Near its target: the target, reached from the last setpoint by at most a step
                // a frame (a jump there opens a fast valve fully, and the image outruns the
                // tracker).
                out[i] = to.clamp(last[i] - step, last[i] + step);
                driving |= out[i] != to;
                continue;
            }
            driving = true;
            let rate = self.valves[i].rate(p, fill).unwrap_or(0.0);
            let past = opening * (1.25 / self.pressure_loop.kp_per_pa.max(1e-9) + rate * t);
            out[i] = if fill {
                (p + past).min(last[i] + step).min(to.max(last[i]))
            } else {
                (p - past).max(last[i] - step).max(to.min(last[i]))
            }
            .clamp(0.0, max_pa);
            // A ramp that has reached the target is the target.
            let reached = if fill { out[i] >= to } else { out[i] <= to };
            if reached {
                out[i] = to;
            }
        }
        let frames = frames + 1;
        if !driving || f64::from(frames) * t > MAX_MOVE_S {
            self.phase = Phase::Settle { frames: 0 };
            return None;
        }
        self.phase = Phase::Move {
            target,
            frames,
            last: out,
        };
        Some(out)
    }

    /// How far the driven valves open this frame, 0-1: fully, unless the image would then move
    /// faster than [`MAX_IMAGE_PX_PER_FRAME`] by J (the tracker loses a feature that jumps
    /// further between frames). The loop's valve opening is about kp times its setpoint's lead,
    /// so a lead scaled by this scales the flow.
    fn opening(&self, measured: Vector3<f64>, target: Vector3<f64>, t: f64, jacobian: &Matrix2x3<f64>) -> f64 {
        let per_frame = Vector3::from_fn(|i, _| {
            let (p, to) = (measured[i].max(0.0), target[i]);
            if (to - p).abs() < MIN_DRIVE_PA {
                return 0.0;
            }
            let rate = self.valves[i].rate(p, to > p).unwrap_or(0.0);
            (to - p).signum() * (rate * t).min((to - p).abs())
        });
        let px = (jacobian * per_frame).norm();
        if px > MAX_IMAGE_PX_PER_FRAME {
            MAX_IMAGE_PX_PER_FRAME / px
        } else {
            1.0
        }
    }

    /// A frame while the body settles after the move: whether the command still holds. Once
    /// the body is at rest (by the body model), or after [`MAX_SETTLE_S`], the planner hands over
    /// to "ibvs".
    pub fn settling(&mut self, at_rest: bool, frame_period_s: f64) -> bool {
        let Phase::Settle { frames } = self.phase else {
            return false;
        };
        let frames = frames + 1;
        if at_rest || f64::from(frames) * frame_period_s > MAX_SETTLE_S {
            self.phase = Phase::Done;
            return false;
        }
        self.phase = Phase::Settle { frames };
        true
    }

    /// Whether the body is settling after a move.
    pub fn settling_now(&self) -> bool {
        matches!(self.phase, Phase::Settle { .. })
    }

    /// What the last look came to, once.
    pub fn take_news(&mut self) -> Option<PlanNews> {
        self.news.take()
    }

    /// A new target: the next frame plans.
    pub fn restart(&mut self) {
        self.phase = Phase::Look;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A valve that fills at `rate` Pa/s at 1 kPa and half that at 10 kPa, and vents the other
    /// way round: slow when low, as an sPAM's exhaust is.
    fn curves(rate: f64) -> ValveCurves {
        ValveCurves {
            fill: vec![(1000.0, rate), (10000.0, 0.5 * rate)],
            vent: vec![(1000.0, 0.05 * rate), (10000.0, rate)],
        }
    }

    const LOOP: PressureLoop = PressureLoop {
        kp_per_pa: 1.2e-3,
        lag_s: 0.03,
    };

    fn body() -> BodyModel {
        BodyModel {
            frequency_hz: 2.4,
            damping: 0.6,
            delay_s: 0.033,
            fit_rms: 0.03,
            frames: 100,
        }
    }

    /// J for three sPAMs 120 degrees apart, 0.03 px/Pa, the same everywhere.
    fn jacobian(_: Vector3<f64>) -> Matrix2x3<f64> {
        let k = 0.03;
        let (c, s) = (0.5, 0.75f64.sqrt());
        Matrix2x3::new(k, -k * c, -k * c, 0.0, k * s, -k * s)
    }

    fn plan_with(valves: [ValveCurves; 3], from: Vector3<f64>, e: Vector2<f64>) -> (Planner, Option<Plan>) {
        let body = body();
        let id = Identified {
            jacobian_at: &jacobian,
            frequency_at: &|_| 2.0 * std::f64::consts::PI * 2.4,
            body: &body,
            min_pa: 1500.0,
            max_pa: 30000.0,
        };
        let mut planner = Planner::new(valves, LOOP);
        let plan = planner.plan(from, e, &id);
        (planner, plan)
    }

    /// Drives the planned move on a chamber model that follows its curve exactly at full
    /// opening and jumps to a setpoint within reach: the frames each chamber is driven.
    fn driven_frames(mut planner: Planner, valves: &[ValveCurves; 3], from: Vector3<f64>) -> [u32; 3] {
        let t = 1.0 / 30.0;
        let mut p = from;
        let mut frames = [0; 3];
        while let Some(cmd) = planner.drive(p, t, 30000.0, 1200.0, &jacobian(p)) {
            for i in 0..3 {
                let fill = cmd[i] > p[i];
                let step = valves[i].rate(p[i], fill).unwrap() * t;
                let target = Vector3::from(planner.last.unwrap().target_pa)[i];
                if (cmd[i] - target).abs() > 1.0 {
                    frames[i] += 1;
                }
                p[i] = if fill {
                    (p[i] + step).min(cmd[i])
                } else {
                    (p[i] - step).max(cmd[i])
                };
            }
        }
        assert!(planner.settling_now());
        frames
    }

    #[test]
    fn half_the_conductance_plans_a_longer_full_open_phase_before_the_move() {
        let from = Vector3::new(1500.0, 1500.0, 1500.0);
        let e = Vector2::new(-120.0, 0.0);
        let (fast_valves, slow_valves) = ([0, 1, 2].map(|_| curves(20000.0)), [0, 1, 2].map(|_| curves(10000.0)));
        let (fast, fast_plan) = plan_with(fast_valves.clone(), from, e);
        let (slow, slow_plan) = plan_with(slow_valves.clone(), from, e);
        let (fast_plan, slow_plan) = (fast_plan.unwrap(), slow_plan.unwrap());
        // The same target (J is the same), reached in twice the time, planned before any frame
        // of the move.
        assert_eq!(fast_plan.target_pa, slow_plan.target_pa);
        assert!(
            (slow_plan.transit_s / fast_plan.transit_s - 2.0).abs() < 1e-9,
            "{fast_plan:?} {slow_plan:?}"
        );
        // sPAM 1 fills (e < 0 along u): it is driven longer on the slower valve.
        let (fast_frames, slow_frames) = (
            driven_frames(fast, &fast_valves, from),
            driven_frames(slow, &slow_valves, from),
        );
        assert!(slow_frames[0] > fast_frames[0], "{fast_frames:?} {slow_frames:?}");
        // A chamber whose curve is unknown: no plan.
        let (mut blind_planner, blind) = plan_with([curves(1.0e4), ValveCurves::default(), curves(1.0e4)], from, e);
        assert!(blind.is_none());
        assert!(
            matches!(blind_planner.take_news(), Some(PlanNews::NoPlan(why)) if why.contains("curve")),
            "the events say why"
        );
    }

    /// A move that would vent two sPAMs down to 1.5 kPa, where their exhausts are slow, is
    /// planned higher along the null space: the third fills instead.
    #[test]
    fn a_move_that_would_vent_where_the_exhaust_is_slow_is_planned_higher() {
        let from = Vector3::new(4000.0, 4000.0, 4000.0);
        // The feature wants sPAM 1 up relative to the others.
        let (_, plan) = plan_with([0, 1, 2].map(|_| curves(20000.0)), from, Vector2::new(-60.0, 0.0));
        let plan = plan.unwrap();
        assert!(plan.level_pa > 0.0, "{plan:?}");
        let lowest = plan.target_pa.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(lowest >= 3000.0, "{plan:?}");
        // The image error the target leaves, through J: none.
        let left = Vector2::new(-60.0, 0.0) + jacobian(from) * (Vector3::from(plan.target_pa) - from);
        assert!(left.norm() < 1e-6, "{left:?}");
    }

    #[test]
    fn the_settling_time_is_the_envelopes() {
        // zeta 0.6, w 15 rad/s: ln(1.25 / 0.05) / 9 = 0.358 s.
        assert!((settle_s(15.0, 0.6) - (1.25f64 / 0.05).ln() / 9.0).abs() < 1e-9);
        assert!(settle_s(15.0, 0.3) > settle_s(15.0, 0.6));
    }
}
