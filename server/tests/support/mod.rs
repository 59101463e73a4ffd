//! Shared by the tests that drive `softarm serve` as a child process.
#![allow(clippy::unwrap_used, dead_code)]

pub mod golden;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// The repository root (the console's working directory: `web/`, `node_modules/`, `examples/`).
pub const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// `softarm serve` as a child process on a free loopback port: the one way the end-to-end tests
/// start a console. Stopped on drop (SIGTERM, then SIGKILL if it has not exited within 10 s), so
/// that a failing test leaves nothing running.
pub struct Console {
    pub child: Child,
    /// `127.0.0.1:PORT`
    pub addr: String,
    /// `http://127.0.0.1:PORT`
    pub url: String,
    /// The line with the operator URL, as printed.
    pub url_line: String,
    /// Everything it printed to stdout so far.
    pub stdout: std::sync::Arc<std::sync::Mutex<String>>,
    /// Where its stderr goes (removed on drop).
    pub log: std::path::PathBuf,
    exited: bool,
}

impl Console {
    /// On the simulator, not recording, with the API token `token`.
    pub fn start(token: &str) -> Self {
        Self::with_args(&["--no-record"], token)
    }

    /// With `args` added to `serve --bind 127.0.0.1:0` (the backend, the config, recording).
    pub fn with_args(args: &[&str], token: &str) -> Self {
        Self::with_env(args, token, &[])
    }

    /// As [`Console::with_args`], with more environment variables (`RUST_LOG` among them).
    pub fn with_env(args: &[&str], token: &str, env: &[(&str, &str)]) -> Self {
        Self::spawn(args, token, env, Path::new(ROOT))
    }

    /// As [`Console::with_env`], started in `dir` rather than the repository's root.
    pub fn spawn(args: &[&str], token: &str, env: &[(&str, &str)], dir: &Path) -> Self {
        // Its errors go to a file, so that a console that fails to start can say why.
        static SPAWNED: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = SPAWNED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let log = std::env::temp_dir().join(format!("softarm-test-serve-{}-{n}.log", std::process::id()));
        let mut child = Command::new(env!("CARGO_BIN_EXE_softarm"))
            .args(["serve", "--bind", "127.0.0.1:0"])
            .args(args)
            .current_dir(dir)
            .env("SOFTARM_TOKEN", token)
            .env("RUST_LOG", "warn")
            .envs(env.iter().copied())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).map_or_else(|_| Stdio::null(), Stdio::from))
            .spawn()
            .unwrap();
        let mut stdout = BufReader::new(child.stdout.take().unwrap());
        let (mut addr, mut url_line) = (String::new(), String::new());
        for _ in 0..3 {
            let mut line = String::new();
            stdout.read_line(&mut line).unwrap();
            if let Some(rest) = line.split("http://").nth(1) {
                addr = rest.split('/').next().unwrap().to_string();
                url_line = line;
                break;
            }
        }
        if addr.is_empty() {
            let _ = child.wait();
            panic!(
                "softarm serve did not print its address; it said: {}",
                std::fs::read_to_string(&log).unwrap_or_default().trim()
            );
        }
        // Keep reading, so that the server's last lines do not hit a closed pipe.
        let printed = std::sync::Arc::new(std::sync::Mutex::new(url_line.clone()));
        let sink = printed.clone();
        std::thread::spawn(move || {
            for line in stdout.lines().map_while(Result::ok) {
                let mut all = sink.lock().unwrap();
                all.push_str(&line);
                all.push('\n');
            }
        });
        Self {
            child,
            url: format!("http://{addr}"),
            addr,
            url_line,
            stdout: printed,
            log,
            exited: false,
        }
    }

    /// Sends `signal` (`-TERM`, `-INT`, `-KILL`, ...) and waits for the exit.
    pub fn stop(&mut self, signal: &str) -> std::process::ExitStatus {
        Command::new("kill")
            .args([signal, &self.child.id().to_string()])
            .status()
            .unwrap();
        self.exited = true;
        self.child.wait().unwrap()
    }
}

impl Drop for Console {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.log);
        if self.exited {
            return;
        }
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .stderr(Stdio::null())
            .status();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while std::time::Instant::now() < deadline {
            if self.child.try_wait().ok().flatten().is_some() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One HTTP/1.1 request; returns the status and the body (with the headers for a JPEG).
pub fn request(addr: &str, method: &str, path: &str, token: Option<&str>, body: Option<&str>) -> (u16, String) {
    request_with(addr, method, path, token, &[], body)
}

/// As [`request`], with extra header lines (`"Name: value"`).
pub fn request_with(
    addr: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    headers: &[&str],
    body: Option<&str>,
) -> (u16, String) {
    let mut stream = TcpStream::connect(addr).unwrap();
    let mut auth = token
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    for h in headers {
        auth.push_str(h);
        auth.push_str("\r\n");
    }
    let body = body.unwrap_or("");
    write!(stream, "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len()).unwrap();
    let mut raw = Vec::new();
    stream.read_to_end(&mut raw).unwrap();
    let response = String::from_utf8_lossy(&raw);
    let status = response
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    // Headers stay readable for checks; a binary body arrives lossily.
    let body = response
        .split_once("\r\n\r\n")
        .map(|(h, b)| {
            if h.contains("image/jpeg") {
                format!("{h}\r\n\r\n{b}")
            } else {
                b.to_string()
            }
        })
        .unwrap_or_default();
    (status, body)
}
