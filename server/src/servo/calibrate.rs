//! Image-Jacobian calibration (paper Eq. 19): perturb each sPAM in turn and measure how the
//! image moves: a salient feature tracked through the move, or, with none in view, whole-image
//! phase correlation, which needs no target.
//!
//! The paper calibrates at zero pressure, where its servo keeps the smallest sPAM. This servo
//! keeps it at `servo.min_pressure_pa` (a flat film tube must fill before it pulls), so the
//! default calibration is around that rest pose: the straight arm with every sPAM at the floor.
//! With `min_pressure_pa = 0` it is the paper's. The two differ by a factor of 1.4 in the
//! simulator, because a little pressure already stiffens every sPAM.

use super::body::{identify, BodyModel, StepRecord};
use super::{ImageJacobian, ServoConfig, ServoError};
use crate::vision::shift::image_shift;
use nalgebra::Matrix2x3;
use softarm_hardware::rig::Frame;

/// What calibration needs from the robot: set sPAM pressures, read them back, let time pass,
/// see a frame.
pub trait CalibrationRig {
    fn set_spam_pa(&mut self, pressures: [f64; 3]);
    /// The measured sPAM pressures.
    fn measured_spam_pa(&mut self) -> [f64; 3];
    fn wait_s(&mut self, seconds: f64);
    fn frame(&mut self) -> Result<Frame, ServoError>;
    /// The loop's clock, s: when the last pressures were read and the last frame arrived.
    fn now_s(&mut self) -> f64;
}

/// What a calibration measured: J, and the body behind it (None when its steps could not
/// identify one).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    pub jacobian: ImageJacobian,
    pub body: Option<BodyModel>,
}

impl From<ImageJacobian> for Calibration {
    fn from(jacobian: ImageJacobian) -> Self {
        Self { jacobian, body: None }
    }
}

/// A chamber counts as there within this much of its setpoint.
pub const REACHED_TOLERANCE_PA: f64 = 300.0;
/// The longest wait for the chambers to get there. Venting to zero gauge is slow (the flow
/// falls with the pressure difference), so a calibration from zero may give up waiting.
pub const REACH_TIMEOUT_S: f64 = 8.0;

/// Waits until every sPAM is within [`REACHED_TOLERANCE_PA`] of `target` (at most
/// [`REACH_TIMEOUT_S`]); true when they got there.
pub fn wait_reached(rig: &mut impl CalibrationRig, target: [f64; 3]) -> bool {
    const POLL_S: f64 = 0.05;
    let mut waited = 0.0;
    loop {
        let m = rig.measured_spam_pa();
        if m.iter().zip(target).all(|(m, t)| (m - t).abs() <= REACHED_TOLERANCE_PA) {
            return true;
        }
        if waited >= REACH_TIMEOUT_S {
            return false;
        }
        rig.wait_s(POLL_S);
        waited += POLL_S;
    }
}

/// The pose the servo rests at and the default calibration is made around: straight, every
/// sPAM at `min_pressure_pa`.
pub fn rest_pose(cfg: &ServoConfig) -> [f64; 3] {
    [cfg.min_pressure_pa; 3]
}

