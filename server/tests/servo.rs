//! The visual servo's parts on the simulated robot, in lockstep on the virtual clock:
//! calibration against the model, tracking accuracy on rendered frames, and the closed loop:
//! targets in each quadrant and 60 degrees off axis settle; a target driven out of view is lost.
#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use softarm_hardware::rig::Camera;
use softarm_hardware::sim::camera::Fisheye;
use softarm_hardware::sim::scene::TipPose;
use softarm_server::control::Source;
use softarm_server::lab::lockstep::LockstepRobot;
use softarm_server::servo::calibrate::{calibrate, Calibration, CalibrationRig};
use softarm_server::servo::{ImageJacobian, ServoState};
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

fn calibration() -> Calibration {
    static C: OnceLock<Calibration> = OnceLock::new();
    *C.get_or_init(|| {
        let mut r = robot();
        let cfg = r.config.servo.clone();
        calibrate(&mut r, &cfg).unwrap()
    })
}

fn jacobian() -> ImageJacobian {
    calibration().jacobian
}

/// Calibration identifies the robot's image Jacobian: each column against the truth body's
/// (the simulator's static equilibrium, with its gravity, sPAM errors and straps, which the
/// paper's model has not), by finite differences over the same step, of the point 2 m out on
/// the camera's axis at the rest pose. The model's Jacobian is printed beside it.
#[test]
fn calibration_recovers_the_robots_jacobian() {
    let j = jacobian();
    let config = softarm_server::config::load(&[]).unwrap();
    let model = softarm_hardware::model::RobotModel::new(&config.robot).unwrap();
    let params = model.params_at(model.nominal_backbone_pa()).unwrap();
    let lens = Fisheye::new(640, 480, config.sim.camera.fov_rad);
    let base = config.sim.scene.base_position_m;
    let r = robot();
    let backbone = model.nominal_backbone_pa();
    let truth_pose = |p: [f64; 3]| {
        let mut w = r.sim.lock();
        w.set_static([backbone, p[0], p[1], p[2]]);
        w.tip_pose()
    };
    let model_pose = |p: [f64; 3]| {
        let e = params.solve(p).unwrap();
        TipPose::new(base, e.bend, e.length_m)
    };
    let rest = j.at_pa;
    let dp = config.servo.calibration_step_pa;
    let column = |pose: &dyn Fn([f64; 3]) -> TipPose, i: usize| {
        let pose0 = pose(rest);
        let target = pose0.position_world + pose0.world_from_camera * Vector3::new(0.0, 0.0, 2.0);
        let centre = lens.project_world(&pose0, target).unwrap();
        let mut p = rest;
        p[i] += dp;
        let px = lens.project_world(&pose(p), target).unwrap();
        [(px[0] - centre[0]) / dp, (px[1] - centre[1]) / dp]
    };
    for i in 0..3 {
        let (truth_col, model_col) = (column(&truth_pose, i), column(&model_pose, i));
        let cal_col = [j.px_per_pa[(0, i)], j.px_per_pa[(1, i)]];
        eprintln!(
            "sPAM {}: calibrated {cal_col:.4?}, truth {truth_col:.4?}, model {model_col:.4?} px/Pa",
            i + 1
        );
        let dot = truth_col[0] * cal_col[0] + truth_col[1] * cal_col[1];
        let (nt, nc) = (truth_col[0].hypot(truth_col[1]), cal_col[0].hypot(cal_col[1]));
        assert!(
            dot / (nt * nc) > 0.95,
            "sPAM {}: direction {cal_col:?} vs the truth's {truth_col:?}",
            i + 1
        );
        // Tight enough to catch the 1.4x of a J measured while the arm still swings.
        assert!(
            (0.8..1.25).contains(&(nc / nt)),
            "sPAM {}: magnitude {nc} vs the truth's {nt} ({:.2}x)",
            i + 1,
            nc / nt
        );
    }
}

