//! What `bench servo` reports of a set of moves: when each settled (#28's "in the 5 % band and
//! staying") apart from the servo's verdict, and a lockstep move against its time-optimal input.

use super::lockstep::LockstepRobot;
use crate::servo::session::ServoSession;
use serde::Serialize;

/// The wall targets `bench servo` moves to.
pub(super) const WALL_TARGETS: [&str; 4] = ["red", "blue", "yellow", "orange"];

/// #28's "from a vented arm": the sPAM setpoints at 0 for 3 s. Then where `name` is in the
/// image, to click (None: out of view).
pub(super) fn vent_and_find(lock: &mut LockstepRobot, name: &str) -> Option<[f64; 2]> {
    lock.set(
        lock.model.nominal_backbone_pa(),
        [0.0; 3],
        crate::control::Source::Manual,
    );
    crate::servo::calibrate::CalibrationRig::wait_s(lock, 3.0);
    lock.pixel_of(name)
}

/// Runs `session` to its verdict and [`super::servo_bench::HOLD_AFTER_VERDICT_S`] past it: when
/// the move settled (in the band and staying) and its verdict, from the click, s.
pub(super) fn time_move(
    lock: &mut LockstepRobot,
    session: &mut ServoSession,
) -> anyhow::Result<(Option<f64>, Option<f64>)> {
    let run = lock.run_session_and_hold(session, 6.0, super::servo_bench::HOLD_AFTER_VERDICT_S)?;
    let verdict = (run.outcome == crate::servo::ServoState::Settled).then_some(run.elapsed_s);
    Ok((verdict.and(run.in_band_s), verdict))
}

/// Each run of a set of moves, from the click, s (None: lost, or not settled within 6 s).
/// Settled (#28's definition, the same live and in lockstep): the image error enters the
/// paper's 5 % band and stays there, through the servo's verdict and half a second after it.
/// The verdict (what the page shows as "settled") comes `servo.settle_frames` frames later;
/// it is reported apart.
#[derive(Debug, Default, Serialize)]
pub struct Settles {
    pub settled_s: Vec<Option<f64>>,
    pub verdict_s: Vec<Option<f64>>,
    pub median_settled_s: Option<f64>,
    pub median_verdict_s: Option<f64>,
}

impl Settles {
    pub(super) fn push(&mut self, settled_s: Option<f64>, verdict_s: Option<f64>) {
        self.settled_s.push(settled_s);
        self.verdict_s.push(verdict_s);
        self.median_settled_s = median_settled(&self.settled_s);
        self.median_verdict_s = median_settled(&self.verdict_s);
    }

    /// "1.23 s (verdict 1.50 s), 3 of 4 settled".
    pub(super) fn text(&self) -> String {
        let s = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2} s"));
        format!(
            "{} (verdict {}), {} of {} settled",
            s(self.median_settled_s),
            s(self.median_verdict_s),
            self.settled_s.iter().flatten().count(),
            self.settled_s.len()
        )
    }
}

/// The median of the runs that settled (of an even count, the mean of the middle two); None if
/// none did.
fn median_settled(runs: &[Option<f64>]) -> Option<f64> {
    let mut v: Vec<f64> = runs.iter().flatten().copied().collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

/// One lockstep move from a vented arm against its time-optimal input (`lab/optimum.rs`'s
/// search, from a fork of the state at the click, to the servo's final pressures or a point
/// along J's null space from them). The optimum is scored on the simulator's projection of the
/// target (no camera delay, no tracker): a baseline a frame or two stronger than one replayed
/// through the camera.
#[derive(Debug, Serialize)]
pub struct OptimumRatio {
    pub target: &'static str,
    pub settled_s: Option<f64>,
    pub optimum_s: Option<f64>,
    /// settled / optimum (#28's goal: at most 1.3).
    pub ratio: Option<f64>,
    pub rollouts: usize,
}

/// How long each what-if of the optimum's search is watched, s.
const OPTIMUM_WINDOW_S: f64 = 4.0;

impl OptimumRatio {
    pub(super) fn search(
        start: &crate::lab::lockstep::LockstepRobot,
        target: &'static str,
        clicked_px: [f64; 2],
        final_pa: [f64; 3],
        jacobian: crate::servo::ImageJacobian,
        settled_s: Option<f64>,
    ) -> anyhow::Result<Self> {
        let desired = [0.5 * f64::from(start.frame.width), 0.5 * f64::from(start.frame.height)];
        let step = super::optimum::Step {
            target,
            desired,
            step_px: (clicked_px[0] - desired[0]).hypot(clicked_px[1] - desired[1]),
            backbone_pa: start.shared.setpoints.load().0.backbone_pa,
            window_s: OPTIMUM_WINDOW_S,
            jacobian,
        };
        let found = super::optimum::search(start, &step, final_pa)?;
        Ok(Self {
            target,
            settled_s,
            optimum_s: found.settle_s,
            ratio: settled_s.zip(found.settle_s).map(|(a, b)| a / b.max(1e-9)),
            rollouts: found.rollouts,
        })
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_median_leaves_out_the_unsettled_runs_and_of_an_even_count_is_the_middle_twos_mean() {
        assert_eq!(super::median_settled(&[Some(3.0), None, Some(1.0)]), Some(2.0));
        assert_eq!(super::median_settled(&[Some(3.0), Some(1.0), Some(2.0)]), Some(2.0));
        assert_eq!(super::median_settled(&[None, None]), None);
    }
}
