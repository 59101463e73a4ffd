//! schemathesis (PyPI, from the venv that scripts/setup.sh makes) against a running console on
//! the simulator, with all of its checks and a bounded budget: the OpenAPI must tell the truth
//! (every status code documented, limits as schema maxima), no request may get a 5xx, and the
//! 500 Hz loop must run on through it.
#![allow(clippy::unwrap_used)]

mod support;

use support::{Console, ROOT};

#[test]
fn schemathesis_finds_nothing_and_the_loop_runs_on() {
    // The poses it saves go to a scratch data directory, not the user's. The console records
    // there too: then GET /api/recordings lists a file, and its links lead schemathesis to the
    // routes that take a recording's name (and a marker has a recording to go into).
    let data = std::env::temp_dir().join(format!("softarm-schemathesis-data-{}", std::process::id()));
    let recordings = data.join("recordings");
    let server = Console::with_env(
        &["--record", recordings.to_str().unwrap()],
        "st-token-0123456",
        &[("XDG_DATA_HOME", data.to_str().unwrap())],
    );
    let diagnostics = || {
        let (status, body) = support::request(&server.addr, "GET", "/api/diagnostics", Some("st-token-0123456"), None);
        assert_eq!(status, 200, "{body}");
        serde_json::from_str::<serde_json::Value>(body.trim()).unwrap()
    };
    let before = diagnostics();
    let report = std::env::temp_dir().join(format!("softarm-schemathesis-{}", std::process::id()));
    let out = std::process::Command::new(format!("{ROOT}/.venv/bin/schemathesis"))
        .args([
            "run",
            &format!("http://{}/api/openapi.json", server.addr),
            "--checks",
            "all",
            "--header",
            "Authorization: Bearer st-token-0123456",
        ])
        // Bounded: a fixed number of examples per operation, one worker, and a time budget.
        .args([
            "--max-examples",
            "20",
            "--workers",
            "1",
            "--max-time",
            "240",
            "--seed",
            "1",
            "--no-color",
        ])
        // A calibration takes seconds (longer on a busy machine): it is the slowest legitimate request.
        .args(["--request-timeout", "120", "--max-response-time", "120"])
        .arg("--report-dir")
        .arg(&report)
        .current_dir(ROOT)
        .env("SCHEMATHESIS_TELEMETRY", "false")
        .output()
        .expect("cannot run .venv/bin/schemathesis: run scripts/setup.sh");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "schemathesis failed:\n{text}");
    assert!(!text.contains("Server error"), "{text}");
    // Each route that takes a recording's name was reached with a name the console listed (its
    // links), not only with made-up names that get a 404.
    for route in ["GET /api/recordings/{name}", "POST /api/recordings/{name}/link"] {
        assert!(
            !text.contains(&format!("- {route}\n")),
            "schemathesis never reached {route} past a 404:\n{text}"
        );
    }
    // The loop ran on throughout, at its rate (the contract's 500 Hz, with a margin of 2).
    let after = diagnostics();
    assert!(after["loop"]["cycles"].as_u64().unwrap() > before["loop"]["cycles"].as_u64().unwrap());
    let rate = after["loop"]["rate_hz"].as_f64().unwrap();
    assert!(rate > 250.0, "the loop ran at {rate} Hz");
    let _ = std::fs::remove_dir_all(&report);
    let _ = std::fs::remove_dir_all(&data);
}
