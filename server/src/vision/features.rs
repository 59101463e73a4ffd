//! Salient features for `GET /api/features`: saturated colour blobs (targets, boxes, markers),
//! found by thresholding HSV and labelling connected components with OpenCV.

use super::tracker::frame_to_mat;
use opencv::core::{Mat, Scalar};
use opencv::prelude::*;
use softarm_hardware::rig::Frame;

/// One feature a script can point at.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct Feature {
    pub u: f64,
    pub v: f64,
    /// Side of the blob's bounding box, pixels (the larger one).
    pub size_px: f64,
    /// Its colour: red, orange, yellow, green, cyan, blue, magenta.
    pub label: String,
}

/// The colour classes, as OpenCV hue ranges (0..180; red wraps around).
const CLASSES: [(&str, &[(f64, f64)]); 7] = [
    ("red", &[(0.0, 8.0), (170.0, 180.0)]),
    ("orange", &[(9.0, 20.0)]),
    ("yellow", &[(21.0, 34.0)]),
    ("green", &[(35.0, 80.0)]),
    ("cyan", &[(81.0, 100.0)]),
    ("blue", &[(101.0, 135.0)]),
    ("magenta", &[(136.0, 169.0)]),
];

/// Saturated, not-too-dark pixels count as colour; greys, whites and dull browns do not.
const MIN_SATURATION: f64 = 120.0;
const MIN_VALUE: f64 = 60.0;

/// Blobs of at least `min_area` pixels, largest first. Each colour is segmented on its own, so
/// a red box on a green mat is two features, not one.
pub fn detect(frame: &Frame, min_area: i32) -> opencv::Result<Vec<Feature>> {
    let rgb = frame_to_mat(frame)?;
    let mut hsv = Mat::default();
    opencv::imgproc::cvt_color(&rgb, &mut hsv, opencv::imgproc::COLOR_RGB2HSV, 0)?;
    let mut out = Vec::new();
    let (mut labels, mut stats, mut centroids) = (Mat::default(), Mat::default(), Mat::default());
    for (label, ranges) in CLASSES {
        let mut mask = Mat::default();
        for (k, (lo, hi)) in ranges.iter().enumerate() {
            let mut part = Mat::default();
            opencv::core::in_range(
                &hsv,
                &Scalar::new(*lo, MIN_SATURATION, MIN_VALUE, 0.0),
                &Scalar::new(*hi, 255.0, 255.0, 0.0),
                &mut part,
            )?;
            if k == 0 {
                mask = part;
            } else {
                let mut both = Mat::default();
                opencv::core::bitwise_or(&mask, &part, &mut both, &opencv::core::no_array())?;
                mask = both;
            }
        }
        if opencv::core::count_non_zero(&mask)? < min_area {
            continue;
        }
        let n = opencv::imgproc::connected_components_with_stats(
            &mask,
            &mut labels,
            &mut stats,
            &mut centroids,
            8,
            opencv::core::CV_32S,
        )?;
        for i in 1..n {
            let area = *stats.at_2d::<i32>(i, opencv::imgproc::CC_STAT_AREA)?;
            if area < min_area {
                continue;
            }
            let (w, h) = (
                *stats.at_2d::<i32>(i, opencv::imgproc::CC_STAT_WIDTH)?,
                *stats.at_2d::<i32>(i, opencv::imgproc::CC_STAT_HEIGHT)?,
            );
            let (cu, cv) = (*centroids.at_2d::<f64>(i, 0)?, *centroids.at_2d::<f64>(i, 1)?);
            out.push((
                area,
                Feature {
                    u: cu + 0.5,
                    v: cv + 0.5,
                    size_px: f64::from(w.max(h)),
                    label: label.to_string(),
                },
            ));
        }
    }
    out.sort_by_key(|(area, _)| std::cmp::Reverse(*area));
    Ok(out.into_iter().map(|(_, f)| f).collect())
}
