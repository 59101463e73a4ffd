//! `softarm serve` end to end: it binds, prints its URL, answers /api/health and the page, and
//! stops cleanly on SIGTERM.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};

fn get(addr: &str, path: &str) -> (u16, String) {
    let mut stream = TcpStream::connect(addr).unwrap();
    write!(stream, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    let status = response.split_whitespace().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let body = response.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (status, body)
}

#[test]
fn serves_health_and_the_page_then_stops_on_sigterm() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["serve", "--bind", "127.0.0.1:0", "--no-record"])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .env("SOFTARM_TOKEN", "test-token")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    // "softarm console (sim backend): http://127.0.0.1:PORT/?token=test-token"
    assert!(line.ends_with("?token=test-token\n"), "{line}");
    let addr = line.split("http://").nth(1).and_then(|r| r.split('/').next()).unwrap().to_string();

    let (status, body) = get(&addr, "/api/health");
    assert_eq!(status, 200);
    let health: serde_json::Value = serde_json::from_str(body.trim()).unwrap_or_else(|e| panic!("{e}: {body}"));
    assert_eq!(health["status"], "ok");
    assert_eq!(health["backend"], "sim");
    assert_eq!(health["version"], env!("CARGO_PKG_VERSION"));

    let (status, body) = get(&addr, "/");
    assert_eq!(status, 200);
    assert!(body.contains("softarm"));
    let (status, body) = get(&addr, "/api/nothing");
    assert_eq!(status, 404);
    assert!(body.contains("\"code\":\"not_found\""), "{body}");

    let kill = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(kill.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "exit {status:?}");
}
