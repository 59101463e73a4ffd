//! The console under a flood, on loopback: the costly routes' rate limits (per token and per
//! connection, 429 `rate_limited` with `Retry-After`), and an e-stop that is answered within the
//! contract's second while a separate process holds 1,200 stalled, unauthenticated connections
//! (1,100 in their headers, 100 in a body never sent) against a console whose descriptors are
//! capped at 1,024. Without `server.max_connections` that e-stop waited 7 s, for the header
//! timeout to free a descriptor. And the headers every answer carries against a hostile page:
//! `nosniff`, and a Content-Security-Policy that forbids framing.
#![allow(clippy::unwrap_used)]

mod support;

use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use support::{request, Console, ROOT};

const OPERATOR: &str = "flood-operator-token-1";
const VIEWER: &str = "flood-viewer-token-22";

fn start() -> Console {
    let data = std::env::temp_dir().join(format!("softarm-flood-{}", std::process::id()));
    Console::with_env(
        &["--no-record"],
        OPERATOR,
        &[
            ("SOFTARM_VIEWER_TOKEN", VIEWER),
            ("XDG_DATA_HOME", data.to_str().unwrap()),
        ],
    )
}

/// One keep-alive connection, for requests one after another on the same socket.
struct KeepAlive(BufReader<TcpStream>);

impl KeepAlive {
    fn new(addr: &str) -> Self {
        let stream = TcpStream::connect(addr).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        Self(BufReader::new(stream))
    }

