//! The console's controls beyond the click, over REST: named poses, and `POST /api/goto` to a tip or a bend
//! through the paper's IK, with the pressures it set; an unreachable target is a 422 that says
//! why and changes nothing; the lease and the roles hold for it as for any command.
#![allow(clippy::unwrap_used)]

mod support;

use serde_json::Value;
use support::{request, request_with, Console};

fn call(addr: &str, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
    let (status, text) = request(addr, method, path, Some("tok"), body);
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
    let console = Console::with_env(&["--no-record"], "tok", &[("SOFTARM_VIEWER_TOKEN", "view")]);
    let addr = console.addr.clone();
    ready(&addr);
    // The model's tip at a bend, and that bend's pressures through goto.
    let (status, bend) = call(&addr, "POST", "/api/goto", Some(r#"{"bend_rad": [0.6, 1.0]}"#));
    assert_eq!(status, 200, "{bend}");
    let spam: Vec<f64> = bend["spam_pa"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert!(spam.iter().filter(|p| **p > 100.0).count() >= 1 && spam.iter().any(|p| *p < 1.0), "two sPAMs pull, one is slack: {bend}");
    assert_eq!(setpoints_once(&addr, |sp| sp["spam"] == bend["spam_pa"])["spam"], bend["spam_pa"], "the answer is what was set");
    // The tip it reached, asked for as a tip: the same place.
    let tip = bend["tip_m"].clone();
    let (status, again) = call(&addr, "POST", "/api/goto", Some(&format!(r#"{{"tip_m": {tip}}}"#)));
    assert_eq!(status, 200, "{again}");
    let gap: f64 = (0..3).map(|k| (again["tip_m"][k].as_f64().unwrap() - tip[k].as_f64().unwrap()).powi(2)).sum::<f64>().sqrt();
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
        assert_eq!((status, answer["error"]["code"].as_str()), (422, Some(code)), "{body}: {answer}");
        assert!(!answer["error"]["message"].as_str().unwrap().is_empty());
    }
    assert_eq!(state(&addr)["setpoint_pa"], before, "a refused goto changes nothing");

    // A viewer may not; while someone holds the lease, nobody else may.
    assert_eq!(request(&addr, "POST", "/api/goto", Some("view"), Some(r#"{"bend_rad": [0.2, 0]}"#)).0, 403);
    let (_, lease) = call(&addr, "POST", "/api/control", Some(r#"{"client": "script"}"#));
    let id = lease["lease"].as_str().unwrap().to_string();
    assert_eq!(call(&addr, "POST", "/api/goto", Some(r#"{"bend_rad": [0.2, 0]}"#)).0, 409);
    let header = format!("X-Softarm-Lease: {id}");
    assert_eq!(request_with(&addr, "POST", "/api/goto", Some("tok"), &[&header], Some(r#"{"bend_rad": [0.2, 0]}"#)).0, 200);
}

/// Named poses: saved from the setpoints held now, listed, read, gone back to, removed, and kept
/// in `server.data_dir` across a restart; bad names and missing poses are clear errors.
#[test]
fn named_poses_are_saved_applied_and_survive_a_restart() {
    let dir = std::env::temp_dir().join(format!("softarm-poses-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("data.toml");
    std::fs::write(&config, format!("[server]\ndata_dir = \"{}\"\n", dir.join("data").display())).unwrap();
    let args = ["--no-record", "--config", config.to_str().unwrap()];
    let console = Console::with_args(&args, "tok");
    let addr = console.addr.clone();
    ready(&addr);
    assert_eq!(call(&addr, "PUT", "/api/setpoints", Some(r#"{"backbone_pa": 9000, "spam_pa": [12000, 0, 3000]}"#)).0, 200);
    let (status, saved) = call(&addr, "PUT", "/api/poses/look_at_table", Some("{}"));
    assert_eq!(status, 200, "{saved}");
    assert_eq!(saved["spam_pa"], serde_json::json!([12000.0, 0.0, 3000.0]));
    assert_eq!(call(&addr, "GET", "/api/poses/look_at_table", None).1["backbone_pa"], 9000.0);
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
    assert_eq!(call(&addr, "PUT", "/api/setpoints", Some(r#"{"backbone_pa": 10000, "spam_pa": [0, 0, 0]}"#)).0, 200);
    let (status, went) = call(&addr, "POST", "/api/poses/look_at_table/apply", None);
    assert_eq!(status, 200, "{went}");
    let sp = setpoints_once(&addr, |sp| sp["backbone"] == 9000.0);
    assert_eq!((sp["backbone"].as_f64(), sp["spam"].clone()), (Some(9000.0), serde_json::json!([12000.0, 0.0, 3000.0])));
    assert_eq!(call(&addr, "PUT", "/api/poses/second", Some("{}")).0, 200);
    drop(console);

    // A restart finds both; removing one leaves the other.
    let console = Console::with_args(&args, "tok");
    let addr = console.addr.clone();
    let names: Vec<String> = call(&addr, "GET", "/api/poses", None).1.as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap().to_string()).collect();
    assert_eq!(names, ["look_at_table", "second"]);
    assert_eq!(call(&addr, "DELETE", "/api/poses/second", None).0, 200);
    assert_eq!(call(&addr, "GET", "/api/poses", None).1.as_array().unwrap().len(), 1);
    drop(console);
    let _ = std::fs::remove_dir_all(&dir);
}
