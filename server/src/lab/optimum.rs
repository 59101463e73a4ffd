//! The time-optimal open-loop input for a Fig. 11 step, found by search on the simulator.
//!
//! The input is bang-bang: each sPAM's valve is opened fully toward its final pressure (the
//! pressure loop's setpoint at the chamber's limit, or at zero to exhaust, saturates the
//! valve), and at its switch time the pressure loop takes the chamber to its final pressure.
//! Switching late overshoots the pressure and swings the body harder; switching early leaves
//! the rest to the slower loop. The search tries switch times from copies of the same start
//! ([`LockstepRobot::fork`]) and keeps the input that settles the image first. The error it
//! scores is the simulator's own projection of the target (no tracker, no camera delay), so
//! the search is not misled by noise; the chosen input is then replayed with the camera and
//! the tracker, as every other run of the figure is measured.

use super::experiment::StepTrace;
use super::lockstep::LockstepRobot;
use crate::control::Source;
use softarm_hardware::sim::camera::Fisheye;

/// Each sPAM: fully open toward `toward_pa` until `switch_s` after the step, then the
/// pressure loop at `final_pa`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BangBang {
    pub toward_pa: [f64; 3],
    pub switch_s: [f64; 3],
    pub final_pa: [f64; 3],
}

impl BangBang {
    /// The sPAM setpoints `t` s after the step.
    pub fn setpoint(&self, t: f64) -> [f64; 3] {
        std::array::from_fn(|i| {
            if t < self.switch_s[i] {
                self.toward_pa[i]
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
    /// The same for the plain pressure-loop step (every switch at 0), s.
    pub pi_step_settle_s: Option<f64>,
    pub rollouts: usize,
}

/// A rollout's score: settle time first, then the integrated error (px s).
type Score = (f64, f64);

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
}

/// Searches the switch times for the step to `final_pa`: from the fill times (when a fully open
/// valve reaches the final pressure), coordinate descent on each switch in shrinking steps.
///
/// The image point it settles to is where the final pressures themselves put the target (the
/// plain step's end): the projection and the tracker's centre differ by a pixel or two, and an
/// open-loop input can only be asked to reach its own pressures' pose quickly.
pub fn search(start: &LockstepRobot, step: &Step, final_pa: [f64; 3]) -> anyhow::Result<Optimum> {
    let cam = &start.config.sim.camera;
    let lens = Fisheye::new(cam.width, cam.height, cam.fov_rad);
    let now = start.spam_pa();
    let max = start.model.max_spam_pa();
    // A chamber that barely moves is left to the loop.
    let moves: [bool; 3] = std::array::from_fn(|i| (final_pa[i] - now[i]).abs() > 300.0);
    let toward: [f64; 3] = std::array::from_fn(|i| {
        if !moves[i] {
            final_pa[i]
        } else if final_pa[i] > now[i] {
            max
        } else {
            0.0
        }
    });
    let fill = fill_times(start, step, toward, final_pa)?;
    let plain = BangBang {
        toward_pa: toward,
        switch_s: [0.0; 3],
        final_pa,
    };
    let end = rollout(start, &lens, step, step.desired, &plain)?.end_px;
    let mut rollouts = 1;
    let mut score = |switch_s: [f64; 3]| -> anyhow::Result<Score> {
        rollouts += 1;
        Ok(rollout(
            start,
            &lens,
            step,
            end,
            &BangBang {
                toward_pa: toward,
                switch_s,
                final_pa,
            },
        )?
        .score)
    };
    let pi_step = score([0.0; 3])?;
    let mut best = (fill, score(fill)?);
    if pi_step < best.1 {
        best = ([0.0; 3], pi_step);
    }
    for delta in [0.04, 0.016, 0.006, 0.002] {
        for i in (0..3).filter(|&i| moves[i]) {
            for k in [-3.0, -2.0, -1.0, 1.0, 2.0, 3.0] {
                let mut s = best.0;
                s[i] = (s[i] + k * delta).max(0.0);
                if s == best.0 {
                    continue;
                }
                let got = score(s)?;
                if got < best.1 {
                    best = (s, got);
                }
            }
        }
    }
    let finite = |s: f64| s.is_finite().then_some(s);
    Ok(Optimum {
        input: BangBang {
            toward_pa: toward,
            switch_s: best.0,
            final_pa,
        },
        settle_s: finite(best.1 .0),
        pi_step_settle_s: finite(pi_step.0),
        rollouts,
    })
}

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
/// the target, every control period.
fn rollout(
    start: &LockstepRobot,
    lens: &Fisheye,
    step: &Step,
    desired: [f64; 2],
    input: &BangBang,
) -> anyhow::Result<Rollout> {
    let mut r = start.fork()?;
    let t0 = r.clock_now();
    let mut trace = StepTrace::default();
    let mut integral = 0.0;
    let dt = r.config.control.period_s();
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
        integral += e[0].hypot(e[1]) * dt;
        trace.time_s.push(r.clock_now() - t0);
        trace.error_px.push(e);
    }
    let end_px = trace
        .error_px
        .last()
        .map_or([f64::NAN; 2], |e| [e[0] + desired[0], e[1] + desired[1]]);
    Ok(Rollout {
        score: (trace.settle_s(step.step_px, 0.05).unwrap_or(f64::INFINITY), integral),
        end_px,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_input_switches_each_chamber_at_its_own_time() {
        let b = BangBang {
            toward_pa: [25_000.0, 0.0, 5_000.0],
            switch_s: [0.1, 0.2, 0.0],
            final_pa: [9_000.0, 2_000.0, 5_000.0],
        };
        assert_eq!(b.setpoint(0.05), [25_000.0, 0.0, 5_000.0]);
        assert_eq!(b.setpoint(0.15), [9_000.0, 0.0, 5_000.0]);
        assert_eq!(b.setpoint(0.25), [9_000.0, 2_000.0, 5_000.0]);
    }
}
