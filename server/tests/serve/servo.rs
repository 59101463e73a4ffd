//! The servo's routes end to end: a target settles, bad ones are refused.

use super::*;

/// The servo through the API: it calibrates at start, a target settles with `?wait_s`, bad
/// targets are refused with 4xx, DELETE holds, an e-stop ends a run as lost; the recording holds
/// the servo's entity paths.
#[test]
fn the_servo_routes_settle_a_target_and_refuse_bad_ones() {
    let dir = std::env::temp_dir().join(format!("softarm-servo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut console = start(&dir);
    let addr = console.addr.clone();
    let state = wait_until(&addr, 120.0, |s| {
        s["servo"]["jacobian_px_per_pa"].is_array() && s["servo"]["calibrating"] == false
    });
    let j = &state["servo"]["jacobian_px_per_pa"];
    assert!(
        j.is_array() && j[0].as_array().unwrap().len() == 3,
        "calibrated at start: {state}"
    );

    for (path, body, want, code) in [
        ("/api/target", r#"{"u":320}"#, 422, "invalid_body"),
        ("/api/target", r#"{"u":320,"v":240,"w":1}"#, 422, "invalid_body"),
        ("/api/target", r#"{"u":-5,"v":240}"#, 422, "out_of_range"),
        ("/api/target", r#"{"u":320,"v":9999}"#, 422, "out_of_range"),
        ("/api/target", r#"{"u":"#, 400, "bad_json"),
        ("/api/target?wait_s=-1", r#"{"u":320,"v":240}"#, 422, "out_of_range"),
        ("/api/target?wait_s=soon", r#"{"u":320,"v":240}"#, 400, "bad_query"),
    ] {
        let (status, text) = request(&addr, "POST", path, Some("tok-0123456789ab"), Some(body));
        assert_eq!(status, want, "{path} {body}: {text}");
        assert!(text.contains(&format!("\"code\":\"{code}\"")), "{path} {body}: {text}");
    }
    assert_eq!(
        request(&addr, "POST", "/api/target", None, Some(r#"{"u":320,"v":240}"#)).0,
        401
    );

    // Servo onto the red target where the scene says it is.
    let objects: serde_json::Value = serde_json::from_str(
        request(&addr, "GET", "/api/sim/objects", Some("tok-0123456789ab"), None)
            .1
            .trim(),
    )
    .unwrap();
    let red = objects.as_array().unwrap().iter().find(|o| o["name"] == "red").unwrap()["pixel"].clone();
    let body = format!(r#"{{"u":{},"v":{}}}"#, red[0], red[1]);
    let (status, text) = request(
        &addr,
        "POST",
        "/api/target?wait_s=30",
        Some("tok-0123456789ab"),
        Some(&body),
    );
    assert_eq!(status, 200, "{text}");
    let answer: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    assert_eq!(answer["outcome"], "settled", "{answer}");
    assert!(answer["elapsed_s"].as_f64().unwrap() > 0.0);
    let e = answer["error_px"].as_array().unwrap();
    assert!(e[0].as_f64().unwrap().hypot(e[1].as_f64().unwrap()) < 5.0, "{answer}");
    let state = wait_for_state(&addr);
    assert_eq!(state["mode"], "servo", "{state}");
    assert!(
        ["settled", "tracking"].contains(&state["servo"]["state"].as_str().unwrap()),
        "{state}"
    );
    let diag: serde_json::Value = serde_json::from_str(
        request(&addr, "GET", "/api/diagnostics", Some("tok-0123456789ab"), None)
            .1
            .trim(),
    )
    .unwrap();
    assert!(diag["servo"]["latency_ms"]["p99"].as_f64().is_some(), "{diag}");
    // From the capture stamp: the frame-to-setpoint time and everything before the servo had
    // the frame (the exposure's second half, the render, the hand-over).
    let glass = diag["servo"]["glass_to_valve_ms"]["p50"].as_f64().unwrap();
    assert!(glass >= diag["servo"]["latency_ms"]["p50"].as_f64().unwrap(), "{diag}");
    assert!(
        diag["servo"]["glass_to_valve_ms"]["p99"].as_f64().unwrap() >= glass,
        "{diag}"
    );
    assert_eq!(diag["camera"]["stamp"], "mid-exposure (the simulated camera)", "{diag}");

    // DELETE: the servo stops and the pressures hold.
    let (status, _) = request(&addr, "DELETE", "/api/target", Some("tok-0123456789ab"), None);
    assert_eq!(status, 200);
    let state = wait_until(&addr, 5.0, |s| s["servo"]["state"] == "idle");
    assert_eq!(state["servo"]["state"], "idle", "{state}");
    assert_eq!(state["mode"], "manual");

    // Calibration around other pressures: bad bodies are refused, a good one answers J.
    for (body, want, code) in [
        (r#"{"around_pa":[99999,0,0]}"#, 422, "out_of_range"),
        (r#"{"around":[0,0,0]}"#, 422, "invalid_body"),
        (r#"{"around":"now"}"#, 422, "invalid_body"),
        (r#"{"around":"current","around_pa":[0,0,0]}"#, 422, "invalid_body"),
        (r#"{"around_pa":"#, 400, "bad_json"),
    ] {
        let (status, text) = request(&addr, "POST", "/api/calibrate", Some("tok-0123456789ab"), Some(body));
        assert_eq!(status, want, "{body}: {text}");
        assert!(text.contains(&format!("\"code\":\"{code}\"")), "{body}: {text}");
    }
    let (status, text) = request(
        &addr,
        "POST",
        "/api/calibrate",
        Some("tok-0123456789ab"),
        Some(r#"{"around_pa":[4000,0,0]}"#),
    );
    assert_eq!(status, 200, "{text}");
    let around: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    assert_eq!(around["jacobian_px_per_pa"].as_array().unwrap().len(), 2, "{around}");
    let state = wait_for_state(&addr);
    assert_eq!(
        state["setpoint_pa"]["spam"][0], 4000.0,
        "calibration leaves the sPAMs where it started: {state}"
    );

    // A 202 without wait_s, then an e-stop: the run ends, and new targets are refused until reset.
    let (status, text) = request(&addr, "POST", "/api/target", Some("tok-0123456789ab"), Some(&body));
    assert_eq!(status, 202, "{text}");
    assert!(text.contains("target_id"), "{text}");
    request(&addr, "POST", "/api/estop", Some("tok-0123456789ab"), None);
    let state = wait_until(&addr, 5.0, |s| s["servo"]["state"] == "idle" && s["mode"] == "estop");
    assert_eq!(
        (state["servo"]["state"].as_str(), state["mode"].as_str()),
        (Some("idle"), Some("estop")),
        "{state}"
    );
    let (status, text) = request(&addr, "POST", "/api/target", Some("tok-0123456789ab"), Some(&body));
    assert_eq!(status, 409, "{text}");
    assert_eq!(
        request(&addr, "POST", "/api/calibrate", Some("tok-0123456789ab"), None).0,
        409
    );
    request(&addr, "POST", "/api/reset", Some("tok-0123456789ab"), None);

    assert!(console.stop("-INT").success());
    let files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    let rerun = concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/rerun");
    let verify = Command::new(rerun)
        .args(["rrd", "verify"])
        .arg(&files[0])
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap();
    assert!(
        verify.status.success(),
        "rrd verify: {}",
        String::from_utf8_lossy(&verify.stderr)
    );
    let print = Command::new(rerun)
        .args(["rrd", "print", "-v"])
        .arg(&files[0])
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&print.stdout);
    for p in ["/camera/track", "/servo/error_px"] {
        assert!(text.contains(p), "{p} missing from the recording");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
