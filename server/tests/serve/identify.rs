//! "Identify now" end to end (`POST /api/observer/identify`): on a console started without
//! observer curves, the run is announced, has the chambers to itself, stops at the e-stop within
//! the contract's second, and, let run, leaves its curves in use and in `server.data_dir`.

use super::*;

const TOKEN: &str = "tok-0123456789ab";

fn get(addr: &str, path: &str) -> serde_json::Value {
    let (status, body) = request(addr, "GET", path, Some(TOKEN), None);
    assert_eq!(status, 200, "{path}: {body}");
    serde_json::from_str(body.trim()).unwrap()
}

/// The diagnostics once `done` holds of them, within `seconds`.
fn diagnostics_once(addr: &str, seconds: f64, done: impl Fn(&serde_json::Value) -> bool) -> serde_json::Value {
    let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(seconds);
    loop {
        let d = get(addr, "/api/diagnostics");
        if done(&d) {
            return d;
        }
        assert!(std::time::Instant::now() < end, "not within {seconds} s: {d}");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

#[test]
fn identify_now_is_announced_holds_the_chambers_stops_at_the_estop_and_leaves_its_curves() {
    let dir = std::env::temp_dir().join(format!("softarm-identify-now-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // A rig with no curves, as the sim backend is without its identification at start. Lower
    // limits than the default robot's shorten the run a little (about 2 minutes, where the
    // default robot's takes 2.3): the procedure is the same.
    let overlay = dir.join("no-curves.toml");
    std::fs::write(
        &overlay,
        "[control]\nobserver_identify_at_start = false\n\n[robot.backbone]\nmax_pressure_pa = 14000.0\n\n[robot.spam]\nmax_pressure_pa = 9000.0\n",
    )
    .unwrap();
    let console = Console::with_env(
        &["--no-record", "--config", overlay.to_str().unwrap()],
        TOKEN,
        &[("XDG_DATA_HOME", dir.to_str().unwrap())],
    );
    let addr = console.addr.clone();
    // After the start-up calibration (a run is refused while one calibrates: 409 calibrating).
    let calibrated = wait_until(&addr, 120.0, |s| {
        s["servo"]["jacobian_px_per_pa"].is_array() && s["servo"]["calibrating"] == false
    });
    assert!(calibrated["servo"]["jacobian_px_per_pa"].is_array(), "{calibrated}");
    let d = get(&addr, "/api/diagnostics");
    assert_eq!(d["observer_curves"]["origin"], "missing", "{d}");
    assert!(d["observer_identifying"].is_null(), "{d}");
    let ask = || request(&addr, "POST", "/api/observer/identify", Some(TOKEN), None);

    // Announced, and the run has the chambers: a second run and manual setpoints are refused.
    let (status, body) = ask();
    assert_eq!(status, 202, "{body}");
    let started: serde_json::Value = serde_json::from_str(body.trim()).unwrap();
    assert!(
        started["message"].as_str().unwrap().contains("e-stop stops it"),
        "{started}"
    );
    assert!(started["longest_s"].as_f64().unwrap() > 60.0, "{started}");
    let (status, body) = ask();
    assert_eq!(status, 409, "{body}");
    assert!(body.contains("\"code\":\"identifying\""), "{body}");
    let (status, body) = request(
        &addr,
        "PUT",
        "/api/setpoints",
        Some(TOKEN),
        Some(r#"{"spam_pa":[5000,0,0]}"#),
    );
    assert_eq!(status, 409, "{body}");
    assert!(body.contains("\"code\":\"identifying\""), "{body}");
    let (status, body) = request(
        &addr,
        "POST",
        "/api/goto",
        Some(TOKEN),
        Some(r#"{"tip_m":[0.05,0.0,0.38]}"#),
    );
    assert_eq!(status, 409, "{body}");

    // The backbone fills open loop, and the state shows it as the run goes.
    diagnostics_once(&addr, 30.0, |d| d["observer_identifying"] == "backbone");
    let filling = wait_until(&addr, 30.0, |s| {
        s["pressure_pa"]["backbone"].as_f64().unwrap_or(0.0) > 3000.0
    });
    assert!(
        filling["pressure_pa"]["backbone"].as_f64().unwrap() > 3000.0,
        "{filling}"
    );
    assert_eq!(filling["setpoint_pa"]["backbone"], 0.0, "{filling}");

    // The e-stop stops it: latched within the contract's second (2 s: its margin of two).
    let pressed = std::time::Instant::now();
    let (status, body) = request(&addr, "POST", "/api/estop", Some(TOKEN), None);
    let latched = wait_until(&addr, 2.0, |s| s["mode"] == "estop");
    let took = pressed.elapsed().as_secs_f64();
    assert_eq!(status, 200, "{body}");
    assert_eq!(latched["mode"], "estop", "{latched}");
    assert!(took < 2.0, "the e-stop latched after {took:.2} s");
    let d = diagnostics_once(&addr, 2.0, |d| d["observer_identifying"].is_null());
    assert_eq!(
        d["observer_curves"]["origin"], "missing",
        "a stopped run leaves no curves: {d}"
    );
    assert_eq!(ask().0, 409, "halted: refused until a reset");
    assert_eq!(request(&addr, "POST", "/api/reset", Some(TOKEN), None).0, 200);

    // Let run, its curves are in use and written for the next start.
    let (status, body) = ask();
    assert_eq!(status, 202, "{body}");
    let d = diagnostics_once(&addr, 240.0, |d| d["observer_curves"]["origin"] == "identified_now");
    let path = std::path::PathBuf::from(d["observer_curves"]["path"].as_str().unwrap());
    assert!(path.starts_with(&dir), "{path:?} is in server.data_dir");
    let curves = softarm_server::control::observer::curves::ObserverCurves::read(&path).unwrap();
    let config = softarm_server::config::load(std::slice::from_ref(&overlay)).unwrap();
    let model = softarm_hardware::model::RobotModel::new(&config.robot).unwrap();
    assert!(curves.observers(&config.control, model.max_pa()).is_ok());
    for chamber in ["backbone", "spam1", "spam2", "spam3"] {
        let fill = d["observer"][chamber]["fill"].as_array().unwrap().len();
        assert!(fill >= 10, "{chamber}'s fill curve in use: {fill} bins: {d}");
    }
    assert!(d["observer_identifying"].is_null());
    let s = get(&addr, "/api/state");
    assert_eq!(s["mode"], "manual", "no fault after the run: {s}");
    assert_eq!(
        request(
            &addr,
            "PUT",
            "/api/setpoints",
            Some(TOKEN),
            Some(r#"{"spam_pa":[5000,0,0]}"#)
        )
        .0,
        200
    );
    drop(console);
    let _ = std::fs::remove_dir_all(&dir);
}
