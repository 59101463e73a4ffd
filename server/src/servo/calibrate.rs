//! Zero-pressure image-Jacobian calibration (paper Eq. 19): perturb each sPAM in turn and
//! measure how the image moves: a salient feature tracked through the move, or, with none in
//! view, whole-image phase correlation, which needs no target.

use super::{ImageJacobian, ServoConfig};
use crate::vision::tracker::{frame_to_mat, gray};
use nalgebra::Matrix2x3;
use opencv::core::{Mat, Rect, Size};
use opencv::prelude::*;
use softarm_hardware::rig::Frame;

/// What calibration needs from the robot: set sPAM pressures, let time pass, see a frame.
pub trait CalibrationRig {
    fn set_spam_pa(&mut self, pressures: [f64; 3]);
    fn wait_s(&mut self, seconds: f64);
    fn frame(&mut self) -> anyhow::Result<Frame>;
}

/// The central crop of a frame as float grey, for phase correlation.
fn central(frame: &Frame, side: i32) -> anyhow::Result<Mat> {
    let g = gray(&frame_to_mat(frame)?)?;
    let (w, h) = (frame.width as i32, frame.height as i32);
    let side = side.min(w).min(h);
    let roi = Mat::roi(&g, Rect::new((w - side) / 2, (h - side) / 2, side, side))?;
    let mut f = Mat::default();
    roi.convert_to(&mut f, opencv::core::CV_64F, 1.0, 0.0)?;
    Ok(f)
}

/// The image motion (px) from `a` to `b`.
pub fn image_shift(a: &Frame, b: &Frame) -> anyhow::Result<[f64; 2]> {
    let (fa, fb) = (central(a, 256)?, central(b, 256)?);
    let mut window = Mat::default();
    opencv::imgproc::create_hanning_window(&mut window, Size::new(fa.cols(), fa.rows()), opencv::core::CV_64F)?;
    let shift = opencv::imgproc::phase_correlate(&fa, &fb, &window, None)?;
    Ok([shift.x, shift.y])
}

/// How far a feature moved between two frames: tracked (template matching, following it frame
/// by frame while the arm moves) when there is a salient feature of moderate size within the
/// central part of the image (the one nearest the centre), else by
/// whole-image phase correlation, which needs no target but can alias on periodic texture.
fn feature_shift(rig: &mut impl CalibrationRig, rest: &Frame, settle_s: f64) -> anyhow::Result<[f64; 2]> {
    let (cx, cy) = (0.5 * f64::from(rest.width), 0.5 * f64::from(rest.height));
    let blobs = crate::vision::features::detect(rest, 30)?;
    let near = blobs.iter().filter(|b| (b.u - cx).hypot(b.v - cy) < 0.8 * cy && b.size_px < 0.5 * cy).min_by(|a, b| (a.u - cx).hypot(a.v - cy).total_cmp(&(b.u - cx).hypot(b.v - cy)));
    if let Some(b) = near {
        let size = ((b.size_px * 1.8) as i32).clamp(24, 96);
        let mut tracker = crate::vision::tracker::FeatureTracker::start(crate::vision::tracker::TrackerKind::Template, rest, b.u, b.v, size)?;
        let start = tracker.update(rest)?.map(|t| t.center);
        let frames = (settle_s * 30.0).ceil() as usize;
        let mut last = start;
        for _ in 0..frames {
            let f = rig.frame()?;
            if let Some(t) = tracker.update(&f)? {
                last = Some(t.center);
            }
        }
        if let (Some(a), Some(b)) = (start, last) {
            return Ok([b[0] - a[0], b[1] - a[1]]);
        }
    }
    rig.wait_s(0.0);
    let moved = rig.frame()?;
    image_shift(rest, &moved)
}

/// Runs the calibration from zero pressure (paper Eq. 19) and returns J (px/Pa). Leaves the
/// sPAMs at zero.
pub fn calibrate(rig: &mut impl CalibrationRig, cfg: &ServoConfig) -> anyhow::Result<ImageJacobian> {
    calibrate_at(rig, cfg, [0.0; 3])
}

/// The same calibration around other sPAM pressures: far from straight, J differs much from
/// its zero-pressure value. Leaves the sPAMs at `base_pa`.
pub fn calibrate_at(rig: &mut impl CalibrationRig, cfg: &ServoConfig, base_pa: [f64; 3]) -> anyhow::Result<ImageJacobian> {
    let dp = cfg.calibration_step_pa;
    rig.set_spam_pa(base_pa);
    rig.wait_s(cfg.calibration_settle_s);
    let mut j = Matrix2x3::zeros();
    for i in 0..3 {
        let rest = rig.frame()?;
        let mut p = base_pa;
        p[i] += dp;
        rig.set_spam_pa(p);
        let shift = feature_shift(rig, &rest, cfg.calibration_settle_s)?;
        j[(0, i)] = shift[0] / dp;
        j[(1, i)] = shift[1] / dp;
        rig.set_spam_pa(base_pa);
        rig.wait_s(cfg.calibration_settle_s);
    }
    let jac = ImageJacobian(j);
    if jac.pseudo_inverse().is_none() {
        anyhow::bail!("calibration found a singular Jacobian {:?}: did the camera see the arm move?", jac.rows());
    }
    Ok(jac)
}
