//! The page's login (docs/interface.md "Authentication"): `serve` prints a one-time login URL,
//! never the token; the code buys one `HttpOnly`, `SameSite=Strict` session cookie, once; a
//! command on the cookie needs the console's own Origin (403 `bad_origin` otherwise), on REST
//! and on `/ws`; Log out ends the session. Tokens shorter than 16 characters are refused at
//! start, naming where they came from; a generated token goes to a file only its owner reads.
#![allow(clippy::unwrap_used)]

mod support;

use std::io::{BufRead as _, Read as _, Write as _};
use std::net::TcpStream;
use support::Console;

const OPERATOR: &str = "login-operator-token";
const VIEWER: &str = "login-viewer-token-2";

/// One HTTP/1.1 request with `headers`: the status, the response's header block and its body.
fn http(addr: &str, method: &str, path: &str, headers: &[&str], body: &str) -> (u16, String, String) {
    let mut stream = TcpStream::connect(addr).unwrap();
    let extra: String = headers.iter().map(|h| format!("{h}\r\n")).collect();
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{extra}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut raw = String::new();
    stream.read_to_string(&mut raw).unwrap();
    let (head, body) = raw.split_once("\r\n\r\n").unwrap();
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, head.to_string(), body.to_string())
}

/// The error code of a JSON error body.
fn code(body: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body}"));
    v["error"]["code"].as_str().unwrap_or_default().to_string()
}

/// The `name=value` of the session cookie a response sets, and its whole `Set-Cookie` line.
fn session_cookie(head: &str) -> (String, String) {
    let line = head
        .lines()
        .find_map(|l| {
            l.strip_prefix("set-cookie: ")
                .or_else(|| l.strip_prefix("Set-Cookie: "))
        })
        .unwrap_or_else(|| panic!("no Set-Cookie in {head}"));
    (line.split(';').next().unwrap().to_string(), line.to_string())
}

