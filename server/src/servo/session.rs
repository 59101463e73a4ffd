//! One servo run on a target: the tracker that follows the clicked feature, and the control law
//! that drives it to the image centre. The lockstep harness and the live servo thread both feed
//! it frames, so that tests exercise the same code the console runs.

use super::calibrate::Calibration;
use super::{ImageJacobian, LawKind, LawStep, ServoConfig, ServoError, ServoLaw, ServoState};
use crate::vision::tracker::{FeatureTracker, Track, TrackerKind};
use crate::vision::ImagePoint;
use softarm_hardware::model::ArmParams;
use softarm_hardware::rig::Frame;

/// Frames in a row without the feature before the servo gives up and holds.
pub const LOST_AFTER_FRAMES: u32 = 6;

/// What one frame did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameOutcome {
    pub step: LawStep,
    /// The feature in this frame, when found.
    pub track: Option<Track>,
}

#[derive(Debug)]
pub struct ServoSession {
    tracker: FeatureTracker,
    law: ServoLaw,
    missed: u32,
    last_frame_s: Option<f64>,
    /// The newest good track.
    pub last_track: Option<Track>,
    /// Why the configured law could not run, and "ibvs" runs instead.
    pub fallback: Option<&'static str>,
}

/// What the servo knows of the arm it drives, for a console's life: the one copy that its
/// thread, its sessions and its jog share.
#[derive(Debug, Clone, Copy)]
pub struct ArmLimits {
    /// The sPAMs' pressure limit, Pa.
    pub max_spam_pa: f64,
    /// The pressure loop's deadband, Pa.
    pub deadband_pa: f64,
    /// The pressure loop's gain and lag, for the planning law to drive it with.
    pub pressure_loop: super::plan::PressureLoop,
    /// The paper's model, to schedule J with the pressures (`servo.model_jacobian`).
    pub model: Option<ArmParams>,
    /// Where the lens's axis meets the image (the principal point from the camera's
    /// intrinsics); the image centre when unknown. Features are servoed there.
    pub principal_px: Option<[f64; 2]>,
}

/// What a session needs to know about the robot it drives.
#[derive(Debug, Clone)]
pub struct KnownRobot {
    pub arm: ArmLimits,
    /// The sPAMs' valve curves as the pneumatic observer knows them, for `servo.law = "plan"`.
    pub valves: Option<[super::plan::ValveCurves; 3]>,
}

impl KnownRobot {
    /// The sPAMs' curves from the observer's models (backbone first), when it knows both the
    /// fill and the vent of each.
    pub fn valves_from(models: &[crate::control::observer::ChamberModel; 4]) -> Option<[super::plan::ValveCurves; 3]> {
        let curves: [super::plan::ValveCurves; 3] =
            std::array::from_fn(|i| super::plan::ValveCurves::from_model(&models[i + 1]));
        curves
            .iter()
            .all(|c| !c.fill.is_empty() && !c.vent.is_empty())
            .then_some(curves)
    }
}

impl ServoSession {
    fn running(tracker: FeatureTracker, law: ServoLaw) -> Self {
        Self {
            fallback: None,
            tracker,
            law,
            missed: 0,
            last_frame_s: None,
            last_track: None,
        }
    }

    /// Starts tracking the feature at (u, v) of `frame`, from the sPAM pressures the arm has now.
    pub fn start(
        cfg: &ServoConfig,
        kind: TrackerKind,
        calibration: Calibration,
        frame: &Frame,
        at: ImagePoint,
        spam_pa: [f64; 3],
        robot: KnownRobot,
    ) -> Result<Self, ServoError> {
        let (w, h) = (f64::from(frame.width), f64::from(frame.height));
        let (u, v) = (at.u(), at.v());
        let size = box_size(frame, u, v, cfg.default_box_px);
        let tracker = FeatureTracker::start(kind, frame, u, v, size)?;
        let center = robot.arm.principal_px.unwrap_or([0.5 * w, 0.5 * h]);
        if cfg.law == LawKind::Paper {
            let law = ServoLaw::paper(
                calibration.jacobian,
                center,
                spam_pa.map(|p| p.max(0.0)),
                robot.arm.max_spam_pa,
            );
            return Ok(Self::running(tracker, law));
        }
        let mut law = ServoLaw::new(
            calibration.jacobian,
            center,
            spam_pa.map(|p| p.max(0.0)),
            robot.arm.max_spam_pa,
        )
        .with_deadband(robot.arm.deadband_pa);
        if let Some(params) = robot.arm.model.filter(|_| cfg.model_jacobian) {
            law = law.with_model(params);
        }
        let mut law = law.with_body(calibration.body);
        let mut note = None;
        if cfg.law == LawKind::Plan {
            match (robot.valves, calibration.body) {
                (Some(valves), Some(_)) => law = law.with_planner(valves, robot.arm.pressure_loop),
                (None, _) => note = Some("servo.law \"plan\" falls back to \"ibvs\": the observer knows no fill and vent curve of some sPAM (identify them: control.observer_curves)"),
                (_, None) => note = Some("servo.law \"plan\" falls back to \"ibvs\": calibration identified no body model"),
            }
        }
        let mut session = Self::running(tracker, law);
        session.fallback = note;
        Ok(session)
    }

