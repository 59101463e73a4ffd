//! The websocket protocol: the binary frame header round-trips (property test), commands parse
//! or are refused, and against a live server: token and Origin checks, hello, frames that keep
//! coming, state at 20 Hz or more, and a bad command answered with an error on a connection
//! that stays open.
#![allow(clippy::unwrap_used)]

mod support;

use futures_util::{SinkExt, StreamExt};
use proptest::prelude::*;
use softarm_server::api::ws::{frame_message, parse_frame_message, ClientMessage, VIDEO_WINDOW};
use support::Console;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

proptest! {
    #[test]
    fn frame_messages_round_trip(seq in any::<u64>(), time in any::<f64>(), jpeg in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let bytes = frame_message(seq, time, &jpeg);
        let (s, t, j) = parse_frame_message(&bytes).unwrap();
        prop_assert_eq!(s, seq);
        prop_assert!(t == time || (t.is_nan() && time.is_nan()));
        prop_assert_eq!(j, &jpeg[..]);
    }

    #[test]
    fn short_messages_do_not_parse(bytes in proptest::collection::vec(any::<u8>(), 0..16)) {
        prop_assert!(parse_frame_message(&bytes).is_none());
    }

    #[test]
    fn target_commands_round_trip(u in -1e6f64..1e6, v in -1e6f64..1e6) {
        let text = serde_json::json!({"type": "target", "u": u, "v": v}).to_string();
        prop_assert_eq!(serde_json::from_str::<ClientMessage>(&text).unwrap(), ClientMessage::Target { u, v });
    }

    #[test]
    fn arbitrary_text_never_panics_the_parser(text in ".{0,200}") {
        let _ = serde_json::from_str::<ClientMessage>(&text);
    }
}

