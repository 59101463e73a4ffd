//! The console page in a real browser: `tests/browser/console.mjs` drives Debian's Chromium
//! with playwright-core against `softarm serve` (see that script for what it checks). The
//! screenshot lands in `out/console.png`.
#![allow(clippy::unwrap_used)]

mod support;

use std::process::Command;
use support::{Console, ROOT};

/// One browser test at a time: two consoles and two Chromiums on a two-core machine starve
/// each other's servo past the scripts' timeouts.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn the_page_shows_video_and_a_click_servos_the_target() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    assert!(std::path::Path::new(&format!("{ROOT}/node_modules/playwright-core")).exists(), "playwright-core is missing: run scripts/setup.sh");
    assert!(std::path::Path::new("/usr/bin/chromium").exists(), "chromium is missing: run scripts/setup.sh");
    // Its named poses go to a scratch data directory, not the user's.
    let data = std::env::temp_dir().join(format!("softarm-browser-data-{}", std::process::id()));
    let console = Console::with_env(&["--no-record"], "browser-token", &[("SOFTARM_VIEWER_TOKEN", "browser-viewer-token"), ("XDG_DATA_HOME", data.to_str().unwrap())]);
    std::fs::create_dir_all(format!("{ROOT}/out")).unwrap();
    let shot = format!("{ROOT}/out/console.png");
    let run = Command::new("node").arg("tests/browser/console.mjs").args([&console.url, "browser-token", &shot, "browser-viewer-token"]).current_dir(ROOT).output().unwrap();
    drop(console);
    assert!(run.status.success(), "{}{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000, "the screenshot is empty");
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn the_pages_controls_jog_tune_and_diagnose_in_a_real_browser() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let data = std::env::temp_dir().join(format!("softarm-browser-controls-{}", std::process::id()));
    let record = data.join("recordings");
    let console = Console::with_env(&["--record", record.to_str().unwrap()], "controls-token", &[("XDG_DATA_HOME", data.to_str().unwrap())]);
    std::fs::create_dir_all(format!("{ROOT}/out")).unwrap();
    let shot = format!("{ROOT}/out/controls.png");
    let run = Command::new("node").arg("tests/browser/controls.mjs").args([&console.url, "controls-token", &shot]).current_dir(ROOT).output().unwrap();
    drop(console);
    assert!(run.status.success(), "{}{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    println!("{}", String::from_utf8_lossy(&run.stdout));
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000, "the screenshot is empty");
    let _ = std::fs::remove_dir_all(&data);
}