#[test]
fn tracking_on_rendered_frames_stays_within_a_few_pixels_of_the_scene() {
    let mut r = robot();
    for kind in [TrackerKind::Template, TrackerKind::Kcf, TrackerKind::Csrt] {
        let [u, v] = r.pixel_of("blue").unwrap();
        let mut tracker = FeatureTracker::start(kind, &r.frame, u, v, 40).unwrap();
        // Sweep the arm while tracking.
        let (mut worst, mut frames): (f64, u32) = (0.0, 0);
        for k in 0..60 {
            let p = 120.0 * f64::from(k);
            r.set(r.model.nominal_backbone_pa(), [0.0, p, 0.5 * p], Source::Manual);
            r.next_frame();
            let Some(truth) = r.pixel_of("blue") else { break };
            let track = tracker
                .update(&r.frame)
                .unwrap()
                .unwrap_or_else(|| panic!("{kind:?} lost the target at frame {k}"));
            worst = worst.max((track.center[0] - truth[0]).hypot(track.center[1] - truth[1]));
            frames += 1;
        }
        assert!(frames >= 50, "{kind:?}: only {frames} frames had the target in view");
        let limit = if kind == TrackerKind::Template { 3.0 } else { 6.0 };
        assert!(worst < limit, "{kind:?}: worst error {worst:.2} px");
        r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
        r.wait_s(3.0);
    }
}

/// Servos `name` from straight and returns the run.
fn settle_on(name: &str) -> (softarm_server::lab::lockstep::ServoRun, [f64; 2], [f64; 3]) {
    let mut r = robot();
    let [u, v] = r
        .pixel_of(name)
        .unwrap_or_else(|| panic!("{name} is not in view from straight"));
    let run = r
        .servo(calibration(), u, v, TrackerKind::Template, 8.0, |_, _| {})
        .unwrap();
    // Where the scene says the target is now, and the pressures.
    let truth = r.pixel_of(name).unwrap();
    (run, truth, r.spam_pa())
}

#[test]
fn a_target_in_each_quadrant_settles_at_the_centre() {
    let r = robot();
    let mut quadrants = Vec::new();
    for name in ["red", "yellow", "blue", "orange"] {
        let [u, v] = r.pixel_of(name).unwrap();
        quadrants.push((u > 320.0, v > 240.0));
    }
    quadrants.sort_unstable();
    quadrants.dedup();
    assert_eq!(quadrants.len(), 4, "the four targets should sit in the four quadrants");
    for name in ["red", "yellow", "blue", "orange"] {
        let (run, truth, p) = settle_on(name);
        assert_eq!(run.outcome, ServoState::Settled, "{name}: {run:?}");
        let off = (truth[0] - 320.0).hypot(truth[1] - 240.0);
        assert!(
            off < 6.0,
            "{name}: the scene puts the target {off:.1} px from the centre"
        );
        // The least-pressure solution: one sPAM near the floor.
        assert!(
            p.iter().copied().fold(f64::INFINITY, f64::min) < 2500.0,
            "{name}: pressures {p:?}"
        );
    }
}

#[test]
fn a_target_sixty_degrees_off_axis_settles() {
    let r = robot();
    let [u, v] = r.pixel_of("green").unwrap();
    let lens = Fisheye::new(640, 480, r.config.sim.camera.fov_rad);
    let angle = lens.ray(u, v).unwrap().z.acos();
    assert!(
        (angle.to_degrees() - 60.0).abs() < 8.0,
        "green is {:.1} degrees off axis",
        angle.to_degrees()
    );
    let (run, truth, _) = settle_on("green");
    assert_eq!(run.outcome, ServoState::Settled, "{run:?}");
    // Settled is the paper's criterion, 5 % of the initial error; allow the tracker's 3 px.
    let step = (u - 320.0).hypot(v - 240.0);
    let off = (truth[0] - 320.0).hypot(truth[1] - 240.0);
    assert!(
        off < 0.05 * step + 3.0,
        "green ends {off:.1} px from the centre after a {step:.0} px step"
    );
}

