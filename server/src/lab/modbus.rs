//! `softarm bench modbus`: the Modbus link's speed against two peers, pymodbus (the plant of
//! `tests/peers`) and the sim rig, and the control loop's lateness over the link against a bare
//! loop measured in the same run.

use crate::control::{rt, stats::Summary, ControlLoop, LoopHandle, Setpoints};
use crate::simulator::device::SimDevice;
use anyhow::Context;
use serde::Serialize;
use softarm_hardware::model::RobotModel;
use softarm_hardware::rig::Clock;
use softarm_hardware::sim::SimHandle;
use softarm_modbus::{LinkStatus, ModbusRig, RigMap};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct ModbusBenchArgs {
    /// Seconds per measurement.
    #[arg(long, default_value_t = 5.0, value_parser = crate::args::parse_finite)]
    pub seconds: f64,
    #[arg(long)]
    pub json: bool,
    /// Also the servo's settle time on the default scene's targets over Modbus + MJPEG (the sim
    /// rig), against the in-process simulator on the same targets from the same rest pose.
    #[arg(long)]
    pub servo: bool,
}

/// One target's settle time on each backend (None: it did not settle within 8 s).
#[derive(Debug, Serialize)]
pub struct SettleFigures {
    pub target: &'static str,
    pub in_process_s: Option<f64>,
    pub modbus_mjpeg_s: Option<f64>,
}

/// One peer's link figures.
#[derive(Debug, Serialize)]
pub struct PeerFigures {
    pub peer: &'static str,
    /// Full I/O cycles (every sensor read, every valve written) per second.
    pub cycles_per_s: f64,
    pub transactions_per_s: f64,
    pub round_trip_ms_p50: f64,
    pub round_trip_ms_p99: f64,
    pub errors: u64,
}

#[derive(Debug, Serialize)]
pub struct ModbusReport {
    pub seconds: f64,
    pub peers: Vec<PeerFigures>,
    pub bare_loop_lateness_us: Summary,
    pub modbus_loop_lateness_us: Summary,
    pub modbus_loop_cycles: u64,
    pub modbus_loop_overruns: u64,
    /// From SIGSTOP of the pymodbus peer to the loop's `sensor_link` fault (contract: 0.5 s).
    pub sensor_link_fault_after_s: Option<f64>,
    /// The loop's rate over the 2 s after the peer froze.
    pub loop_rate_while_link_lost_hz: f64,
    /// p99 lateness, the loop on the Modbus backend over the bare loop.
    pub p99_lateness_ratio: f64,
    pub servo: Vec<SettleFigures>,
}

const TARGETS: [&str; 4] = ["red", "blue", "yellow", "orange"];

