//! Calibrations that queue behind a running one (#29 item 5): one whose caller has gone, or
//! that was asked before the control lease changed hands, is dropped when its turn comes, and
//! never moves the arm. On the simulator, in real time on loopback.
#![allow(clippy::unwrap_used)]

mod support;

use serde_json::Value;
use std::io::Write as _;
use std::time::{Duration, Instant};
use support::{request_with, Console};

const TOKEN: &str = "calibrate-queue-token";

fn call(c: &Console, method: &str, path: &str, lease: Option<&str>, body: Option<&str>) -> (u16, Value) {
    let header = lease.map(|l| format!("X-Softarm-Lease: {l}"));
    let headers: Vec<&str> = header.iter().map(String::as_str).collect();
    let (status, text) = request_with(&c.addr, method, path, Some(TOKEN), &headers, body);
    (status, serde_json::from_str(&text).unwrap_or(Value::Null))
}

fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while !done() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_queued_calibration_is_dropped_when_its_caller_is_gone_or_the_lease_changed_hands() {
    let c = Console::with_env(&["--no-record"], TOKEN, &[("RUST_LOG", "info,rerun=warn,re_=warn")]);
    let calibrating = |c: &Console| call(c, "GET", "/api/state", None, None).1["servo"]["calibrating"] == true;
    // The calibration at start first, so that the one asked below is the one running.
    wait_for("the calibration at start", || {
        let s = call(&c, "GET", "/api/state", None, None).1;
        s["servo"]["jacobian_px_per_pa"].is_array() && s["servo"]["calibrating"] != true
    });
    let (status, body) = call(&c, "POST", "/api/control", None, Some(r#"{"client": "script-a"}"#));
    assert_eq!(status, 200, "{body}");
    let lease = body["lease"].as_str().unwrap().to_string();

    std::thread::scope(|scope| {
        // The running one, answered.
        let running = scope.spawn(|| call(&c, "POST", "/api/calibrate", Some(&lease), None));
        wait_for("the calibration to run", || calibrating(&c));

        // One asked behind it whose caller then hangs up.
        let mut gone = std::net::TcpStream::connect(&c.addr).unwrap();
        write!(
            gone,
            "POST /api/calibrate HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {TOKEN}\r\nX-Softarm-Lease: {lease}\r\nContent-Length: 0\r\n\r\n",
            c.addr
        )
        .unwrap();
        std::thread::sleep(Duration::from_millis(300));
        drop(gone);

        // One asked behind that, by the holder, before another client forces the lease away.
        let superseded = scope.spawn(|| call(&c, "POST", "/api/calibrate", Some(&lease), None));
        std::thread::sleep(Duration::from_millis(300));
        let (status, body) = call(
            &c,
            "POST",
            "/api/control",
            None,
            Some(r#"{"client": "script-b", "force": true}"#),
        );
        assert_eq!(status, 200, "{body}");

        let (status, body) = running.join().unwrap();
        assert_eq!(status, 200, "the running calibration: {body}");
        let (status, body) = superseded.join().unwrap();
        assert_eq!(status, 409, "{body}");
        assert_eq!(body["error"]["code"], "calibration_failed", "{body}");
        assert!(
            body["error"]["message"]
                .as_str()
                .unwrap()
                .contains("the control lease changed hands while it queued"),
            "{body}"
        );
    });

    // Both were dropped in their turn, said in the events (the log is one of their paths), and
    // neither ran: the servo is idle once the running one has answered.
    let log = || std::fs::read_to_string(&c.log).unwrap_or_default();
    wait_for("the dropped calibrations' events", || {
        let log = log();
        log.contains("a calibration whose caller has gone is dropped")
            && log.contains("a calibration asked before the control lease changed hands is dropped")
    });
    assert!(!calibrating(&c), "a dropped calibration ran");
}
