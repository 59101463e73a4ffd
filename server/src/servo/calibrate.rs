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

/// How a calibration step measures the image's shift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ShiftMethod {
    /// The shift most of its votes agree on: up to [`TRACKED_FEATURES`] tracked features, their
    /// blobs found again by colour and size, and the whole image (see [`feature_shift`]).
    #[default]
    Votes,
    /// The feature nearest the centre, tracked; the whole image's shift if it is lost. What
    /// calibration did before the votes: `softarm bench calibrate`'s baseline.
    NearestFeature,
}

/// How many salient features a calibration step tracks at once.
pub const TRACKED_FEATURES: usize = 3;
/// The largest feature a step tracks, as a fraction of the image's half height: the pick and
/// place's mat (134 px from its look pose) is one, a wall filling the view is not.
pub const MAX_FEATURE_FRACTION: f64 = 0.6;

/// One feature followed through a calibration step: its tracker, where it started, where it is
/// now (None once lost), and its shift over time for the body's record.
struct Followed {
    tracker: crate::vision::tracker::FeatureTracker,
    start: [f64; 2],
    now: Option<[f64; 2]>,
    shift_px: Vec<(f64, [f64; 2])>,
}

/// How far the image moved from `rest` once the arm has come to rest at `target` (the
/// chambers there, then `settle_s`).
///
/// Up to [`TRACKED_FEATURES`] salient features of moderate size within the central part of the
/// image (those nearest the centre) are tracked frame by frame (template matching), and the
/// whole image's shift (phase correlation, which needs no target) is taken at the end. Each
/// is a vote. A template can jump to a look-alike mid-step, and phase correlation can alias on
/// periodic texture or split between the table and the wall behind it (at the pick and place's
/// look pose both happened: columns 2.5x too long and 70 degrees off, or with the wrong sign);
/// so the answer is the shift most of the others agree with (see [`agrees`]): the mean of the
/// tracked features that agree with it, else of the blobs found again by colour and size,
/// else the whole image's.
fn feature_shift(
    rig: &mut impl CalibrationRig,
    rest: &Frame,
    base: [f64; 3],
    target: [f64; 3],
    settle_s: f64,
    method: ShiftMethod,
) -> Result<([f64; 2], StepRecord), ServoError> {
    let tracked_features = match method {
        ShiftMethod::Votes => TRACKED_FEATURES,
        ShiftMethod::NearestFeature => 1,
    };
    let (cx, cy) = (0.5 * f64::from(rest.width), 0.5 * f64::from(rest.height));
    let mut blobs: Vec<_> = crate::vision::features::detect(rest, 30)?
        .into_iter()
        .filter(|b| (b.u - cx).hypot(b.v - cy) < 0.8 * cy && b.size_px < MAX_FEATURE_FRACTION * cy)
        .collect();
    blobs.sort_by(|a, b| (a.u - cx).hypot(a.v - cy).total_cmp(&(b.u - cx).hypot(b.v - cy)));
    let mut followed = Vec::with_capacity(tracked_features);
    for b in blobs.iter().take(tracked_features) {
        let size = ((b.size_px * 1.8) as i32).clamp(24, 96);
        let mut tracker = crate::vision::tracker::FeatureTracker::start(
            crate::vision::tracker::TrackerKind::Template,
            rest,
            b.u,
            b.v,
            size,
        )?;
        if let Some(start) = tracker.update(rest)? {
            followed.push(Followed {
                tracker,
                start: start.center,
                now: Some(start.center),
                shift_px: Vec::new(),
            });
        }
    }
    // The chamber that steps, and its progress through the step, for the body's record.
    let chamber = (0..3)
        .max_by(|&a, &b| (target[a] - base[a]).abs().total_cmp(&(target[b] - base[b]).abs()))
        .unwrap_or(0);
    let progress = |m: [f64; 3]| (m[chamber] - base[chamber]) / (target[chamber] - base[chamber]);
    let mut record = StepRecord::default();
    let started = rig.now_s();
    record.input.push((started, progress(rig.measured_spam_pa())));
    for f in &mut followed {
        f.shift_px.push((started, [0.0, 0.0]));
    }
    // Follow the features until the chambers are there, then for `settle_s` more.
    let mut reached_at = None::<f64>;
    let mut whole_path = Vec::new();
    let mut last;
    loop {
        last = rig.frame()?;
        let (now, measured) = (rig.now_s(), rig.measured_spam_pa());
        let waited = now - started;
        record.input.push((now, progress(measured)));
        record.latency_s.push(now - last.time_s);
        for f in followed.iter_mut().filter(|f| f.now.is_some()) {
            f.now = f.tracker.update(&last)?.map(|t| t.center);
            if let Some(b) = f.now {
                f.shift_px.push((now, [b[0] - f.start[0], b[1] - f.start[1]]));
            }
        }
        if followed.is_empty() {
            whole_path.push((now, image_shift(rest, &last)?));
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
    let whole = whole_path
        .last()
        .map_or_else(|| image_shift(rest, &last), |(_, s)| Ok(*s))?;
    if followed.is_empty() {
        // No feature: the whole image, frame by frame, is the record.
        record.shift_px = whole_path;
        return Ok((whole, record));
    }
    let tracked: Vec<(usize, [f64; 2])> = followed
        .iter()
        .enumerate()
        .filter_map(|(i, f)| f.now.map(|b| (i, [b[0] - f.start[0], b[1] - f.start[1]])))
        .collect();
    if method == ShiftMethod::NearestFeature {
        return Ok(match (tracked.first(), followed.first()) {
            (Some(&(_, shift)), Some(f)) => (
                shift,
                StepRecord {
                    shift_px: f.shift_px.clone(),
                    ..record
                },
            ),
            _ => (whole, StepRecord::default()),
        });
    }
    // The same blobs found again in the last frame by their colour and size: a template lost on
    // the way (a fast swing) or jumped still has its blob to vote.
    let found = crate::vision::features::detect(&last, 30)?;
    let matched: Vec<[f64; 2]> = blobs
        .iter()
        .take(TRACKED_FEATURES)
        .filter_map(|b| {
            found
                .iter()
                .filter(|f| f.label == b.label && (0.6..1.6).contains(&(f.size_px / b.size_px.max(1.0))))
                .min_by(|x, y| (x.u - b.u).hypot(x.v - b.v).total_cmp(&(y.u - b.u).hypot(y.v - b.v)))
                .map(|f| [f.u - b.u, f.v - b.v])
        })
        .collect();
    let votes: Vec<[f64; 2]> = tracked
        .iter()
        .map(|(_, s)| *s)
        .chain([whole])
        .chain(matched.iter().copied())
        .collect();
    let support = |s: [f64; 2]| votes.iter().filter(|o| agrees(s, **o)).count();
    // The vote with the most support (itself included); on a tie, the first: the tracked
    // features nearest the centre first, then the whole image, then the blobs.
    let best = votes
        .iter()
        .copied()
        .enumerate()
        .max_by(|(i, a), (j, b)| support(*a).cmp(&support(*b)).then(j.cmp(i)))
        .map_or(whole, |(_, s)| s);
    let agreeing: Vec<&(usize, [f64; 2])> = tracked.iter().filter(|(_, s)| agrees(*s, best)).collect();
    if votes.iter().any(|v| !agrees(*v, best)) {
        tracing::warn!(
            "calibration step of sPAM {}: the tracked features moved {:.1?} px, the whole image {whole:.1?} px, the blobs {matched:.1?} px; taken: those that agree with {best:.1?}",
            chamber + 1,
            tracked.iter().map(|(_, s)| *s).collect::<Vec<_>>()
        );
    }
    let Some(&&(first, _)) = agreeing.first() else {
        // No tracked feature stands: the blobs' (or the whole image's) shift, and no step
        // response (no path was followed).
        let blobs: Vec<&[f64; 2]> = matched.iter().filter(|m| agrees(**m, best)).collect();
        let shift = if agrees(whole, best) || blobs.is_empty() {
            best
        } else {
            let n = blobs.len() as f64;
            blobs.iter().fold([0.0, 0.0], |m, s| [m[0] + s[0] / n, m[1] + s[1] / n])
        };
        return Ok((shift, StepRecord::default()));
    };
    let n = agreeing.len() as f64;
    let mean = agreeing
        .iter()
        .fold([0.0, 0.0], |m, (_, s)| [m[0] + s[0] / n, m[1] + s[1] / n]);
    let f = &followed[first];
    if f.shift_px.len() == record.input.len() {
        record.shift_px = f.shift_px.clone();
    } else {
        // Lost and found again on the way: no step response.
        record = StepRecord::default();
    }
    Ok((mean, record))
}

/// A tracked shift agrees with the whole image's when they differ by at most
/// [`AGREE_PX`] plus [`AGREE_FRACTION`] of the larger (parallax grows with the shift).
fn agrees(feature: [f64; 2], whole: [f64; 2]) -> bool {
    let gap = (feature[0] - whole[0]).hypot(feature[1] - whole[1]);
    let size = feature[0].hypot(feature[1]).max(whole[0].hypot(whole[1]));
    gap <= AGREE_PX + AGREE_FRACTION * size
}

/// See [`agrees`]: a few pixels for noise and the image shift's resolution...
pub const AGREE_PX: f64 = 5.0;
/// ...and a fraction of the shift for parallax (up to 15 % measured at the look pose).
pub const AGREE_FRACTION: f64 = 0.25;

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
    calibrate_with(rig, cfg, base_pa, ShiftMethod::Votes)
}

/// [`calibrate_at`] with each step's shift measured by `method`.
pub fn calibrate_with(
    rig: &mut impl CalibrationRig,
    cfg: &ServoConfig,
    base_pa: [f64; 3],
    method: ShiftMethod,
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
        let (shift, record) = feature_shift(rig, &rest, base_pa, p, cfg.calibration_settle_s, method)?;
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
