//! Developer tool: the pick of the paper's Fig. 12 in lockstep, printing the approach.
//! `cargo run --release -p softarm-server --example pick_debug`
use softarm_server::control::Source;
use softarm_server::servo::calibrate::{calibrate, CalibrationRig};
use softarm_server::servo::lockstep::LockstepRobot;
fn main() {
    let config = softarm_server::config::load(&[]).unwrap();
    let mut r = LockstepRobot::new(&config).unwrap();
    let mut backbone = r.model.nominal_backbone_pa();
    r.set(backbone, [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    let cfg = r.config.servo.clone();
    let j = calibrate(&mut r, &cfg).unwrap();
    // Look down first: sPAM 1 bends the tip toward the floor.
    r.set(backbone, [14000.0, 0.0, 0.0], Source::Manual);
    r.wait_s(3.0);
    let [u, v] = r.pixel_of("box").expect("box in view");
    println!("box at ({u:.0}, {v:.0})");
    let mut session = r.session(j, u, v, cfg.tracker).unwrap();
    let run = r.run_session(&mut session, 8.0, |_, _| {}).unwrap();
    println!("servo onto box: {run:?}");
    r.shared.vacuum.store(true);
    for k in 0..40 {
        let tip = r.sim.lock().tip_pose().position_world;
        let b = r.camera.objects.iter().find(|o| o.name == "box").unwrap().position_m;
        let holding = r.shared.state.load().and_then(|s| s.holding);
        println!("k {k} backbone {backbone:.0} tip {:.3?} box {:.3?} pixel {:?} holding {holding:?} spam {:.0?}", tip.as_slice(), b, r.pixel_of("box").map(|p| p.map(|x| x.round())), r.spam_pa());
        if holding == Some(true) {
            break;
        }
        backbone -= 400.0;
        let sp = r.shared.setpoints.load().0.spam_pa;
        r.set(backbone, sp, Source::Servo);
        let run = r.run_session(&mut session, 0.7, |_, _| {}).unwrap();
        if run.outcome == softarm_server::servo::ServoState::Lost {
            println!("lost");
            break;
        }
    }
}
