//! `GET /api/sim/truth` on the simulator: the true pressures, the supply valve and the tip,
//! and the supply that the e-stop closes and a reset reopens.
#![allow(clippy::unwrap_used)]

mod support;

use std::time::{Duration, Instant};
use support::{request, Console};

fn truth(c: &Console) -> serde_json::Value {
    let (status, body) = request(&c.addr, "GET", "/api/sim/truth", Some("truth-token-0123"), None);
    assert_eq!(status, 200, "{body}");
    serde_json::from_str(body.trim()).unwrap()
}

fn wait_supply(c: &Console, open: bool) -> serde_json::Value {
    let t = Instant::now();
    loop {
        let v = truth(c);
        if v["supply_open"] == open {
            return v;
        }
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "supply_open never became {open}: {v}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn the_truth_shows_the_supply_the_estop_closes_and_a_reset_reopens() {
    let c = Console::start("truth-token-0123");
    let v = wait_supply(&c, true);
    assert_eq!(v["pressure_pa"]["spam"].as_array().unwrap().len(), 3, "{v}");
    let tip = v["tip_m"].as_array().unwrap();
    assert!(
        tip[2].as_f64().unwrap() > 0.3,
        "the straight arm's tip is about 0.41 m up: {v}"
    );
    let (status, _) = request(&c.addr, "POST", "/api/estop", Some("truth-token-0123"), Some("{}"));
    assert_eq!(status, 200);
    wait_supply(&c, false);
    let (status, body) = request(&c.addr, "POST", "/api/reset", Some("truth-token-0123"), Some("{}"));
    assert_eq!(status, 200, "{body}");
    wait_supply(&c, true);
    let (status, _) = request(&c.addr, "GET", "/api/sim/truth", None, None);
    assert_eq!(status, 401);
}

#[test]
fn a_camera_that_stops_delivering_is_a_fault_and_stops_the_servo() {
    let c = Console::start("truth-token-0123");
    let state = |c: &Console| -> serde_json::Value {
        let t = Instant::now();
        loop {
            let (status, body) = request(&c.addr, "GET", "/api/state", Some("truth-token-0123"), None);
            // 503 until the loop's first cycle (its thread may still be locking memory).
            if status == 503 && t.elapsed() < Duration::from_secs(20) {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
            assert_eq!(status, 200, "{body}");
            return serde_json::from_str(body.trim()).unwrap();
        }
    };
    let wait = |what: &str, done: &dyn Fn(&serde_json::Value) -> bool| {
        let t = Instant::now();
        loop {
            let s = state(&c);
            if done(&s) {
                return s;
            }
            assert!(t.elapsed() < Duration::from_secs(60), "{what}: {s}");
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    wait("the start-up calibration", &|s| {
        s["servo"]["jacobian_px_per_pa"].is_array() && s["servo"]["calibrating"] != true
    });
    let (_, body) = request(&c.addr, "GET", "/api/features", Some("truth-token-0123"), None);
    let features: serde_json::Value = serde_json::from_str(body.trim()).unwrap();
    let f = features
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["label"] == "red")
        .unwrap()
        .clone();
    let (status, body) = request(
        &c.addr,
        "POST",
        "/api/target",
        Some("truth-token-0123"),
        Some(&format!(r#"{{"u": {}, "v": {}}}"#, f["u"], f["v"])),
    );
    assert_eq!(status, 202, "{body}");
    // The servo takes a request with its next frame: wait until it servoes.
    wait("the servo tracking", &|s| {
        s["servo"]["state"] == "tracking" || s["servo"]["state"] == "settled"
    });
    let (status, body) = request(
        &c.addr,
        "POST",
        "/api/sim/faults",
        Some("truth-token-0123"),
        Some(r#"{"kind": "camera_dropout"}"#),
    );
    assert_eq!(status, 200, "{body}");
    wait("a camera fault", &|s| {
        s["faults"].as_array().unwrap().iter().any(|f| f["code"] == "camera")
    });
    // The servo says lost at once; the loop's mode follows when the servo gives its claim up.
    let s = wait("the servo stopped", &|s| {
        s["servo"]["state"] == "lost" && s["mode"] != "servo"
    });
    assert_eq!(s["mode"], "manual", "{s}");
    // The camera comes back: the fault clears.
    let (status, _) = request(&c.addr, "DELETE", "/api/sim/faults", Some("truth-token-0123"), None);
    assert_eq!(status, 200);
    wait("the camera fault cleared", &|s| {
        !s["faults"].as_array().unwrap().iter().any(|f| f["code"] == "camera")
    });
}
