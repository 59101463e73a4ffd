//! The console over Modbus and MJPEG against `softarm sim rig`: calibration and a servo move.

use super::*;

/// The vacuum switch that config/hardware.toml leaves commented out, as `[rig.gripper]` TOML.
const VACUUM_SENSOR: &str = "[rig.gripper]\nvacuum_sensor = { table = \"input\", address = 8, type = \"f32\", scale = 25.0, offset = -125.0 }\n";

/// `softarm sim rig` on free loopback ports, with the map of config/hardware.toml and `extra`
/// over it; returns the child, the Modbus and camera addresses.
fn sim_rig(dir: &Path, extra: &str) -> (Killed, String, String) {
    let extra_path = dir.join("sim-rig.toml");
    std::fs::write(&extra_path, extra).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["sim", "rig", "--modbus", "127.0.0.1:0", "--camera-http", "127.0.0.1:0"])
        .args([
            "--config",
            &format!("{ROOT}/config/hardware.toml"),
            "--config",
            extra_path.to_str().unwrap(),
        ])
        .current_dir(ROOT)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        // Its log (what the simulated world did: a seal, a buckled backbone), for a failure's
        // message.
        .stderr(std::fs::File::create(dir.join("sim-rig.log")).unwrap())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    // "softarm sim rig: modbus tcp 127.0.0.1:P, camera http://127.0.0.1:Q/video.mjpg"
    let modbus = line
        .split("modbus tcp ")
        .nth(1)
        .and_then(|r| r.split(',').next())
        .unwrap_or_else(|| panic!("{line}"))
        .to_string();
    let camera = line.split("camera ").nth(1).unwrap().trim().to_string();
    (Killed(child), modbus, camera)
}

#[test]
fn the_console_over_modbus_and_mjpeg_calibrates_and_servoes_against_the_sim_rig() {
    let _serial = serial();
    let dir = scratch("simrig");
    // Both ends have the vacuum switch, so that the script knows when the cup seals (its
    // approach without one trusts the closest it got, and the camera judges the result).
    let (rig_child, modbus, camera) = sim_rig(&dir, VACUUM_SENSOR);
    // The sim rig is the default robot: its sPAMs take 25 kPa (hardware.toml keeps the real one to 20).
    let rig = overlay(&dir, &format!("[server]\ninflate_backbone_at_start = true\n[servo]\ncalibrate_at_start = true\n[robot.spam]\nmax_pressure_pa = 25000.0\n[rig.modbus]\naddress = \"{modbus}\"\n[rig.camera]\nsource = \"{camera}\"\n{VACUUM_SENSOR}"));
    let console = Console::start(&rig);
    // Frames arrive over HTTP; the start-up calibration runs over Modbus.
    let s = console.wait(60.0, "the start-up calibration", |s| {
        s["servo"]["jacobian_px_per_pa"].is_array() && s["servo"]["calibrating"] != true
    });
    assert!(!has_fault(&s, "camera"), "{s}");
    let features = console.get("/api/features");
    let feature = features
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["label"] == "red")
        .or_else(|| features.as_array().unwrap().first())
        .unwrap_or_else(|| panic!("no features: {features}"))
        .clone();
    let (u, v) = (feature["u"].as_f64().unwrap(), feature["v"].as_f64().unwrap());
    let (status, answer) = console.send("POST", "/api/target?wait_s=20", &format!(r#"{{"u": {u}, "v": {v}}}"#));
    assert_eq!(status, 200, "{answer}");
    assert_eq!(answer["outcome"], "settled", "{answer}");
    let e = &answer["error_px"];
    assert!(e[0].as_f64().unwrap().hypot(e[1].as_f64().unwrap()) < 10.0, "{answer}");
    let (status, _) = console.send("DELETE", "/api/target", "");
    assert_eq!(status, 200);

    // Pick and place on a backend without /api/sim/objects: the script judges from the camera,
    // and the sim rig's own ground truth agrees.
    let run = Command::new(format!("{ROOT}/.venv/bin/python"))
        .args([
            format!("{ROOT}/examples/pick_and_place.py"),
            "--url".into(),
            format!("http://{}", console.addr),
        ])
        .env("SOFTARM_TOKEN", TOKEN)
        .output()
        .unwrap();
    let out = format!(
        "{}{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        run.status.success(),
        "{out}\nthe sim rig's log:\n{}",
        std::fs::read_to_string(dir.join("sim-rig.log")).unwrap_or_default()
    );
    assert!(
        out.contains("the camera judges the result") && out.contains("in the image"),
        "{out}"
    );
    assert!(
        out.contains("sealed at backbone"),
        "the vacuum switch did not report the seal: {out}"
    );
    let truth_url = camera.replace("/video.mjpg", "/objects");
    let host = truth_url
        .trim_start_matches("http://")
        .split('/')
        .next()
        .unwrap()
        .to_string();
    let (status, body) = request(&host, "GET", "/objects", None, None);
    assert_eq!(status, 200);
    let objects: Value = serde_json::from_str(body.trim()).unwrap();
    let find =
        |kind: &str| objects.as_array().unwrap().iter().find(|o| o["kind"] == kind).unwrap()["position_m"].clone();
    let (b, m) = (find("box"), find("marker"));
    let off = (b[0].as_f64().unwrap() - m[0].as_f64().unwrap()).hypot(b[1].as_f64().unwrap() - m[1].as_f64().unwrap());
    assert!(off < 0.04, "the box is {off:.3} m from the mat: {objects}\n{out}");
    drop(console);
    drop(rig_child);
}

/// `softarm doctor` against `softarm sim rig` with config/hardware.toml's map moved to loopback,
/// as a new user tries it: every check passes. The valve checks fill each film tube to
/// `control.fill_check_from_pa` first, since a vented film unfolds before its pressure rises
/// (half-open inlets for 1 s from vented raised these chambers by 54-570 Pa).
#[test]
fn doctor_passes_every_check_against_the_sim_rig() {
    let _serial = serial();
    let dir = scratch("simrig-doctor");
    // The camera at 10 fps on both sides: doctor holds it to half its configured rate over 2 s
    // of real time, and this test shares two cores with the rest of the suite (at 30 fps, beside
    // two busy loops, the sim rig's render and encode made 13).
    let (rig_child, modbus, camera) = sim_rig(&dir, "[sim.camera]\nfps = 10.0\n");
    let rig = overlay(
        &dir,
        &format!("[rig.modbus]\naddress = \"{modbus}\"\n[rig.camera]\nsource = \"{camera}\"\nfps = 10.0\n"),
    );
    let (ok, out) = doctor(&rig, &[]);
    assert!(ok, "{out}");
    for c in ["backbone", "spam1", "spam2", "spam3"] {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("ok    valves {c}: filled to ")))
            .unwrap_or_else(|| panic!("valves {c}: {out}"));
        eprintln!("{line}");
    }
    for name in [
        "link",
        "sensor backbone",
        "sensor spam1",
        "sensor spam2",
        "sensor spam3",
        "camera",
    ] {
        assert_doctor_ok(&out, name);
    }
    // The sim rig's MPX5100s behind 12-bit converters are noisy at rest: doctor measures each
    // one's noise in converter steps and the run of repeats that means frozen.
    for c in ["backbone", "spam1", "spam2", "spam3"] {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("ok    sensor {c}: ")))
            .unwrap_or_else(|| panic!("sensor {c}: {out}"));
        assert!(
            line.contains(" codes of ") && line.contains(" in a row mean frozen"),
            "{line}"
        );
    }
    assert!(!out.lines().any(|l| l.starts_with("FAIL")), "{out}");
    drop(rig_child);
}
