//! Feature tracking with OpenCV: normalised cross-correlation template matching (the default),
//! or OpenCV's KCF and CSRT trackers, behind one interface. `softarm bench track` compares them.
//!
//! A track starts from a pixel with a box sized automatically and reports itself lost when the
//! match is poor or the feature leaves the fisheye's image circle.

use opencv::core::{Mat, Point, Rect};
use opencv::prelude::*;
use softarm_hardware::rig::Frame;

/// Which algorithm follows the feature.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum TrackerKind {
    /// Normalised cross-correlation in a window around the last position (cv::matchTemplate).
    Template,
    Kcf,
    Csrt,
}

/// Where the feature is in one frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Track {
    /// Centre, pixels (u right, v down).
    pub center: [f64; 2],
    /// Box side, pixels.
    pub size: f64,
    /// Match quality in [0, 1] (template: the correlation peak; KCF and CSRT: 1 when found).
    pub score: f64,
}

/// An RGB frame as an OpenCV 8UC3 image (copied once).
pub fn frame_to_mat(frame: &Frame) -> opencv::Result<Mat> {
    let flat = Mat::from_slice(&frame.rgb)?;
    flat.reshape(3, frame.height as i32)?.try_clone()
}

pub fn gray(rgb: &Mat) -> opencv::Result<Mat> {
    let mut g = Mat::default();
    opencv::imgproc::cvt_color(rgb, &mut g, opencv::imgproc::COLOR_RGB2GRAY, 0)?;
    Ok(g)
}

enum Inner {
    Template { templ: Mat },
    Kcf(opencv::core::Ptr<opencv::tracking::TrackerKCF>),
    Csrt(opencv::core::Ptr<opencv::tracking::TrackerCSRT>),
}

/// A feature being tracked.
pub struct FeatureTracker {
    pub kind: TrackerKind,
    inner: Inner,
    last: [f64; 2],
    size: i32,
    width: i32,
    height: i32,
    /// Radius of the usable image circle around the centre, pixels.
    circle: f64,
    /// Frames in a row without a match: the search window grows with each, so that a feature
    /// that moved on while a fast swing blurred it is found again.
    misses: i32,
}

impl std::fmt::Debug for FeatureTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeatureTracker")
            .field("kind", &self.kind)
            .field("last", &self.last)
            .field("size", &self.size)
            .finish_non_exhaustive()
    }
}

/// The score below which a template match counts as lost.
pub const MIN_SCORE: f64 = 0.55;

/// Above this score the template follows the feature's appearance; below it, the tracker also
/// tries the template a [`SCALE_STEP`] larger and smaller.
const ADAPT_SCORE: f64 = 0.8;

/// How much the template grows or shrinks in one frame at most.
const SCALE_STEP: f64 = 1.08;

/// The best match of a template in a window around where the feature was.
struct Match {
    /// The template's top-left corner in the frame, pixels.
    corner: Point,
    /// The feature's centre, sub-pixel.
    center: [f64; 2],
    score: f64,
}

