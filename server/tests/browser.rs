//! The console page in a real browser: `tests/browser/console.mjs` and `controls.mjs` drive
//! Debian's Chromium with playwright-core against `softarm serve` (see those scripts for what
//! they check), `h264.mjs` plays the session's recorded video with WebCodecs, and `lease.mjs`
//! holds the control lease by using the page. The screenshots land in `out/`.
#![allow(clippy::unwrap_used)]

mod support;

use std::process::Command;
use support::{Console, ROOT};

/// One browser test at a time: two consoles and two Chromiums on a two-core machine starve
/// each other's servo past the scripts' timeouts. (This lock holds under `cargo test`; under
/// nextest, a process per test, the `browser` test group in `.config/nextest.toml` does.)
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs a browser script (`node` with `args`) from the repository's root.
fn node(args: &[&str]) -> std::process::Output {
    Command::new("node").args(args).current_dir(ROOT).output().unwrap()
}

/// Asserts that a browser script passed (with all it said, if not), and prints its output.
fn passed(run: &std::process::Output) {
    assert!(
        run.status.success(),
        "{}{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    println!("{}", String::from_utf8_lossy(&run.stdout));
}

#[test]
fn the_page_shows_video_and_a_click_servos_the_target() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    assert!(
        std::path::Path::new(&format!("{ROOT}/node_modules/playwright-core")).exists(),
        "playwright-core is missing: run scripts/setup.sh"
    );
    assert!(
        std::path::Path::new("/usr/bin/chromium").exists(),
        "chromium is missing: run scripts/setup.sh"
    );
    // Its named poses go to a scratch data directory, not the user's.
    let data = std::env::temp_dir().join(format!("softarm-browser-data-{}", std::process::id()));
    let console = Console::with_env(
        &["--no-record"],
        "browser-token-01",
        &[
            ("SOFTARM_VIEWER_TOKEN", "browser-viewer-token"),
            ("XDG_DATA_HOME", data.to_str().unwrap()),
        ],
    );
    std::fs::create_dir_all(format!("{ROOT}/out")).unwrap();
    let shot = format!("{ROOT}/out/console.png");
    // The one-time login URL the console printed.
    let login = console
        .url_line
        .split_whitespace()
        .find(|w| w.contains("#login="))
        .unwrap()
        .to_string();
    let run = node(&[
        "tests/browser/console.mjs",
        &console.url,
        "browser-token-01",
        &shot,
        "browser-viewer-token",
        &login,
    ]);
    drop(console);
    passed(&run);
    assert!(
        std::fs::metadata(&shot).unwrap().len() > 10_000,
        "the screenshot is empty"
    );
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn the_pages_controls_jog_tune_and_diagnose_in_a_real_browser() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let data = std::env::temp_dir().join(format!("softarm-browser-controls-{}", std::process::id()));
    let record = data.join("recordings");
    let console = Console::with_env(
        &["--record", record.to_str().unwrap()],
        "controls-token-01",
        &[("XDG_DATA_HOME", data.to_str().unwrap())],
    );
    std::fs::create_dir_all(format!("{ROOT}/out")).unwrap();
    let shot = format!("{ROOT}/out/controls.png");
    let run = node(&["tests/browser/controls.mjs", &console.url, "controls-token-01", &shot]);
    let (_, state) = support::request(&console.addr, "GET", "/api/state", Some("controls-token-01"), None);
    drop(console);
    passed(&run);
    assert!(
        std::fs::metadata(&shot).unwrap().len() > 10_000,
        "the screenshot is empty"
    );

    // The session's recording plays in the browser: its H.264 stream, read back out of the
    // file, decodes with WebCodecs (what rerun's web viewer plays a VideoStream with).
    let file = std::fs::read_dir(&record)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "rrd"))
        .unwrap();
    let samples = softarm_server::record::read::read_video(&file).unwrap();
    assert!(
        samples.len() > 30,
        "{} H.264 samples in the session's recording",
        samples.len()
    );
    let json: Vec<serde_json::Value> = samples
        .iter()
        .map(|s| serde_json::json!({"time_s": s.time_s, "keyframe": s.keyframe, "bytes": s.bytes}))
        .collect();
    let samples_file = data.join("samples.json");
    std::fs::write(&samples_file, serde_json::to_vec(&json).unwrap()).unwrap();
    let camera = &serde_json::from_str::<serde_json::Value>(state.trim()).unwrap()["camera"];
    let (w, h) = (camera["width"].to_string(), camera["height"].to_string());
    passed(&node(&[
        "tests/browser/h264.mjs",
        samples_file.to_str().unwrap(),
        &w,
        &h,
    ]));
    let _ = std::fs::remove_dir_all(&data);
}

/// The page renews the control lease while its operator uses it, and lets it lapse hidden or
/// idle (`tests/browser/lease.mjs`), on a console with a 4 s lease.
#[test]
fn the_page_keeps_control_while_used_and_lets_it_lapse_hidden_or_idle() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let data = std::env::temp_dir().join(format!("softarm-browser-lease-{}", std::process::id()));
    std::fs::create_dir_all(&data).unwrap();
    let config = data.join("lease.toml");
    std::fs::write(&config, "[server]\nlease_timeout_s = 4.0\n").unwrap();
    let console = Console::with_env(
        &["--no-record", "--config", config.to_str().unwrap()],
        "lease-token-0123",
        &[("XDG_DATA_HOME", data.to_str().unwrap())],
    );
    let run = node(&["tests/browser/lease.mjs", &console.url, "lease-token-0123", "4"]);
    drop(console);
    passed(&run);
    let _ = std::fs::remove_dir_all(&data);
}
