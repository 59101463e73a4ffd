//! `softarm doctor`: checks that each piece the console needs is installed and works.

use crate::capture::CaptureCamera;
use crate::control::identify;
use crate::robot::Backend;
use anyhow::bail;
use clap::Args;
use softarm_hardware::rig::{Camera, Chamber, Clock, Frame, Pneumatics, RealClock, ValveCommand};
use softarm_modbus::ModbusRig;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// Also check the rig of this backend: `modbus` checks the link, each sensor at rest, each
    /// valve moving its chamber (at most 5 kPa for at most 1 s, announced first) and the camera.
    #[arg(long, value_enum, default_value = "sim")]
    pub backend: Backend,
    /// Do not pause after announcing the valve steps.
    #[arg(long)]
    pub yes: bool,
    /// Zero the sensors: write each sensor's offset at rest to this overlay config.
    #[arg(long, value_name = "FILE.toml")]
    pub write_offsets: Option<PathBuf>,
    /// Identify the pneumatic observer's curves: fill each chamber in turn to 85 % of its limit
    /// and vent it, at four openings (about two minutes, announced first), and write them to
    /// this file, for `control.observer_curves`. With `--backend sim`, of the simulated robot,
    /// on a virtual clock.
    #[arg(long, value_name = "FILE.json")]
    pub identify_observer: Option<PathBuf>,
}

/// The doctor's spinner: its message is the check under way; the checks' lines print above it.
fn spinner() -> &'static indicatif::ProgressBar {
    static SPINNER: std::sync::OnceLock<indicatif::ProgressBar> = std::sync::OnceLock::new();
    SPINNER.get_or_init(|| {
        let s = indicatif::ProgressBar::new_spinner();
        s.set_style(
            indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] doctor: {pos} checks, {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
        );
        s.enable_steady_tick(std::time::Duration::from_millis(200));
        s
    })
}

fn check(name: &str, result: Result<String, String>, failures: &mut usize) {
    let line = match result {
        Ok(detail) => format!("ok    {name}: {detail}"),
        Err(reason) => {
            *failures += 1;
            format!("FAIL  {name}: {reason}")
        }
    };
    let s = spinner();
    s.inc(1);
    s.set_message(format!("after {name}"));
    if s.is_hidden() {
        println!("{line}");
    } else {
        s.suspend(|| println!("{line}"));
    }
}