    /// The same start with the paper's law ([`ServoLaw::paper`]), for a baseline.
    pub fn paper_law(
        cfg: &ServoConfig,
        kind: TrackerKind,
        jacobian: ImageJacobian,
        frame: &Frame,
        at: ImagePoint,
        spam_pa: [f64; 3],
        robot: KnownRobot,
    ) -> Result<Self, ServoError> {
        let (w, h) = (f64::from(frame.width), f64::from(frame.height));
        let size = box_size(frame, at.u(), at.v(), cfg.default_box_px);
        let tracker = FeatureTracker::start(kind, frame, at.u(), at.v(), size)?;
        let center = robot.arm.principal_px.unwrap_or([0.5 * w, 0.5 * h]);
        let law = ServoLaw::paper(jacobian, center, spam_pa.map(|p| p.max(0.0)), robot.arm.max_spam_pa);
        Ok(Self::running(tracker, law))
    }

    /// Moves the image point the feature is servoed to (the centre by default): a new move,
    /// as a new target would be.
    pub fn set_desired(&mut self, px: [f64; 2]) {
        self.law.retarget(px);
    }

    pub fn jacobian(&self) -> ImageJacobian {
        self.law.jacobian
    }

    /// The planning law's last plan (None with another law, or before its first look).
    pub fn plan(&self) -> Option<super::plan::Plan> {
        self.law.planner.as_ref().and_then(|p| p.last)
    }

    /// What the planning law's last look came to, once (its plan, or why it had none).
    pub fn take_plan_news(&mut self) -> Option<super::plan::PlanNews> {
        self.law.planner.as_mut().and_then(super::plan::Planner::take_news)
    }

    /// The sPAM pressures the law last commanded.
    pub fn pressures_pa(&self) -> [f64; 3] {
        self.law.pressures_pa()
    }

    pub fn broyden_updates(&self) -> u32 {
        self.law.broyden_updates
    }

    /// Tracks the feature in `frame` and runs one law step. A feature missing for a frame or
    /// two holds the pressures; missing for [`LOST_AFTER_FRAMES`] it is lost.
    pub fn on_frame(
        &mut self,
        cfg: &ServoConfig,
        frame: &Frame,
        measured_spam_pa: [f64; 3],
    ) -> Result<FrameOutcome, ServoError> {
        if let Some(t) = self.last_frame_s {
            self.law.set_frame_period(frame.time_s - t);
        }
        self.last_frame_s = Some(frame.time_s);
        let track = self.tracker.update(frame)?;
        if track.is_some() {
            self.missed = 0;
            self.last_track = track;
        } else {
            self.missed += 1;
        }
        let step = match track {
            Some(t) => self.law.step(cfg, Some(t.center), Some(measured_spam_pa)),
            None => {
                let mut held = self.law.step(cfg, None, None);
                if self.missed < LOST_AFTER_FRAMES {
                    held.state = ServoState::Tracking;
                }
                held
            }
        };
        Ok(FrameOutcome { step, track })
    }
}

/// The tracker's box: the colour blob under the click with a margin of what surrounds it, or
/// the default. A box inside the blob holds a flat patch of one colour, which matches anywhere:
/// a 96-pixel cap inside the pick and place's 105-pixel lid let the tracker slide onto the
/// table in about one servo move in four. A large blob gets a margin of [`BOX_MARGIN_PX`] a side
/// rather than 1.8 times its size (the match's cost grows with the box's area), and the box
/// stays within half the frame's smaller side (the tracker's own bound) and within the frame
/// around the click.
pub fn box_size(frame: &Frame, u: f64, v: f64, default: i32) -> i32 {
    let (w, h) = (f64::from(frame.width), f64::from(frame.height));
    let largest = (0.5 * w.min(h)).min(2.0 * u.min(v).min(w - u).min(h - v)).floor() as i32;
    let blobs = crate::vision::features::detect(frame, 20).unwrap_or_default();
    blobs
        .iter()
        .find(|b| (b.u - u).hypot(b.v - v) < 0.75 * b.size_px + 4.0)
        .map_or(default, |b| {
            let around = (b.size_px * 1.8).min((b.size_px + 2.0 * BOX_MARGIN_PX).max(96.0));
            (around as i32).min(largest).max(24)
        })
}

/// What a large blob's tracker box holds of its surroundings, px a side.
const BOX_MARGIN_PX: f64 = 16.0;
