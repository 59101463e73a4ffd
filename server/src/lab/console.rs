//! `softarm serve` as a child process, for the commands that measure or drive a whole console
//! (`bench viewers`, `reproduce fig12`): its CPU is then its own, and it is driven only through
//! its API, as a user would.

use serde_json::Value;
use std::path::PathBuf;

/// A running console; stopped (SIGTERM: vents, flushes) on drop.
#[derive(Debug)]
pub struct Child {
    pub child: std::process::Child,
    /// `127.0.0.1:PORT`
    pub addr: String,
}

impl Drop for Child {
    fn drop(&mut self) {
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let _ = self.child.wait();
    }
}

/// `examples/pick_and_place.py` against the console at `addr` (`127.0.0.1:PORT`), run as a
/// user runs it: REST only, with the operator token in `SOFTARM_TOKEN`. Run from the
/// repository root.
pub fn pick_and_place_script(addr: &str, token: &str) -> std::process::Command {
    let mut command = std::process::Command::new("python3");
    command
        .args(["examples/pick_and_place.py", "--url", &format!("http://{addr}")])
        .env("SOFTARM_TOKEN", token);
    command
}

/// Starts `softarm serve` (this binary) on a free loopback port, without recording.
pub fn start_console(config_files: &[PathBuf], token: &str) -> anyhow::Result<Child> {
    start_console_recording(config_files, token, None)
}

/// As [`start_console`], recording into `record` when given.
pub fn start_console_recording(
    config_files: &[PathBuf],
    token: &str,
    record: Option<&std::path::Path>,
) -> anyhow::Result<Child> {
    use std::io::BufRead as _;
    let mut command = std::process::Command::new(std::env::current_exe()?);
    for c in config_files {
        command.arg("--config").arg(c);
    }
    command.args(["serve", "--bind", "127.0.0.1:0"]);
    match record {
        Some(dir) => command.arg("--record").arg(dir),
        None => command.arg("--no-record"),
    };
    let mut child = command
        .env("SOFTARM_TOKEN", token)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let stdout = child.stdout.take().ok_or_else(|| anyhow::anyhow!("no stdout"))?;
    let mut lines = std::io::BufReader::new(stdout).lines();
    let addr = loop {
        let line = lines
            .next()
            .ok_or_else(|| anyhow::anyhow!("the console exited before printing its URL"))??;
        if let Some(rest) = line.split("http://").nth(1) {
            break rest.split('/').next().unwrap_or_default().to_string();
        }
    };
    // Keep reading, so that the console's later lines do not meet a closed pipe.
    std::thread::spawn(move || lines.for_each(drop));
    Ok(Child { child, addr })
}

/// One request with the token and a JSON body; answers the status and the JSON body (null
/// when there is none).
pub fn send_json(
    addr: &str,
    method: &str,
    path: &str,
    token: &str,
    body: Option<&Value>,
) -> anyhow::Result<(u16, Value)> {
    use std::io::{Read as _, Write as _};
    let mut stream = std::net::TcpStream::connect(addr)?;
    let body = body.map(Value::to_string).unwrap_or_default();
    write!(stream, "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len())?;
    let mut raw = String::new();
    stream.read_to_string(&mut raw)?;
    let (head, text) = raw.split_once("\r\n\r\n").unwrap_or((raw.as_str(), ""));
    let status = head.split_whitespace().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    Ok((status, serde_json::from_str(text.trim()).unwrap_or(Value::Null)))
}

/// `GET path` with the token, as JSON.
pub fn get_json(addr: &str, path: &str, token: &str) -> anyhow::Result<Value> {
    use std::io::{Read as _, Write as _};
    let mut stream = std::net::TcpStream::connect(addr)?;
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\nConnection: close\r\n\r\n"
    )?;
    let mut raw = String::new();
    stream.read_to_string(&mut raw)?;
    let (head, body) = raw.split_once("\r\n\r\n").unwrap_or((raw.as_str(), ""));
    if !head.starts_with("HTTP/1.1 200") {
        anyhow::bail!("GET {path}: {}", head.lines().next().unwrap_or_default());
    }
    Ok(serde_json::from_str(body.trim())?)
}