#[test]
fn commands_parse_and_unknown_ones_are_refused() {
    let ok = [
        (r#"{"type":"clear_target"}"#, ClientMessage::ClearTarget {}),
        (r#"{"type":"estop"}"#, ClientMessage::Estop {}),
        (
            r#"{"type":"gripper","vacuum":true}"#,
            ClientMessage::Gripper {
                vacuum: true,
                load_kg: None,
            },
        ),
        (
            r#"{"type":"gripper","vacuum":true,"load_kg":0.1}"#,
            ClientMessage::Gripper {
                vacuum: true,
                load_kg: Some(0.1),
            },
        ),
        (
            r#"{"type":"setpoints","backbone_pa":9000}"#,
            ClientMessage::Setpoints {
                backbone_pa: Some(9000.0),
                spam_pa: None,
            },
        ),
        (r#"{"type":"ping","id":7}"#, ClientMessage::Ping { id: 7 }),
        (r#"{"type":"frame_ack","seq":12}"#, ClientMessage::FrameAck { seq: 12 }),
    ];
    for (text, want) in ok {
        assert_eq!(serde_json::from_str::<ClientMessage>(text).unwrap(), want, "{text}");
    }
    for bad in [
        r#"{"type":"fly"}"#,
        r#"{"type":"target","u":1}"#,
        r#"{"type":"estop","now":true}"#,
        r#"{"u":1,"v":2}"#,
        "[]",
    ] {
        assert!(serde_json::from_str::<ClientMessage>(bad).is_err(), "{bad}");
    }
}

fn status_of(err: tokio_tungstenite::tungstenite::Error) -> u16 {
    match err {
        tokio_tungstenite::tungstenite::Error::Http(r) => r.status().as_u16(),
        other => panic!("expected an HTTP refusal, got {other}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_gets_frames_and_state_and_bad_commands_get_errors() {
    let server = Console::start("ws-token-0123456");
    let url = format!("ws://{}/ws?token=ws-token-0123456", server.addr);

    // Refusals: no token, a wrong token, a foreign Origin.
    let no_token = tokio_tungstenite::connect_async(format!("ws://{}/ws", server.addr))
        .await
        .unwrap_err();
    assert_eq!(status_of(no_token), 401);
    let wrong = tokio_tungstenite::connect_async(format!("ws://{}/ws?token=nope", server.addr))
        .await
        .unwrap_err();
    assert_eq!(status_of(wrong), 401);
    let mut request = url.as_str().into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Origin", "http://evil.example".parse().unwrap());
    assert_eq!(
        status_of(tokio_tungstenite::connect_async(request).await.unwrap_err()),
        403
    );
    let mut request = url.as_str().into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Origin", format!("http://{}", server.addr).parse().unwrap());
    let (same_origin, _) = tokio_tungstenite::connect_async(request).await.unwrap();
    drop(same_origin);

    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let first = ws.next().await.unwrap().unwrap();
    let hello: serde_json::Value = serde_json::from_str(first.to_text().unwrap()).unwrap();
    assert_eq!(hello["type"], "hello");
    assert!(hello["limits"]["spam_pa"].as_f64().unwrap() > 0.0);

    // Two seconds of traffic.
    let start = std::time::Instant::now();
    let (mut frames, mut states, mut last_seq, mut first_seq) = (0u64, 0, 0u64, None);
    let mut state_times = Vec::new();
    while start.elapsed() < std::time::Duration::from_secs(2) {
        match ws.next().await.unwrap().unwrap() {
            Message::Binary(bytes) => {
                let (seq, _, jpeg) = parse_frame_message(&bytes).unwrap();
                assert!(seq > last_seq, "frames arrive in order, newest only");
                first_seq.get_or_insert(seq);
                assert_eq!(&jpeg[..2], &[0xFF, 0xD8], "a JPEG");
                last_seq = seq;
                frames += 1;
            }
            Message::Text(text) => {
                let v: serde_json::Value = serde_json::from_str(&text).unwrap();
                if v["type"] == "state" {
                    states += 1;
                    state_times.push(v["time_s"].as_f64().unwrap());
                    for key in [
                        "mode",
                        "pressure_pa",
                        "setpoint_pa",
                        "tip_m",
                        "servo",
                        "gripper",
                        "faults",
                        "camera",
                    ] {
                        assert!(v.get(key).is_some(), "state.{key}");
                    }
                }
            }
            _ => {}
        }
    }
    // The camera's rate is the machine's (the simulator renders at about 18 frames/s here, less
    // when the machine is busy): every frame it made reaches a lone reading viewer.
    let made = last_seq + 1 - first_seq.unwrap_or(last_seq + 1);
    assert!(
        frames >= 5 && frames as f64 >= 0.9 * made as f64,
        "{frames} of the camera's {made} frames in 2 s"
    );
    // The contract's 20 Hz, with the margin of 2 that a real-time bound gets.
    assert!(states >= 20, "{states} states in 2 s: 20 Hz is 40");

    // A bad command is answered, and the connection stays open for a good one.
    ws.send(Message::Text(r#"{"type":"fly"}"#.into())).await.unwrap();
    ws.send(Message::Text(r#"{"type":"setpoints","spam_pa":[99999,0,0]}"#.into()))
        .await
        .unwrap();
    ws.send(Message::Text("not json".into())).await.unwrap();
    ws.send(Message::Text(r#"{"type":"ping","id":42}"#.into()))
        .await
        .unwrap();
    let mut codes = Vec::new();
    let mut pong = false;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while std::time::Instant::now() < deadline && !(pong && codes.len() == 3) {
        if let Message::Text(text) = ws.next().await.unwrap().unwrap() {
            let v: serde_json::Value = serde_json::from_str(&text).unwrap();
            if v["type"] == "error" {
                codes.push(v["code"].as_str().unwrap().to_string());
            }
            pong |= v["type"] == "pong" && v["id"] == 42;
        }
    }
    assert_eq!(codes, ["invalid_message", "out_of_range", "bad_json"]);
    assert!(pong, "the connection stayed open after the errors");

    // A command through the socket reaches the robot, and another viewer sees it.
    let (mut other, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    ws.send(Message::Text(r#"{"type":"setpoints","backbone_pa":8000}"#.into()))
        .await
        .unwrap();
    let mut seen = false;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while std::time::Instant::now() < deadline && !seen {
        if let Message::Text(text) = other.next().await.unwrap().unwrap() {
            let v: serde_json::Value = serde_json::from_str(&text).unwrap();
            seen = v["type"] == "state" && v["setpoint_pa"]["backbone"] == 8000.0;
        }
    }
    assert!(seen, "the second viewer sees the new backbone setpoint");

    // A viewer that stops reading does not slow the others: they keep getting every frame the
    // camera makes (judged by the frames' sequence numbers, whatever this machine's render rate).
    let (stalled, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let start = std::time::Instant::now();
    let mut seqs = Vec::new();
    while start.elapsed() < std::time::Duration::from_secs(3) {
        if let Message::Binary(bytes) = other.next().await.unwrap().unwrap() {
            seqs.push(u64::from_le_bytes(bytes[..8].try_into().unwrap()));
        }
    }
    let made = seqs.last().unwrap() - seqs.first().unwrap() + 1;
    assert!(seqs.len() >= 20, "{} frames in 3 s beside a stalled viewer", seqs.len());
    assert!(
        seqs.len() as f64 >= 0.9 * made as f64,
        "{} of the camera's {made} frames reached the reading viewer beside a stalled one",
        seqs.len()
    );

    // The stalled viewers (this one, and `ws`, unread since) are dropped; the reading one stays.
    let addr = server.addr.clone();
    let clients = move || {
        let (status, body) = support::request(&addr, "GET", "/api/diagnostics", Some("ws-token-0123456"), None);
        assert_eq!(status, 200);
        serde_json::from_str::<serde_json::Value>(body.trim()).unwrap()["clients"]
            .as_u64()
            .unwrap()
    };
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let mut last_check = std::time::Instant::now();
    let mut remaining = u64::MAX;
    while std::time::Instant::now() < deadline {
        let _ = other.next().await.unwrap().unwrap();
        if last_check.elapsed() > std::time::Duration::from_secs(1) {
            last_check = std::time::Instant::now();
            let c = clients.clone();
            remaining = tokio::task::spawn_blocking(c).await.unwrap();
            if remaining == 1 {
                break;
            }
        }
    }
    assert_eq!(remaining, 1, "stalled viewers are dropped, the reading one stays");
    drop((ws, stalled));
    drop(server);
}

/// Reads one websocket's messages for `for_s`: the frames' sequence numbers and the states.
async fn read_for(
    ws: &mut tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>,
    for_s: f64,
) -> (Vec<u64>, usize) {
    let (mut seqs, mut states) = (Vec::new(), 0);
    let until = tokio::time::Instant::now() + std::time::Duration::from_secs_f64(for_s);
    while let Ok(Some(message)) = tokio::time::timeout_at(until, ws.next()).await {
        match message.unwrap() {
            Message::Binary(bytes) => seqs.push(parse_frame_message(&bytes).unwrap().0),
            Message::Text(text) if text.contains(r#""type":"state""#) => states += 1,
            _ => {}
        }
    }
    (seqs, states)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_that_acknowledges_frames_has_at_most_the_window_in_flight() {
    let server = Console::start("ack-token-012345");
    let url = format!("ws://{}/ws?token=ack-token-012345", server.addr);
    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let ack = |seq: u64| Message::Text(format!(r#"{{"type":"frame_ack","seq":{seq}}}"#).into());

    // Until it acknowledges, it gets every frame it reads.
    let (seen, _) = read_for(&mut ws, 2.0).await;
    assert!(
        seen.len() >= 10,
        "{} frames in 2 s before any acknowledgement",
        seen.len()
    );

    // It acknowledges the newest and then stops: the frames in flight when the acknowledgement
    // crossed them, and the window, and no more. The state keeps coming at 20 Hz all the while.
    ws.send(ack(*seen.last().unwrap())).await.unwrap();
    let (held, states) = read_for(&mut ws, 2.0).await;
    assert!(
        held.len() <= VIDEO_WINDOW + 2,
        "{} frames in 2 s after the viewer stopped acknowledging",
        held.len()
    );
    assert!(
        states >= 20,
        "{states} states in 2 s beside a closed video window: 20 Hz is 40"
    );

    // Acknowledging what arrived opens the window again, with the newest frame first.
    ws.send(ack(held.last().copied().unwrap_or(*seen.last().unwrap())))
        .await
        .unwrap();
    let mut resumed = Vec::new();
    for _ in 0..5 {
        let (seqs, _) = read_for(&mut ws, 0.5).await;
        if let Some(&last) = seqs.last() {
            ws.send(ack(last)).await.unwrap();
        }
        resumed.extend(seqs);
    }
    assert!(
        resumed.len() >= 5,
        "{} frames in 2.5 s from a viewer acknowledging each",
        resumed.len()
    );
    assert!(resumed.windows(2).all(|w| w[0] < w[1]), "frames in order: {resumed:?}");
    drop(server);
}

/// A hostile or broken client's messages: valid commands with their fields renamed, dropped,
/// retyped or set to extreme numbers, truncated JSON, arbitrary text and binary frames.
fn hostile_message() -> impl Strategy<Value = Message> {
    let weird = prop_oneof![
        Just(serde_json::json!(null)),
        Just(serde_json::json!(1e308)),
        Just(serde_json::json!(-1e308)),
        Just(serde_json::json!(u64::MAX)),
        Just(serde_json::json!(-1)),
        any::<f64>().prop_map(|v| serde_json::json!(v)),
        any::<bool>().prop_map(|v| serde_json::json!(v)),
        ".{0,40}".prop_map(|s| serde_json::json!(s)),
        proptest::collection::vec(-1e9f64..1e9, 0..6).prop_map(|v| serde_json::json!(v)),
        Just(serde_json::json!({"type": "setpoints", "nested": {"deeper": [1, 2, 3]}})),
    ];
    let templates = vec![
        serde_json::json!({"type": "target", "u": 320.0, "v": 240.0}),
        serde_json::json!({"type": "clear_target"}),
        serde_json::json!({"type": "setpoints", "backbone_pa": 9000.0, "spam_pa": [1000.0, 1000.0, 1000.0]}),
        serde_json::json!({"type": "gripper", "vacuum": false}),
        serde_json::json!({"type": "take_control", "client": "fuzz", "force": false}),
        serde_json::json!({"type": "release_control"}),
        serde_json::json!({"type": "ping", "id": 1}),
    ];
    let mutated = (
        proptest::sample::select(templates),
        proptest::collection::vec((0usize..6, ".{0,12}", weird), 1..4),
        0usize..400,
    )
        .prop_map(|(mut m, edits, cut)| {
            for (what, name, value) in edits {
                let obj = m.as_object_mut().unwrap();
                let keys: Vec<String> = obj.keys().cloned().collect();
                if keys.is_empty() {
                    obj.insert(name, value);
                    continue;
                }
                let key = keys[name.len() % keys.len()].clone();
                match what {
                    0 => _ = obj.insert(key, value),
                    1 => _ = obj.remove(&key),
                    2 => _ = obj.insert(name, value),
                    3 => _ = obj.insert("type".into(), serde_json::json!(name)),
                    _ => _ = obj.insert(key, value),
                }
            }
            let text = m.to_string();
            // Now and then, cut short (a broken client's half-sent message).
            if cut < text.len() && cut % 5 == 0 {
                text.chars().take(cut).collect()
            } else {
                text
            }
        });
    prop_oneof![
        6 => mutated.prop_map(|t: String| Message::Text(t.into())),
        1 => ".{0,300}".prop_map(|t| Message::Text(t.into())),
        1 => proptest::collection::vec(any::<u8>(), 0..300).prop_map(|b| Message::Binary(b.into())),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fuzzed_session_is_answered_and_leaves_the_server_and_its_loop_running() {
    use proptest::strategy::ValueTree as _;
    let server = Console::start("fuzz-token-01234");
    let url = format!("ws://{}/ws?token=fuzz-token-01234", server.addr);
    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let hello: serde_json::Value = serde_json::from_str(ws.next().await.unwrap().unwrap().to_text().unwrap()).unwrap();
    assert_eq!(hello["type"], "hello");
    let addr = server.addr.clone();
    let diagnostics = move || {
        let (status, body) = support::request(&addr, "GET", "/api/diagnostics", Some("fuzz-token-01234"), None);
        assert_eq!(status, 200, "{body}");
        serde_json::from_str::<serde_json::Value>(body.trim()).unwrap()
    };
    let before = tokio::task::spawn_blocking(diagnostics.clone()).await.unwrap();

    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strategy = hostile_message();
    let mut sent = 0;
    for i in 0..400u64 {
        let message = strategy.new_tree(&mut runner).unwrap().current();
        ws.send(message).await.unwrap();
        sent += 1;
        // A ping after each message: every answer before its pong belongs to that message.
        ws.send(Message::Text(
            serde_json::json!({"type": "ping", "id": 1_000_000 + i})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        loop {
            assert!(std::time::Instant::now() < deadline, "no pong after message {i}");
            match ws
                .next()
                .await
                .expect("the server closed the connection")
                .expect("the connection failed")
            {
                Message::Text(text) => {
                    let v: serde_json::Value =
                        serde_json::from_str(&text).unwrap_or_else(|e| panic!("not JSON from the server: {e}: {text}"));
                    if v["type"] == "error" {
                        let code = v["code"].as_str().unwrap_or_default();
                        assert!(
                            !code.is_empty() && code.chars().all(|c| c.is_ascii_lowercase() || c == '_'),
                            "an error without a code: {v}"
                        );
                        assert!(
                            v["message"].as_str().is_some_and(|m| !m.is_empty()),
                            "an error without a message: {v}"
                        );
                    }
                    if v["type"] == "pong" && v["id"] == 1_000_000 + i {
                        break;
                    }
                }
                Message::Close(frame) => panic!("the server closed the connection after message {i}: {frame:?}"),
                _ => {}
            }
        }
    }
    assert_eq!(sent, 400);
    // The server still serves, and its loop ran on throughout, at its rate (the contract's
    // 500 Hz, with the margin of 2 a real-time bound gets).
    let after = tokio::task::spawn_blocking(diagnostics).await.unwrap();
    assert!(after["loop"]["cycles"].as_u64().unwrap() > before["loop"]["cycles"].as_u64().unwrap());
    let rate = after["loop"]["rate_hz"].as_f64().unwrap();
    assert!(rate > 250.0, "the loop ran at {rate} Hz");
    let (status, body) = support::request(&server.addr, "GET", "/api/state", Some("fuzz-token-01234"), None);
    assert_eq!(status, 200);
    let state: serde_json::Value = serde_json::from_str(body.trim()).unwrap();
    assert!(
        state["faults"].as_array().unwrap().is_empty(),
        "faults after the fuzzing: {}",
        state["faults"]
    );
    drop(server);
}

/// Every message and response that #30's typed wire replaces keeps its keys and value types:
/// `GET /api/state`, `GET /api/diagnostics`, an error body, and the websocket's `hello`,
/// `control` (a viewer's and the holder's), `state`, `event`, `error` and `pong` messages, against
/// `tests/golden/wire.json` (taken before the change; `SOFTARM_BLESS=1` writes it anew).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_wire_keeps_its_golden_shapes() {
    use support::golden::{check, shape};
    let token = "ws-golden-0123456";
    let server = Console::start(token);
    let get = |path: &str| {
        let (status, body) = support::request(&server.addr, "GET", path, Some(token), None);
        assert_eq!(status, 200, "GET {path}: {body}");
        serde_json::from_str::<serde_json::Value>(&body).unwrap()
    };
    // The console prints its URL before its loop's first cycle: until then the state is 503.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while support::request(&server.addr, "GET", "/api/state", Some(token), None).0 == 503 {
        assert!(std::time::Instant::now() < deadline, "the loop did not run in 20 s");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let mut shapes = serde_json::Map::new();
    shapes.insert("GET /api/state".into(), shape(&get("/api/state")));
    shapes.insert("GET /api/diagnostics".into(), shape(&get("/api/diagnostics")));
    let (status, body) = support::request(
        &server.addr,
        "PUT",
        "/api/setpoints",
        Some(token),
        Some(r#"{"spam_pa":[99999,0,0]}"#),
    );
    assert_eq!(status, 422, "{body}");
    shapes.insert("error body".into(), shape(&serde_json::from_str(&body).unwrap()));

    let url = format!("ws://{}/ws?token={token}", server.addr);
    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    ws.send(Message::Text(r#"{"type":"take_control","client":"golden"}"#.into()))
        .await
        .unwrap();
    ws.send(Message::Text(r#"{"type":"fly"}"#.into())).await.unwrap();
    ws.send(Message::Text(r#"{"type":"ping","id":7}"#.into()))
        .await
        .unwrap();
    // The first control message is a viewer's (nobody holds the lease); the one after the
    // take_control, the holder's.
    let wanted = ["hello", "control", "control (yours)", "state", "event", "error", "pong"];
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while wanted.iter().any(|w| !shapes.contains_key(&format!("ws {w}"))) {
        assert!(
            std::time::Instant::now() < deadline,
            "in 20 s the websocket sent only {:?}",
            shapes.keys().collect::<Vec<_>>()
        );
        let Some(Ok(Message::Text(text))) = ws.next().await else {
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let kind = match v["type"].as_str().unwrap() {
            "control" if v["yours"] == true => "control (yours)".to_string(),
            other => other.to_string(),
        };
        shapes.entry(format!("ws {kind}")).or_insert_with(|| shape(&v));
    }
    shapes.retain(|k, _| !k.starts_with("ws ") || wanted.iter().any(|w| *k == format!("ws {w}")));
    check("wire.json", &serde_json::Value::Object(shapes));
}
