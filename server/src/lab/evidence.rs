//! The evidence that a fault was seen, for the fault campaign and the soak: the recording's
//! events (read back with the `rerun` CLI) and the console page's banner (Chromium).

use anyhow::Context as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `rerun` from the venv when there is one, else from PATH.
fn rerun_cli() -> PathBuf {
    let venv = Path::new(".venv/bin/rerun");
    if venv.exists() {
        venv.to_path_buf()
    } else {
        PathBuf::from("rerun")
    }
}

/// Whether `rerun rrd verify` passes on a recording.
pub(crate) fn rrd_verifies(file: &Path) -> anyhow::Result<bool> {
    let rerun = rerun_cli();
    let out = std::process::Command::new(&rerun)
        .args(["rrd", "verify"])
        .arg(file)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .with_context(|| format!("cannot run {}", rerun.display()))?;
    Ok(out.status.success())
}

/// The events of a recording, as `rerun rrd print -vvv --entity /events` prints them.
pub(crate) fn recorded_events(file: &Path) -> anyhow::Result<String> {
    let rerun = rerun_cli();
    let out = std::process::Command::new(&rerun)
        .args(["rrd", "print", "-vvv", "--entity", "/events"])
        .arg(file)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .with_context(|| format!("cannot run {}", rerun.display()))?;
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The page in Chromium, printing each banner text it shows.
pub(crate) struct BannerWatch {
    child: std::process::Child,
    lines: std::sync::Arc<std::sync::Mutex<Vec<(Instant, String)>>>,
}

impl BannerWatch {
    pub(crate) fn start(addr: &str, token: &str) -> anyhow::Result<Self> {
        use std::io::BufRead as _;
        let mut child = std::process::Command::new("node")
            .args(["tests/browser/banner.mjs", &format!("http://{addr}"), token])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::inherit())
            .spawn()
            .context("cannot run node tests/browser/banner.mjs")?;
        let stdout = child.stdout.take().context("no stdout")?;
        let lines: std::sync::Arc<std::sync::Mutex<Vec<(Instant, String)>>> = std::sync::Arc::default();
        let sink = lines.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
                if line == "ready" {
                    let _ = ready_tx.send(());
                }
                sink.lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .push((Instant::now(), line));
            }
        });
        ready_rx
            .recv_timeout(Duration::from_secs(60))
            .context("the page did not come up in Chromium")?;
        Ok(Self { child, lines })
    }

    /// An error if the page's watcher has exited: then no banner can show, and a missed banner
    /// would blame the page.
    pub(crate) fn check_alive(&mut self) -> anyhow::Result<()> {
        match self.child.try_wait()? {
            None => Ok(()),
            Some(status) => anyhow::bail!("the page's watcher (node tests/browser/banner.mjs) exited early: {status}"),
        }
    }

    /// Whether a banner naming `code` showed after `since`, waiting up to `within` for it. The
    /// fault stays raised until the caller recovers it, so the page has all that time to draw it;
    /// a page starved by a loaded machine draws it late, not never.
    pub(crate) fn saw(&self, code: &str, since: Instant, within: Duration) -> bool {
        let until = Instant::now() + within;
        loop {
            let shown = self
                .lines
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .iter()
                .any(|(t, l)| *t >= since && l.contains(code));
            if shown || Instant::now() >= until {
                return shown;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for BannerWatch {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