#[test]
fn a_target_driven_out_of_view_is_lost_and_the_servo_holds() {
    let mut r = robot();
    // Green sits near the edge of the view; ask for a point far beyond that edge, so that the
    // servo pushes the feature out of the image.
    let [u, v] = r.pixel_of("green").unwrap();
    let mut session = r.session(jacobian(), u, v, TrackerKind::Template).unwrap();
    session.set_desired([320.0 + 4.0 * (u - 320.0), 240.0 + 4.0 * (v - 240.0)]);
    let run = r.run_session(&mut session, 10.0, |_, _| {}).unwrap();
    assert_eq!(run.outcome, ServoState::Lost, "{run:?}");
    let held = r.shared.setpoints.load().0.spam_pa;
    r.wait_s(1.0);
    assert_eq!(
        r.shared.setpoints.load().0.spam_pa,
        held,
        "the setpoints must hold once the target is lost"
    );
}

/// The servo knows nothing of the simulator's body: it identifies it at each calibration. With
/// the hidden bending frequency and damping changed by -40 % and +40 %, the identified values
/// follow, and the servo still settles.
#[test]
fn the_identified_body_follows_a_hidden_change_and_the_servo_still_settles() {
    let mut found = Vec::new();
    for scale in [1.0, 0.6, 1.4] {
        let mut config = softarm_server::config::load(&[]).unwrap();
        config.sim.body.bending_frequency_hz *= scale;
        config.sim.body.damping_ratio *= scale;
        let mut r = LockstepRobot::new(&config).unwrap();
        r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
        r.wait_s(7.0);
        let cal = calibrate(&mut r, &config.servo).unwrap();
        let body = cal.body.unwrap_or_else(|| panic!("x{scale}: no body identified"));
        eprintln!("hidden body x{scale}: identified {body:?}");
        let [u, v] = r.pixel_of("blue").unwrap();
        let run = r.servo(cal, u, v, TrackerKind::Template, 8.0, |_, _| {}).unwrap();
        assert_eq!(run.outcome, ServoState::Settled, "x{scale}: {run:?}");
        assert!(run.frames >= 5, "x{scale}: {run:?}");
        found.push((scale, body));
    }
    let base = found[0].1;
    for (scale, body) in &found[1..] {
        let f = body.frequency_hz / base.frequency_hz;
        let z = body.damping / base.damping;
        assert!(
            (f / scale - 1.0).abs() < 0.15,
            "x{scale}: identified frequency moved {f:.2}x: {body:?} vs {base:?}"
        );
        assert!(
            (z / scale - 1.0).abs() < 0.3,
            "x{scale}: identified damping moved {z:.2}x: {body:?} vs {base:?}"
        );
    }
}