/// How far the image moved from `rest` once the arm has come to rest at `target` (the
/// chambers there, then `settle_s`). Measured by tracking (template matching, frame by frame
/// while the arm moves) when there is a salient feature of moderate size within the central
/// part of the image (the one nearest the centre) and it is still tracked at the end; else by
/// whole-image phase correlation, which needs no target but can alias on periodic texture.
fn feature_shift(
    rig: &mut impl CalibrationRig,
    rest: &Frame,
    base: [f64; 3],
    target: [f64; 3],
    settle_s: f64,
) -> Result<([f64; 2], StepRecord), ServoError> {
    let (cx, cy) = (0.5 * f64::from(rest.width), 0.5 * f64::from(rest.height));
    let blobs = crate::vision::features::detect(rest, 30)?;
    let near = blobs
        .iter()
        .filter(|b| (b.u - cx).hypot(b.v - cy) < 0.8 * cy && b.size_px < 0.5 * cy)
        .min_by(|a, b| (a.u - cx).hypot(a.v - cy).total_cmp(&(b.u - cx).hypot(b.v - cy)));
    let mut tracker = match near {
        Some(b) => {
            let size = ((b.size_px * 1.8) as i32).clamp(24, 96);
            let mut t = crate::vision::tracker::FeatureTracker::start(
                crate::vision::tracker::TrackerKind::Template,
                rest,
                b.u,
                b.v,
                size,
            )?;
            t.update(rest)?.map(|start| (t, start.center))
        }
        None => None,
    };
    // The chamber that steps, and its progress through the step, for the body's record.
    let chamber = (0..3)
        .max_by(|&a, &b| (target[a] - base[a]).abs().total_cmp(&(target[b] - base[b]).abs()))
        .unwrap_or(0);
    let progress = |m: [f64; 3]| (m[chamber] - base[chamber]) / (target[chamber] - base[chamber]);
    let mut record = StepRecord::default();
    let started = rig.now_s();
    record.input.push((started, progress(rig.measured_spam_pa())));
    record.shift_px.push((started, [0.0, 0.0]));
    // Follow the feature until the chambers are there, then for `settle_s` more.
    let (mut reached_at, mut lost) = (None::<f64>, false);
    let mut last;
    let mut tracked = tracker.as_ref().map(|(_, start)| *start);
    loop {
        last = rig.frame()?;
        let (now, measured) = (rig.now_s(), rig.measured_spam_pa());
        let waited = now - started;
        let shift = match tracker.as_mut() {
            Some((t, start)) => {
                tracked = t.update(&last)?.map(|t| t.center);
                tracked.map(|b| [b[0] - start[0], b[1] - start[1]])
            }
            None => Some(image_shift(rest, &last)?),
        };
        match shift {
            Some(s) => {
                record.input.push((now, progress(measured)));
                record.shift_px.push((now, s));
                record.latency_s.push(now - last.time_s);
            }
            None => lost = true,
        }
        if reached_at.is_none()
            && (waited >= REACH_TIMEOUT_S
                || measured
                    .iter()
                    .zip(target)
                    .all(|(m, t)| (m - t).abs() <= REACHED_TOLERANCE_PA))
        {
            reached_at = Some(waited);
        }
        if reached_at.is_some_and(|r| waited - r >= settle_s) {
            break;
        }
    }
    if let (Some((_, a)), Some(b)) = (tracker, tracked) {
        return Ok(([b[0] - a[0], b[1] - a[1]], record));
    }
    // The feature was lost on the way: the whole image says how far it moved, and the record
    // (with gaps) is no step response.
    let shift = image_shift(rest, &last)?;
    if lost {
        record = StepRecord::default();
    }
    Ok((shift, record))
}

/// Runs the calibration around the servo's rest pose ([`rest_pose`]; the paper's zero pressure
/// when `min_pressure_pa` is 0) and returns J (px/Pa). Leaves the sPAMs there.
pub fn calibrate(rig: &mut impl CalibrationRig, cfg: &ServoConfig) -> Result<Calibration, ServoError> {
    calibrate_at(rig, cfg, rest_pose(cfg))
}

/// The same calibration around other sPAM pressures: far from straight, J differs much from
/// its value at the rest pose. Leaves the sPAMs at `base_pa`.
///
/// Each measurement starts from rest: the chambers back at `base_pa` and then
/// `calibration_settle_s` for the arm. A move measured while the arm still swings back from the
/// last one, or still travels to the base pose, gave columns off by a factor of 1.4 and more.
pub fn calibrate_at(
    rig: &mut impl CalibrationRig,
    cfg: &ServoConfig,
    base_pa: [f64; 3],
) -> Result<Calibration, ServoError> {
    let dp = cfg.calibration_step_pa;
    let mut j = Matrix2x3::zeros();
    let mut records = Vec::with_capacity(3);
    for i in 0..3 {
        rig.set_spam_pa(base_pa);
        wait_reached(rig, base_pa);
        rig.wait_s(cfg.calibration_settle_s);
        let rest = rig.frame()?;
        let mut p = base_pa;
        p[i] += dp;
        rig.set_spam_pa(p);
        let (shift, record) = feature_shift(rig, &rest, base_pa, p, cfg.calibration_settle_s)?;
        records.push(record);
        j[(0, i)] = shift[0] / dp;
        j[(1, i)] = shift[1] / dp;
    }
    rig.set_spam_pa(base_pa);
    wait_reached(rig, base_pa);
    let jac = ImageJacobian {
        px_per_pa: j,
        at_pa: base_pa,
    };
    if jac.pseudo_inverse().is_none() {
        return Err(ServoError::Singular(jac.rows()));
    }
    Ok(Calibration {
        jacobian: jac,
        body: identify(&records),
    })
}
