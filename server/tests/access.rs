//! Who may command, against a live console (docs/interface.md "Control and roles"), and the server's
//! edges: the viewer token reads but never commands; one client holds the control lease and
//! the others get 409 `control_held`; e-stop is never refused; the lease lapses, follows its
//! websocket, and is announced to every page. Then the caps: bodies (413), websocket messages
//! (1009), viewers (503), origins, the header-read timeout, and no token in the logs.
#![allow(clippy::unwrap_used)]

mod support;

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::io::{Read, Write};
use std::time::{Duration, Instant};
use support::{request, request_with, Console, ROOT};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

const OPERATOR: &str = "operator-secret-1";
const VIEWER: &str = "viewer-secret-2-01";

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

fn start(dir_name: &str, extra: &str) -> Console {
    let dir = std::env::temp_dir().join(format!("softarm-access-{dir_name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("access.toml");
    std::fs::write(&config, format!("[server]\nlease_timeout_s = 1.0\nmax_body_bytes = 4096\nmax_ws_message_bytes = 2048\nmax_viewers = 4\nheader_read_timeout_s = 1.0\nbody_read_timeout_s = 1.0\nallowed_origins = [\"http://lab.example\"]\n{extra}")).unwrap();
    Console::with_env(
        &["--no-record", "--config", config.to_str().unwrap()],
        OPERATOR,
        &[
            ("SOFTARM_VIEWER_TOKEN", VIEWER),
            ("RUST_LOG", "debug,hyper=info,hyper_util=info,rerun=warn,re_=warn"),
        ],
    )
}

fn call(c: &Console, method: &str, path: &str, token: &str, lease: Option<&str>, body: Option<Value>) -> (u16, Value) {
    let header = lease.map(|l| format!("X-Softarm-Lease: {l}"));
    let headers: Vec<&str> = header.iter().map(String::as_str).collect();
    let body = body.map(|b| b.to_string());
    let (status, text) = request_with(&c.addr, method, path, Some(token), &headers, body.as_deref());
    (status, serde_json::from_str(&text).unwrap_or(Value::Null))
}

fn code(v: &Value) -> &str {
    v["error"]["code"].as_str().unwrap_or("")
}

fn wait_state(c: &Console, done: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let (status, s) = call(c, "GET", "/api/state", OPERATOR, None, None);
        if status == 200 && done(&s) {
            return s;
        }
        assert!(Instant::now() < deadline, "timed out; last state {s}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

async fn connect(c: &Console, token: &str) -> Ws {
    let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{}/ws?token={token}", c.addr))
        .await
        .unwrap();
    ws
}

/// The events any test websocket has seen, in order.
static EVENTS: std::sync::Mutex<String> = std::sync::Mutex::new(String::new());

/// The next text message of `kind`, skipping frames and states (events are kept in EVENTS).
async fn next_of(ws: &mut Ws, kind: &str) -> Value {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let m = tokio::time::timeout_at(deadline, ws.next())
            .await
            .unwrap_or_else(|_| panic!("no {kind} message"))
            .unwrap()
            .unwrap();
        if let Message::Text(t) = m {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["type"] == "event" {
                let mut events = EVENTS.lock().unwrap();
                events.push_str(v["message"].as_str().unwrap_or(""));
                events.push('\n');
            }
            if v["type"] == kind {
                return v;
            }
        }
    }
}

async fn say(ws: &mut Ws, v: Value) {
    ws.send(Message::Text(v.to_string().into())).await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn roles_and_the_control_lease() {
    let c = start("lease", "");
    wait_state(&c, |s| s["mode"] == "manual");

    // The viewer reads and watches, and may e-stop; it may not command or take control.
    assert_eq!(call(&c, "GET", "/api/state", VIEWER, None, None).0, 200);
    assert_eq!(call(&c, "GET", "/api/diagnostics", VIEWER, None, None).0, 200);
    let (status, body) = call(
        &c,
        "PUT",
        "/api/setpoints",
        VIEWER,
        None,
        Some(json!({"spam_pa": [1000, 0, 0]})),
    );
    assert_eq!((status, code(&body)), (403, "forbidden"), "{body}");
    let (status, body) = call(
        &c,
        "POST",
        "/api/control",
        VIEWER,
        None,
        Some(json!({"client": "viewer"})),
    );
    assert_eq!((status, code(&body)), (403, "forbidden"), "{body}");
    assert_eq!(call(&c, "GET", "/api/state", "not-a-token", None, None).0, 401);

    // A script takes the lease: others' commands get 409, its own pass, and so does anyone's e-stop.
    let (status, body) = call(
        &c,
        "POST",
        "/api/control",
        OPERATOR,
        None,
        Some(json!({"client": "script-a"})),
    );
    assert_eq!(status, 200, "{body}");
    let lease_a = body["lease"].as_str().unwrap().to_string();
    let (_, holder) = call(&c, "GET", "/api/control", VIEWER, None, None);
    assert_eq!(holder["holder"]["client"], "script-a", "{holder}");
    let (status, body) = call(
        &c,
        "PUT",
        "/api/setpoints",
        OPERATOR,
        None,
        Some(json!({"spam_pa": [2000, 0, 0]})),
    );
    assert_eq!((status, code(&body)), (409, "control_held"), "{body}");
    assert!(
        body["error"]["message"].as_str().unwrap().contains("script-a"),
        "{body}"
    );
    let (status, body) = call(
        &c,
        "PUT",
        "/api/setpoints",
        OPERATOR,
        Some("a-forged-lease"),
        Some(json!({"spam_pa": [2000, 0, 0]})),
    );
    assert_eq!(status, 409, "{body}");
    let (status, body) = call(
        &c,
        "PUT",
        "/api/setpoints",
        OPERATOR,
        Some(&lease_a),
        Some(json!({"spam_pa": [2000, 0, 0]})),
    );
    assert_eq!(status, 200, "{body}");
    // Renewing answers the same id; another taker is refused without force.
    let (_, renewed) = call(
        &c,
        "POST",
        "/api/control",
        OPERATOR,
        Some(&lease_a),
        Some(json!({"client": "script-a"})),
    );
    assert_eq!(renewed["lease"], lease_a.as_str());
    let (status, body) = call(
        &c,
        "POST",
        "/api/control",
        OPERATOR,
        None,
        Some(json!({"client": "script-b"})),
    );
    assert_eq!((status, code(&body)), (409, "control_held"), "{body}");
    // Fault injection ignores the lease; the role is still checked.
    assert_eq!(call(&c, "DELETE", "/api/sim/faults", OPERATOR, None, None).0, 200);
    assert_eq!(call(&c, "DELETE", "/api/sim/faults", VIEWER, None, None).0, 403);
    // E-stop from the viewer, while script-a holds the lease: never refused.
    let (status, body) = call(&c, "POST", "/api/estop", VIEWER, None, None);
    assert_eq!(status, 200, "{body}");
    wait_state(&c, |s| s["mode"] == "estop");
    let (status, body) = call(&c, "POST", "/api/reset", OPERATOR, None, None);
    assert_eq!(
        (status, code(&body)),
        (409, "control_held"),
        "reset is a command: {body}"
    );
    let (status, body) = call(&c, "POST", "/api/reset", OPERATOR, Some(&lease_a), None);
    assert_eq!(status, 200, "{body}");

    // A page watching hears every change of holder.
    let mut page = connect(&c, VIEWER).await;
    let hello = next_of(&mut page, "hello").await;
    assert_eq!(hello["role"], "viewer");
    let first = next_of(&mut page, "control").await;
    assert_eq!(first["holder"]["client"], "script-a", "{first}");
    assert_eq!(first["yours"], false);
    // The viewer's page may not command over the websocket either, but may e-stop.
    say(&mut page, json!({"type": "setpoints", "backbone_pa": 5000})).await;
    assert_eq!(next_of(&mut page, "error").await["code"], "forbidden");
    say(&mut page, json!({"type": "take_control", "client": "sneaky"})).await;
    assert_eq!(next_of(&mut page, "error").await["code"], "forbidden");

    // Forcing takes it over; script-a's lease is then worthless.
    let (status, body) = call(
        &c,
        "POST",
        "/api/control",
        OPERATOR,
        None,
        Some(json!({"client": "script-b", "force": true})),
    );
    assert_eq!(status, 200, "{body}");
    let lease_b = body["lease"].as_str().unwrap().to_string();
    assert_eq!(next_of(&mut page, "control").await["holder"]["client"], "script-b");
    assert_eq!(
        call(
            &c,
            "PUT",
            "/api/gripper",
            OPERATOR,
            Some(&lease_a),
            Some(json!({"vacuum": false}))
        )
        .0,
        409
    );
    assert_eq!(
        call(&c, "DELETE", "/api/control", OPERATOR, Some(&lease_a), None).0,
        409,
        "only the holder releases"
    );
    let (status, _) = call(&c, "DELETE", "/api/control", OPERATOR, Some(&lease_b), None);
    assert_eq!(status, 200);
    assert!(next_of(&mut page, "control").await["holder"].is_null());
    // With no holder, every operator command passes, as before.
    assert_eq!(
        call(
            &c,
            "PUT",
            "/api/gripper",
            OPERATOR,
            None,
            Some(json!({"vacuum": false}))
        )
        .0,
        200
    );

    // An operator page takes control over its websocket: its commands pass, REST's do not.
    let mut operator = connect(&c, OPERATOR).await;
    assert_eq!(next_of(&mut operator, "hello").await["role"], "operator");
    say(&mut operator, json!({"type": "take_control", "client": "console page"})).await;
    let mine = next_of(&mut operator, "control").await;
    let mine = if mine["yours"] == true {
        mine
    } else {
        next_of(&mut operator, "control").await
    };
    assert_eq!(mine["yours"], true, "{mine}");
    let page_lease = mine["lease"].as_str().unwrap().to_string();
    assert_eq!(next_of(&mut page, "control").await["holder"]["client"], "console page");
    say(&mut operator, json!({"type": "gripper", "vacuum": false})).await;
    assert_eq!(
        call(&c, "PUT", "/api/gripper", OPERATOR, None, Some(json!({"vacuum": true}))).0,
        409
    );
    // The page's REST calls present the lease it was given.
    assert_eq!(
        call(
            &c,
            "PUT",
            "/api/gripper",
            OPERATOR,
            Some(&page_lease),
            Some(json!({"vacuum": false}))
        )
        .0,
        200
    );
    // A page that renews its lease (take_control with renew, as the page does while its
    // operator uses it) keeps control past the timeout (1 s here), and is told the timeout ...
    let renew = json!({"type": "take_control", "client": "console page", "renew": true});
    for id in 0..5 {
        tokio::time::sleep(Duration::from_millis(500)).await;
        say(&mut operator, renew.clone()).await;
        let renewed = next_of(&mut operator, "control").await;
        assert_eq!(
            (&renewed["yours"], &renewed["lease_timeout_s"]),
            (&json!(true), &json!(1.0)),
            "{renewed}"
        );
        say(&mut operator, json!({"type": "ping", "id": id})).await;
        let _ = next_of(&mut operator, "pong").await;
    }
    let holder = || call(&c, "GET", "/api/control", OPERATOR, None, None).1["holder"].clone();
    assert_eq!(holder()["client"], "console page");
    // ... one that only pings (and answers the server's pings) keeps its connection, not its
    // lease: a page left open and unused lets it lapse ...
    for id in 5..10 {
        tokio::time::sleep(Duration::from_millis(400)).await;
        say(&mut operator, json!({"type": "ping", "id": id})).await;
        let _ = next_of(&mut operator, "pong").await;
    }
    assert!(holder().is_null(), "{}", holder());
    assert!(
        next_of(&mut page, "control").await["holder"].is_null(),
        "the other pages hear of it"
    );
    // A renewal takes no lease back: the page is told it is not its own.
    say(&mut operator, renew.clone()).await;
    let refused = next_of(&mut operator, "control").await;
    assert!(refused["yours"] == false && refused["holder"].is_null(), "{refused}");
    say(&mut operator, json!({"type": "take_control", "client": "console page"})).await;
    assert_eq!(next_of(&mut operator, "control").await["yours"], true);
    assert_eq!(next_of(&mut page, "control").await["holder"]["client"], "console page");
    // ... and one loses it at once when its websocket closes.
    drop(operator);
    assert!(next_of(&mut page, "control").await["holder"].is_null());

    // A REST holder that goes silent lapses after lease_timeout_s (1 s), and everyone hears.
    let (_, body) = call(
        &c,
        "POST",
        "/api/control",
        OPERATOR,
        None,
        Some(json!({"client": "script-c"})),
    );
    let lease_c = body["lease"].as_str().unwrap().to_string();
    assert_eq!(next_of(&mut page, "control").await["holder"]["client"], "script-c");
    let lapsed = next_of(&mut page, "control").await;
    assert!(lapsed["holder"].is_null(), "{lapsed}");
    assert_eq!(
        call(
            &c,
            "PUT",
            "/api/gripper",
            OPERATOR,
            Some(&lease_c),
            Some(json!({"vacuum": false}))
        )
        .0,
        200,
        "no holder: accepted"
    );

    // Every take and release was logged with the client's name.
    let _ = call(
        &c,
        "PUT",
        "/api/gripper",
        OPERATOR,
        None,
        Some(json!({"vacuum": false})),
    );
    let _ = next_of(&mut page, "event").await;
    let events = EVENTS.lock().unwrap().clone();
    for line in [
        "script-b took control from script-a (forced)",
        "script-b released control",
        "console page took control",
        "console page's connection closed",
        "script-c's lease lapsed",
    ] {
        assert!(events.contains(line), "no {line:?} in the events:\n{events}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_edges_refuse_hostile_input_with_clear_errors() {
    let c = start("edges", "");
    wait_state(&c, |s| s["mode"] == "manual");

    // A declared body over max_body_bytes (4096 here): 413 with the JSON error.
    let big = format!("{{\"spam_pa\": [0, 0, 0], \"pad\": \"{}\"}}", "x".repeat(5000));
    let (status, text) = request(&c.addr, "PUT", "/api/setpoints", Some(OPERATOR), Some(&big));
    let body: Value = serde_json::from_str(&text).unwrap();
    assert_eq!((status, code(&body)), (413, "too_large"), "{text}");
    // Streamed (chunked, no length): cut off as it is read, also 413 JSON.
    let mut s = std::net::TcpStream::connect(&c.addr).unwrap();
    write!(s, "PUT /api/setpoints HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {OPERATOR}\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n", c.addr).unwrap();
    for _ in 0..4 {
        let chunk = "y".repeat(2000);
        let _ = write!(s, "{:x}\r\n{chunk}\r\n", chunk.len());
    }
    let _ = write!(s, "0\r\n\r\n");
    let mut raw = String::new();
    let _ = s.read_to_string(&mut raw);
    assert!(raw.starts_with("HTTP/1.1 413"), "{raw}");
    assert!(raw.contains("too_large"), "{raw}");
    // No body is read before its token is checked: a request without one is a 401 on its
    // headers alone, while its declared body has not come (the client sends a little, then
    // stalls). With the token, a body that stalls is a 408 once server.body_read_timeout_s (1 s
    // here) has passed. (The read timeout only bounds a console that would wait for ever.)
    for (auth, answer) in [
        ("", "HTTP/1.1 401"),
        (format!("Authorization: Bearer {OPERATOR}\r\n").as_str(), "HTTP/1.1 408"),
    ] {
        let mut s = std::net::TcpStream::connect(&c.addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
        write!(s, "PUT /api/setpoints HTTP/1.1\r\nHost: {}\r\n{auth}Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n{{\"spam_pa\"", c.addr).unwrap();
        let mut head = [0u8; 12];
        s.read_exact(&mut head).unwrap();
        assert_eq!(String::from_utf8_lossy(&head), answer, "{auth:?}");
    }
    // Nothing changed.
    assert_eq!(
        call(&c, "GET", "/api/state", OPERATOR, None, None).1["setpoint_pa"]["spam"],
        json!([0.0, 0.0, 0.0])
    );

    // Origins: the console's own and the configured one pass; a foreign one is refused.
    let url = format!("ws://{}/ws?token={OPERATOR}", c.addr);
    for (origin, ok) in [
        ("http://lab.example", true),
        (format!("http://{}", c.addr).as_str(), true),
        ("http://evil.example", false),
    ] {
        let mut r = url.as_str().into_client_request().unwrap();
        r.headers_mut().insert("Origin", origin.parse().unwrap());
        assert_eq!(tokio_tungstenite::connect_async(r).await.is_ok(), ok, "{origin}");
    }

    // A websocket message over max_ws_message_bytes (2048 here) closes the connection with 1009.
    let mut ws = connect(&c, OPERATOR).await;
    let huge = json!({"type": "ping", "id": 1, "pad": "z".repeat(3000)}).to_string();
    ws.send(Message::Text(huge.into())).await.unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    let close = loop {
        match tokio::time::timeout_at(deadline, ws.next())
            .await
            .expect("no close frame")
        {
            Some(Ok(Message::Close(frame))) => break frame,
            Some(Ok(_)) => {}
            other => panic!("expected a close frame, got {other:?}"),
        }
    };
    assert_eq!(u16::from(close.unwrap().code), 1009);

    // Viewers beyond max_viewers (4 here): 503 JSON; a place frees when one leaves.
    let deadline = Instant::now() + Duration::from_secs(10);
    while call(&c, "GET", "/api/diagnostics", OPERATOR, None, None).1["clients"] != 0 {
        assert!(Instant::now() < deadline, "the closed websockets are still counted");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let mut viewers = Vec::new();
    for _ in 0..4 {
        viewers.push(connect(&c, VIEWER).await);
    }
    match tokio_tungstenite::connect_async(format!("ws://{}/ws?token={VIEWER}", c.addr))
        .await
        .unwrap_err()
    {
        tokio_tungstenite::tungstenite::Error::Http(r) => {
            assert_eq!(r.status().as_u16(), 503);
            let body: Value = serde_json::from_slice(r.body().as_deref().unwrap_or_default()).unwrap();
            assert_eq!(code(&body), "too_many_viewers");
        }
        other => panic!("expected 503, got {other}"),
    }
    // One place more is kept for the operator: the viewers who fill the rest cannot shut out
    // the one who can stop the robot.
    let operator = connect(&c, OPERATOR).await;
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{}/ws?token={OPERATOR}", c.addr))
            .await
            .is_err(),
        "a second operator socket past the kept place"
    );
    drop(operator);
    let deadline = Instant::now() + Duration::from_secs(10);
    while call(&c, "GET", "/api/diagnostics", OPERATOR, None, None).1["clients"] != 4 {
        assert!(Instant::now() < deadline, "the operator's place was not given back");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    drop(viewers.pop());
    let deadline = Instant::now() + Duration::from_secs(5);
    while tokio_tungstenite::connect_async(format!("ws://{}/ws?token={VIEWER}", c.addr))
        .await
        .is_err()
    {
        assert!(Instant::now() < deadline, "a place did not free up");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    drop(viewers);

    // A client that opens a connection and sends half a header is cut off (timeout 1 s here),
    // while the loop runs on.
    let cycles = |c: &Console| {
        call(c, "GET", "/api/diagnostics", OPERATOR, None, None).1["loop"]["cycles"]
            .as_u64()
            .unwrap()
    };
    let before = cycles(&c);
    let mut slow = std::net::TcpStream::connect(&c.addr).unwrap();
    slow.set_read_timeout(Some(Duration::from_secs(8))).unwrap();
    write!(slow, "GET /api/state HTTP/1.1\r\nHost: x\r\n").unwrap();
    let started = Instant::now();
    let mut buf = [0u8; 256];
    let n = slow.read(&mut buf).unwrap_or(0);
    assert!(
        started.elapsed() < Duration::from_secs(8),
        "the slow client was not cut off"
    );
    let _ = n;
    assert!(cycles(&c) > before, "the loop runs");

    // No line the console printed or logged holds a token: the URL it prints has a login code.
    let _ = request(&c.addr, "GET", &format!("/ws?token={OPERATOR}"), None, None);
    let _ = request(
        &c.addr,
        "GET",
        &format!("/api/state?token={VIEWER}"),
        Some(OPERATOR),
        None,
    );
    std::thread::sleep(Duration::from_millis(300));
    let printed = c.stdout.lock().unwrap().clone();
    assert!(!printed.contains(OPERATOR), "{printed}");
    assert!(c.url_line.contains("/#login="), "{}", c.url_line);
    assert!(!printed.contains(VIEWER), "{printed}");
    let log = std::fs::read_to_string(&c.log).unwrap();
    assert!(
        log.contains("token=REDACTED"),
        "the debug log traces requests: {}",
        &log[..log.len().min(2000)]
    );
    assert!(!log.contains(OPERATOR) && !log.contains(VIEWER), "a token in the log");
    let _ = ROOT;
}

#[test]
fn bad_server_limits_name_their_key() {
    let dir = std::env::temp_dir().join(format!("softarm-access-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (toml, key) in [
        ("[server]\nmax_body_bytes = 10\n", "server.max_body_bytes"),
        ("[server]\nmax_viewers = 0\n", "server.max_viewers"),
        ("[server]\nlease_timeout_s = -1.0\n", "server.lease_timeout_s"),
        (
            "[server]\nallowed_origins = [\"evil.example\"]\n",
            "server.allowed_origins[0]",
        ),
        (
            "[server]\nheader_read_timeout_s = nan\n",
            "server.header_read_timeout_s",
        ),
    ] {
        let path = dir.join("bad.toml");
        std::fs::write(&path, toml).unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_softarm"))
            .args([
                "serve",
                "--no-record",
                "--bind",
                "127.0.0.1:0",
                "--config",
                path.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(key), "{toml}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
    // The viewer token must not be the operator's.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["serve", "--no-record", "--bind", "127.0.0.1:0"])
        .env("SOFTARM_TOKEN", "same-0123456789a")
        .env("SOFTARM_VIEWER_TOKEN", "same-0123456789a")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("viewer token must differ"));
}
