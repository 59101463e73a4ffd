//! The time-optimal open-loop input for a Fig. 11 step, found by search on the simulator.
//!
//! The input is bang-bang with a braking pulse: each sPAM's valve is opened fully toward its
//! final pressure (the pressure loop's setpoint at the chamber's limit, or at zero to exhaust,
//! saturates the valve); at its first switch it is opened fully the other way for a braking
//! pulse (which may be empty); at its second the pressure loop takes the chamber to its final
//! pressure. Switching late overshoots the pressure and swings the body harder; the brake takes
//! the swing back out; switching early leaves the rest to the slower loop.
//!
//! The final pressures are free along J's null space: three sPAMs and a two-dimensional image
//! leave one direction of pressures (about all three together) that moves the target nowhere
//! but stiffens the arm, which settles a stiffer arm faster and costs a longer fill. The search
//! tries points along it from where the servo ended, then the switch times and the brakes, from
//! copies of the same start ([`LockstepRobot::fork`]), and keeps the input that settles the image
//! first. The error it scores is the simulator's own projection of the target (no tracker, no
//! camera delay), so the search is not misled by noise; the chosen input is then replayed with
//! the camera and the tracker, as every other run of the figure is measured.
//!
//! A rollout is stopped as soon as it cannot beat the best so far: once past the best settling
//! time, an error outside the band means a later settle.

use super::experiment::StepTrace;
use super::lockstep::LockstepRobot;
use crate::control::Source;
use softarm_hardware::sim::camera::Fisheye;

/// Each sPAM: fully open toward `toward_pa` until `switch_s` after the step, fully open the
/// other way (`away_pa`) for `brake_s` more, then the pressure loop at `final_pa`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BangBang {
    pub toward_pa: [f64; 3],
    pub switch_s: [f64; 3],
    pub away_pa: [f64; 3],
    pub brake_s: [f64; 3],
    pub final_pa: [f64; 3],
}

impl BangBang {
    /// The plain pressure-loop step to `final_pa`: every switch at 0, no brake.
    pub fn step(final_pa: [f64; 3]) -> Self {
        Self {
            toward_pa: final_pa,
            switch_s: [0.0; 3],
            away_pa: final_pa,
            brake_s: [0.0; 3],
            final_pa,
        }
    }

    /// The sPAM setpoints `t` s after the step.
    pub fn setpoint(&self, t: f64) -> [f64; 3] {
        std::array::from_fn(|i| {
            if t < self.switch_s[i] {
                self.toward_pa[i]
            } else if t < self.switch_s[i] + self.brake_s[i] {
                self.away_pa[i]
            } else {
                self.final_pa[i]
            }
        })
    }
}

/// What the search found, and how hard it looked.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Optimum {
    pub input: BangBang,
    /// Its settling time on the simulator's projection, s.
    pub settle_s: Option<f64>,
    /// The same for the plain pressure-loop step to the servo's final pressures, s.
    pub pi_step_settle_s: Option<f64>,
    /// How far along J's null space from the servo's final pressures it ends, Pa.
    pub null_shift_pa: f64,
    pub rollouts: usize,
}

/// A rollout's score: settle time first, then the integrated error (px s).
type Score = (f64, f64);

/// The score of a rollout stopped because it could not beat the best.
const BEATEN: Score = (f64::INFINITY, f64::INFINITY);

/// A rollout's score and where the target ended in the image.
struct Rollout {
    score: Score,
    end_px: [f64; 2],
}

/// How a step from `start` is judged.
#[derive(Debug)]
pub struct Step<'a> {
    pub target: &'a str,
    pub desired: [f64; 2],
    pub step_px: f64,
    pub backbone_pa: f64,
    pub window_s: f64,
    /// The calibrated image Jacobian: its null space is the direction the final pressures
    /// are searched along, and its pseudo-inverse corrects each point back onto the servo's end.
    pub jacobian: crate::servo::ImageJacobian,
}

/// The unit direction of J's null space (the cross product of its rows), pointing toward more
/// pressure; None for a J of rank below two.
pub fn null_direction(rows: [[f64; 3]; 2]) -> Option<[f64; 3]> {
    let [a, b] = rows.map(nalgebra::Vector3::from);
    let n = a.cross(&b);
    let len = n.norm();
    if !len.is_finite() || len <= 1e-12 * a.norm() * b.norm() {
        return None;
    }
    let n = n / len * n.sum().signum();
    Some([n[0], n[1], n[2]])
}

