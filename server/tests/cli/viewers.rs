//! `softarm bench viewers`, run short.

use super::*;

/// `softarm bench viewers --record`: the loaded run records while its viewers watch, and both
/// runs say the camera's rate as the state gave it, once a second (#28's 30 fps with the recorder
/// and two viewers is read from this bench, not asserted here: speed is the bench's).
#[test]
fn bench_viewers_records_and_samples_the_cameras_rate() {
    let out = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args([
            "bench",
            "viewers",
            "--viewers",
            "2",
            "--seconds",
            "2",
            "--record",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["loaded"]["recording"], true, "{r}");
    for run in ["idle", "loaded"] {
        let fps = &r[run]["camera_fps"];
        let (min, median) = (fps["min"].as_f64().unwrap(), fps["median"].as_f64().unwrap());
        assert!(min > 0.0 && min <= median, "{run}: {r}");
    }
    assert!(r["loaded"]["min_viewer_fps"].as_f64().unwrap() > 0.0, "{r}");
    assert!(r["loaded"]["frames_sent"].as_u64().unwrap() > 0, "{r}");
}