    /// Sends a request; returns the status, the headers (lower-cased) and the body.
    fn call(&mut self, method: &str, path: &str, token: &str, body: &str) -> (u16, String, String) {
        let s = self.0.get_mut();
        write!(
            s,
            "{method} {path} HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        )
        .unwrap();
        let mut status_line = String::new();
        self.0.read_line(&mut status_line).unwrap();
        let status = status_line
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        let (mut headers, mut length) = (String::new(), 0usize);
        loop {
            let mut line = String::new();
            self.0.read_line(&mut line).unwrap();
            if line == "\r\n" || line.is_empty() {
                break;
            }
            let lower = line.to_ascii_lowercase();
            if let Some(v) = lower.strip_prefix("content-length:") {
                length = v.trim().parse().unwrap();
            }
            headers.push_str(&lower);
        }
        let mut body = vec![0u8; length];
        self.0.read_exact(&mut body).unwrap();
        (status, headers, String::from_utf8_lossy(&body).into_owned())
    }
}

fn code(body: &str) -> String {
    serde_json::from_str::<Value>(body).map_or_else(
        |_| String::new(),
        |v| v["error"]["code"].as_str().unwrap_or("").to_string(),
    )
}

#[test]
fn the_costly_routes_are_limited_per_token_and_per_connection() {
    let console = start();
    // A calibration's limit refills slowly (one every 4 s on a connection), so a burst of
    // refused calibrations (a body the handler refuses costs the same) finds it at once.
    let bad = r#"{"around": "nowhere"}"#;
    let mut first = KeepAlive::new(&console.addr);
    let mut answers = Vec::new();
    for _ in 0..6 {
        let (status, headers, body) = first.call("POST", "/api/calibrate", OPERATOR, bad);
        answers.push((status, code(&body)));
        if status == 429 {
            assert_eq!(code(&body), "rate_limited", "{body}");
            let after: u64 = headers
                .lines()
                .find_map(|l| l.strip_prefix("retry-after:"))
                .unwrap_or_else(|| panic!("no Retry-After: {headers}"))
                .trim()
                .parse()
                .unwrap();
            assert!((1..=5).contains(&after), "Retry-After: {after}");
            break;
        }
    }
    assert_eq!(
        answers.iter().filter(|a| a.0 == 422).count(),
        4,
        "the connection's burst of 4: {answers:?}"
    );
    assert_eq!(answers.last().unwrap().0, 429, "{answers:?}");
    // Another connection of the same token has what is left of the token's 6, then no more.
    let mut second = KeepAlive::new(&console.addr);
    let mut rest = Vec::new();
    while rest.last() != Some(&429) && rest.len() < 5 {
        rest.push(second.call("POST", "/api/calibrate", OPERATOR, bad).0);
    }
    // (A second's refill at 0.5/s may add one.)
    assert!(
        rest.starts_with(&[422, 422]) && rest.len() <= 4 && rest.last() == Some(&429),
        "the token's burst of 6: {rest:?}"
    );
    // The viewer's token has its own budget: its calibration is refused for its role, not
    // for the operator's flood.
    let (status, _, body) = KeepAlive::new(&console.addr).call("POST", "/api/calibrate", VIEWER, bad);
    assert_eq!((status, code(&body).as_str()), (403, "forbidden"), "{body}");

    // A viewer that floods the features (OpenCV on every call) is held to its budget...
    let mut flood = KeepAlive::new(&console.addr);
    let statuses: Vec<u16> = (0..120)
        .map(|_| flood.call("GET", "/api/features", VIEWER, "").0)
        .collect();
    let ok = statuses.iter().take_while(|s| **s == 200).count();
    assert!(ok >= 20, "the connection's burst of 20 first: {statuses:?}");
    assert!(
        statuses.contains(&429),
        "120 back to back were never limited: {statuses:?}"
    );
    assert!(statuses.iter().all(|s| *s == 200 || *s == 429), "{statuses:?}");
    // ... and the operator's features are not touched by it, nor its cheap routes by anything.
    let (status, body) = request(&console.addr, "GET", "/api/features", Some(OPERATOR), None);
    assert_eq!(status, 200, "{body}");
    for _ in 0..50 {
        let (status, body) = request(&console.addr, "GET", "/api/state", Some(VIEWER), None);
        assert_eq!(status, 200, "{body}");
    }
}

fn rss_mb(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .unwrap()
        / 1024.0
}

/// The contract: an e-stop within 1 s, tested in real time with the 2x margin.
#[test]
fn an_estop_is_answered_within_a_second_under_1200_stalled_connections() {
    let console = start();
    let pid = console.child.id();
    // The console's descriptors capped at 1,024 (the machine allows far more): the held
    // connections would take them all but for the cap on unauthenticated ones.
    let limited = Command::new("prlimit")
        .args(["--pid", &pid.to_string(), "--nofile=1024:1024"])
        .status()
        .unwrap();
    assert!(limited.success(), "prlimit failed");
    let t = Instant::now();
    loop {
        let (status, body) = request(&console.addr, "GET", "/api/state", Some(OPERATOR), None);
        if status == 200 {
            break;
        }
        // 503 until the loop's first cycle.
        assert!(
            status == 503 && t.elapsed() < Duration::from_secs(30),
            "{status} {body}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let rss_before = rss_mb(pid);

    let mut attacker = Command::new(format!("{ROOT}/.venv/bin/python"))
        .arg(format!("{ROOT}/tests/peers/stall.py"))
        .args([
            "--addr",
            &console.addr,
            "--connections",
            "1100",
            "--bodies",
            "100",
            "--seconds",
            "40",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the attacker needs .venv: run scripts/setup.sh");
    let mut said = BufReader::new(attacker.stdout.take().unwrap());
    let mut line = String::new();
    said.read_line(&mut line).unwrap();
    // (It counts every connection it opened, those it opened again after a close among them.)
    assert!(line.starts_with("opened "), "the attacker said {line:?}");
    // Let the console take in the flood (each one opened past the cap sheds an older one).
    std::thread::sleep(Duration::from_secs(2));

    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, Iterator::count);
    let mut worst = Duration::ZERO;
    for _ in 0..3 {
        let t = Instant::now();
        let (status, body) = request(&console.addr, "POST", "/api/estop", Some(OPERATOR), None);
        let took = t.elapsed();
        assert_eq!(status, 200, "the e-stop under the flood: {body}");
        worst = worst.max(took);
        let (status, body) = request(&console.addr, "POST", "/api/reset", Some(OPERATOR), None);
        assert!(status == 200 || status == 409, "{status} {body}");
        std::thread::sleep(Duration::from_millis(300));
    }
    let rss_after = rss_mb(pid);
    let _ = attacker.kill();
    let _ = attacker.wait();
    eprintln!("e-stop under 1,200 stalled connections: worst {worst:?}; {fds} descriptors open; RSS {rss_before:.0} -> {rss_after:.0} MB");
    assert!(
        worst < Duration::from_secs(2),
        "the e-stop took {worst:?} (1 s, 2x margin)"
    );
    assert!(
        rss_after - rss_before < 200.0,
        "RSS grew from {rss_before:.0} to {rss_after:.0} MB"
    );
    // And the console serves on.
    let (status, body) = request(&console.addr, "GET", "/api/state", Some(OPERATOR), None);
    assert_eq!(status, 200, "{body}");
}

#[test]
fn every_answer_says_nosniff_and_a_policy_that_forbids_framing() {
    let console = start();
    for (path, token, policy) in [
        ("/", None, "script-src 'self'"),
        ("/app.js", None, "script-src 'self'"),
        ("/api/health", None, "script-src 'self'"),
        ("/api/state", Some(OPERATOR), "script-src 'self'"),
        ("/api/state", None, "script-src 'self'"),
        ("/viewer/", None, "frame-ancestors 'none'"),
    ] {
        let mut c = KeepAlive::new(&console.addr);
        let (status, headers, _) = c.call("GET", path, token.unwrap_or("none"), "");
        assert!(status != 0, "{path}");
        assert!(headers.contains("x-content-type-options: nosniff"), "{path}: {headers}");
        let csp = headers
            .lines()
            .find_map(|l| l.strip_prefix("content-security-policy:"))
            .unwrap_or_else(|| panic!("{path}: no policy in {headers}"));
        assert!(
            csp.contains("frame-ancestors 'none'") && csp.contains(policy),
            "{path}: {csp}"
        );
    }
}