#[test]
fn the_login_url_buys_one_session_and_a_cookie_command_needs_the_pages_origin() {
    let console = Console::with_env(&["--no-record"], OPERATOR, &[("SOFTARM_VIEWER_TOKEN", VIEWER)]);
    let addr = console.addr.clone();
    // The printed URL holds a code, not the token.
    assert!(!console.url_line.contains(OPERATOR), "{}", console.url_line);
    let login_code = console.url_line.split("#login=").nth(1).unwrap().trim().to_string();
    assert!(login_code.len() >= 32, "{login_code}");

    // The code buys a session once: HttpOnly, SameSite=Strict.
    let body = format!(r#"{{"code": "{login_code}"}}"#);
    let (status, head, answer) = http(&addr, "POST", "/api/login", &[], &body);
    assert_eq!(status, 200, "{answer}");
    assert!(answer.contains("operator"), "{answer}");
    let (cookie, line) = session_cookie(&head);
    assert!(line.contains("HttpOnly") && line.contains("SameSite=Strict"), "{line}");
    let (status, _, answer) = http(&addr, "POST", "/api/login", &[], &body);
    assert_eq!(
        (status, code(&answer).as_str()),
        (401, "unauthorized"),
        "a spent code: {answer}"
    );
    for bad in [r#"{"token": "wrong-token-wrong-token"}"#, r#"{"code": "0123"}"#] {
        assert_eq!(http(&addr, "POST", "/api/login", &[], bad).0, 401, "{bad}");
    }
    for bad in [r"{}", r#"{"code": "a", "token": "b"}"#, r#"{"user": "x"}"#] {
        assert_eq!(http(&addr, "POST", "/api/login", &[], bad).0, 422, "{bad}");
    }
    let evil = http(&addr, "POST", "/api/login", &["Origin: http://evil.example"], &body);
    assert_eq!((evil.0, code(&evil.2).as_str()), (403, "bad_origin"));

    // The cookie reads; it commands only from the console's own page.
    let with_cookie = format!("Cookie: {cookie}");
    let (status, _, answer) = http(&addr, "GET", "/api/session", &[&with_cookie], "");
    assert_eq!(status, 200, "{answer}");
    assert!(
        answer.contains(r#""cookie":true"#) && answer.contains("operator"),
        "{answer}"
    );
    // 503 until the loop's first cycle (on a busy machine, a second or more after the start).
    let started = std::time::Instant::now();
    let state = loop {
        let status = http(&addr, "GET", "/api/state", &[&with_cookie], "").0;
        if status != 503 || started.elapsed() > std::time::Duration::from_secs(30) {
            break status;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    assert_eq!(state, 200);
    let gripper = r#"{"vacuum": false}"#;
    let (status, _, answer) = http(&addr, "PUT", "/api/gripper", &[&with_cookie], gripper);
    assert_eq!(
        (status, code(&answer).as_str()),
        (403, "bad_origin"),
        "no Origin: {answer}"
    );
    let (status, _, answer) = http(
        &addr,
        "PUT",
        "/api/gripper",
        &[&with_cookie, "Origin: http://evil.example"],
        gripper,
    );
    assert_eq!((status, code(&answer).as_str()), (403, "bad_origin"), "{answer}");
    let own = format!("Origin: http://{addr}");
    assert_eq!(
        http(&addr, "PUT", "/api/gripper", &[&with_cookie, &own], gripper).0,
        200
    );
    let fetch_site = "Sec-Fetch-Site: same-origin";
    assert_eq!(
        http(&addr, "PUT", "/api/gripper", &[&with_cookie, fetch_site], gripper).0,
        200
    );
    // A bearer token needs no Origin (scripts), and a wrong one is refused whatever the cookie.
    let bearer = format!("Authorization: Bearer {OPERATOR}");
    assert_eq!(http(&addr, "PUT", "/api/gripper", &[&bearer], gripper).0, 200);
    let wrong = "Authorization: Bearer wrong-token-wrong-token";
    assert_eq!(http(&addr, "GET", "/api/state", &[wrong, &with_cookie], "").0, 401);

    // The websocket takes the cookie from the page's origin only.
    let upgrade = |origin: &str| {
        let mut s = TcpStream::connect(&addr).unwrap();
        write!(s, "GET /ws HTTP/1.1\r\nHost: {addr}\r\nConnection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n{with_cookie}\r\nOrigin: {origin}\r\n\r\n").unwrap();
        let mut line = String::new();
        std::io::BufReader::new(s).read_line(&mut line).unwrap();
        line.split_whitespace().nth(1).unwrap().parse::<u16>().unwrap()
    };
    assert_eq!(upgrade(&format!("http://{addr}")), 101);
    assert_eq!(upgrade("http://evil.example"), 403);

    // A typed viewer token opens a viewer's session; Log out ends the operator's.
    let (status, _, answer) = http(&addr, "POST", "/api/login", &[], &format!(r#"{{"token": "{VIEWER}"}}"#));
    assert_eq!(status, 200);
    assert!(answer.contains("viewer"), "{answer}");
    let (status, head, answer) = http(&addr, "POST", "/api/logout", &[&with_cookie, &own], "");
    assert_eq!(status, 200);
    assert!(answer.contains(r#""logged_out":true"#), "{answer}");
    assert!(session_cookie(&head).1.contains("Max-Age=0"), "{head}");
    assert_eq!(http(&addr, "GET", "/api/state", &[&with_cookie], "").0, 401);
}

#[test]
fn short_tokens_are_refused_at_start_and_a_generated_one_is_written_for_its_owner_alone() {
    let dir = std::env::temp_dir().join(format!("softarm-login-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("short.toml");
    std::fs::write(&config, "[server]\ntoken = \"fifteen-chars-1\"\n").unwrap();
    let serve = |env: &[(&str, &str)], config: Option<&std::path::Path>| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_softarm"));
        if let Some(config) = config {
            c.arg("--config").arg(config);
        }
        c.args(["serve", "--no-record", "--bind", "127.0.0.1:0"])
            .env_remove("SOFTARM_TOKEN")
            .env_remove("SOFTARM_VIEWER_TOKEN")
            .env("XDG_DATA_HOME", &dir)
            .envs(env.iter().copied());
        c
    };
    for (env, config, named) in [
        (vec![("SOFTARM_TOKEN", "short")], None, "SOFTARM_TOKEN"),
        (vec![], Some(config.as_path()), "server.token"),
        (
            vec![("SOFTARM_TOKEN", OPERATOR), ("SOFTARM_VIEWER_TOKEN", "viewer")],
            None,
            "SOFTARM_VIEWER_TOKEN",
        ),
    ] {
        let out = serve(&env, config).output().unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(named) && err.contains("16"), "{named}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }

    // No token chosen: one is generated, written to the data directory (mode 0600) and named
    // by path, never printed.
    let mut child = serve(&[], None).stdout(std::process::Stdio::piped()).spawn().unwrap();
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    let printed: Vec<String> = (0..3).map(|_| lines.next().unwrap().unwrap()).collect();
    let _ = child.kill();
    let _ = child.wait();
    let file = dir.join("softarm/token");
    let token = std::fs::read_to_string(&file).unwrap();
    let token = token.trim();
    assert_eq!(token.len(), 32, "{token}");
    let printed = printed.join("\n");
    assert!(
        printed.contains("#login=") && printed.contains(file.to_str().unwrap()),
        "{printed}"
    );
    assert!(!printed.contains(token), "{printed}");
    use std::os::unix::fs::PermissionsExt as _;
    assert_eq!(std::fs::metadata(&file).unwrap().permissions().mode() & 0o777, 0o600);
    let _ = std::fs::remove_dir_all(&dir);
}