/// Normalised cross-correlation of `templ` in a window around `last`, which grows with each
/// frame missed in a row (a feature that moved on while a fast swing blurred it is found
/// again). None when the window does not fit the frame.
fn match_near(g: &Mat, templ: &Mat, last: [f64; 2], misses: i32) -> opencv::Result<Option<Match>> {
    let (w, h, size) = (g.cols(), g.rows(), templ.cols());
    let margin = size.max(48) * (1 + misses.min(4));
    let region = clip(
        Rect::new(
            last[0].round() as i32 - size / 2 - margin,
            last[1].round() as i32 - size / 2 - margin,
            size + 2 * margin,
            size + 2 * margin,
        ),
        w,
        h,
    );
    if region.width <= size || region.height <= size {
        return Ok(None);
    }
    let window = Mat::roi(g, region)?;
    let mut result = Mat::default();
    opencv::imgproc::match_template(
        &window,
        templ,
        &mut result,
        opencv::imgproc::TM_CCOEFF_NORMED,
        &opencv::core::no_array(),
    )?;
    let (mut best, mut at) = (0.0, Point::default());
    opencv::core::min_max_loc(
        &result,
        None,
        Some(&mut best),
        None,
        Some(&mut at),
        &opencv::core::no_array(),
    )?;
    // Sub-pixel peak by a parabola through the neighbours.
    let value = |x: i32, y: i32| result.at_2d::<f32>(y, x).map(|v| f64::from(*v)).unwrap_or(0.0);
    let sub = |m: f64, c: f64, p: f64| {
        let d = m - 2.0 * c + p;
        if d.abs() > 1e-9 {
            (0.5 * (m - p) / d).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let dx = if at.x > 0 && at.x + 1 < result.cols() {
        sub(value(at.x - 1, at.y), best, value(at.x + 1, at.y))
    } else {
        0.0
    };
    let dy = if at.y > 0 && at.y + 1 < result.rows() {
        sub(value(at.x, at.y - 1), best, value(at.x, at.y + 1))
    } else {
        0.0
    };
    let corner = Point::new(region.x + at.x, region.y + at.y);
    let center = [
        f64::from(corner.x) + dx + 0.5 * f64::from(size),
        f64::from(corner.y) + dy + 0.5 * f64::from(size),
    ];
    Ok(Some(Match {
        corner,
        center,
        score: best,
    }))
}

fn clip(r: Rect, w: i32, h: i32) -> Rect {
    let x0 = r.x.clamp(0, w);
    let y0 = r.y.clamp(0, h);
    let x1 = (r.x + r.width).clamp(0, w);
    let y1 = (r.y + r.height).clamp(0, h);
    Rect::new(x0, y0, x1 - x0, y1 - y0)
}

impl FeatureTracker {
    /// Starts tracking the feature at (u, v) in `frame`, with a `size`-pixel box.
    pub fn start(kind: TrackerKind, frame: &Frame, u: f64, v: f64, size: i32) -> opencv::Result<Self> {
        let (w, h) = (frame.width as i32, frame.height as i32);
        let size = size.clamp(16, (w.min(h) / 2).max(16));
        let rect = clip(
            Rect::new(u.round() as i32 - size / 2, v.round() as i32 - size / 2, size, size),
            w,
            h,
        );
        if rect.width < size || rect.height < size {
            return Err(opencv::Error::new(
                opencv::core::StsOutOfRange,
                format!("({u:.0}, {v:.0}) is too close to the image edge to track"),
            ));
        }
        let rgb = frame_to_mat(frame)?;
        let inner = match kind {
            TrackerKind::Template => Inner::Template {
                templ: Mat::roi(&gray(&rgb)?, rect)?.try_clone()?,
            },
            TrackerKind::Kcf => {
                let mut t = opencv::tracking::TrackerKCF::create(opencv::tracking::TrackerKCF_Params::default()?)?;
                t.init(&rgb, rect)?;
                Inner::Kcf(t)
            }
            TrackerKind::Csrt => {
                let mut t = opencv::tracking::TrackerCSRT::create(&opencv::tracking::TrackerCSRT_Params::default()?)?;
                t.init(&rgb, rect)?;
                Inner::Csrt(t)
            }
        };
        let circle = 0.5 * f64::from(w) * 0.97;
        Ok(Self {
            kind,
            inner,
            last: [
                f64::from(rect.x) + 0.5 * f64::from(size),
                f64::from(rect.y) + 0.5 * f64::from(size),
            ],
            size,
            width: w,
            height: h,
            circle,
            misses: 0,
        })
    }

    /// Follows the feature into `frame`; None when it is lost.
    pub fn update(&mut self, frame: &Frame) -> opencv::Result<Option<Track>> {
        let rgb = frame_to_mat(frame)?;
        let (w, h) = (self.width, self.height);
        let found = match &mut self.inner {
            Inner::Template { templ } => {
                let g = gray(&rgb)?;
                let mut best = match_near(&g, templ, self.last, self.misses)?;
                // A feature the arm approaches grows in the view, and one it backs away from
                // shrinks: when the match weakens, try the template a step larger and smaller,
                // and keep the size that matches best. Only while the feature is held: a
                // template resized while it is searched for, in a growing window, finds
                // something else sooner than the feature.
                if self.misses == 0 && best.as_ref().is_none_or(|m| m.score < ADAPT_SCORE) {
                    let mut resized: Option<(Mat, i32)> = None;
                    for factor in [SCALE_STEP, 1.0 / SCALE_STEP] {
                        let side = (f64::from(self.size) * factor).round() as i32;
                        if !(16..=w.min(h) / 2).contains(&side) {
                            continue;
                        }
                        let mut scaled = Mat::default();
                        let interpolation = if factor < 1.0 {
                            opencv::imgproc::INTER_AREA
                        } else {
                            opencv::imgproc::INTER_LINEAR
                        };
                        opencv::imgproc::resize(
                            &*templ,
                            &mut scaled,
                            opencv::core::Size::new(side, side),
                            0.0,
                            0.0,
                            interpolation,
                        )?;
                        if let Some(m) = match_near(&g, &scaled, self.last, self.misses)? {
                            if best.as_ref().is_none_or(|b| m.score > b.score) {
                                best = Some(m);
                                resized = Some((scaled, side));
                            }
                        }
                    }
                    if let Some((scaled, side)) = resized {
                        *templ = scaled;
                        self.size = side;
                    }
                }
                match best.filter(|m| m.score >= MIN_SCORE) {
                    None => None,
                    Some(m) => {
                        // Follow slow changes of appearance (the fisheye stretches features off axis).
                        if m.score > ADAPT_SCORE {
                            let size = self.size;
                            let patch_rect = clip(Rect::new(m.corner.x, m.corner.y, size, size), w, h);
                            if patch_rect.width == size && patch_rect.height == size {
                                let patch = Mat::roi(&g, patch_rect)?;
                                let mut blended = Mat::default();
                                opencv::core::add_weighted(&*templ, 0.9, &patch, 0.1, 0.0, &mut blended, -1)?;
                                *templ = blended;
                            }
                        }
                        Some((m.center, m.score))
                    }
                }
            }
            Inner::Kcf(t) => {
                let mut r = Rect::default();
                t.update(&rgb, &mut r)?.then(|| {
                    (
                        [
                            f64::from(r.x) + 0.5 * f64::from(r.width),
                            f64::from(r.y) + 0.5 * f64::from(r.height),
                        ],
                        1.0,
                    )
                })
            }
            Inner::Csrt(t) => {
                let mut r = Rect::default();
                t.update(&rgb, &mut r)?.then(|| {
                    (
                        [
                            f64::from(r.x) + 0.5 * f64::from(r.width),
                            f64::from(r.y) + 0.5 * f64::from(r.height),
                        ],
                        1.0,
                    )
                })
            }
        };
        let Some((center, score)) = found else {
            self.misses += 1;
            return Ok(None);
        };
        // Off the lens's image circle, or at the frame's edge: gone.
        let size = self.size;
        let off = (center[0] - 0.5 * f64::from(w)).hypot(center[1] - 0.5 * f64::from(h));
        let edge = 0.5 * f64::from(size);
        if off > self.circle
            || center[0] < edge
            || center[1] < edge
            || center[0] > f64::from(w) - edge
            || center[1] > f64::from(h) - edge
        {
            self.misses += 1;
            return Ok(None);
        }
        self.misses = 0;
        self.last = center;
        Ok(Some(Track {
            center,
            size: f64::from(size),
            score,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A uniform red square of side `side` centred at (cx, cy) on a textured brown table, like
    /// the box's lid in the simulator's scene.
    fn lid(seq: u64, cx: f64, cy: f64, side: f64) -> Frame {
        let (w, h) = (640_u32, 480_u32);
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        // Fresh noise each frame, as a sensor makes it.
        let mut noise = 0x2545_F491_u32 ^ (seq as u32).wrapping_mul(0x9E37_79B9);
        for y in 0..h {
            for x in 0..w {
                noise ^= noise << 13;
                noise ^= noise >> 17;
                noise ^= noise << 5;
                let grain = (noise % 21) as u8;
                let inside = (f64::from(x) - cx).abs() < 0.5 * side && (f64::from(y) - cy).abs() < 0.5 * side;
                rgb.extend_from_slice(&if inside {
                    [180 + grain / 2, 30 + grain / 2, 30 + grain / 2]
                } else {
                    [100 + grain, 80 + grain, 60 + grain]
                });
            }
        }
        Frame {
            seq,
            time_s: seq as f64 / 30.0,
            width: w,
            height: h,
            rgb,
        }
    }

    #[test]
    fn the_template_follows_a_feature_that_grows_as_the_arm_approaches_it() {
        // The lid grows 6 % a frame, from 70 px to over twice that, while it drifts to the centre.
        let mut side = 70.0;
        let (mut cx, mut cy) = (270.0, 370.0);
        let mut tracker = FeatureTracker::start(TrackerKind::Template, &lid(0, cx, cy, side), cx, cy, 96).unwrap();
        for seq in 1..16 {
            side *= 1.06;
            cx += 3.0;
            cy -= 8.0;
            let track = tracker.update(&lid(seq, cx, cy, side)).unwrap();
            let track = track.unwrap_or_else(|| panic!("lost at frame {seq}, the lid {side:.0} px wide"));
            let error = (track.center[0] - cx).hypot(track.center[1] - cy);
            assert!(
                error < 0.1 * side,
                "frame {seq}: {error:.1} px off the lid's centre ({track:?})"
            );
        }
        assert!(tracker.size > 140, "the box grew with the lid: {} px", tracker.size);
    }

    #[test]
    fn a_lid_larger_than_the_old_box_is_tracked_by_its_edges() {
        // The pick and place's lid at the look pose is 105 px wide. A box inside it holds a
        // flat red patch and its noise, which match anywhere; the box the session gives holds
        // its edges too, and follows it through a fast move.
        let side = 105.0;
        let (mut cx, mut cy) = (262.0, 222.0);
        let first = lid(0, cx, cy, side);
        let size = crate::servo::session::box_size(&first, cx, cy, 48);
        assert!(
            f64::from(size) >= side + 20.0 && size <= 240,
            "a {side} px lid gets a {size} px box"
        );
        let mut tracker = FeatureTracker::start(TrackerKind::Template, &first, cx, cy, size).unwrap();
        for seq in 1..20 {
            cx += 6.0;
            cy += 2.0;
            let track = tracker.update(&lid(seq, cx, cy, side)).unwrap();
            let track = track.unwrap_or_else(|| panic!("lost at frame {seq}"));
            let error = (track.center[0] - cx).hypot(track.center[1] - cy);
            assert!(
                error < 3.0,
                "frame {seq}: {error:.1} px off the lid's centre ({track:?})"
            );
        }
        // Near the frame's edge the box shrinks to fit rather than refuse the click.
        let at_edge = lid(0, 60.0, 240.0, side);
        let size = crate::servo::session::box_size(&at_edge, 60.0, 240.0, 48);
        assert!(size <= 120, "{size} px at 60 px from the edge");
        assert!(FeatureTracker::start(TrackerKind::Template, &at_edge, 60.0, 240.0, size).is_ok());
    }
}