/// How far a point along the null space may end from the servo's own end and still be the same
/// step, as a fraction of the step (half the settling band).
const SAME_END_FRACTION: f64 = 0.025;

/// At most this many corrections through J+ bring a point along the null space back onto the
/// servo's end.
const NULL_CORRECTIONS: usize = 4;

/// Points along J's null space tried from the servo's final pressures, Pa.
const NULL_SHIFTS_PA: [f64; 6] = [0.0, -1500.0, 1500.0, 3000.0, 5000.0, 8000.0];

/// The switch-time steps of the coordinate descent, s: the first two for each point along the
/// null space, all of them (with the brakes) around the best.
const DELTAS_S: [f64; 4] = [0.04, 0.016, 0.006, 0.002];

/// A point along the null space is searched while its rollouts settle within this multiple of
/// the best point's time so far.
const PROMISING: f64 = 3.0;

/// The best so far: the point, its switches, its brakes, its score and its shift along the
/// null space (Pa).
type Best = (Candidate, [f64; 3], [f64; 3], Score, f64);

/// One point's search: the valves' directions and the end it is judged against.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    toward: [f64; 3],
    away: [f64; 3],
    final_pa: [f64; 3],
    moves: [bool; 3],
    end_px: [f64; 2],
}

/// Searches the input for the step to the servo's `final_pa`, or to a point along J's null
/// space from it: for each point, coordinate descent on the switch times from the fill times
/// (when a fully open valve reaches the final pressure); then, around the best point, on the
/// switch times and the braking pulses together, in shrinking steps.
///
/// Each point's image target is where its final pressures themselves put the target (its plain
/// step's end): the projection and the tracker's centre differ by a pixel or two, and an open-loop
/// input can only be asked to reach its own pressures' pose quickly.
pub fn search(start: &LockstepRobot, step: &Step, final_pa: [f64; 3]) -> anyhow::Result<Optimum> {
    let cam = &start.config.sim.camera;
    let lens = Fisheye::new(cam.width, cam.height, cam.fov_rad);
    let now = start.spam_pa();
    let max = start.model.max_spam_pa();
    let rollouts = std::cell::Cell::new(0usize);
    let run = |c: &Candidate, switch_s: [f64; 3], brake_s: [f64; 3], beat: f64| -> anyhow::Result<Score> {
        rollouts.set(rollouts.get() + 1);
        let input = c.input(switch_s, brake_s);
        Ok(rollout(start, &lens, step, c.end_px, &input, beat)?.score)
    };
    let null = null_direction(step.jacobian.rows())
        .ok_or_else(|| anyhow::anyhow!("J {:?} has no null space of its own", step.jacobian.rows()))?;
    let pinv = step
        .jacobian
        .pseudo_inverse()
        .ok_or_else(|| anyhow::anyhow!("J {:?} has no pseudo-inverse", step.jacobian.rows()))?;
    let servo_final = Candidate::new(start, step, &lens, now, max, final_pa)?;
    rollouts.set(rollouts.get() + 1);
    let pi_step = run(&servo_final, [0.0; 3], [0.0; 3], f64::INFINITY)?;
    let mut best: Option<Best> = None;
    for shift in NULL_SHIFTS_PA {
        let within = |p: &[f64; 3]| p.iter().all(|&p| (0.0..=max).contains(&p));
        let shifted: [f64; 3] = std::array::from_fn(|i| final_pa[i] + shift * null[i]);
        if !within(&shifted) {
            continue;
        }
        let c = if shift == 0.0 {
            servo_final
        } else {
            // J's null space is J's, not the arm's (more pressure in every sPAM also shortens
            // and stiffens the arm, which lifts its sag): corrections through J+ bring the point's
            // end back onto the servo's, and a point that still ends elsewhere is not the same
            // step.
            let mut c = Candidate::new(start, step, &lens, now, max, shifted)?;
            rollouts.set(rollouts.get() + 1);
            let off = |c: &Candidate| (c.end_px[0] - servo_final.end_px[0]).hypot(c.end_px[1] - servo_final.end_px[1]);
            for _ in 0..NULL_CORRECTIONS {
                if !within(&c.final_pa) || off(&c) <= SAME_END_FRACTION * step.step_px {
                    break;
                }
                let miss =
                    nalgebra::Vector2::new(servo_final.end_px[0] - c.end_px[0], servo_final.end_px[1] - c.end_px[1]);
                let p = nalgebra::Vector3::from(c.final_pa) + pinv * miss;
                c = Candidate::new(start, step, &lens, now, max, [p[0], p[1], p[2]])?;
                rollouts.set(rollouts.get() + 1);
            }
            let same_end = off(&c) <= SAME_END_FRACTION * step.step_px;
            if !within(&c.final_pa) || !same_end {
                continue;
            }
            c
        };
        // A point is searched while it is within reach of the best so far: a rollout cut short
        // scores nothing, and a descent from nothing goes nowhere (a point whose first guess
        // missed the best was never searched, and the servo beat that "optimum" by 0.3 s).
        let beat = best.as_ref().map_or(f64::INFINITY, |b| PROMISING * b.3 .0);
        let fill = fill_times(start, step, c.toward, c.final_pa)?;
        let mut here = (fill, run(&c, fill, [0.0; 3], beat)?);
        if shift == 0.0 && pi_step < here.1 {
            here = ([0.0; 3], pi_step);
        }
        for delta in &DELTAS_S[..2] {
            for i in (0..3).filter(|&i| c.moves[i]) {
                for k in [-3.0, -2.0, -1.0, 1.0, 2.0, 3.0] {
                    let mut s = here.0;
                    s[i] = (s[i] + k * delta).max(0.0);
                    if s == here.0 {
                        continue;
                    }
                    let beat = here.1 .0.min(beat);
                    let got = run(&c, s, [0.0; 3], beat)?;
                    if got < here.1 {
                        here = (s, got);
                    }
                }
            }
        }
        if best.as_ref().is_none_or(|b| here.1 < b.3) {
            best = Some((c, here.0, [0.0; 3], here.1, shift));
        }
    }
    let Some((c, mut switch_s, mut brake_s, mut score, shift)) = best else {
        anyhow::bail!("no point along J's null space from {final_pa:?} Pa lies within the sPAMs' limits");
    };
    // Around the best point: the switches and the brakes together.
    for delta in DELTAS_S {
        for i in (0..3).filter(|&i| c.moves[i]) {
            for k in [-3.0, -2.0, -1.0, 1.0, 2.0, 3.0] {
                for brake in [false, true] {
                    let (mut s, mut b) = (switch_s, brake_s);
                    let x = if brake { &mut b[i] } else { &mut s[i] };
                    *x = (*x + k * delta).max(0.0);
                    if (s, b) == (switch_s, brake_s) {
                        continue;
                    }
                    let got = run(&c, s, b, score.0)?;
                    if got < score {
                        (switch_s, brake_s, score) = (s, b, got);
                    }
                }
            }
        }
    }
    let finite = |s: f64| s.is_finite().then_some(s);
    Ok(Optimum {
        input: c.input(switch_s, brake_s),
        settle_s: finite(score.0),
        pi_step_settle_s: finite(pi_step.0),
        null_shift_pa: shift,
        rollouts: rollouts.get(),
    })
}

