//! Salient features for `GET /api/features`: saturated colour blobs (targets, boxes, markers),
//! found by thresholding HSV and labelling connected components with OpenCV.

use super::tracker::frame_to_mat;
use opencv::core::{Mat, Scalar};
use opencv::prelude::*;
use softarm_hardware::rig::Frame;

/// One feature a script can point at.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Feature {
    pub u: f64,
    pub v: f64,
    /// Side of the blob's bounding box, pixels (the larger one).
    pub size_px: f64,
    /// Its colour: red, orange, yellow, green, cyan, blue, magenta.
    pub label: String,
}

fn hue_name(h: f64) -> &'static str {
    // OpenCV hue runs 0..180.
    match h as u32 {
        0..=8 | 170..=180 => "red",
        9..=20 => "orange",
        21..=34 => "yellow",
        35..=80 => "green",
        81..=100 => "cyan",
        101..=135 => "blue",
        _ => "magenta",
    }
}

/// Blobs of at least `min_area` pixels, largest first.
pub fn detect(frame: &Frame, min_area: i32) -> opencv::Result<Vec<Feature>> {
    let rgb = frame_to_mat(frame)?;
    let mut hsv = Mat::default();
    opencv::imgproc::cvt_color(&rgb, &mut hsv, opencv::imgproc::COLOR_RGB2HSV, 0)?;
    let mut mask = Mat::default();
    opencv::core::in_range(&hsv, &Scalar::new(0.0, 120.0, 60.0, 0.0), &Scalar::new(180.0, 255.0, 255.0, 0.0), &mut mask)?;
    let (mut labels, mut stats, mut centroids) = (Mat::default(), Mat::default(), Mat::default());
    let n = opencv::imgproc::connected_components_with_stats(&mask, &mut labels, &mut stats, &mut centroids, 8, opencv::core::CV_32S)?;
    let mut out = Vec::new();
    for i in 1..n {
        let area = *stats.at_2d::<i32>(i, opencv::imgproc::CC_STAT_AREA)?;
        if area < min_area {
            continue;
        }
        let (w, h) = (*stats.at_2d::<i32>(i, opencv::imgproc::CC_STAT_WIDTH)?, *stats.at_2d::<i32>(i, opencv::imgproc::CC_STAT_HEIGHT)?);
        let (cu, cv) = (*centroids.at_2d::<f64>(i, 0)?, *centroids.at_2d::<f64>(i, 1)?);
        let px = hsv.at_2d::<opencv::core::Vec3b>(cv.round() as i32, cu.round() as i32).map(|p| f64::from(p[0])).unwrap_or(0.0);
        out.push((area, Feature { u: cu + 0.5, v: cv + 0.5, size_px: f64::from(w.max(h)), label: hue_name(px).to_string() }));
    }
    out.sort_by(|a, b| b.0.cmp(&a.0));
    Ok(out.into_iter().map(|(_, f)| f).collect())
}
