//! A short `softarm bench soak`: viewers, a pick and place, servo moves and faults against a
//! recording console. Long use must not break what the console promises: every injected fault
//! is caught, the recorder drops nothing, the viewers keep getting frames, and the recording
//! verifies. (The figures, RSS growth among them, are the bench's to report: `--minutes 30`.)
#![allow(clippy::unwrap_used)]

mod support;

use support::ROOT;

#[test]
fn a_short_soak_keeps_every_promise() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["bench", "soak", "--minutes", "1", "--viewers", "2", "--json"])
        .current_dir(ROOT)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(r["pick_and_place_ok"], true, "{r}");
    assert!(r["faults_injected"].as_u64().unwrap() >= 1, "{r}");
    assert_eq!(r["faults_injected"], r["faults_detected"], "{r}");
    assert_eq!(r["recorder"]["dropped"], 0, "{r}");
    assert!(r["min_viewer_fps"].as_f64().unwrap() > 0.0, "{r}");
    let recordings = r["recordings"].as_array().unwrap();
    assert!(!recordings.is_empty() && recordings.iter().all(|f| f[1] == true), "{r}");
    assert!(r["rss_growth_mb_per_min"].as_f64().unwrap().is_finite(), "{r}");
}
