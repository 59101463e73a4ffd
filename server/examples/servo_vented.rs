//! Developer tool: one lockstep move from a vented arm (sPAMs at 0 for 3 s, then the click), as
//! `softarm bench servo` makes it, printing every frame: the tracker's error, the command, the
//! measured pressures and the simulator's own projection of the target.
//!
//! `cargo run -p softarm-server --example servo_vented -- red [plan|ibvs|paper] [extra.toml]`.
//! The observer's curves are identified first (the planning law plans with them).
use anyhow::Context as _;
use softarm_server::control::Source;
use softarm_server::lab::lockstep::LockstepRobot;
use softarm_server::servo::calibrate::{calibrate, CalibrationRig};
use softarm_server::servo::LawKind;
use softarm_server::vision::tracker::TrackerKind;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().cloned().unwrap_or_else(|| "red".into());
    let law = match args.get(1).map(String::as_str) {
        None | Some("ibvs") => LawKind::Ibvs,
        Some("plan") => LawKind::Plan,
        Some("paper") => LawKind::Paper,
        Some(other) => anyhow::bail!("no law {other:?}"),
    };
    let extra: Vec<std::path::PathBuf> = args.iter().filter(|a| a.ends_with(".toml")).map(Into::into).collect();
    let mut config = softarm_server::config::load(&extra)?;
    config.servo.law = law;
    let mut r = LockstepRobot::new(&config)?;
    r.identify_observer()?;
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    let j = calibrate(&mut r, &config.servo)?;
    if std::env::var("CURVES").is_ok() {
        let v = softarm_server::servo::session::KnownRobot::valves_from(&r.control.observer_models());
        for (i, c) in v.iter().flatten().enumerate() {
            println!("spam{} fill {:.0?}", i + 1, c.fill);
            println!("spam{} vent {:.0?}", i + 1, c.vent);
        }
    }
    println!("J = {:?}; body {:?}", j.jacobian.rows(), j.body);
    let lens = softarm_hardware::sim::camera::Fisheye::new(
        config.sim.camera.width,
        config.sim.camera.height,
        config.sim.camera.fov_rad,
    );
    let centre = [0.5 * f64::from(r.frame.width), 0.5 * f64::from(r.frame.height)];
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(3.0);
    let [u, v] = r.pixel_of(&name).context("no such target in view")?;
    println!("click ({u:.1}, {v:.1}), pressures {:.0?}", r.spam_pa());
    let mut session = r.session(j, u, v, TrackerKind::Template)?;
    if let Some(why) = session.fallback {
        println!("fallback: {why}");
    }
    let t0 = r.clock_now();
    let run = r.run_session(&mut session, 6.0, |rb, s| {
        let truth = rb
            .sim
            .objects(&lens)
            .into_iter()
            .find(|o| o.name == name)
            .and_then(|o| o.pixel)
            .map(|p| [p[0] - centre[0], p[1] - centre[1]]);
        println!(
            "t {:.3} e {:>6.1?} truth {:>6.1?} cmd {:>6.0?} meas {:>6.0?} {:?}",
            rb.clock_now() - t0,
            s.step.error_px,
            truth.unwrap_or([f64::NAN; 2]),
            s.step.pressures_pa,
            rb.spam_pa(),
            s.step.state
        );
    })?;
    println!("{run:?}; plan {:?}", session.plan());
    Ok(())
}
