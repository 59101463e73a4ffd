//! `softarm serve` end to end: it binds, prints its URL, answers /api/health and the page, and
//! stops cleanly on SIGTERM.
#![allow(clippy::unwrap_used)]

#[path = "../support/mod.rs"]
mod support;

use std::process::Command;
use support::{request, Console};

/// `rerun` from the venv (rerun-sdk, the same minor version as the crate).
const RERUN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/rerun");

/// `rerun rrd verify FILE`: Ok or the verifier's words.
fn verify(file: &std::path::Path) -> Result<(), String> {
    assert!(
        std::path::Path::new(RERUN).exists(),
        "the verifier is missing: run scripts/setup.sh"
    );
    let out = Command::new(RERUN)
        .args(["rrd", "verify"])
        .arg(file)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap();
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// The one recording in `dir`.
fn only_recording(dir: &std::path::Path) -> std::path::PathBuf {
    let files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

#[test]
fn serves_health_and_the_page_then_stops_on_sigterm() {
    // Recording, so that the SIGTERM's file can be checked too.
    let dir = std::env::temp_dir().join(format!("softarm-sigterm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut console = Console::with_args(&["--record", dir.to_str().unwrap()], "test-token-01234");
    // "softarm console (sim backend): http://127.0.0.1:PORT/#login=CODE": a one-time code,
    // never the token.
    assert!(
        console.url_line.contains("/#login=") && !console.url_line.contains("test-token"),
        "{}",
        console.url_line
    );
    let addr = console.addr.clone();

    let (status, body) = request(&addr, "GET", "/api/health", None, None);
    assert_eq!(status, 200);
    let health: serde_json::Value = serde_json::from_str(body.trim()).unwrap_or_else(|e| panic!("{e}: {body}"));
    assert_eq!(health["status"], "ok");
    assert_eq!(health["backend"], "sim");
    assert_eq!(health["version"], env!("CARGO_PKG_VERSION"));

    let (status, body) = request(&addr, "GET", "/", None, None);
    assert_eq!(status, 200);
    assert!(body.contains("softarm"));
    // The OpenAPI description covers every route of the contract.
    let (status, body) = request(&addr, "GET", "/api/openapi.json", Some("test-token-01234"), None);
    assert_eq!(status, 200, "{body}");
    let doc: serde_json::Value = serde_json::from_str(body.trim()).unwrap();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."), "{}", doc["openapi"]);
    for (path, method) in [
        ("/api/health", "get"),
        ("/api/state", "get"),
        ("/api/setpoints", "put"),
        ("/api/target", "post"),
        ("/api/target", "delete"),
        ("/api/calibrate", "post"),
        ("/api/gripper", "put"),
        ("/api/estop", "post"),
        ("/api/reset", "post"),
        ("/api/camera.jpg", "get"),
        ("/api/features", "get"),
        ("/api/diagnostics", "get"),
        ("/api/sim/objects", "get"),
        ("/api/sim/faults", "post"),
        ("/api/sim/faults", "delete"),
        ("/api/sim/truth", "get"),
        ("/api/control", "get"),
        ("/api/control", "post"),
        ("/api/control", "delete"),
    ] {
        assert!(
            doc["paths"][path][method].is_object(),
            "{method} {path} missing from the OpenAPI description"
        );
    }
    assert!(doc["components"]["securitySchemes"]["bearer"].is_object());
    // No operation answers a bare JSON value: each success's JSON body names its type.
    let mut untyped = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            for (status, response) in op["responses"].as_object().unwrap() {
                let schema = &response["content"]["application/json"]["schema"];
                let typed = ["$ref", "type", "items", "oneOf", "allOf"]
                    .iter()
                    .any(|k| !schema[k].is_null());
                if status.starts_with('2') && !schema.is_null() && !typed {
                    untyped.push(format!("{method} {path} {status}: {schema}"));
                }
            }
        }
    }
    assert!(untyped.is_empty(), "untyped responses: {untyped:?}");
    // Every protected route refuses a request without the token, and one with a wrong token.
    for (path, method) in [
        ("/api/state", "GET"),
        ("/api/setpoints", "PUT"),
        ("/api/target", "POST"),
        ("/api/target", "DELETE"),
        ("/api/calibrate", "POST"),
        ("/api/gripper", "PUT"),
        ("/api/estop", "POST"),
        ("/api/reset", "POST"),
        ("/api/camera.jpg", "GET"),
        ("/api/features", "GET"),
        ("/api/diagnostics", "GET"),
        ("/api/openapi.json", "GET"),
        ("/api/sim/objects", "GET"),
        ("/api/sim/faults", "POST"),
        ("/api/sim/faults", "DELETE"),
        ("/api/control", "GET"),
        ("/api/control", "POST"),
        ("/api/control", "DELETE"),
    ] {
        for token in [None, Some("wrong")] {
            let (status, text) = request(&addr, method, path, token, Some("{}"));
            assert_eq!(status, 401, "{method} {path} with {token:?}: {text}");
            assert!(text.contains("\"code\":\"unauthorized\""), "{method} {path}: {text}");
        }
    }
    let (status, body) = request(&addr, "GET", "/api/nothing", Some("test-token-01234"), None);
    assert_eq!(status, 404);
    assert!(body.contains("\"code\":\"not_found\""), "{body}");

    // The recorder reports what it wrote.
    let (_, body) = request(&addr, "GET", "/api/diagnostics", Some("test-token-01234"), None);
    let d: serde_json::Value = serde_json::from_str(body.trim()).unwrap();
    for key in ["samples", "dropped", "bytes", "flushes"] {
        assert!(d["recorder"][key].is_u64(), "recorder.{key}: {d}");
    }
    // And what its flushes to disk take, us.
    assert!(d["recorder"]["flush_us"]["p99"].is_f64(), "recorder.flush_us: {d}");

    let status = console.stop("-TERM");
    assert!(status.success(), "exit {status:?}");
    // SIGTERM leaves a complete recording.
    verify(&only_recording(&dir)).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

/// Rows of `entity`'s chunks in a recording, from `rerun rrd print -v` (which reads a file
/// cut short by a crash up to where it ends).
fn rows_of(file: &std::path::Path, entity: &str) -> u64 {
    let out = Command::new(RERUN)
        .args(["rrd", "print", "-v"])
        .arg(file)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .filter(|l| l.contains(&format!(" - {entity} - ")))
        .filter_map(|l| l.split(" with ").nth(1)?.split(' ').next()?.parse::<u64>().ok())
        .sum()
}

/// kill -9 mid-run: the file left behind reads back, and holds the loop's samples up to at
/// most 1 s before the kill (the recorder flushes every 0.5 s). (That the next start is
/// vented is the Modbus test's: the rig is what outlives the console.)
#[test]
fn after_kill_9_the_recording_holds_all_but_the_last_second() {
    let dir = std::env::temp_dir().join(format!("softarm-kill9-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut console = start(&dir);
    let addr = console.addr.clone();
    wait_for_state(&addr);
    request(
        &addr,
        "PUT",
        "/api/setpoints",
        Some("tok-0123456789ab"),
        Some(r#"{"spam_pa":[8000,0,0]}"#),
    );
    std::thread::sleep(std::time::Duration::from_millis(3000));
    // The loop's cycle count just before the kill: every one of them was queued for the file.
    let (_, body) = request(&addr, "GET", "/api/diagnostics", Some("tok-0123456789ab"), None);
    let d: serde_json::Value = serde_json::from_str(body.trim()).unwrap();
    let cycles = d["loop"]["cycles"].as_u64().unwrap();
    let rate = d["loop"]["rate_hz"].as_f64().unwrap();
    let _ = console.stop("-KILL");
    let file = only_recording(&dir);
    let rows = rows_of(&file, "/pressure/measured/backbone");
    let lost_s = cycles.saturating_sub(rows) as f64 / rate;
    assert!(
        lost_s <= 1.0,
        "the file holds {rows} of {cycles} samples: {lost_s:.2} s lost"
    );

    let _ = std::fs::remove_dir_all(&dir);
}

/// Starts `softarm serve` recording into `dir`.
fn start(dir: &std::path::Path) -> Console {
    Console::with_args(&["--record", dir.to_str().unwrap()], "tok-0123456789ab")
}

fn wait_for_state(addr: &str) -> serde_json::Value {
    for _ in 0..500 {
        let (status, body) = request(addr, "GET", "/api/state", Some("tok-0123456789ab"), None);
        if status == 200 {
            return serde_json::from_str(body.trim()).unwrap();
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    panic!("no state");
}

#[test]
fn the_first_routes_answer_with_auth_and_json_errors() {
    let dir = std::env::temp_dir().join(format!("softarm-routes-{}", std::process::id()));
    let mut console = start(&dir);
    let addr = console.addr.clone();
    let state = wait_for_state(&addr);
    for key in [
        "time_s",
        "mode",
        "pressure_pa",
        "setpoint_pa",
        "tip_m",
        "servo",
        "gripper",
        "faults",
        "camera",
    ] {
        assert!(state.get(key).is_some(), "state.{key}: {state}");
    }
    assert_eq!(state["pressure_pa"]["spam"].as_array().unwrap().len(), 3);
    // Auth: none, wrong, right.
    assert_eq!(request(&addr, "GET", "/api/state", None, None).0, 401);
    assert_eq!(request(&addr, "GET", "/api/state", Some("nope"), None).0, 401);
    assert!(request(&addr, "GET", "/api/diagnostics", None, None)
        .1
        .contains("unauthorized"));
    // Setpoints: good, out of range, unknown field, bad JSON, wrong shape.
    let (status, _) = request(
        &addr,
        "PUT",
        "/api/setpoints",
        Some("tok-0123456789ab"),
        Some(r#"{"spam_pa":[4000,0,0]}"#),
    );
    assert_eq!(status, 200);
    for (body, want, code) in [
        (r#"{"spam_pa":[40000,0,0]}"#, 422, "out_of_range"),
        (r#"{"backbone_pa":-1}"#, 422, "out_of_range"),
        (r#"{"spam_pa":[1,2,3],"extra":1}"#, 422, "invalid_body"),
        (r#"{"spam_pa":[1,2]}"#, 422, "invalid_body"),
        (r#"{"spam_pa":"#, 400, "bad_json"),
    ] {
        let (status, text) = request(&addr, "PUT", "/api/setpoints", Some("tok-0123456789ab"), Some(body));
        assert_eq!(status, want, "{body}: {text}");
        assert!(text.contains(&format!("\"code\":\"{code}\"")), "{body}: {text}");
    }
    let diag: serde_json::Value = serde_json::from_str(
        request(&addr, "GET", "/api/diagnostics", Some("tok-0123456789ab"), None)
            .1
            .trim(),
    )
    .unwrap();
    for key in ["rate_hz", "lateness_us", "compute_us", "overruns", "cycles"] {
        assert!(diag["loop"].get(key).is_some(), "loop.{key}: {diag}");
    }
    // Gripper, camera frame, and the simulator's routes.
    assert_eq!(
        request(
            &addr,
            "PUT",
            "/api/gripper",
            Some("tok-0123456789ab"),
            Some(r#"{"vacuum":true}"#)
        )
        .0,
        200
    );
    assert_eq!(
        request(
            &addr,
            "PUT",
            "/api/gripper",
            Some("tok-0123456789ab"),
            Some(r#"{"vacuum":"yes"}"#)
        )
        .0,
        422
    );
    // A declared load: kept while the vacuum is on, refused out of range (changing nothing),
    // forgotten when the vacuum goes off. The limit follows the measured backbone.
    assert_eq!(
        request(
            &addr,
            "PUT",
            "/api/gripper",
            Some("tok-0123456789ab"),
            Some(r#"{"vacuum":true,"load_kg":0.05}"#)
        )
        .0,
        200
    );
    for bad in [
        r#"{"vacuum":true,"load_kg":-1}"#,
        r#"{"vacuum":false,"load_kg":11}"#,
        r#"{"vacuum":true,"load_kg":"heavy"}"#,
    ] {
        assert_eq!(
            request(&addr, "PUT", "/api/gripper", Some("tok-0123456789ab"), Some(bad)).0,
            422,
            "{bad}"
        );
    }
    // The loop takes the command on its next cycle, and the state shows it on its next publish.
    let g = wait_until(&addr, 3.0, |s| s["gripper"]["vacuum"] == true)["gripper"].clone();
    assert_eq!(
        (g["vacuum"].as_bool(), g["load_kg"].as_f64()),
        (Some(true), Some(0.05)),
        "{g}"
    );
    let backbone = wait_for_state(&addr)["pressure_pa"]["backbone"].as_f64().unwrap();
    let limit = g["payload_limit_kg"].as_f64().unwrap();
    assert!(
        (limit - 0.1054 * backbone / 10_000.0).abs() < 0.01,
        "limit {limit} kg at {backbone} Pa"
    );
    assert_eq!(
        request(
            &addr,
            "PUT",
            "/api/gripper",
            Some("tok-0123456789ab"),
            Some(r#"{"vacuum":false}"#)
        )
        .0,
        200
    );
    assert!(wait_for_state(&addr)["gripper"]["load_kg"].is_null());
    let mut jpeg = (0, String::new());
    for _ in 0..200 {
        jpeg = request(&addr, "GET", "/api/camera.jpg", Some("tok-0123456789ab"), None);
        if jpeg.0 == 200 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert_eq!(jpeg.0, 200);
    assert!(jpeg.1.contains("image/jpeg"), "content type");
    // Features: the coloured targets in view.
    let features: serde_json::Value = serde_json::from_str(
        request(&addr, "GET", "/api/features", Some("tok-0123456789ab"), None)
            .1
            .trim(),
    )
    .unwrap();
    let labels: Vec<&str> = features
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|f| f["label"].as_str())
        .collect();
    for colour in ["red", "blue", "yellow", "orange", "green"] {
        assert!(labels.contains(&colour), "{colour} missing from {features}");
    }
    for key in ["u", "v", "size_px", "label"] {
        assert!(features[0].get(key).is_some(), "{key}");
    }
    let objects: serde_json::Value = serde_json::from_str(
        request(&addr, "GET", "/api/sim/objects", Some("tok-0123456789ab"), None)
            .1
            .trim(),
    )
    .unwrap();
    let names: Vec<&str> = objects
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|o| o["name"].as_str())
        .collect();
    assert!(
        names.contains(&"box") && names.contains(&"red") && names.contains(&"place"),
        "{objects}"
    );
    let red = objects.as_array().unwrap().iter().find(|o| o["name"] == "red").unwrap();
    assert!(red["pixel"].is_array(), "the red target is in view at start: {red}");
    let (status, text) = request(
        &addr,
        "POST",
        "/api/sim/faults",
        Some("tok-0123456789ab"),
        Some(r#"{"kind":"sensor_nan","chamber":"spam3"}"#),
    );
    assert_eq!(status, 200, "{text}");
    let mut seen = false;
    for _ in 0..200 {
        if wait_for_state(&addr)["faults"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["code"] == "sensor_invalid")
        {
            seen = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert!(seen, "the injected fault reached the supervisor");
    assert_eq!(
        request(
            &addr,
            "POST",
            "/api/sim/faults",
            Some("tok-0123456789ab"),
            Some(r#"{"kind":"gremlins"}"#)
        )
        .0,
        422
    );
    assert_eq!(
        request(
            &addr,
            "POST",
            "/api/sim/faults",
            Some("tok-0123456789ab"),
            Some(r#"{"kind":"leak","chamber":"spam1","fraction":-2}"#)
        )
        .0,
        422
    );
    assert_eq!(
        request(&addr, "DELETE", "/api/sim/faults", Some("tok-0123456789ab"), None).0,
        200
    );
    // While the fault's latch remains, reset works once the sensor is healthy again.
    let mut reset = 0;
    for _ in 0..100 {
        reset = request(&addr, "POST", "/api/reset", Some("tok-0123456789ab"), None).0;
        if reset == 200 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert_eq!(reset, 200);

    let (status, body) = request(&addr, "POST", "/api/estop", Some("tok-0123456789ab"), None);
    assert_eq!((status, body.contains("estop")), (200, true), "{body}");
    assert_eq!(wait_for_state(&addr)["mode"], "estop");
    let (status, body) = request(&addr, "POST", "/api/reset", Some("tok-0123456789ab"), None);
    assert_eq!(status, 200, "{body}");
    assert_eq!(wait_for_state(&addr)["mode"], "manual");
    assert!(console.stop("-TERM").success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Started anywhere, the console serves its page and the page's libraries from the binary, and
/// its log, written to a file, carries no colour codes.
#[test]
fn the_page_is_served_from_anywhere_and_a_piped_log_is_plain() {
    let elsewhere = std::env::temp_dir().join(format!("softarm-elsewhere-{}", std::process::id()));
    std::fs::create_dir_all(&elsewhere).unwrap();
    let console = support::Console::spawn(
        &["--no-record"],
        "tok-0123456789ab",
        &[("RUST_LOG", "info")],
        &elsewhere,
    );
    let addr = console.addr.clone();
    let (status, page) = request(&addr, "GET", "/", None, None);
    assert_eq!(status, 200, "{page}");
    assert!(page.contains("softarm") && page.contains("app.js"), "{page}");
    // (The browser test runs the embedded page, its types included.)
    for (path, inside) in [
        ("/app.js", "WebSocket"),
        ("/style.css", "body {"),
        ("/vendor/uPlot.iife.min.js", "uPlot"),
    ] {
        let (status, text) = request(&addr, "GET", path, None, None);
        assert_eq!(status, 200, "{path}");
        assert!(text.contains(inside), "{path}: {}", &text[..text.len().min(300)]);
    }
    assert_eq!(request(&addr, "GET", "/nothing.js", None, None).0, 404);
    wait_for_state(&addr);
    let log = std::fs::read_to_string(&console.log).unwrap();
    assert!(
        !log.is_empty() && !log.contains('\u{1b}'),
        "colour codes in a piped log: {log:?}"
    );
    drop(console);
    let _ = std::fs::remove_dir_all(&elsewhere);
}

/// The recording of a run stopped with SIGINT is complete: `rerun rrd verify` from rerun-sdk
/// passes, and every entity path the control core writes is in it.
#[test]
fn a_recording_stopped_with_sigint_verifies_and_holds_the_entity_paths() {
    let dir = std::env::temp_dir().join(format!("softarm-rrd-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut console = start(&dir);
    let addr = console.addr.clone();
    wait_for_state(&addr);
    request(
        &addr,
        "PUT",
        "/api/setpoints",
        Some("tok-0123456789ab"),
        Some(r#"{"backbone_pa":8000,"spam_pa":[6000,0,0]}"#),
    );
    request(&addr, "POST", "/api/estop", Some("tok-0123456789ab"), None);
    request(&addr, "POST", "/api/reset", Some("tok-0123456789ab"), None);
    // Let the loop, the camera and the recorder run for a moment of real time.
    std::thread::sleep(std::time::Duration::from_millis(1500));
    assert!(console.stop("-INT").success());
    let file = only_recording(&dir);
    verify(&file).unwrap();
    let print = Command::new(RERUN)
        .args(["rrd", "print", "-v"])
        .arg(&file)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&print.stdout);
    let mut paths = vec![
        "/robot/backbone".to_string(),
        "/robot/tip".to_string(),
        "/camera/video".to_string(),
        "/camera/image".to_string(),
        "/events".to_string(),
    ];
    for c in ["backbone", "spam1", "spam2", "spam3"] {
        paths.push(format!("/pressure/measured/{c}"));
        paths.push(format!("/pressure/setpoint/{c}"));
        paths.push(format!("/valve/{c}/inlet"));
        paths.push(format!("/valve/{c}/exhaust"));
    }
    for p in paths {
        assert!(text.contains(&p), "{p} missing from the recording");
    }
    assert!(text.contains("time"), "the time timeline");
    // The camera is an H.264 stream that opens with a keyframe, a sample per frame.
    let video = softarm_server::record::read::read_video(&file).unwrap();
    assert!(video.len() >= 5, "{} H.264 samples in 1.5 s", video.len());
    assert!(
        video[0].keyframe && video[0].bytes.starts_with(&[0, 0, 0, 1]),
        "the stream opens with an Annex B keyframe"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Polls the state until `done` holds, for at most `seconds`.
fn wait_until(addr: &str, seconds: f64, done: impl Fn(&serde_json::Value) -> bool) -> serde_json::Value {
    let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(seconds);
    loop {
        let state = wait_for_state(addr);
        if done(&state) || std::time::Instant::now() > end {
            return state;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

mod identify;
mod recordings;
mod servo;