impl Candidate {
    /// The step to `final_pa` from pressures `now`: each moving chamber's directions, and the
    /// end its plain step comes to.
    fn new(
        start: &LockstepRobot,
        step: &Step,
        lens: &Fisheye,
        now: [f64; 3],
        max: f64,
        final_pa: [f64; 3],
    ) -> anyhow::Result<Self> {
        // A chamber that barely moves is left to the loop.
        let moves: [bool; 3] = std::array::from_fn(|i| (final_pa[i] - now[i]).abs() > 300.0);
        let toward = std::array::from_fn(|i| match (moves[i], final_pa[i] > now[i]) {
            (false, _) => final_pa[i],
            (true, true) => max,
            (true, false) => 0.0,
        });
        let away = std::array::from_fn(|i| match (moves[i], final_pa[i] > now[i]) {
            (false, _) => final_pa[i],
            (true, true) => 0.0,
            (true, false) => max,
        });
        let end_px = rollout(
            start,
            lens,
            step,
            step.desired,
            &BangBang::step(final_pa),
            f64::INFINITY,
        )?
        .end_px;
        Ok(Self {
            toward,
            away,
            final_pa,
            moves,
            end_px,
        })
    }

    fn input(&self, switch_s: [f64; 3], brake_s: [f64; 3]) -> BangBang {
        BangBang {
            toward_pa: self.toward,
            switch_s,
            away_pa: self.away,
            brake_s,
            final_pa: self.final_pa,
        }
    }
}

/// The paper's settling band: 5 % of the step.
const SETTLE_FRACTION: f64 = 0.05;