pub fn run(config_files: &[PathBuf], args: &DoctorArgs) -> anyhow::Result<()> {
    let mut failures = 0;
    let config = crate::config::load(config_files);
    check(
        "config",
        config
            .as_ref()
            .map(|_| "loads and validates".to_string())
            .map_err(|e| e.to_string()),
        &mut failures,
    );
    let model = config
        .as_ref()
        .ok()
        .map(|c| softarm_hardware::model::RobotModel::new(&c.robot));
    if let Some(model) = model {
        check(
            "models",
            model
                .map(|m| {
                    format!(
                        "sPAM k = {:.3e} N/(m Pa), rest length {:.3} m",
                        m.spam_stiffness_n_per_m_pa, m.spam_rest_length_m
                    )
                })
                .map_err(|e| e.to_string()),
            &mut failures,
        );
    }
    if let Ok(c) = &config {
        match &c.server.web_dir {
            Some(dir) => {
                let index = dir.join("index.html");
                check(
                    "web page",
                    if index.is_file() {
                        Ok(index.display().to_string())
                    } else {
                        Err(format!("{} is missing (server.web_dir)", index.display()))
                    },
                    &mut failures,
                );
                let uplot = dir.join("vendor/uPlot.iife.min.js");
                check(
                    "charts (uPlot)",
                    if uplot.is_file() {
                        Ok(uplot.display().to_string())
                    } else {
                        Err(format!(
                            "{} is missing: run scripts/setup.sh (it copies it from node_modules)",
                            uplot.display()
                        ))
                    },
                    &mut failures,
                );
            }
            None => {
                let embedded = |p: &str| crate::api::web::file(p).map(<[u8]>::len);
                check(
                    "web page",
                    embedded("index.html")
                        .map(|n| format!("embedded in the binary ({n} bytes)"))
                        .ok_or_else(|| "not embedded".to_string()),
                    &mut failures,
                );
                check(
                    "charts (uPlot)",
                    embedded("vendor/uPlot.iife.min.js")
                        .map(|n| format!("embedded ({n} bytes)"))
                        .ok_or_else(|| {
                            "web/vendor was empty when this binary was built: run scripts/setup.sh, then rebuild"
                                .to_string()
                        }),
                    &mut failures,
                );
            }
        }
    }
    if let Ok(c) = &config {
        check(
            "poses",
            crate::api::poses::doctor_check(&crate::config::data_dir(&c.server)).map_err(|e| e.to_string()),
            &mut failures,
        );
    }
    check(
        "OpenCV",
        opencv::core::get_version_string().map_err(|e| e.to_string()),
        &mut failures,
    );
    let rerun_ok = rerun::RecordingStreamBuilder::new("softarm-doctor")
        .memory()
        .map_err(|e| e.to_string())
        .and_then(|(rec, _storage)| {
            rec.log("doctor", &rerun::TextLog::new("doctor check"))
                .map_err(|e| e.to_string())
        })
        .map(|()| "SDK logs to a memory sink".to_string());
    check("rerun SDK", rerun_ok, &mut failures);
    let verifier = Path::new(".venv/bin/rerun");
    check(
        "rerun verifier",
        if verifier.is_file() {
            Ok(verifier.display().to_string())
        } else {
            Err("no .venv/bin/rerun: run scripts/setup.sh".into())
        },
        &mut failures,
    );
    let browser = Path::new("node_modules/playwright-core");
    check(
        "browser tests",
        if browser.is_dir() && Path::new("/usr/bin/chromium").is_file() {
            Ok("playwright-core and /usr/bin/chromium".into())
        } else {
            Err("playwright-core or /usr/bin/chromium missing: run scripts/setup.sh".into())
        },
        &mut failures,
    );
    match (&config, args.backend) {
        (Ok(c), Backend::Modbus) => rig_checks(c, args, &mut failures),
        (Err(_), Backend::Modbus) => check("rig", Err("the config does not load".into()), &mut failures),
        (Ok(c), Backend::Sim) => {
            if let Some(path) = &args.identify_observer {
                check(
                    "observer curves (simulated robot)",
                    crate::simulator::identify_observer(c)
                        .map_err(|e| e.to_string())
                        .and_then(|id| write_curves(path, &id)),
                    &mut failures,
                );
            }
        }
        (Err(_), Backend::Sim) => {}
    }
    spinner().finish_and_clear();
    if failures > 0 {
        bail!("{failures} check(s) failed");
    }
    Ok(())
}

/// The largest step a valve check may make, Pa, and for how long at most.
const STEP_LIMIT_PA: f64 = 5000.0;
const STEP_TIME_S: f64 = 1.0;

/// How long a chamber may take to fill to `control.fill_check_from_pa`, inlet open, s.
const FILL_TIME_S: f64 = 30.0;

/// Fills chamber `c` from wherever it is, its inlet open wide and the others vented, until it
/// reads `to_pa`, then closes its valves (it holds there). Bounded by [`FILL_TIME_S`].
fn fill_to(rig: &mut ModbusRig, c: Chamber, to_pa: f64) -> Result<f64, String> {
    let mut commands = [ValveCommand::VENT; 4];
    commands[c.index()] = ValveCommand {
        inlet: 1.0,
        exhaust: 0.0,
    };
    let t = Instant::now();
    let mut reached = f64::NAN;
    while t.elapsed().as_secs_f64() < FILL_TIME_S {
        if let Ok(r) = rig.read_pressures() {
            let r = r[c.index()];
            if r.valid {
                reached = r.pressure_pa;
                if reached >= to_pa {
                    commands[c.index()] = ValveCommand::HOLD;
                    return rig
                        .write_valves(&commands)
                        .map(|()| t.elapsed().as_secs_f64())
                        .map_err(|e| e.to_string());
                }
            }
        }
        rig.write_valves(&commands).map_err(|e| e.to_string())?;
        std::thread::sleep(Duration::from_millis(5));
    }
    Err(format!(
        "inlet open for {FILL_TIME_S:.0} s filled it only to {reached:.0} Pa, short of control.fill_check_from_pa's {to_pa:.0} Pa (supply, valve driver or wiring)"
    ))
}

