//! Developer tool: calibrates and servos one target (default red) in lockstep, printing every
//! few frames. `cargo run --release -p softarm-server --example servo_debug -- green`
use softarm_server::control::Source;
use softarm_server::servo::calibrate::{calibrate, CalibrationRig};
use softarm_server::servo::lockstep::LockstepRobot;
use softarm_server::vision::tracker::TrackerKind;
fn main() {
    let name = std::env::args().nth(1).unwrap_or_else(|| "red".into());
    let extra: Vec<std::path::PathBuf> = std::env::args().nth(2).into_iter().map(Into::into).collect();
    let config = softarm_server::config::load(&extra).unwrap();
    let mut r = LockstepRobot::new(&config).unwrap();
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    let cfg = r.config.servo.clone();
    let j = calibrate(&mut r, &cfg).unwrap();
    // As the tests do: servo from a fresh robot, straight after the backbone is up.
    let mut r = LockstepRobot::new(&config).unwrap();
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    println!("J = {:?}", j.rows());
    let [u, v] = r.pixel_of(&name).unwrap();
    let mut n = 0;
    let run = r.servo(j, u, v, TrackerKind::Template, 8.0, |rb, s| {
        n += 1;
        if n % 5 == 0 {
            println!("t {:.2} e {:?} p {:.0?} meas {:.0?} truth {:?} {:?}", rb.clock_now(), s.step.error_px.map(|x| x.round()), s.step.pressures_pa, rb.spam_pa(), rb.pixel_of(&name).map(|p| p.map(|x| x.round())), s.step.state);
        }
    }).unwrap();
    println!("{run:?}");
}