/// Settle times on each target of the scene, each from the servo's rest pose (found by the
/// colour detector in the newest frame, as an operator's click would be).
fn settle_times(config: &crate::config::Config, backend: crate::robot::Backend) -> anyhow::Result<Vec<Option<f64>>> {
    use crate::servo::ServoState;
    let mut cfg = config.clone();
    cfg.server.inflate_backbone_at_start = true;
    cfg.servo.calibrate_at_start = true;
    let robot = crate::robot::Robot::start(&cfg, backend, None, None)?;
    let beating = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let heartbeat = {
        let (shared, beating) = (robot.shared.clone(), beating.clone());
        std::thread::spawn(move || {
            while beating.load(Ordering::Relaxed) {
                shared.beat();
                std::thread::sleep(Duration::from_millis(100));
            }
        })
    };
    let t = Instant::now();
    while robot.servo.status().jacobian_px_per_pa.is_none() || robot.servo.status().calibrating {
        anyhow::ensure!(
            t.elapsed() < Duration::from_secs(90),
            "{}: the start-up calibration did not finish",
            backend.name()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let rest = Setpoints {
        backbone_pa: robot.model.nominal_backbone_pa(),
        spam_pa: [cfg.servo.min_pressure_pa; 3],
    };
    let mut out = Vec::new();
    for name in TARGETS {
        std::thread::sleep(Duration::from_millis(200));
        robot.shared.setpoints.set(rest);
        std::thread::sleep(Duration::from_secs(4));
        let Some(frame) = robot.camera.latest_rgb() else {
            out.push(None);
            continue;
        };
        let found = crate::vision::features::detect(&frame, 30)?
            .into_iter()
            .find(|f| f.label == name);
        let Some(f) = found else {
            out.push(None);
            continue;
        };
        let started = Instant::now();
        let id = robot
            .servo
            .request_target(crate::vision::ImagePoint::inside(f.u, f.v, frame.width, frame.height)?)?;
        let mut settled = None;
        while started.elapsed() < Duration::from_secs(8) {
            let s = robot.servo.status();
            if s.target_id == id && s.state == ServoState::Settled {
                settled = Some(started.elapsed().as_secs_f64());
                break;
            }
            if s.target_id == id && s.state == ServoState::Lost {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        robot.shared.setpoints.release();
        robot.servo.clear_status();
        out.push(settled);
    }
    beating.store(false, Ordering::Relaxed);
    let _ = heartbeat.join();
    robot.stop()?;
    Ok(out)
}

fn with_address(map: &RigMap, addr: std::net::SocketAddr) -> RigMap {
    let mut m = map.clone();
    m.link.address = Some(addr.to_string());
    m
}

/// The link alone against one peer for `seconds`.
fn measure(peer: &'static str, map: RigMap, seconds: f64) -> anyhow::Result<PeerFigures> {
    let rig = ModbusRig::start(map, Arc::new(softarm_hardware::rig::RealClock::new()))
        .map_err(|e| anyhow::anyhow!("{peer}: {e}"))?;
    let monitor = rig.monitor();
    std::thread::sleep(Duration::from_millis(300));
    let before: LinkStatus = monitor.status();
    let t = Instant::now();
    std::thread::sleep(softarm_hardware::rig::wait(seconds));
    let after = monitor.status();
    let elapsed = t.elapsed().as_secs_f64();
    drop(rig);
    Ok(PeerFigures {
        peer,
        cycles_per_s: after.io_hz,
        transactions_per_s: (after.transactions - before.transactions) as f64 / elapsed,
        round_trip_ms_p50: after.round_trip_ms_p50,
        round_trip_ms_p99: after.round_trip_ms_p99,
        errors: after.errors - before.errors,
    })
}

/// The pymodbus plant on a free port; killed on drop.
struct Pymodbus(std::process::Child);

impl Drop for Pymodbus {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_pymodbus() -> anyhow::Result<(Pymodbus, std::net::SocketAddr)> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let child = std::process::Command::new(".venv/bin/python")
        .args(["tests/peers/pneumatic_plant.py", "--port", &port.to_string()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .context("bench modbus runs the pymodbus plant from the repository root: run scripts/setup.sh first")?;
    let addr: std::net::SocketAddr = ([127, 0, 0, 1], port).into();
    let t = Instant::now();
    while std::net::TcpStream::connect(addr).is_err() {
        anyhow::ensure!(
            t.elapsed() < Duration::from_secs(20),
            "the pymodbus plant did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok((Pymodbus(child), addr))
}

pub fn run(config_files: &[PathBuf], args: &ModbusBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1.0..=600.0).contains(&args.seconds),
        "--seconds must lie in [1, 600] (got {})",
        args.seconds
    );
    let mut config = crate::config::load(config_files)?;
    if config.rig.is_none() {
        config.rig = crate::config::hardware_profile()?.rig;
    }
    let map = config.rig.as_ref().context("rig: missing")?.map();
    let model = RobotModel::new(&config.robot)?;

    // The sim rig, in this process, on its own runtime.
    let clock = Arc::new(rt::MonotonicClock::new());
    let sim = SimHandle::new(&model, &config.sim, clock.clone());
    let device = Arc::new(SimDevice::new(sim, map.clone()));
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let listener = runtime.block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))?;
    let sim_addr = listener.local_addr()?;
    runtime.spawn(crate::simulator::device::serve_modbus(listener, device));

    let mut peers = Vec::new();
    let (plant, py_addr) = start_pymodbus()?;
    peers.push(measure("pymodbus", with_address(&map, py_addr), args.seconds)?);
    peers.push(measure("sim rig", with_address(&map, sim_addr), args.seconds)?);

    // The loop over the link (to the pymodbus plant), against the bare loop in the same run;
    // at the end the plant is frozen with SIGSTOP, and the loop must fault and keep its period.
    let bare = crate::lab::timing::bare_loop(&config.control, args.seconds);
    let rig_cfg = config.rig.as_ref().context("rig: missing")?;
    let rig = ModbusRig::start(with_address(&map, py_addr), clock.clone() as Arc<dyn Clock>)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let shared = LoopHandle::new(config.control.sample_queue);
    shared.stop_recording();
    let control = ControlLoop::for_model(
        rig,
        clock.clone() as Arc<dyn Clock>,
        config.control.clone(),
        shared.clone(),
        &model,
    )?
    .with_link_limits(rig_cfg.link_limits());
    let priority = config.control.realtime_priority;
    let thread = std::thread::spawn(move || {
        rt::setup_current_thread(priority, false);
        control.run();
    });
    let t = Instant::now();
    let mut k = 0;
    while t.elapsed().as_secs_f64() < args.seconds {
        let p = [[8_000.0, 0.0, 0.0], [0.0, 8_000.0, 2_000.0], [3_000.0, 0.0, 9_000.0]][k % 3];
        shared.setpoints.set(Setpoints {
            backbone_pa: 10_000.0,
            spam_pa: p,
        });
        for _ in 0..10 {
            shared.beat();
            std::thread::sleep(Duration::from_millis(100));
        }
        k += 1;
    }
    let before_stop = shared.stats.load();
    std::process::Command::new("kill")
        .args(["-STOP", &plant.0.id().to_string()])
        .status()?;
    let frozen = Instant::now();
    let mut fault_after_s = None;
    while frozen.elapsed() < Duration::from_secs(2) {
        shared.beat();
        let faulted = shared.state.load().is_some_and(|s| {
            crate::control::fault_list(&s).any(|f| f.code == crate::control::supervisor::FaultCode::SensorLink)
        });
        if faulted && fault_after_s.is_none() {
            fault_after_s = Some(frozen.elapsed().as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let during = shared.stats.load();
    std::process::Command::new("kill")
        .args(["-CONT", &plant.0.id().to_string()])
        .status()?;
    shared.request_stop();
    let _ = thread.join();
    drop(plant);
    let loaded = shared.stats.load();
    let span = |a: &crate::control::LoopStats, b: &crate::control::LoopStats| {
        (b.cycles - a.cycles) as f64 / (b.last_s - a.last_s).max(1e-9)
    };
    let rate_while_lost_hz = span(&before_stop, &during);
    let mut servo = Vec::new();
    if args.servo {
        let in_process = settle_times(&config, crate::robot::Backend::Sim)?;
        let rig = crate::simulator::device::SimRig::start(&config, "127.0.0.1:0".parse()?, "127.0.0.1:0".parse()?)?;
        let mut over = config.clone();
        if let Some(r) = over.rig.as_mut() {
            r.modbus.address = Some(rig.modbus.to_string());
            r.camera.source = rig.camera_url.clone();
        }
        let modbus = settle_times(&over, crate::robot::Backend::Modbus)?;
        drop(rig);
        servo = TARGETS
            .iter()
            .zip(in_process.into_iter().zip(modbus))
            .map(|(t, (a, b))| SettleFigures {
                target: t,
                in_process_s: a,
                modbus_mjpeg_s: b,
            })
            .collect();
    }
    let report = ModbusReport {
        seconds: args.seconds,
        peers,
        bare_loop_lateness_us: bare.summary(),
        modbus_loop_lateness_us: loaded.lateness_us.summary(),
        modbus_loop_cycles: loaded.cycles,
        modbus_loop_overruns: loaded.overruns,
        sensor_link_fault_after_s: fault_after_s,
        loop_rate_while_link_lost_hz: rate_while_lost_hz,
        p99_lateness_ratio: loaded.lateness_us.quantile(0.99) / bare.quantile(0.99).max(1.0),
        servo,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "Modbus TCP on loopback, the register map of config/hardware.toml, {} s each:",
            args.seconds
        );
        println!("(a cycle reads the four sensors and writes the eight valves: 3 transactions)");
        println!(
            "{:<10} {:>10} {:>14} {:>12} {:>12} {:>7}",
            "peer", "cycles/s", "transactions/s", "rt p50 ms", "rt p99 ms", "errors"
        );
        for p in &report.peers {
            println!(
                "{:<10} {:>10.0} {:>14.0} {:>12.3} {:>12.3} {:>7}",
                p.peer, p.cycles_per_s, p.transactions_per_s, p.round_trip_ms_p50, p.round_trip_ms_p99, p.errors
            );
        }
        let (b, m) = (report.bare_loop_lateness_us, report.modbus_loop_lateness_us);
        println!("loop lateness p50/p99/max: bare {:.1}/{:.1}/{:.1} us, on the Modbus backend {:.1}/{:.1}/{:.1} us ({} cycles, {} overruns)", b.p50, b.p99, b.max, m.p50, m.p99, m.max, report.modbus_loop_cycles, report.modbus_loop_overruns);
        println!("p99 lateness ratio modbus/bare: {:.2}", report.p99_lateness_ratio);
        println!(
            "pymodbus frozen with SIGSTOP: sensor_link after {} (contract 0.5 s); the loop ran at {:.1} Hz meanwhile",
            report
                .sensor_link_fault_after_s
                .map_or("never".to_string(), |s| format!("{:.3} s", s)),
            report.loop_rate_while_link_lost_hz
        );
        let show = |v: Option<f64>| v.map_or("none".to_string(), |s| format!("{s:.2} s"));
        for f in &report.servo {
            let ratio = match (f.in_process_s, f.modbus_mjpeg_s) {
                (Some(a), Some(b)) => format!("{:.2}", b / a),
                _ => "-".into(),
            };
            println!(
                "servo settle on {:<6}: in process {:>7}, over Modbus + MJPEG {:>7}, ratio {ratio}",
                f.target,
                show(f.in_process_s),
                show(f.modbus_mjpeg_s)
            );
        }
    }
    Ok(())
}