/// The newest reading, after waiting a few I/O cycles for it to be fresh.
fn fresh(rig: &mut ModbusRig, clock: &dyn Clock) -> Option<[f64; 4]> {
    let t = clock.now_s();
    let deadline = Instant::now() + Duration::from_millis(300);
    while Instant::now() < deadline {
        if let Ok(r) = rig.read_pressures() {
            if r.iter().all(|r| r.time_s > t && r.valid) {
                return Some(r.map(|r| r.pressure_pa));
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    None
}

/// How long the sensors' noise is sampled at rest, s.
const NOISE_S: f64 = 2.0;

/// Each sensor's noise from its fresh readings over [`NOISE_S`] at rest (a reading counts when
/// its sample stamp is new: a link that repeats the last value is not the sensor repeating).
fn at_rest_noise(rig: &mut ModbusRig) -> [crate::control::noise::Noise; 4] {
    let mut readings: [Vec<f64>; 4] = Default::default();
    let mut stamps = [f64::NAN; 4];
    let end = Instant::now() + Duration::from_secs_f64(NOISE_S);
    while Instant::now() < end {
        if let Ok(r) = rig.read_pressures() {
            for c in Chamber::ALL {
                let r = r[c.index()];
                if r.valid && r.time_s != stamps[c.index()] {
                    stamps[c.index()] = r.time_s;
                    readings[c.index()].push(r.pressure_pa);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    readings.map(|r| crate::control::noise::Noise::measure(&r))
}

/// A sensor's noise, and the stuck rule it gives, in words.
fn describe_noise(n: &crate::control::noise::Noise) -> String {
    let spread = match n.codes() {
        Some(codes) => format!(
            "noise {:.0} Pa ({codes:.1} codes of {:.0} Pa)",
            n.sigma_pa,
            n.step_pa.unwrap_or(0.0)
        ),
        None => format!("noise {:.0} Pa (no reading changed)", n.sigma_pa),
    };
    match n.stuck_after {
        Some(k) => format!(
            "{spread}: a run of repeats goes on {:.0} % of the time, so {k} in a row mean frozen",
            100.0 * n.repeat_rate
        ),
        None => format!(
            "{spread}: under a code, so the repeat rule is off for it (runs go on {:.0} % of the time) and only the air balance catches it frozen",
            100.0 * n.repeat_rate
        ),
    }
}

/// The rig: link, sensors at rest, each valve, the camera. Each check is bounded in time.
fn rig_checks(config: &crate::config::Config, args: &DoctorArgs, failures: &mut usize) {
    let Some(rig_cfg) = &config.rig else {
        check(
            "rig",
            Err("--backend modbus needs a [rig] table (see config/hardware.toml)".into()),
            failures,
        );
        return;
    };
    let clock = Arc::new(RealClock::new());
    let started = Instant::now();
    let mut rig = match ModbusRig::start(rig_cfg.map(), clock.clone()) {
        Ok(r) => r,
        Err(e) => {
            check("link", Err(e.to_string()), failures);
            return;
        }
    };
    std::thread::sleep(Duration::from_millis(300));
    let status = rig.monitor().status();
    check(
        "link",
        Ok(format!(
            "answers; safe outputs written in {:.0} ms; {:.0} I/O cycles/s, round trip p50 {:.2} ms",
            started.elapsed().as_secs_f64() * 1e3 - 300.0,
            status.io_hz,
            status.round_trip_ms_p50
        )),
        failures,
    );

    // At rest, every chamber vented: each sensor should read about zero, and its noise there
    // says how long a run of repeats its stuck rule may allow.
    let rest = fresh(&mut rig, clock.as_ref());
    let noise = rest.map(|_| at_rest_noise(&mut rig));
    let mut offsets = [0.0; 4];
    for c in Chamber::ALL {
        let result = match rest {
            None => Err("no fresh, valid reading in 300 ms".to_string()),
            Some(p) if p[c.index()].abs() <= 2000.0 => {
                offsets[c.index()] = p[c.index()];
                let noise = noise
                    .as_ref()
                    .map(|n| describe_noise(&n[c.index()]))
                    .unwrap_or_default();
                Ok(format!("{:.0} Pa at rest; {noise}", p[c.index()]))
            }
            Some(p) => Err(format!(
                "{:.0} Pa at rest, vented: more than 2 kPa off (wiring, supply_v, or a chamber that cannot vent)",
                p[c.index()]
            )),
        };
        check(&format!("sensor {}", c.name()), result, failures);
    }

    // A vented film tube must unfold before its pressure rises (the paper's robot would fail a
    // step from vented too): each chamber is first filled to where the supply check starts
    // judging a fill, then stepped from there.
    let unfolded_pa = config.control.fill_check_from_pa;
    println!(
        "doctor: filling each chamber in turn to {:.1} kPa (control.fill_check_from_pa: a vented film tube unfolds first; the backbone takes several seconds), then stepping it by at most {:.0} kPa for at most {STEP_TIME_S} s",
        unfolded_pa / 1e3,
        STEP_LIMIT_PA / 1e3
    );
    if !args.yes {
        std::thread::sleep(Duration::from_secs(3));
    }
    let _ = rig.set_supply(true);
    for c in Chamber::ALL {
        let mut commands = [ValveCommand::VENT; 4];
        let unfolding_s = match fill_to(&mut rig, c, unfolded_pa) {
            Ok(took) => took,
            Err(e) => {
                let _ = rig.write_valves(&[ValveCommand::VENT; 4]);
                check(&format!("valves {}", c.name()), Err(e), failures);
                continue;
            }
        };
        let base = fresh(&mut rig, clock.as_ref()).map_or(f64::NAN, |p| p[c.index()]);
        commands[c.index()] = ValveCommand {
            inlet: 0.5,
            exhaust: 0.0,
        };
        let _ = rig.write_valves(&commands);
        let t = Instant::now();
        let mut rise = 0.0;
        while t.elapsed().as_secs_f64() < STEP_TIME_S {
            if let Ok(r) = rig.read_pressures() {
                rise = r[c.index()].pressure_pa - base;
                if rise >= 0.6 * STEP_LIMIT_PA {
                    break;
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let took = t.elapsed().as_secs_f64();
        let _ = rig.write_valves(&[ValveCommand::VENT; 4]);
        let vent_t = Instant::now();
        let mut fell = 0.0;
        while vent_t.elapsed().as_secs_f64() < STEP_TIME_S && rise > 0.0 {
            if let Ok(r) = rig.read_pressures() {
                fell = base + rise - r[c.index()].pressure_pa;
                if fell >= 0.5 * rise {
                    break;
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let result = if !base.is_finite() {
            Err("no reading".into())
        } else if rise < 1000.0 {
            Err(format!(
                "inlet half open for {took:.2} s raised it only {rise:.0} Pa (supply, valve driver or wiring)"
            ))
        } else if fell < 0.5 * rise {
            Err(format!(
                "filled {rise:.0} Pa in {took:.2} s but the exhaust let out only {fell:.0} Pa in {STEP_TIME_S} s"
            ))
        } else {
            Ok(format!(
                "filled to {:.1} kPa in {unfolding_s:.1} s; then inlet: +{rise:.0} Pa in {took:.2} s; exhaust: -{fell:.0} Pa in {:.2} s",
                base / 1e3,
                vent_t.elapsed().as_secs_f64()
            ))
        };
        check(&format!("valves {}", c.name()), result, failures);
    }
    let _ = rig.set_supply(false);
    let _ = rig.vent_all();

    if let Some(path) = &args.identify_observer {
        println!("doctor: filling each chamber in turn to {:.0} % of its limit and venting it, at {} openings, for the observer's curves (at most {:.0} s)", identify::TOP_OF_LIMIT * 100.0, identify::OPENINGS.len(), identify::longest_s());
        if !args.yes {
            std::thread::sleep(Duration::from_secs(3));
        }
        check(
            "observer curves",
            identify_observer(path, &mut rig, clock.as_ref(), config),
            failures,
        );
    }

    let camera = CaptureCamera::start(rig_cfg.camera.clone(), clock.clone());
    let result = camera.map_err(|e| e.to_string()).and_then(|mut cam| {
        let (mut frame, mut frames) = (Frame::default(), 0u32);
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(2) {
            if let Ok(true) = cam.grab(&mut frame) {
                frames += 1;
            }
            std::thread::sleep(Duration::from_millis(3));
        }
        let fps = f64::from(frames) / 2.0;
        if fps >= 0.5 * cam.fps() {
            Ok(format!(
                "{fps:.1} fps from {} ({}x{})",
                rig_cfg.camera.source, frame.width, frame.height
            ))
        } else {
            Err(format!(
                "{fps:.1} fps from {} in 2 s (configured {})",
                rig_cfg.camera.source,
                cam.fps()
            ))
        }
    });
    check("camera", result, failures);

    if let (Some(path), Some(noise)) = (&args.write_offsets, noise) {
        check(
            "sensor offsets",
            write_offsets(path, rig_cfg, offsets, noise.map(|n| n.repeat_rate))
                .map(|()| format!("written to {}, with each sensor's repeat rate at rest", path.display())),
            failures,
        );
    }
}

/// Runs the observer's identification on `rig` and writes its curves to `path`; what it learned.
fn identify_observer(
    path: &Path,
    rig: &mut dyn Pneumatics,
    clock: &dyn Clock,
    config: &crate::config::Config,
) -> Result<String, String> {
    let limits = softarm_hardware::model::RobotModel::new(&config.robot)
        .map_err(|e| e.to_string())?
        .max_pa();
    let id = identify::run(
        rig,
        clock,
        &config.control,
        limits,
        &mut |c| spinner().set_message(format!("identifying {}", c.name())),
        &mut |_, _| true,
    )
    .map_err(|e| e.to_string())?;
    write_curves(path, &id)
}

/// Writes an identification's curves to `path`; what it learned.
fn write_curves(path: &Path, id: &identify::Identification) -> Result<String, String> {
    id.curves.write(path).map_err(|e| e.to_string())?;
    let each: Vec<String> = id
        .runs
        .iter()
        .map(|r| {
            format!(
                "{} to {:.1} kPa in {:.0} s, {}+{} bins",
                r.chamber.name(),
                r.top_pa / 1e3,
                r.took_s,
                r.fill_bins,
                r.vent_bins
            )
        })
        .collect();
    let rules: Vec<String> = Chamber::ALL
        .iter()
        .zip(&id.noise)
        .map(|(c, n)| match n.stuck_after {
            Some(k) => format!("{} {k}", c.name()),
            None => format!("{} off", c.name()),
        })
        .collect();
    Ok(format!(
        "written to {} ({}; fill+vent bins of {}; frozen after this many identical readings, from each sensor's noise at rest: {})",
        path.display(),
        each.join(", "),
        crate::control::observer::BINS,
        rules.join(", ")
    ))
}

/// An overlay that zeroes each sensor: its channel with the offset (volts) that cancels the
/// reading at rest.
fn write_offsets(
    path: &Path,
    rig: &crate::rig_config::RigConfig,
    at_rest_pa: [f64; 4],
    repeat_rate: [f64; 4],
) -> Result<(), String> {
    let mut text = format!(
        "# Sensor zero offsets measured at rest by `softarm doctor --backend modbus --write-offsets`,\n# and how often each sensor's fresh reading repeated there (its stuck rule starts from it).\n[control]\nsensor_repeat_rate = [{}]\n\n[rig.sensors]\n",
        repeat_rate.map(|r| format!("{r:.4}")).join(", ")
    );
    for c in Chamber::ALL {
        let ch = rig.sensors.channel(c);
        // A reading of P at rest is P times the sensor's volts per pascal too many.
        let offset = ch.offset - softarm_hardware::sensor::volts_per_pa(rig.sensors.supply_v) * at_rest_pa[c.index()];
        let kind = ch
            .kind
            .map(|k| format!(", type = \"{}\"", format!("{k:?}").to_lowercase()))
            .unwrap_or_default();
        text.push_str(&format!(
            "{} = {{ table = \"{}\", address = {}{kind}, scale = {}, offset = {offset:.6} }}\n",
            c.name(),
            ch.table.name(),
            ch.address,
            ch.scale
        ));
    }
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}
