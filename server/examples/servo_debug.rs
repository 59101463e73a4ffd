//! Developer tool: calibrates and servos the red target in lockstep, printing every frame.
//! `cargo run --release -p softarm-server --example servo_debug`
use softarm_server::control::Source;
use softarm_server::servo::calibrate::{calibrate, CalibrationRig};
use softarm_server::servo::lockstep::LockstepRobot;
use softarm_server::vision::tracker::TrackerKind;
fn main() {
    let config = softarm_server::config::load(&[]).unwrap();
    let mut r = LockstepRobot::new(&config).unwrap();
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    let cfg = r.config.servo.clone();
    let j = calibrate(&mut r, &cfg).unwrap();
    println!("J = {:?}", j.rows());
    let [u, v] = r.pixel_of("red").unwrap();
    let run = r.servo(j, u, v, TrackerKind::Template, 6.0, |rb, s| {
        println!("t {:.2} e {:?} p {:.0?} meas {:.0?} truth {:?} {:?}", rb.clock_now(), s.step.error_px.map(|x| x.round()), s.step.pressures_pa, rb.spam_pa(), rb.pixel_of("red").map(|p| p.map(|x| x.round())), s.step.state);
    }).unwrap();
    println!("{run:?}");
}
