//! The visual servo's parts on the simulated robot, in lockstep on the virtual clock:
//! calibration against the model, and tracking accuracy on rendered frames.
//! (Closed-loop settling tests come with the servo thread: see issue 5's notes.)
#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use softarm_hardware::sim::camera::Fisheye;
use softarm_hardware::sim::scene::TipPose;
use softarm_server::control::Source;
use softarm_server::servo::calibrate::{calibrate, CalibrationRig};
use softarm_server::servo::lockstep::LockstepRobot;
use softarm_server::servo::ImageJacobian;
use softarm_server::vision::tracker::{FeatureTracker, TrackerKind};
use std::sync::OnceLock;

fn robot() -> LockstepRobot {
    let config = softarm_server::config::load(&[]).unwrap();
    let mut r = LockstepRobot::new(&config).unwrap();
    // Inflate the backbone to its nominal pressure first, as the console does at start.
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    r
}

fn jacobian() -> ImageJacobian {
    static J: OnceLock<ImageJacobian> = OnceLock::new();
    *J.get_or_init(|| {
        let mut r = robot();
        let cfg = r.config.servo.clone();
        calibrate(&mut r, &cfg).unwrap()
    })
}

#[test]
fn calibration_recovers_the_models_jacobian() {
    let j = jacobian();
    // The model's Jacobian by finite differences: how the image centre's world point moves.
    let config = softarm_server::config::load(&[]).unwrap();
    let model = softarm_hardware::model::RobotModel::new(&config.robot).unwrap();
    let params = model.params_at(model.nominal_backbone_pa()).unwrap();
    let lens = Fisheye::new(640, 480, config.sim.camera.fov_rad);
    let base = config.sim.scene.base_position_m;
    let straight = params.solve([0.0; 3]).unwrap();
    let pose0 = TipPose::new(base, straight.bend, straight.length_m);
    let target = pose0.position_world + pose0.world_from_camera * Vector3::new(0.0, 0.0, 2.0 - pose0.position_world[0]);
    let dp = config.servo.calibration_step_pa;
    for i in 0..3 {
        let mut p = [0.0; 3];
        p[i] = dp;
        let e = params.solve(p).unwrap();
        let pose = TipPose::new(base, e.bend, e.length_m);
        let px = lens.project_world(&pose, target).unwrap();
        let model_col = [(px[0] - 320.0) / dp, (px[1] - 240.0) / dp];
        let cal_col = [j.0[(0, i)], j.0[(1, i)]];
        let dot = model_col[0] * cal_col[0] + model_col[1] * cal_col[1];
        let (nm, nc) = (model_col[0].hypot(model_col[1]), cal_col[0].hypot(cal_col[1]));
        assert!(dot / (nm * nc) > 0.95, "sPAM {}: direction {cal_col:?} vs model {model_col:?}", i + 1);
        assert!((0.5..2.0).contains(&(nc / nm)), "sPAM {}: magnitude {nc} vs model {nm}", i + 1);
    }
}

#[test]
fn tracking_on_rendered_frames_stays_within_a_few_pixels_of_the_scene() {
    let mut r = robot();
    for kind in [TrackerKind::Template, TrackerKind::Kcf, TrackerKind::Csrt] {
        let [u, v] = r.pixel_of("blue").unwrap();
        let mut tracker = FeatureTracker::start(kind, &r.frame, u, v, 40).unwrap();
        // Sweep the arm while tracking.
        let mut worst: f64 = 0.0;
        for k in 0..60 {
            let p = 120.0 * f64::from(k);
            r.set(r.model.nominal_backbone_pa(), [0.0, p, 0.5 * p], Source::Manual);
            r.next_frame();
            let Some(truth) = r.pixel_of("blue") else { break };
            let track = tracker.update(&r.frame).unwrap().unwrap_or_else(|| panic!("{kind:?} lost the target at frame {k}"));
            worst = worst.max((track.center[0] - truth[0]).hypot(track.center[1] - truth[1]));
        }
        let limit = if kind == TrackerKind::Template { 3.0 } else { 6.0 };
        assert!(worst < limit, "{kind:?}: worst error {worst:.2} px");
        r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
        r.wait_s(3.0);
    }
}