/// When each moving chamber, its valve held fully open, reaches its final pressure.
fn fill_times(start: &LockstepRobot, step: &Step, toward: [f64; 3], final_pa: [f64; 3]) -> anyhow::Result<[f64; 3]> {
    let mut r = start.fork()?;
    let from = r.spam_pa();
    let t0 = r.clock_now();
    let mut fill = [0.0; 3];
    let mut done: [bool; 3] = std::array::from_fn(|i| toward[i] == final_pa[i]);
    while !done.iter().all(|d| *d) && r.clock_now() - t0 < step.window_s {
        let t = r.clock_now() - t0;
        let setpoints: [f64; 3] = std::array::from_fn(|i| if done[i] { final_pa[i] } else { toward[i] });
        r.set(step.backbone_pa, setpoints, Source::Manual);
        r.cycle_blind();
        let p = r.spam_pa();
        for i in 0..3 {
            if !done[i] && (p[i] - final_pa[i]) * (final_pa[i] - from[i]) >= 0.0 {
                done[i] = true;
                fill[i] = t;
            }
        }
    }
    Ok(fill)
}

/// One what-if: the input from a copy of `start`, scored on the simulator's projection of
/// the target, every control period; stopped ([`BEATEN`]) once it cannot settle by `beat` s.
fn rollout(
    start: &LockstepRobot,
    lens: &Fisheye,
    step: &Step,
    desired: [f64; 2],
    input: &BangBang,
    beat: f64,
) -> anyhow::Result<Rollout> {
    let mut r = start.fork()?;
    let t0 = r.clock_now();
    let mut trace = StepTrace::default();
    let mut integral = 0.0;
    let dt = r.config.control.period_s();
    let band = SETTLE_FRACTION * step.step_px;
    while r.clock_now() - t0 < step.window_s {
        let t = r.clock_now() - t0;
        r.set(step.backbone_pa, input.setpoint(t), Source::Manual);
        r.cycle_blind();
        let seen = r.sim.objects(lens);
        let Some([u, v]) = seen.iter().find(|o| o.name == step.target).and_then(|o| o.pixel) else {
            // Out of view: as bad as a run gets.
            return Ok(Rollout {
                score: (f64::INFINITY, f64::INFINITY),
                end_px: [f64::NAN; 2],
            });
        };
        let e = [u - desired[0], v - desired[1]];
        if t > beat && e[0].hypot(e[1]) > band {
            return Ok(Rollout {
                score: BEATEN,
                end_px: [f64::NAN; 2],
            });
        }
        integral += e[0].hypot(e[1]) * dt;
        trace.time_s.push(r.clock_now() - t0);
        trace.error_px.push(e);
    }
    let end_px = trace
        .error_px
        .last()
        .map_or([f64::NAN; 2], |e| [e[0] + desired[0], e[1] + desired[1]]);
    Ok(Rollout {
        score: (
            trace.settle_s(step.step_px, SETTLE_FRACTION).unwrap_or(f64::INFINITY),
            integral,
        ),
        end_px,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_input_switches_each_chamber_at_its_own_time_and_brakes() {
        let b = BangBang {
            toward_pa: [25_000.0, 0.0, 5_000.0],
            switch_s: [0.1, 0.2, 0.0],
            away_pa: [0.0, 25_000.0, 5_000.0],
            brake_s: [0.05, 0.0, 0.0],
            final_pa: [9_000.0, 2_000.0, 5_000.0],
        };
        assert_eq!(b.setpoint(0.05), [25_000.0, 0.0, 5_000.0]);
        // sPAM 1's braking pulse: its valve fully open the other way.
        assert_eq!(b.setpoint(0.12), [0.0, 0.0, 5_000.0]);
        assert_eq!(b.setpoint(0.17), [9_000.0, 0.0, 5_000.0]);
        assert_eq!(b.setpoint(0.25), [9_000.0, 2_000.0, 5_000.0]);
        assert_eq!(BangBang::step([1.0, 2.0, 3.0]).setpoint(0.0), [1.0, 2.0, 3.0]);
    }

    #[test]
    fn the_null_direction_moves_the_image_nowhere_and_adds_pressure() {
        let rows = [[0.004, -0.002, -0.002], [0.0, 0.0035, -0.0035]];
        let n = null_direction(rows).unwrap();
        for r in rows {
            let moved: f64 = r.iter().zip(n).map(|(a, b)| a * b).sum();
            assert!(moved.abs() < 1e-15, "{moved}");
        }
        assert!(n.iter().sum::<f64>() > 0.0);
        assert!((n.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(null_direction([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]]), None);
    }
}
