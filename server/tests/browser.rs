//! The console page in a real browser: `tests/browser/console.mjs` drives Debian's Chromium
//! with playwright-core against `softarm serve` (see that script for what it checks). The
//! screenshot lands in `out/console.png`.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

#[test]
fn the_page_shows_video_and_a_click_servos_the_target() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    assert!(std::path::Path::new(&format!("{root}/node_modules/playwright-core")).exists(), "playwright-core is missing: run scripts/setup.sh");
    assert!(std::path::Path::new("/usr/bin/chromium").exists(), "chromium is missing: run scripts/setup.sh");
    let mut child = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["serve", "--bind", "127.0.0.1:0", "--no-record"])
        .current_dir(root)
        .env("SOFTARM_TOKEN", "browser-token")
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut url = String::new();
    for _ in 0..3 {
        let mut line = String::new();
        stdout.read_line(&mut line).unwrap();
        if let Some(rest) = line.split("http://").nth(1) {
            url = format!("http://{}", rest.split('/').next().unwrap());
            break;
        }
    }
    std::fs::create_dir_all(format!("{root}/out")).unwrap();
    let shot = format!("{root}/out/console.png");
    let run = Command::new("node").arg("tests/browser/console.mjs").args([&url, "browser-token", &shot]).current_dir(root).output().unwrap();
    Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    let _ = child.wait();
    assert!(run.status.success(), "{}{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000, "the screenshot is empty");
}
