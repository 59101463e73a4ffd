//! `softarm serve` as a child process, for the commands that measure or drive a whole console
//! (`bench viewers`, `reproduce fig12`): its CPU is then its own, and it is driven only through
//! its API, as a user would.

use serde_json::Value;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// A running console; stopped (SIGTERM: vents, flushes) on drop.
#[derive(Debug)]
pub struct Child {
    pub child: std::process::Child,
    /// `127.0.0.1:PORT`
    pub addr: String,
    /// The last [`LOG_TAIL`] lines of its log (its events, from info up), for a failure message.
    log: Arc<Mutex<VecDeque<String>>>,
}

/// How many of a console's last log lines [`Child::log_tail`] keeps.
pub const LOG_TAIL: usize = 40;

impl Child {
    /// The console's last log lines, oldest first: what it said before something went wrong.
    pub fn log_tail(&self) -> String {
        let log = self.log.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        log.iter().map(String::as_str).collect::<Vec<_>>().join("\n")
    }

    /// `e`, with the console's last log lines after it.
    pub fn explain(&self, e: anyhow::Error) -> anyhow::Error {
        anyhow::anyhow!("{e:#}\nthe console's last {LOG_TAIL} log lines:\n{}", self.log_tail())
    }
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
        // Its own events from info up (a target, its settling or loss, a calibration), the
        // rest from warn: a few lines a move.
        .env("RUST_LOG", "warn,softarm_server=info")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()?;
    let log = Arc::new(Mutex::new(VecDeque::with_capacity(LOG_TAIL)));
    if let Some(stderr) = child.stderr.take() {
        let log = Arc::clone(&log);
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
                let mut log = log.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                if log.len() == LOG_TAIL {
                    log.pop_front();
                }
                log.push_back(line);
            }
        });
    }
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
    Ok(Child { child, addr, log })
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
