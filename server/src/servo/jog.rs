//! Jog: the operator steers the view with the keys or a gamepad, through the image Jacobian.
//!
//! A jog command is a direction in the image, each component in [-1, 1], scaled by
//! `console.jog_px_s`, that holds for a short while (`for_s`): a client sends it again and
//! again while a key is down, so a page that dies mid-jog stops the arm within `for_s` (a
//! dead-man's handle). The direction is where the view should go: "right" turns the camera
//! right, so the scene slides left in the image.
//!
//! Each frame, the feature motion wanted, -v dt, becomes sPAM pressure through J+ (the
//! calibrated J, scheduled with the pressures by the paper's model as the servo does): open
//! loop, as a jog is. The step is rate-limited like the servo's (`servo.max_step_pa`), the
//! pressures kept within the limits, and the null space (equal pressures) drifts the smallest
//! sPAM toward `servo.min_pressure_pa` no faster than the jog itself moves. When the command
//! lapses or is zeroed, the setpoints go back to manual control where they are: the pose holds.

use super::jacobian::pseudo_inverse;
use super::schedule::JacobianSchedule;
use super::{ImageJacobian, ServoConfig};
use crate::control::Claim;
use nalgebra::{Vector2, Vector3};
use std::time::Instant;

/// The longest a single jog command holds, s.
pub const MAX_FOR_S: f64 = 1.0;
/// A frame gap longer than this is taken as this (a stalled camera must not make one big step), s.
const MAX_DT_S: f64 = 0.1;

/// The newest jog command: the velocity wanted in the image, and until when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JogCommand {
    /// Where the view should move, px/s (the scene moves the other way).
    pub velocity_px_s: [f64; 2],
    pub until: Instant,
}

impl JogCommand {
    pub fn active(&self, now: Instant) -> bool {
        now < self.until && self.velocity_px_s.iter().any(|v| *v != 0.0)
    }
}

/// A jog under way: its claim on the sPAM setpoints and its own integrator.
#[derive(Debug)]
pub struct JogRun {
    pub claim: Claim,
    pressures: Vector3<f64>,
    last_time_s: Option<f64>,
    calibrated: ImageJacobian,
    schedule: Option<JacobianSchedule>,
    max_pa: f64,
}

impl JogRun {
    /// Starts from the sPAM setpoints held now.
    pub fn new(
        claim: Claim,
        held_pa: [f64; 3],
        calibrated: ImageJacobian,
        arm: Option<softarm_hardware::model::ArmParams>,
        max_pa: f64,
    ) -> Self {
        let schedule = arm.and_then(|a| JacobianSchedule::new(a, calibrated));
        Self {
            claim,
            pressures: Vector3::from(held_pa),
            last_time_s: None,
            calibrated,
            schedule,
            max_pa,
        }
    }

    /// One frame at control-clock time `time_s`: the new sPAM setpoints.
    pub fn step(&mut self, cfg: &ServoConfig, velocity_px_s: [f64; 2], time_s: f64) -> [f64; 3] {
        let dt = self
            .last_time_s
            .map_or(1.0 / 30.0, |t| (time_s - t).clamp(0.0, MAX_DT_S));
        self.last_time_s = Some(time_s);
        let j = self
            .schedule
            .as_ref()
            .map_or(self.calibrated, |s| s.at(self.pressures.into()))
            .px_per_pa;
        let Some(pinv) = pseudo_inverse(&j) else {
            return self.pressures.into();
        };
        // The feature moves against the view.
        let feature = -Vector2::from(velocity_px_s) * dt;
        let mut dp = pinv * feature;
        let biggest = dp.abs().max();
        if biggest > cfg.max_step_pa {
            dp *= cfg.max_step_pa / biggest;
        }
        let mut p = self.pressures + dp;
        let reach = dp.abs().max();
        let shift = (cfg.min_pressure_pa - p.min()).clamp(-reach, reach);
        p.add_scalar_mut(shift);
        self.pressures = p.map(|v| v.clamp(0.0, self.max_pa));
        self.pressures.into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix2x3;

    fn cfg() -> ServoConfig {
        crate::config::load(&[]).unwrap().servo
    }

    #[test]
    fn a_jog_moves_the_feature_against_the_view_at_the_commanded_speed() {
        // A linear plant: feature = J p.
        let j = Matrix2x3::new(0.004, -0.002, -0.002, 0.0, 0.0035, -0.0035);
        let jac = ImageJacobian {
            px_per_pa: j,
            at_pa: [1500.0; 3],
        };
        let claim = crate::control::SetpointArbiter::default().claim();
        let mut run = JogRun::new(claim, [1500.0; 3], jac, None, 25_000.0);
        let cfg = cfg();
        let start = j * Vector3::from([1500.0; 3]);
        let mut p = [1500.0; 3];
        for k in 1..=30 {
            p = run.step(&cfg, [60.0, 0.0], f64::from(k) / 30.0);
        }
        let moved = j * Vector3::from(p) - start;
        // One second at 60 px/s to the right: the scene slides 60 px left (less the first frame).
        assert!((moved[0] + 60.0).abs() < 3.0 && moved[1].abs() < 1.0, "{moved:?}");
        assert!(p.iter().all(|v| (0.0..=25_000.0).contains(v)), "{p:?}");
    }

    #[test]
    fn a_lapsed_or_zero_command_is_not_active() {
        let now = Instant::now();
        let later = now + std::time::Duration::from_millis(200);
        assert!(JogCommand {
            velocity_px_s: [1.0, 0.0],
            until: later
        }
        .active(now));
        assert!(!JogCommand {
            velocity_px_s: [1.0, 0.0],
            until: now
        }
        .active(later));
        assert!(!JogCommand {
            velocity_px_s: [0.0, 0.0],
            until: later
        }
        .active(now));
    }
}