/// The fast renderer against the reference raycaster (the ground truth) where it matters: a
/// servo move to blue, with a second camera on the same world rendering every frame by the
/// reference, noise and all. The template tracker, run on each image stream from the same start, ends within
/// half a pixel.
#[test]
fn the_tracker_on_the_reference_stream_of_a_servo_move_ends_where_it_does_on_the_fast_one() {
    let mut r = robot();
    // Two fresh cameras on the one world: the same exposures, the same noise.
    r.camera = r.sim.camera();
    let mut reference = r.sim.camera();
    reference.reference = true;
    let mut reference_frame = softarm_hardware::rig::Frame::default();
    loop {
        r.cycle_blind();
        let fast = r.camera.grab(&mut r.frame).unwrap();
        assert_eq!(fast, reference.grab(&mut reference_frame).unwrap());
        if fast {
            break;
        }
    }
    let [u, v] = r.pixel_of("blue").unwrap();
    let mut session = r.session(calibration(), u, v, TrackerKind::Template).unwrap();
    let backbone = r.shared.setpoints.load().0.backbone_pa;
    let cfg = r.config.servo.clone();
    let mut trackers: Option<(FeatureTracker, FeatureTracker)> = None;
    let (mut frames, mut last) = (0u32, ([0.0; 2], [0.0; 2]));
    let mut state = ServoState::Tracking;
    while r.clock_now() < 20.0 && state != ServoState::Settled {
        r.cycle_blind();
        let fast = r.camera.grab(&mut r.frame).unwrap();
        let slow = reference.grab(&mut reference_frame).unwrap();
        assert_eq!(fast, slow, "the two cameras deliver together");
        if !fast {
            continue;
        }
        assert_eq!(r.frame.time_s, reference_frame.time_s);
        let (a, b) = trackers.get_or_insert_with(|| {
            (
                FeatureTracker::start(TrackerKind::Template, &r.frame, u, v, 40).unwrap(),
                FeatureTracker::start(TrackerKind::Template, &reference_frame, u, v, 40).unwrap(),
            )
        });
        let (ta, tb) = (a.update(&r.frame).unwrap(), b.update(&reference_frame).unwrap());
        // A fast swing can blur the feature out of a match for a frame (then both miss it).
        match (ta, tb) {
            (Some(ta), Some(tb)) => last = (ta.center, tb.center),
            (None, None) => {}
            _ => panic!("one tracker lost blue at frame {frames}: fast {ta:?}, reference {tb:?}"),
        }
        frames += 1;
        let out = session.on_frame(&cfg, &r.frame, r.spam_pa()).unwrap();
        state = out.step.state;
        if state != ServoState::Lost {
            r.set(backbone, out.step.pressures_pa, Source::Servo);
        }
    }
    assert_eq!(state, ServoState::Settled, "after {frames} frames");
    assert!(frames >= 10, "{frames} frames");
    let gap = (last.0[0] - last.1[0]).hypot(last.0[1] - last.1[1]);
    eprintln!(
        "{frames} frames: the trackers end {gap:.3} px apart ({:?} and {:?})",
        last.0, last.1
    );
    assert!(
        gap < 0.5,
        "the trackers end {gap:.2} px apart: {:?} and {:?}",
        last.0,
        last.1
    );
}

