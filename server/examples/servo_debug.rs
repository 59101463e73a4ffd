//! Developer tool: servos one target in lockstep, printing every few frames.
//!
//! `cargo run --release -p softarm-server --example servo_debug -- red` calibrates at zero
//! pressure and servos the wall target `red` from straight. With a look pose, as the
//! pick-and-place script does, it looks there, calibrates around it and servos the colour blob:
//! `... --example servo_debug -- red 12000,1500,1500 [extra-config.toml]`.
//! Environment: `EVERY=n` prints every n-th frame (3); `PROBE=s` first measures the blob's shift
//! for each sPAM perturbed, waiting s seconds; `TWICE=1` then servos the colour again from
//! close up, as the pick-and-place script does.
use anyhow::Context as _;
use softarm_server::control::Source;
use softarm_server::lab::lockstep::LockstepRobot;
use softarm_server::servo::calibrate::{calibrate, calibrate_at, CalibrationRig};
use softarm_server::vision::tracker::TrackerKind;
fn main() -> anyhow::Result<()> {
    let name = std::env::args().nth(1).unwrap_or_else(|| "red".into());
    let pose: Option<[f64; 3]> = std::env::args()
        .nth(2)
        .filter(|a| a.contains(','))
        .map(|a| softarm_server::cli::parse_floats::<3>(&a).map_err(anyhow::Error::msg))
        .transpose()?;
    let extra: Vec<std::path::PathBuf> = std::env::args()
        .skip(2)
        .filter(|a| a.ends_with(".toml"))
        .map(Into::into)
        .collect();
    let config = softarm_server::config::load(&extra)?;
    let mut r = LockstepRobot::new(&config)?;
    r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    r.wait_s(7.0);
    let cfg = r.config.servo.clone();
    let (j, [u, v]) = match pose {
        None => {
            let j = calibrate(&mut r, &cfg)?;
            // As the tests do: servo from a fresh robot, straight after the backbone is up.
            r = LockstepRobot::new(&config)?;
            r.set(r.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
            r.wait_s(7.0);
            (j, r.pixel_of(&name).context("no such target in view")?)
        }
        Some(look) => {
            if std::env::var("PROBE").is_ok() {
                for i in 0..4 {
                    let mut p = look;
                    if i < 3 {
                        p[i] += cfg.calibration_step_pa;
                    }
                    r.set_spam_pa(p);
                    r.wait_s(std::env::var("PROBE").ok().and_then(|v| v.parse().ok()).unwrap_or(2.0));
                    println!("  measured {:.0?}", r.spam_pa());
                    let blobs = softarm_server::vision::features::detect(&r.frame, 20)?;
                    let b = blobs
                        .iter()
                        .filter(|b| b.label == name)
                        .max_by(|a, b| a.size_px.total_cmp(&b.size_px));
                    println!(
                        "at {p:?}: {name} blob {:?}",
                        b.map(|b| (b.u.round(), b.v.round(), b.size_px.round()))
                    );
                }
            }
            let j = calibrate_at(&mut r, &cfg, look)?;
            r.wait_s(1.0);
            let blobs = softarm_server::vision::features::detect(&r.frame, 20)?;
            let b = blobs
                .iter()
                .filter(|b| b.label == name)
                .max_by(|a, b| a.size_px.total_cmp(&b.size_px))
                .context("no blob of that colour")?;
            (j, [b.u, b.v])
        }
    };
    println!("J = {:?}, feature at ({u:.0}, {v:.0})", j.jacobian.rows());
    let mut n = 0;
    let run = r.servo(j, u, v, TrackerKind::Template, 20.0, |rb, s| {
        n += 1;
        if n % std::env::var("EVERY").ok().and_then(|v| v.parse().ok()).unwrap_or(3) == 0 {
            println!(
                "t {:.2} e {:?} p {:.0?} meas {:.0?} {:?}",
                rb.clock_now(),
                s.step.error_px.map(|x| x.round()),
                s.step.pressures_pa,
                rb.spam_pa(),
                s.step.state
            );
        }
    })?;
    println!("{run:?}");
    if std::env::var("TWICE").is_ok() {
        // As the pick-and-place script does: servo onto the same colour again, from close up.
        let blobs = softarm_server::vision::features::detect(&r.frame, 20)?;
        let b = blobs
            .iter()
            .filter(|b| b.label == name)
            .max_by(|a, b| a.size_px.total_cmp(&b.size_px))
            .context("no blob of that colour")?;
        println!("again, from ({:.0}, {:.0}), {:.0} px", b.u, b.v, b.size_px);
        let mut n = 0;
        let run = r.servo(j, b.u, b.v, TrackerKind::Template, 20.0, |rb, s| {
            n += 1;
            println!(
                "t {:.2} e {:?} p {:.0?} meas {:.0?} {:?}",
                rb.clock_now(),
                s.step.error_px.map(|x| x.round()),
                s.step.pressures_pa,
                rb.spam_pa(),
                s.step.state
            );
        })?;
        println!("{run:?}");
    }
    Ok(())
}
