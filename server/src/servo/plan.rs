//! The planning law (`servo.law = "plan"`): plan the move, then let the image correct it. At
//! a target's first frame it takes the pressures that J says bring the feature to the desired
//! point, commands them at once (the pressure loop fills and vents as fast as its valves
//! allow), and plans how long the move takes from what the console identified: each chamber's
//! transit through the valves' fill or vent curve (the pneumatic observer's, at full opening),
//! then the body's settling into the paper's 5 % band (its frequency and damping from
//! calibration) behind the image delay. It holds the command that long; then "ibvs" corrects
//! what is left from the image (friction and J's error leave a few pixels that steps of a few
//! hundred pascals, within the pressure loop's deadband, do not close). Nothing of it is tuned
//! on the robot: a robot with slower valves gets a longer plan before the move starts.

use super::body::BodyModel;
use nalgebra::Vector3;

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
        let curve = if to_pa >= from_pa { &self.fill } else { &self.vent };
        if curve.is_empty() {
            return None;
        }
        let rate = |p: f64| -> f64 {
            match curve.iter().position(|&(c, _)| c >= p) {
                None => curve[curve.len() - 1].1,
                Some(0) => curve[0].1,
                Some(i) => {
                    let ((c0, r0), (c1, r1)) = (curve[i - 1], curve[i]);
                    r0 + (r1 - r0) * (p - c0) / (c1 - c0).max(1e-9)
                }
            }
        };
        const STEPS: usize = 40;
        let h = (to_pa - from_pa) / STEPS as f64;
        let t: f64 = (0..STEPS)
            .map(|k| h.abs() / rate(from_pa + (k as f64 + 0.5) * h).max(1.0))
            .sum();
        Some(t)
    }
}

/// What the plan for one move came to, for the events and the tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    /// The slowest chamber's transit through its valve, s.
    pub transit_s: f64,
    /// The body's settling into the band once the pressure is there, s.
    pub settle_s: f64,
    /// The image delay, s.
    pub delay_s: f64,
    /// Frames the command is held.
    pub hold_frames: u32,
}

/// What a frame is to the planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanFrame {
    /// The target's move is to be planned now.
    Plan,
    /// A planned move is under way: the command holds.
    Hold,
    /// The move has run its plan: "ibvs" corrects what is left from the image.
    Done,
}

/// The planner's memory between frames.
#[derive(Debug, Clone)]
pub struct Planner {
    valves: [ValveCurves; 3],
    /// Frames left to hold the current move.
    hold_frames: u32,
    /// Whether this target's move has been planned (then the image corrects what is left).
    moved: bool,
    /// The last plan made.
    pub last: Option<Plan>,
}

/// A move is planned to settle within this fraction of its step (the paper's band).
const BAND: f64 = 0.05;
/// A plan never holds longer than this, s (a look at least this often).
const MAX_HOLD_S: f64 = 1.5;

/// How long a second-order body of this frequency (rad/s) and damping takes to stay within
/// `BAND` of a step: the envelope of its slowest mode.
pub fn settle_s(w: f64, damping: f64) -> f64 {
    let z = damping.max(1e-3);
    let decay = if z < 1.0 { z * w } else { w * (z - (z * z - 1.0).sqrt()) };
    let scale = if z < 1.0 { 1.0 / (1.0 - z * z).sqrt() } else { 1.0 };
    (scale / BAND).ln() / decay.max(1e-6)
}

impl Planner {
    pub fn new(valves: [ValveCurves; 3]) -> Self {
        Self {
            valves,
            hold_frames: 0,
            moved: false,
            last: None,
        }
    }

    /// What this frame is to the planner (see [`PlanFrame`]).
    pub fn frame(&mut self) -> PlanFrame {
        if self.hold_frames > 0 {
            self.hold_frames -= 1;
            PlanFrame::Hold
        } else if self.moved {
            PlanFrame::Done
        } else {
            PlanFrame::Plan
        }
    }

    /// Plans the move from the measured pressures `from` to the command `to`: the slowest
    /// chamber's transit, then the body's settling (`w` its frequency here, rad/s), behind the
    /// delay. None when a chamber's curve is unknown: the law then steps as "ibvs" does.
    pub fn plan(
        &mut self,
        from: Vector3<f64>,
        to: Vector3<f64>,
        body: &BodyModel,
        w: f64,
        frame_period_s: f64,
    ) -> Option<Plan> {
        let mut transit_s: f64 = 0.0;
        for i in 0..3 {
            transit_s = transit_s.max(self.valves[i].transit_s(from[i].max(0.0), to[i].max(0.0))?);
        }
        let settle_s = settle_s(w, body.damping);
        let total = (transit_s + settle_s + body.delay_s).min(MAX_HOLD_S);
        let plan = Plan {
            transit_s,
            settle_s,
            delay_s: body.delay_s,
            hold_frames: (total / frame_period_s.max(1e-3)).ceil() as u32,
        };
        self.hold_frames = plan.hold_frames;
        self.moved = true;
        self.last = Some(plan);
        Some(plan)
    }

    /// A new target: the next frame is a look.
    pub fn restart(&mut self) {
        self.hold_frames = 0;
        self.moved = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curves(rate: f64) -> ValveCurves {
        ValveCurves {
            fill: vec![(1000.0, rate), (10000.0, 0.5 * rate)],
            vent: vec![(1000.0, 0.5 * rate), (10000.0, rate)],
        }
    }

    #[test]
    fn half_the_conductance_plans_a_longer_transit_before_the_move() {
        let body = BodyModel {
            frequency_hz: 2.4,
            damping: 0.6,
            delay_s: 0.033,
            fit_rms: 0.03,
            frames: 100,
        };
        let w = 2.0 * std::f64::consts::PI * body.frequency_hz;
        let (from, to) = (
            Vector3::new(1500.0, 1500.0, 1500.0),
            Vector3::new(6000.0, 1500.0, 3000.0),
        );
        let fast = Planner::new([curves(20000.0), curves(20000.0), curves(20000.0)])
            .plan(from, to, &body, w, 1.0 / 30.0)
            .unwrap();
        let slow = Planner::new([curves(10000.0), curves(10000.0), curves(10000.0)])
            .plan(from, to, &body, w, 1.0 / 30.0)
            .unwrap();
        assert!(
            (slow.transit_s / fast.transit_s - 2.0).abs() < 1e-9,
            "{fast:?} {slow:?}"
        );
        assert!(slow.hold_frames > fast.hold_frames, "{fast:?} {slow:?}");
        // A chamber whose curve is unknown: no plan.
        let mut blind = Planner::new([curves(1.0e4), ValveCurves::default(), curves(1.0e4)]);
        assert!(blind.plan(from, to, &body, w, 1.0 / 30.0).is_none());
    }

    #[test]
    fn the_settling_time_is_the_envelopes() {
        // zeta 0.6, w 15 rad/s: ln(1.25 / 0.05) / 9 = 0.358 s.
        assert!((settle_s(15.0, 0.6) - (1.25f64 / 0.05).ln() / 9.0).abs() < 1e-9);
        assert!(settle_s(15.0, 0.3) > settle_s(15.0, 0.6));
    }
}