/// At the pick and place's look pose (sPAM 1 at 13.5 kPa, the camera on the table) the
/// calibration's tracked feature is the box's lid, beside the mat's edge. The template once
/// jumped from one to the other mid-step (seed 9: sPAM 1's column came out 2.5x too long and 70
/// degrees off); a step's shift is now the one most of its votes agree on (three tracked
/// features, their blobs found again by colour, the whole image). Each column against the
/// truth's, by finite differences of the point on the table at the image centre: each within
/// 25 degrees, and (loosely) a length within 0.5-2x. sPAM 1's reads 0.58x the static
/// truth's there: 1.5 s after a step at 13.5 kPa the arm has not come to its static
/// equilibrium (the others read 0.98-1.05x).
#[test]
fn calibration_at_the_look_pose_is_not_fooled_by_a_look_alike() {
    let look = [13500.0, 1500.0, 1500.0];
    let mut config = softarm_server::config::load(&[]).unwrap();
    config.sim.seed = 9;
    let model = softarm_hardware::model::RobotModel::new(&config.robot).unwrap();
    let backbone = model.nominal_backbone_pa();
    let mut r = LockstepRobot::new(&config).unwrap();
    r.set(backbone, [config.servo.min_pressure_pa; 3], Source::Manual);
    r.wait_s(7.0);
    r.set(backbone, look, Source::Manual);
    r.wait_s(3.0);
    let j = softarm_server::servo::calibrate::calibrate_at(&mut r, &config.servo, look)
        .unwrap()
        .jacobian;
    let lens = Fisheye::new(640, 480, config.sim.camera.fov_rad);
    let table_z = config.sim.scene.tables[0].top_center_m[2];
    let pose = |p: [f64; 3]| {
        let mut w = r.sim.lock();
        w.set_static([backbone, p[0], p[1], p[2]]);
        w.tip_pose()
    };
    let pose0 = pose(look);
    let axis = pose0.world_from_camera * Vector3::new(0.0, 0.0, 1.0);
    let on_table = pose0.position_world + axis * ((table_z - pose0.position_world[2]) / axis[2]);
    let centre = lens.project_world(&pose0, on_table).unwrap();
    let dp = config.servo.calibration_step_pa;
    for i in 0..3 {
        let mut p = look;
        p[i] += dp;
        let px = lens.project_world(&pose(p), on_table).unwrap();
        let truth = [(px[0] - centre[0]) / dp, (px[1] - centre[1]) / dp];
        let cal = [j.px_per_pa[(0, i)], j.px_per_pa[(1, i)]];
        let (nt, nc) = (truth[0].hypot(truth[1]), cal[0].hypot(cal[1]));
        let cos = (truth[0] * cal[0] + truth[1] * cal[1]) / (nt * nc);
        eprintln!(
            "sPAM {}: calibrated {cal:.4?}, truth {truth:.4?} px/Pa (cos {cos:.3}, {:.2}x)",
            i + 1,
            nc / nt
        );
        assert!(cos > 0.9, "sPAM {}: direction {cal:?} vs the truth's {truth:?}", i + 1);
        assert!(
            (0.5..2.0).contains(&(nc / nt)),
            "sPAM {}: magnitude {nc} vs the truth's {nt} ({:.2}x)",
            i + 1,
            nc / nt
        );
    }
}

/// `servo.law` picks the law a target runs: the paper's holds the smallest sPAM pressure at
/// zero and J constant, where "ibvs" (and the default, "plan", once its move has run) keeps the
/// smallest at `min_pressure_pa` and corrects J by Broyden.
#[test]
fn servo_law_paper_runs_the_papers_law() {
    let mut config = softarm_server::config::load(&[]).unwrap();
    assert_eq!(
        config.servo.law,
        softarm_server::servo::LawKind::Plan,
        "the default law"
    );
    config.servo.law = softarm_server::servo::LawKind::Paper;
    // Its fixed gain is gain_at_infinity: the default 0.8 belongs to the adaptive law and loses
    // the feature in the paper's; 0.2 is the largest of fig11's choices.
    config.servo.gain_at_infinity = 0.2;
    let mut r = LockstepRobot::new(&config).unwrap();
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    let [u, v] = r.pixel_of("red").unwrap();
    let cal = calibration();
    let mut corrected = false;
    let run = r
        .servo(cal, u, v, TrackerKind::Template, 8.0, |_, out| {
            corrected |= out.step.broyden_update
        })
        .unwrap();
    // It gets there (settled or not: the paper's law may keep hunting within a few pixels).
    assert!(run.error_px[0].hypot(run.error_px[1]) < 5.0, "{run:?}");
    assert!(!corrected, "the paper's J is constant: no Broyden update");
    let smallest = r.spam_pa().iter().copied().fold(f64::INFINITY, f64::min);
    assert!(
        smallest < 0.5 * config.servo.min_pressure_pa,
        "the paper's law keeps the smallest pressure at zero: {:?}",
        r.spam_pa()
    );
}

