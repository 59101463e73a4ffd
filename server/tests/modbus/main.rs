//! The Modbus backend against peers no one here wrote: a pneumatic plant behind a pymodbus
//! server (`tests/peers/pneumatic_plant.py`, over TCP and over RTU on a pseudo-terminal pair),
//! and the whole console over Modbus + MJPEG against `softarm sim rig`. Loopback only.
#![allow(clippy::unwrap_used)]

#[path = "../support/mod.rs"]
mod support;

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use support::{request, ROOT};

const TOKEN: &str = "modbus-token-012";

/// The link's deadlines where a test against the pymodbus plant is not about them (`doctor`'s
/// identification, an exception answer): a Python peer starved beside a busy suite answers
/// late, where the map's 20 ms per transaction (`config/hardware.toml`) would have the link
/// drop and reconnect, shutting every valve each time, hundreds of times a minute (seen: "the
/// inlet 13 % open for 10 s moved it only -340 Pa", 166 connections). The deadlines have tests
/// of their own (a frozen peer is a fault within half a second, below).
const STARVED_PEER: &str = "timeout_ms = 250\nstale_after_s = 0.5\nlink_timeout_s = 2.0\n";

/// These tests run one at a time: a Python peer starved of CPU by a neighbouring test would miss
/// its deadlines, and the faults under test would no longer be the only ones. (This lock holds
/// under `cargo test`; nextest runs each test in a process of its own, and its `modbus` test
/// group in `.config/nextest.toml` keeps them one at a time there.)
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("softarm-modbus-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The pymodbus plant; killed on drop.
struct Plant {
    child: Child,
    state: PathBuf,
}

impl Plant {
    fn start(dir: &Path, args: &[&str]) -> Self {
        let state = dir.join("plant.json");
        // A state file left by an earlier plant in this directory would pass for this one's.
        let _ = std::fs::remove_file(&state);
        let child = Command::new(format!("{ROOT}/.venv/bin/python"))
            .arg(format!("{ROOT}/tests/peers/pneumatic_plant.py"))
            .args(["--state", state.to_str().unwrap()])
            .args(args)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join("plant.err")).map_or_else(|_| Stdio::null(), Stdio::from))
            .spawn()
            .expect("the plant needs .venv with pymodbus: run scripts/setup.sh");
        let plant = Self { child, state };
        let t = Instant::now();
        while plant.read().is_none() {
            assert!(t.elapsed() < Duration::from_secs(20), "the plant did not start");
            std::thread::sleep(Duration::from_millis(50));
        }
        plant
    }

    fn tcp(dir: &Path) -> (Self, u16) {
        let port = free_port();
        (Self::start(dir, &["--port", &port.to_string()]), port)
    }

    /// What the plant last said of itself, and what it printed to stderr: for a failure's message.
    fn account(&self) -> String {
        let err = std::fs::read_to_string(self.state.with_file_name("plant.err")).unwrap_or_default();
        let state = self.read().map(|mut v| {
            for k in ["recent_writes", "first_writes", "opening_writes"] {
                v[k] = Value::Null;
            }
            v.to_string()
        });
        format!("the plant's state: {}\nits stderr: {err}", state.unwrap_or_default())
    }

    /// The plant's own account of its outputs and pressures.
    fn read(&self) -> Option<Value> {
        serde_json::from_str(&std::fs::read_to_string(&self.state).ok()?).ok()
    }

    /// The plant's account, written after now (a loaded machine can delay its writes).
    fn read_fresh(&self) -> Value {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64();
        let t = Instant::now();
        loop {
            if let Some(v) = self
                .read()
                .filter(|v| v["written_unix_s"].as_f64().unwrap_or(0.0) > now)
            {
                return v;
            }
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "the plant wrote no state for 10 s"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn signal(&self, sig: &str) {
        Command::new("kill")
            .args([sig, &self.child.id().to_string()])
            .status()
            .unwrap();
    }
}

impl Drop for Plant {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-CONT", &self.child.id().to_string()])
            .status();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// An overlay over config/hardware.toml that points it at loopback.
fn overlay(dir: &Path, rig: &str) -> PathBuf {
    let path = dir.join("rig.toml");
    std::fs::write(&path, rig).unwrap();
    path
}

fn console_args(rig: &Path) -> Vec<String> {
    [
        "--backend",
        "modbus",
        "--no-record",
        "--config",
        &format!("{ROOT}/config/hardware.toml"),
        "--config",
        rig.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// The console on the Modbus backend (a [`support::Console`], stopped on drop).
struct Console(support::Console);

impl std::ops::Deref for Console {
    type Target = support::Console;
    fn deref(&self) -> &support::Console {
        &self.0
    }
}

impl Console {
    fn start(rig: &Path) -> Self {
        let args = console_args(rig);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        Self(support::Console::with_args(&args, TOKEN))
    }

    fn get(&self, path: &str) -> Value {
        let (status, body) = request(&self.addr, "GET", path, Some(TOKEN), None);
        assert_eq!(status, 200, "{path}: {body}");
        serde_json::from_str(body.trim()).unwrap()
    }

    fn send(&self, method: &str, path: &str, body: &str) -> (u16, Value) {
        let (status, text) = request(&self.addr, method, path, Some(TOKEN), Some(body));
        (status, serde_json::from_str(text.trim()).unwrap_or(Value::Null))
    }

    fn wait(&self, seconds: f64, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let t = Instant::now();
        loop {
            let (status, body) = request(&self.addr, "GET", "/api/state", Some(TOKEN), None);
            if status == 503 && t.elapsed().as_secs_f64() < seconds {
                // The loop's first cycle has not run yet.
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
            assert_eq!(status, 200, "{body}");
            let s: Value = serde_json::from_str(body.trim()).unwrap();
            if done(&s) {
                return s;
            }
            assert!(t.elapsed().as_secs_f64() < seconds, "{what} within {seconds} s: {s}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn has_fault(state: &Value, code: &str) -> bool {
    state["faults"]
        .as_array()
        .is_some_and(|f| f.iter().any(|f| f["code"] == code))
}

fn tcp_rig(port: u16) -> String {
    // No camera behind the plant: the camera fault it causes is not what these tests look at.
    format!("[rig.modbus]\naddress = \"127.0.0.1:{port}\"\n[rig.camera]\nsource = \"/nonexistent/camera\"\n")
}

#[test]
fn regulates_through_the_wire_and_a_frozen_peer_is_a_fault_within_half_a_second() {
    let _serial = serial();
    let dir = scratch("regulate");
    let (plant, port) = Plant::tcp(&dir);
    let console = Console::start(&overlay(&dir, &tcp_rig(port)));
    let (status, health) = request(&console.addr, "GET", "/api/health", None, None);
    assert_eq!(status, 200);
    assert!(health.contains("\"backend\":\"modbus\""), "{health}");
    for route in ["/api/sim/objects", "/api/sim/truth"] {
        let (status, body) = request(&console.addr, "GET", route, Some(TOKEN), None);
        assert_eq!(status, 404, "{route}: {body}");
        assert!(body.contains("not_simulated"), "{body}");
    }

    // Regulation to a setpoint through the wire: the plant's own pressure gets there.
    let (status, body) = console.send("PUT", "/api/setpoints", r#"{"spam_pa": [8000, 0, 0]}"#);
    assert_eq!(status, 200, "{body}");
    console.wait(10.0, "sPAM 1 at 8 kPa", |s| {
        (s["pressure_pa"]["spam"][0].as_f64().unwrap_or(0.0) - 8000.0).abs() < 400.0
    });
    std::thread::sleep(Duration::from_millis(500));
    let p = plant.read_fresh();
    assert!(
        (p["pressure_kpa"][1].as_f64().unwrap() - 8.0).abs() < 0.6,
        "the plant's sPAM 1: {p}"
    );
    assert_eq!(p["supply"], 1, "the supply opens once the loop regulates: {p}");
    let d = console.get("/api/diagnostics");
    assert!(d["rig"]["io_hz"].as_f64().unwrap() > 20.0, "{d}");
    assert!(d["rig"]["round_trip_ms"]["p99"].as_f64().unwrap() > 0.0, "{d}");

    // A peer frozen with SIGSTOP: sensor_link within 0.5 s (2x margin here), the loop keeps 500 Hz.
    let cycles = |c: &Console| c.get("/api/diagnostics")["loop"]["cycles"].as_f64().unwrap();
    let before = (Instant::now(), cycles(&console));
    plant.signal("-STOP");
    let frozen = Instant::now();
    let s = console.wait(2.0, "a sensor_link fault", |s| has_fault(s, "sensor_link"));
    let took = frozen.elapsed().as_secs_f64();
    assert!(took < 1.0, "sensor_link after {took:.3} s (contract: 0.5 s)");
    assert_eq!(s["mode"], "fault", "{s}");
    std::thread::sleep(Duration::from_millis(500));
    let after = (Instant::now(), cycles(&console));
    let rate = (after.1 - before.1) / after.0.duration_since(before.0).as_secs_f64();
    assert!(rate > 250.0, "the loop ran at {rate:.0} Hz while the link was lost");

    // The link comes back: reset works again, and the supply reopens.
    plant.signal("-CONT");
    let t = Instant::now();
    loop {
        let (status, body) = console.send("POST", "/api/reset", "{}");
        if status == 200 {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "reset after the link came back: {status} {body}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    console.wait(3.0, "no fault but the camera's", |s| {
        !has_fault(s, "sensor_link") && s["mode"] != "fault"
    });
}

#[test]
fn bad_maps_dead_addresses_and_exception_answers_are_one_line_errors_or_faults() {
    let _serial = serial();
    let dir = scratch("bad");
    let run = |rig: &str| {
        let path = dir.join("bad.toml");
        std::fs::write(&path, rig).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_softarm"))
            .args(["serve", "--bind", "127.0.0.1:0"])
            .args(console_args(&path))
            .current_dir(ROOT)
            .env("SOFTARM_TOKEN", TOKEN)
            .env("RUST_LOG", "off")
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).trim().to_string();
        assert!(!out.status.success(), "{rig} started");
        assert_eq!(err.lines().count(), 1, "{err}");
        err
    };
    // A closed port fails fast, naming the key.
    let t = Instant::now();
    let e = run(&tcp_rig(free_port()));
    assert!(e.contains("rig.modbus.address"), "{e}");
    assert!(t.elapsed() < Duration::from_secs(10));
    // A wrong register type, an unknown table and an overlapping map.
    let e = run("[rig.supply]\nvalve = { table = \"coil\", address = 1, type = \"f32\" }\n");
    assert!(e.contains("rig.supply.valve.type"), "{e}");
    let e = run("[rig.supply]\nvalve = { table = \"registers\", address = 1 }\n");
    assert!(e.contains("rig.supply.valve"), "{e}");
    let e = run("[rig.gripper]\nvacuum = { table = \"holding\", address = 1001 }\n");
    assert!(
        e.contains("rig.gripper.vacuum.address") && e.contains("overlaps"),
        "{e}"
    );
    let e = run("[rig.sensorz]\nsupply_v = 5.0\n");
    assert!(e.contains("rig.sensorz"), "{e}");

    // The plant answers an exception for an address it does not have: a start-up error.
    let (plant, port) = Plant::tcp(&dir);
    let e = run(&format!(
        "{}[rig.sensors]\nspam3 = {{ table = \"input\", address = 100, type = \"f32\" }}\n",
        tcp_rig(port)
    ));
    assert!(e.contains("rig.sensors") && e.contains("exception"), "{e}");
    drop(plant);

    // A plant that starts answering DEVICE_FAILURE: a sensor_link fault that says so. It fails
    // 10 s after its own start, well after the console's start-up read (a cold first start of
    // the console took over 3 s on a fresh clone, and then its start-up read failed instead).
    // The starved peer's deadlines: beside a loaded suite the Python plant once answered a
    // write later than the map's 20 ms before it began to fail, and the link's own timeout
    // was the sensor_link fault seen (the deadlines have their real-time test above).
    let plant = Plant::start(&dir, &["--port", &port.to_string(), "--fail-reads-after", "10"]);
    let starved = tcp_rig(port).replacen("[rig.camera]", &format!("{STARVED_PEER}[rig.camera]"), 1);
    let console = Console::start(&overlay(&dir, &starved));
    let s = console.wait(20.0, "a sensor_link fault", |s| has_fault(s, "sensor_link"));
    let message = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["code"] == "sensor_link")
        .unwrap()["message"]
        .to_string();
    assert!(message.contains("exception"), "{message}");
    drop(console);
    drop(plant);
}

#[test]
fn regulates_over_rtu_on_a_pseudo_terminal_pair() {
    let _serial = serial();
    let dir = scratch("rtu");
    let (a, b) = (dir.join("plant-tty"), dir.join("console-tty"));
    let socat = Command::new("socat")
        .args([
            format!("pty,raw,echo=0,link={}", a.display()),
            format!("pty,raw,echo=0,link={}", b.display()),
        ])
        .stderr(Stdio::null())
        .spawn()
        .expect("socat: run scripts/setup.sh");
    let socat = Killed(socat);
    let t = Instant::now();
    while !(a.exists() && b.exists()) {
        assert!(t.elapsed() < Duration::from_secs(5), "socat made no pty pair");
        std::thread::sleep(Duration::from_millis(20));
    }
    let plant = Plant::start(&dir, &["--rtu", a.to_str().unwrap(), "--baud", "115200"]);
    let rig = format!(
        "[rig.modbus]\ntransport = \"rtu\"\ndevice = \"{}\"\nbaud = 115200\ntimeout_ms = 100\nstale_after_s = 0.2\nlink_timeout_s = 0.45\n[rig.camera]\nsource = \"/nonexistent/camera\"\n",
        b.display()
    );
    let console = Console::start(&overlay(&dir, &rig));
    let (status, body) = console.send("PUT", "/api/setpoints", r#"{"spam_pa": [6000, 0, 0]}"#);
    assert_eq!(status, 200, "{body}");
    console.wait(15.0, "sPAM 1 at 6 kPa over RTU", |s| {
        (s["pressure_pa"]["spam"][0].as_f64().unwrap_or(0.0) - 6000.0).abs() < 500.0
    });
    let d = console.get("/api/diagnostics");
    assert!(d["rig"]["io_hz"].as_f64().unwrap() > 5.0, "{d}");
    drop(console);
    drop(plant);
    drop(socat);
}

/// A child process killed on drop, so that a failing test leaves nothing running.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Asserts that `doctor`'s output `out` has an `ok` line for the check `name`.
fn assert_doctor_ok(out: &str, name: &str) {
    assert!(
        out.lines().any(|l| l.starts_with(&format!("ok    {name}:"))),
        "{name}: {out}"
    );
}

fn doctor(rig: &Path, extra: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args([
            "doctor",
            "--backend",
            "modbus",
            "--yes",
            "--config",
            &format!("{ROOT}/config/hardware.toml"),
            "--config",
            rig.to_str().unwrap(),
        ])
        .args(extra)
        .current_dir(ROOT)
        .env("RUST_LOG", "off")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).to_string())
}

#[test]
fn doctor_checks_the_rig_zeroes_the_sensors_and_fails_fast_against_a_dead_address() {
    let _serial = serial();
    let dir = scratch("doctor");
    let (plant, port) = Plant::tcp(&dir);
    let video = test_video(&dir);
    let rig = overlay(
        &dir,
        &format!(
            "[rig.modbus]\naddress = \"127.0.0.1:{port}\"\n{STARVED_PEER}[rig.camera]\nsource = \"{}\"\n",
            video.display()
        ),
    );
    let offsets = dir.join("offsets.toml");
    let curves = dir.join("curves.json");
    let (ok, out) = doctor(
        &rig,
        &[
            "--write-offsets",
            offsets.to_str().unwrap(),
            "--identify-observer",
            curves.to_str().unwrap(),
        ],
    );
    assert!(ok, "{out}\n{}", plant.account());
    for name in [
        "link",
        "sensor backbone",
        "sensor spam3",
        "valves backbone",
        "valves spam1",
        "valves spam2",
        "valves spam3",
        "observer curves",
        "camera",
        "sensor offsets",
    ] {
        assert_doctor_ok(&out, name);
    }
    // The identification ran over Modbus against the plant: every chamber's curves are learned,
    // and they are the plant's (its first-order fill dp/dt = 6 u (60 kPa - p) and vent
    // 6 u p at full opening, not the simulator's). What is checked is the rates, not how many
    // bins they fill: a starved plant steps in coarse stretches that skip bins, but what it
    // learns where it lands must still be the plant's.
    eprintln!(
        "{}",
        out.lines()
            .find(|l| l.starts_with("ok    observer curves"))
            .unwrap_or_default()
    );
    let identified = softarm_server::control::observer::curves::ObserverCurves::read(&curves).unwrap();
    let config = softarm_server::config::load(&[format!("{ROOT}/config/hardware.toml").into(), rig.clone()]).unwrap();
    let model = softarm_hardware::model::RobotModel::new(&config.robot).unwrap();
    for (c, o) in softarm_hardware::rig::Chamber::ALL
        .iter()
        .zip(identified.observers(&config.control, model.max_pa()).unwrap())
    {
        let m = o.model(&config.control);
        let against = |rates: &[Option<f64>], plant: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
            rates
                .iter()
                .zip(&m.centre_pa)
                .filter_map(|(r, &p)| r.map(|r| (p, r / plant(p))))
                .collect()
        };
        for (curve, ratios) in [
            ("fill", against(&m.fill, &|p| 6.0 * (60_000.0 - p))),
            ("vent", against(&m.vent, &|p| 6.0 * p)),
        ] {
            let mut sorted: Vec<f64> = ratios.iter().map(|r| r.1).collect();
            sorted.sort_by(f64::total_cmp);
            let near = sorted.iter().filter(|r| (0.75..=1.25).contains(*r)).count();
            let span = ratios.first().zip(ratios.last()).map_or(0.0, |(a, b)| b.0 - a.0);
            assert!(
                sorted.len() >= 6
                    && span >= 8_000.0
                    && (0.9..=1.1).contains(&sorted[sorted.len() / 2])
                    && near * 5 >= sorted.len() * 4,
                "{}: the {curve} learned is not the plant's (bin centre Pa, learned / plant): {ratios:.2?}\n{out}",
                c.name()
            );
        }
    }
    // The plant's float32 volts carry no noise: a vented chamber reads the same at every sample,
    // so the repeat rule is off for every sensor (the air balance alone catches a frozen one),
    // and doctor says so.
    for c in ["backbone", "spam1", "spam2", "spam3"] {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("ok    sensor {c}: ")))
            .unwrap_or_else(|| panic!("sensor {c}: {out}"));
        assert!(line.contains("the repeat rule is off for it"), "{line}");
    }
    // The offsets file is an overlay the console loads, with each sensor's repeat rate.
    let text = std::fs::read_to_string(&offsets).unwrap();
    assert!(text.contains("[rig.sensors]") && text.contains("offset ="), "{text}");
    assert!(text.contains("[control]\nsensor_repeat_rate = ["), "{text}");
    let loaded = softarm_server::config::load(&[
        format!("{ROOT}/config/hardware.toml").into(),
        rig.clone(),
        offsets.clone(),
    ])
    .unwrap();
    let rates = loaded.control.sensor_repeat_rate.unwrap();
    assert!(rates.iter().all(|&r| r > 0.5), "noise-free sensors repeat: {rates:?}");
    let check = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args([
            "doctor",
            "--config",
            &format!("{ROOT}/config/hardware.toml"),
            "--config",
            rig.to_str().unwrap(),
            "--config",
            offsets.to_str().unwrap(),
        ])
        .current_dir(ROOT)
        .output()
        .unwrap();
    let printed = String::from_utf8_lossy(&check.stdout);
    assert!(printed.contains("ok    config"), "{printed}");
    drop(plant);

    // A dead address: every check is bounded, and the run fails fast.
    let t = Instant::now();
    let (ok, out) = doctor(&overlay(&dir, &tcp_rig(free_port())), &[]);
    assert!(!ok && out.contains("FAIL  link"), "{out}");
    assert!(t.elapsed() < Duration::from_secs(10), "took {:?}", t.elapsed());
}

mod restart;
mod sim_rig;

/// A short video the camera check can play (written with OpenCV, as a lab's file would be).
fn test_video(dir: &Path) -> PathBuf {
    use opencv::prelude::*;
    let path = dir.join("camera.avi");
    let fourcc = opencv::videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut w = opencv::videoio::VideoWriter::new(
        path.to_str().unwrap(),
        fourcc,
        30.0,
        opencv::core::Size::new(320, 240),
        true,
    )
    .unwrap();
    for i in 0..10 {
        let m = opencv::core::Mat::new_rows_cols_with_default(
            240,
            320,
            opencv::core::CV_8UC3,
            opencv::core::Scalar::all(f64::from(i * 20)),
        )
        .unwrap();
        w.write(&m).unwrap();
    }
    w.release().unwrap();
    path
}
