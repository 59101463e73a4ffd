//! Whole-image motion between two frames by phase correlation: it needs no target, but it can
//! alias on periodic texture. The calibration falls back to it when no feature is trackable.

use super::tracker::{frame_to_mat, gray};
use opencv::core::{Mat, Rect, Size};
use opencv::prelude::*;
use softarm_hardware::rig::Frame;

/// The central crop of a frame as float grey, for phase correlation.
fn central(frame: &Frame, side: i32) -> opencv::Result<Mat> {
    let g = gray(&frame_to_mat(frame)?)?;
    let (w, h) = (frame.width as i32, frame.height as i32);
    let side = side.min(w).min(h);
    let roi = Mat::roi(&g, Rect::new((w - side) / 2, (h - side) / 2, side, side))?;
    let mut f = Mat::default();
    roi.convert_to(&mut f, opencv::core::CV_64F, 1.0, 0.0)?;
    Ok(f)
}

/// The image motion (px) from `a` to `b`.
pub fn image_shift(a: &Frame, b: &Frame) -> opencv::Result<[f64; 2]> {
    let (fa, fb) = (central(a, 256)?, central(b, 256)?);
    let mut window = Mat::default();
    opencv::imgproc::create_hanning_window(&mut window, Size::new(fa.cols(), fa.rows()), opencv::core::CV_64F)?;
    let shift = opencv::imgproc::phase_correlate(&fa, &fb, &window, None)?;
    Ok([shift.x, shift.y])
}
