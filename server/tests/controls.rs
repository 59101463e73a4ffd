//! The console's controls beyond the click, over REST: named poses, and `POST /api/goto` to a tip or a bend
//! through the paper's IK, with the pressures it set; an unreachable target is a 422 that says
//! why and changes nothing; the lease and the roles hold for it as for any command.
#![allow(clippy::unwrap_used)]

mod support;

use serde_json::Value;
use support::{request, request_with, Console};

fn call(addr: &str, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
    let (status, text) = request(addr, method, path, Some("tok-0123456789ab"), body);
    (status, serde_json::from_str(text.trim()).unwrap_or(Value::Null))
}

fn state(addr: &str) -> Value {
    call(addr, "GET", "/api/state", None).1
}

/// The setpoints once the loop shows them (it publishes a cycle after a command).
fn setpoints_once(addr: &str, done: impl Fn(&Value) -> bool) -> Value {
    for _ in 0..100 {
        let sp = state(addr)["setpoint_pa"].clone();
        if done(&sp) {
            return sp;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    state(addr)["setpoint_pa"].clone()
}

/// Waits for the start-up calibration to end (it holds the sPAM setpoints while it runs).
fn ready(addr: &str) {
    for _ in 0..600 {
        let s = state(addr);
        if s["servo"]["jacobian_px_per_pa"].is_array() && s["servo"]["calibrating"] != true {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    panic!("the start-up calibration did not end");
}

#[test]
fn goto_sets_the_iks_pressures_and_refuses_what_it_cannot_reach() {
    let console = Console::with_env(
        &["--no-record"],
        "tok-0123456789ab",
        &[("SOFTARM_VIEWER_TOKEN", "view-0123456789a")],
    );
    let addr = console.addr.clone();
    ready(&addr);
    // The model's tip at a bend, and that bend's pressures through goto.
    let (status, bend) = call(&addr, "POST", "/api/goto", Some(r#"{"bend_rad": [0.6, 1.0]}"#));
    assert_eq!(status, 200, "{bend}");
    let spam: Vec<f64> = bend["spam_pa"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        spam.iter().filter(|p| **p > 100.0).count() >= 1 && spam.iter().any(|p| *p < 1.0),
        "two sPAMs pull, one is slack: {bend}"
    );
    assert_eq!(
        setpoints_once(&addr, |sp| sp["spam"] == bend["spam_pa"])["spam"],
        bend["spam_pa"],
        "the answer is what was set"
    );
    // The tip it reached, asked for as a tip: the same place.
    let tip = bend["tip_m"].clone();
    let (status, again) = call(&addr, "POST", "/api/goto", Some(&format!(r#"{{"tip_m": {tip}}}"#)));
    assert_eq!(status, 200, "{again}");
    let gap: f64 = (0..3)
        .map(|k| (again["tip_m"][k].as_f64().unwrap() - tip[k].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(gap < 1e-3, "{again} against {tip}");

    // Unreachable or malformed: a 422 that says why, and the setpoints stay.
    let before = setpoints_once(&addr, |sp| sp["spam"] == again["spam_pa"]);
    for (body, code) in [
        (r#"{"tip_m": [0.3, 0.0, 0.05]}"#, "unreachable"),
        (r#"{"bend_rad": [3.0, 0.0]}"#, "unreachable"),
        (r#"{"tip_m": [0, 0, 5]}"#, "out_of_range"),
        (r#"{"bend_rad": [-1, 0]}"#, "out_of_range"),
        (r#"{}"#, "invalid_body"),
        (r#"{"tip_m": [0, 0, 0.4], "bend_rad": [0.1, 0]}"#, "invalid_body"),
    ] {
        let (status, answer) = call(&addr, "POST", "/api/goto", Some(body));
        assert_eq!(
            (status, answer["error"]["code"].as_str()),
            (422, Some(code)),
            "{body}: {answer}"
        );
        assert!(!answer["error"]["message"].as_str().unwrap().is_empty());
    }
    assert_eq!(state(&addr)["setpoint_pa"], before, "a refused goto changes nothing");

    // A viewer may not; while someone holds the lease, nobody else may.
    assert_eq!(
        request(
            &addr,
            "POST",
            "/api/goto",
            Some("view-0123456789a"),
            Some(r#"{"bend_rad": [0.2, 0]}"#)
        )
        .0,
        403
    );
    let (_, lease) = call(&addr, "POST", "/api/control", Some(r#"{"client": "script"}"#));
    let id = lease["lease"].as_str().unwrap().to_string();
    assert_eq!(
        call(&addr, "POST", "/api/goto", Some(r#"{"bend_rad": [0.2, 0]}"#)).0,
        409
    );
    let header = format!("X-Softarm-Lease: {id}");
    assert_eq!(
        request_with(
            &addr,
            "POST",
            "/api/goto",
            Some("tok-0123456789ab"),
            &[&header],
            Some(r#"{"bend_rad": [0.2, 0]}"#)
        )
        .0,
        200
    );
}

/// Named poses: saved from the setpoints held now, listed, read, gone back to, removed, and kept
/// in `server.data_dir` across a restart; bad names and missing poses are clear errors.
#[test]
fn named_poses_are_saved_applied_and_survive_a_restart() {
    let dir = std::env::temp_dir().join(format!("softarm-poses-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("data.toml");
    std::fs::write(
        &config,
        format!("[server]\ndata_dir = \"{}\"\n", dir.join("data").display()),
    )
    .unwrap();
    let args = ["--no-record", "--config", config.to_str().unwrap()];
    let console = Console::with_args(&args, "tok-0123456789ab");
    let addr = console.addr.clone();
    ready(&addr);
    assert_eq!(
        call(
            &addr,
            "PUT",
            "/api/setpoints",
            Some(r#"{"backbone_pa": 9000, "spam_pa": [12000, 0, 3000]}"#)
        )
        .0,
        200
    );
    let (status, saved) = call(&addr, "PUT", "/api/poses/look_at_table", Some("{}"));
    assert_eq!(status, 200, "{saved}");
    assert_eq!(saved["spam_pa"], serde_json::json!([12000.0, 0.0, 3000.0]));
    assert_eq!(
        call(&addr, "GET", "/api/poses/look_at_table", None).1["backbone_pa"],
        9000.0
    );
    for (method, path, body, want) in [
        ("PUT", "/api/poses/bad%20name", Some("{}"), 422),
        ("PUT", "/api/poses/.hidden", Some("{}"), 422),
        ("PUT", "/api/poses/extra", Some(r#"{"x": 1}"#), 422),
        ("GET", "/api/poses/nothing", None, 404),
        ("POST", "/api/poses/nothing/apply", None, 404),
        ("DELETE", "/api/poses/nothing", None, 404),
    ] {
        let (status, answer) = call(&addr, method, path, body);
        assert_eq!(status, want, "{method} {path}: {answer}");
    }
    // Elsewhere, then back by name.
    assert_eq!(
        call(
            &addr,
            "PUT",
            "/api/setpoints",
            Some(r#"{"backbone_pa": 10000, "spam_pa": [0, 0, 0]}"#)
        )
        .0,
        200
    );
    let (status, went) = call(&addr, "POST", "/api/poses/look_at_table/apply", None);
    assert_eq!(status, 200, "{went}");
    let sp = setpoints_once(&addr, |sp| sp["backbone"] == 9000.0);
    assert_eq!(
        (sp["backbone"].as_f64(), sp["spam"].clone()),
        (Some(9000.0), serde_json::json!([12000.0, 0.0, 3000.0]))
    );
    assert_eq!(call(&addr, "PUT", "/api/poses/second", Some("{}")).0, 200);
    drop(console);

    // A restart finds both; removing one leaves the other.
    let console = Console::with_args(&args, "tok-0123456789ab");
    let addr = console.addr.clone();
    let names: Vec<String> = call(&addr, "GET", "/api/poses", None)
        .1
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, ["look_at_table", "second"]);
    assert_eq!(call(&addr, "DELETE", "/api/poses/second", None).0, 200);
    assert_eq!(call(&addr, "GET", "/api/poses", None).1.as_array().unwrap().len(), 1);
    drop(console);

    // A poses.json that does not parse is moved aside under its own name, never overwritten:
    // the console starts with none, and a save then writes a new file beside it.
    let poses = dir.join("data").join("poses.json");
    std::fs::write(&poses, "{ torn").unwrap();
    let console = Console::with_args(&args, "tok-0123456789ab");
    let addr = console.addr.clone();
    ready(&addr);
    assert_eq!(call(&addr, "GET", "/api/poses", None).1, serde_json::json!([]));
    let aside: Vec<std::path::PathBuf> = std::fs::read_dir(dir.join("data"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("poses.json.unreadable-"))
        })
        .collect();
    assert_eq!(aside.len(), 1, "{aside:?}");
    assert_eq!(std::fs::read_to_string(&aside[0]).unwrap(), "{ torn");
    assert_eq!(call(&addr, "PUT", "/api/poses/third", Some("{}")).0, 200);
    assert_eq!(std::fs::read_to_string(&aside[0]).unwrap(), "{ torn");
    drop(console);
    // doctor says so: the pose saved since, and the file moved aside.
    let doctor = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_softarm"))
            .arg("doctor")
            .args(args)
            .current_dir(support::ROOT)
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let config_args = &args[1..];
    let said = doctor(config_args);
    let line = said
        .lines()
        .find(|l| l.contains(" poses:"))
        .unwrap_or_else(|| panic!("{said}"));
    let name = aside[0].file_name().unwrap().to_str().unwrap();
    assert!(
        line.starts_with("ok    poses: 1 saved") && line.contains(name),
        "{line}"
    );
    // A torn poses.json fails the check, and names it.
    std::fs::write(&poses, "{ torn again").unwrap();
    let said = doctor(config_args);
    let line = said
        .lines()
        .find(|l| l.contains(" poses:"))
        .unwrap_or_else(|| panic!("{said}"));
    assert!(
        line.starts_with("FAIL  poses:") && line.contains("does not parse"),
        "{line}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The pixel of the simulated scene's object `name`.
fn pixel(addr: &str, name: &str) -> [f64; 2] {
    let objects = call(addr, "GET", "/api/sim/objects", None).1;
    let o = objects
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["name"] == name)
        .unwrap_or_else(|| panic!("{objects}"));
    [o["pixel"][0].as_f64().unwrap(), o["pixel"][1].as_f64().unwrap()]
}

#[test]
fn jog_steers_the_view_at_the_live_speed_and_holds_when_released() {
    let dir = std::env::temp_dir().join(format!("softarm-jog-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    let data_s = data.to_str().unwrap();
    let console = Console::with_env(
        &["--no-record"],
        "tok-0123456789ab",
        &[("SOFTARM_VIEWER_TOKEN", "view-0123456789a"), ("XDG_DATA_HOME", data_s)],
    );
    let addr = console.addr.clone();
    ready(&addr);

    // Live settings: the jog speed and a gain change at once; bad ones are refused by name.
    let (status, settings) = call(&addr, "GET", "/api/settings", None);
    assert_eq!(
        (status, settings["servo"]["gain_at_zero"].as_f64()),
        (200, Some(1.0)),
        "{settings}"
    );
    let (status, settings) = call(
        &addr,
        "PATCH",
        "/api/settings",
        Some(r#"{"console": {"jog_px_s": 60}, "servo": {"gain_at_zero": 0.9}}"#),
    );
    assert_eq!(
        (status, settings["console"]["jog_px_s"].as_f64()),
        (200, Some(60.0)),
        "{settings}"
    );
    for (body, code, named) in [
        (
            r#"{"servo": {"gain_at_zer": 1}}"#,
            "invalid_setting",
            "servo.gain_at_zer",
        ),
        (
            r#"{"servo": {"max_step_pa": -5}}"#,
            "invalid_setting",
            "servo.max_step_pa",
        ),
        // A wait no arm needs (it once panicked the servo thread at the next calibration).
        (
            r#"{"servo": {"calibration_settle_s": 1e19}}"#,
            "invalid_setting",
            "servo.calibration_settle_s",
        ),
        (
            r#"{"robot": {"backbone": {"max_pressure_pa": 50000}}}"#,
            "not_live",
            "robot",
        ),
        (r#"{"control": {"pressure_margin_pa": 1}}"#, "not_live", "control"),
    ] {
        let (status, answer) = call(&addr, "PATCH", "/api/settings", Some(body));
        assert_eq!(
            (status, answer["error"]["code"].as_str()),
            (422, Some(code)),
            "{body}: {answer}"
        );
        assert!(answer["error"]["message"].as_str().unwrap().contains(named), "{answer}");
    }
    assert_eq!(
        call(&addr, "GET", "/api/settings", None).1,
        settings,
        "a refused patch changes nothing"
    );
    assert_eq!(
        request(
            &addr,
            "PATCH",
            "/api/settings",
            Some("view-0123456789a"),
            Some(r#"{"servo": {"gain_at_zero": 0.5}}"#)
        )
        .0,
        403
    );
    let (status, saved) = call(&addr, "POST", "/api/settings/save", None);
    assert_eq!(status, 200, "{saved}");
    let text = std::fs::read_to_string(saved["path"].as_str().unwrap()).unwrap();
    assert!(
        text.contains("jog_px_s = 60") && text.contains("gain_at_zero = 0.9") && !text.contains("lead_pa"),
        "{text}"
    );

    // Jog right for 1.5 s, renewing the command as a held key does: the scene slides left.
    for (body, code) in [
        (r#"{"direction": [2, 0]}"#, 422),
        (r#"{"direction": [1, 0], "for_s": 5}"#, 422),
        (r#"{"direction": [1]}"#, 422),
    ] {
        assert_eq!(call(&addr, "POST", "/api/jog", Some(body)).0, code, "{body}");
    }
    assert_eq!(
        request(
            &addr,
            "POST",
            "/api/jog",
            Some("view-0123456789a"),
            Some(r#"{"direction": [1, 0]}"#)
        )
        .0,
        403
    );
    // The object nearest the image's centre, to watch.
    let objects = call(&addr, "GET", "/api/sim/objects", None).1;
    let seen = objects
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["pixel"].is_array() && o["kind"] != "gripper")
        .min_by(|a, b| {
            let off =
                |o: &&Value| (o["pixel"][0].as_f64().unwrap() - 320.0).hypot(o["pixel"][1].as_f64().unwrap() - 240.0);
            off(a).total_cmp(&off(b))
        });
    let name = seen.unwrap_or_else(|| panic!("nothing in view: {objects}"))["name"]
        .as_str()
        .unwrap()
        .to_string();
    let before = pixel(&addr, &name);
    let start = std::time::Instant::now();
    let mut jogging_seen = false;
    while start.elapsed() < std::time::Duration::from_millis(1500) {
        let (status, answer) = call(&addr, "POST", "/api/jog", Some(r#"{"direction": [1, 0]}"#));
        assert_eq!(
            (status, answer["velocity_px_s"][0].as_f64()),
            (202, Some(60.0)),
            "{answer}"
        );
        jogging_seen |= state(&addr)["servo"]["jogging"] == true;
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert!(jogging_seen, "the state says the jog is on");
    // Released: the jog ends on the next frame (a step already in flight may still land), and
    // from then on the setpoints, and the pose, hold.
    assert_eq!(call(&addr, "POST", "/api/jog", Some(r#"{"direction": [0, 0]}"#)).0, 202);
    let released_by = std::time::Instant::now() + std::time::Duration::from_secs(2);
    while state(&addr)["servo"]["jogging"] == true {
        assert!(
            std::time::Instant::now() < released_by,
            "the jog did not end within 2 s of its release"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let held = setpoints_once(&addr, |_| true);
    std::thread::sleep(std::time::Duration::from_millis(1500));
    assert_eq!(state(&addr)["setpoint_pa"], held, "released: the setpoints hold");
    assert_eq!(state(&addr)["servo"]["jogging"], false);
    let after = pixel(&addr, &name);
    let moved = [after[0] - before[0], after[1] - before[1]];
    eprintln!("jog: {name} moved {moved:.1?} px for 90 px asked");
    // 1.5 s at 60 px/s: 90 px through the calibrated J, open loop on a body that is not linear.
    assert!(
        moved[0] < -40.0 && moved[0] > -160.0 && moved[1].abs() < 0.6 * moved[0].abs(),
        "{name} moved {moved:?} px for a jog to the right"
    );

    // The e-stop ends a jog and refuses new ones until reset.
    assert_eq!(call(&addr, "POST", "/api/estop", None).0, 200);
    let (status, answer) = call(&addr, "POST", "/api/jog", Some(r#"{"direction": [0, 1]}"#));
    assert_eq!(
        (status, answer["error"]["code"].as_str()),
        (409, Some("halted")),
        "{answer}"
    );
    drop(console);
    let _ = std::fs::remove_dir_all(&dir);
}