/// `servo.law = "plan"` with the observer's curves identified: each look plans a hold from the
/// valves' transit and the body's settling, and the red target settles from a vented arm.
/// Without curves it says it falls back to "ibvs".
#[test]
fn the_planning_law_plans_with_the_identified_valves_and_settles() {
    let mut config = softarm_server::config::load(&[]).unwrap();
    config.servo.law = softarm_server::servo::LawKind::Plan;
    let mut r = LockstepRobot::new(&config).unwrap();
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    let [u, v] = r.pixel_of("red").unwrap();
    let blind = r.session(calibration(), u, v, TrackerKind::Template).unwrap();
    assert!(
        blind.fallback.is_some_and(|why| why.contains("ibvs")),
        "{:?}",
        blind.fallback
    );
    r.identify_observer().unwrap();
    r.wait_s(3.0);
    let [u, v] = r.pixel_of("red").unwrap();
    let mut session = r.session(calibration(), u, v, TrackerKind::Template).unwrap();
    assert_eq!(session.fallback, None);
    let run = r.run_session(&mut session, 8.0, |_, _| {}).unwrap();
    assert_eq!(run.outcome, ServoState::Settled, "{run:?}");
    let plan = session.plan().expect("a plan was made");
    assert!(
        plan.transit_s > 0.0 && plan.settle_s > 0.0 && plan.full_open_s.iter().any(|s| *s > 0.0),
        "{plan:?}"
    );
}

/// #28's perturbed robots (`config/robots/`): each loads over the defaults and changes the
/// simulator's side alone, so what the console knows of it, it must identify. It does: the
/// softer body's calibration finds a lower bending frequency, and the slow valves' observer
/// curves (which the planning law plans with) take longer over the same fill. On each, red
/// settles from a vented arm under the planning law (in the band and staying, half a second
/// past the verdict).
#[test]
fn each_perturbed_robot_is_identified_by_the_console_and_red_settles_on_it() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/robots");
    let default = softarm_server::config::load(&[]).unwrap();
    let mut found = std::collections::HashMap::new();
    for name in ["default", "soft-damped", "slow-valves", "moved-targets"] {
        let mut config = if name == "default" {
            default.clone()
        } else {
            let config = softarm_server::config::load(&[dir.join(format!("{name}.toml"))]).unwrap();
            assert_ne!(config.sim, default.sim, "{name} changes nothing");
            assert_eq!(
                (&config.robot, &config.control, &config.servo),
                (&default.robot, &default.control, &default.servo),
                "{name} changes more than the simulator's side"
            );
            config
        };
        config.servo.law = softarm_server::servo::LawKind::Plan;
        let mut r = LockstepRobot::new(&config).unwrap();
        r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
        r.wait_s(7.0);
        let cal = calibrate(&mut r, &config.servo).unwrap();
        let body = cal.body.unwrap_or_else(|| panic!("{name}: no body identified"));
        r.identify_observer().unwrap();
        // sPAM 1's identified fill from 1 to 6 kPa at full opening, the same span on every robot.
        let fill_s = softarm_server::servo::plan::ValveCurves::from_model(&r.control.observer_models()[1])
            .transit_s(1000.0, 6000.0)
            .unwrap_or_else(|| panic!("{name}: no fill curve identified"));
        r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
        r.wait_s(3.0);
        let [u, v] = r.pixel_of("red").unwrap();
        let mut session = r.session(cal, u, v, TrackerKind::Template).unwrap();
        let run = r.run_session_and_hold(&mut session, 8.0, 0.5).unwrap();
        assert_eq!(run.outcome, ServoState::Settled, "{name}: {run:?}");
        let in_band = run
            .in_band_s
            .unwrap_or_else(|| panic!("{name}: out of the band at the hold's end: {run:?}"));
        let plan = session.plan().unwrap_or_else(|| panic!("{name}: no plan"));
        eprintln!(
            "{name}: {body:?}, sPAM 1 fills 1-6 kPa in {fill_s:.3} s, {plan:?}, settled {in_band:.2} s, verdict {:.2} s",
            run.elapsed_s
        );
        found.insert(name, (body.frequency_hz, fill_s));
    }
    let (f0, fill0) = found["default"];
    assert!(found["soft-damped"].0 < 0.85 * f0, "{found:?}");
    assert!(found["slow-valves"].1 > 1.4 * fill0, "{found:?}");
}
