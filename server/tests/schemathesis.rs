//! schemathesis (PyPI, from the venv that scripts/setup.sh makes) against a running console on
//! the simulator, with all of its checks, each phase once, through `softarm bench api --one-pass`: the
//! OpenAPI must tell the truth (every status code documented, limits as schema maxima), no
//! request may get a 5xx, the routes that take a recording's name are reached with one the
//! console listed, and the 500 Hz loop runs on through it. One pass is a fixed amount of work: a
//! time budget tested less on a busy machine (in CI, 90 s went on four calibrations and 7 test
//! cases). `softarm bench api` alone runs for 240 s, which reaches every link between the routes.
#![allow(clippy::unwrap_used)]

mod support;

use support::ROOT;

#[test]
fn schemathesis_finds_nothing_and_the_loop_runs_on() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["bench", "api", "--one-pass", "--json"])
        .current_dir(ROOT)
        .env("RUST_LOG", "off")
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "bench api failed:\n{stdout}\n{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(report["passed"], true, "{report}");
    assert_eq!(report["schemathesis_ok"], true, "{report}");
    assert_eq!(report["server_errors"], false, "{report}");
    // Each route that takes a recording's name was reached with a name the console listed.
    assert_eq!(report["unreached"], serde_json::json!([]), "{report}");
    assert!(report["test_cases"].as_u64().unwrap() > 100, "{report}");
    assert!(report["links_covered"].as_u64().unwrap() > 0, "{report}");
    // The loop ran on throughout, at its rate (the contract's 500 Hz, with a margin of 2).
    assert!(report["loop_cycles"].as_u64().unwrap() > 0, "{report}");
    assert!(report["loop_rate_hz"].as_f64().unwrap() > 250.0, "{report}");
}

#[test]
fn a_budget_too_short_is_refused_in_one_line() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["bench", "api", "--seconds", "2"])
        .current_dir(ROOT)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("--seconds"), "{stderr}");
}
