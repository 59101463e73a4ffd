//! The tracker, end to end: the simulator's EM tracker (`GET /api/sim/tracker`) and an external
//! one (`POST /api/tracker`) are recorded as `tracker/tip`; a session that holds the arm at a
//! set of poses identifies the robot from its recording (`softarm model identify
//! --from-recording`), as a lab would with a real tracker.
#![allow(clippy::unwrap_used)]

mod support;

use serde_json::Value;
use std::process::Command;
use support::{request, Console};

fn json(addr: &str, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
    let (status, text) = request(addr, method, path, Some("tok-0123456789ab"), body);
    (status, serde_json::from_str(text.trim()).unwrap_or(Value::Null))
}

#[test]
fn a_held_session_with_the_tracker_identifies_the_robot_from_its_recording() {
    let dir = std::env::temp_dir().join(format!("softarm-tracker-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut console = Console::with_args(&["--record", dir.to_str().unwrap()], "tok-0123456789ab");
    let addr = console.addr.clone();

    // The simulator's tracker: near the model's tip, noisy, on the control clock.
    let (status, t) = json(&addr, "GET", "/api/sim/tracker", None);
    assert_eq!(status, 200, "{t}");
    let p: Vec<f64> = t["position_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(p.len(), 3);
    assert!(p[2] > 0.3 && p[2] < 0.5 && t["time_s"].as_f64().unwrap() >= 0.0, "{t}");
    // An external tracker: three finite coordinates within reach, or a 422 that changes nothing.
    let (status, echo) = json(
        &addr,
        "POST",
        "/api/tracker",
        Some(r#"{"position_m": [0.01, 0.02, 0.41]}"#),
    );
    assert_eq!(status, 200, "{echo}");
    assert_eq!(echo["position_m"], serde_json::json!([0.01, 0.02, 0.41]));
    for bad in [
        r#"{"position_m": [0, 0]}"#,
        r#"{"position_m": [0, 0, 99]}"#,
        r#"{"position_m": [0, 0, 0.4], "x": 1}"#,
        r#"{"position_m": "here"}"#,
    ] {
        let (status, body) = request(&addr, "POST", "/api/tracker", Some("tok-0123456789ab"), Some(bad));
        assert_eq!(status, 422, "{bad}: {body}");
    }

    // Hold the arm at a set of poses, as Fig. 10's experiment did, while the tracker records.
    let poses = [
        [0, 0, 0],
        [8000, 0, 0],
        [0, 8000, 0],
        [0, 0, 8000],
        [14000, 4000, 0],
        [0, 14000, 4000],
        [4000, 0, 14000],
        [10000, 10000, 0],
        [0, 10000, 10000],
        [10000, 0, 10000],
        [20000, 2000, 2000],
        [2000, 20000, 2000],
        [2000, 2000, 20000],
    ];
    for p in poses {
        let (status, _) = json(
            &addr,
            "PUT",
            "/api/setpoints",
            Some(&format!(r#"{{"spam_pa": [{}, {}, {}]}}"#, p[0], p[1], p[2])),
        );
        assert_eq!(status, 200);
        std::thread::sleep(std::time::Duration::from_millis(3500));
    }
    assert!(console.stop("-INT").success());
    let files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");

    let out = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["model", "identify", "--json", "--from-recording"])
        .arg(&files[0])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let fit: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rests = fit["source"]["rests"].as_u64().unwrap();
    assert!(
        rests >= poses.len() as u64 - 2 && rests <= poses.len() as u64 + 2,
        "one sample per held pose: {fit}"
    );
    assert!(fit["samples"].as_u64().unwrap() >= 10, "{fit}");
    assert!(
        (fit["backbone_pa"].as_f64().unwrap() - 10_000.0).abs() < 1000.0,
        "{fit}"
    );
    assert!(
        fit["mean_error_m"].as_f64().unwrap() < 0.02,
        "the fit explains the tracked tips: {fit}"
    );

    // A file without a tracker, and one that is not a recording, are one-line errors.
    let junk = dir.join("junk.rrd");
    std::fs::write(&junk, b"not a recording").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["model", "identify", "--from-recording"])
        .arg(&junk)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("junk.rrd") && err.trim().lines().count() == 1, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
