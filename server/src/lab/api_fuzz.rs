//! `softarm bench api`: schemathesis (PyPI, from the venv that `scripts/setup.sh` makes) against
//! a console on the simulator, with all of its checks, for a time budget: the OpenAPI must tell
//! the truth (every status code documented, limits as schema maxima), no request may get a 5xx,
//! and the 500 Hz loop must run on through it. Its fuzzing and stateful phases repeat until the
//! budget is spent, so the budget is how deep it goes: 240 s reaches every link between the
//! routes on this machine. `--one-pass` runs each phase once instead, a fixed amount of work
//! whatever the machine's speed: the test suite's (`server/tests/schemathesis.rs`). Run from the
//! repository root (schemathesis reads `schemathesis.toml` there, which also fixes the order of
//! the operations: the spec's).

use super::console::{get_json, start_console_recording};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub struct ApiBenchArgs {
    /// schemathesis's time budget, s (at least 10): its fuzzing and stateful phases repeat
    /// until it is spent.
    #[arg(long, default_value_t = 240.0, value_parser = crate::args::parse_finite, conflicts_with = "one_pass")]
    pub seconds: f64,
    /// Each of schemathesis's phases once, with no time budget: the same work on a busy
    /// machine as on an idle one (a budget that a busy machine spends on a few slow requests
    /// tests less there).
    #[arg(long)]
    pub one_pass: bool,
    #[arg(long)]
    pub json: bool,
}

/// The routes that take a recording's name: each must be reached with a name the console
/// listed (through its links), not only with made-up names that get a 404.
const NAMED_ROUTES: [&str; 2] = ["GET /api/recordings/{name}", "POST /api/recordings/{name}/link"];
/// The loop's rate through the run must stay above this, Hz (the contract's 500, with a
/// margin of 2).
const MIN_LOOP_HZ: f64 = 250.0;
const TOKEN: &str = "bench-api-0123456";

#[derive(Debug, Serialize)]
pub struct ApiReport {
    /// The time budget, s; none for `--one-pass`.
    pub seconds: Option<f64>,
    /// What schemathesis reported: its exit, the test cases it generated, and the links
    /// between routes its stateful phase covered, of those it found.
    pub schemathesis_ok: bool,
    pub server_errors: bool,
    pub test_cases: Option<u64>,
    pub links_covered: Option<u64>,
    pub links_total: Option<u64>,
    /// Of [`NAMED_ROUTES`], those schemathesis never reached past a 404.
    pub unreached: Vec<String>,
    /// The loop through the run: its cycles and its rate at the end, Hz.
    pub loop_cycles: u64,
    pub loop_rate_hz: f64,
    pub took_s: f64,
    pub passed: bool,
}

/// A scratch directory removed on drop, whatever ends the run.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The number before `word` in `text` (as in "15 covered").
fn number_before(text: &str, word: &str) -> Option<u64> {
    let at = text.find(word)?;
    text[..at].split_whitespace().last()?.parse().ok()
}

pub fn run(config_files: &[PathBuf], args: &ApiBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.one_pass || args.seconds >= 10.0,
        "--seconds must be at least 10 (schemathesis's phases need that much to start)"
    );
    let schemathesis = Path::new(".venv/bin/schemathesis");
    anyhow::ensure!(
        schemathesis.exists(),
        "bench api runs {} from the repository root: run scripts/setup.sh first",
        schemathesis.display()
    );
    let scratch = Scratch(std::env::temp_dir().join(format!("softarm-bench-api-{}", std::process::id())));
    // The poses it saves and the settings go to a scratch data directory, not the user's. The
    // console records there too: then GET /api/recordings lists a file, and its links lead
    // schemathesis to the routes that take a recording's name (and a marker has a recording
    // to go into).
    let (data, recordings) = (scratch.0.join("data"), scratch.0.join("recordings"));
    std::fs::create_dir_all(&data)?;
    let overlay = scratch.0.join("bench-api.toml");
    std::fs::write(
        &overlay,
        format!("[server]\ndata_dir = {:?}\n", data.display().to_string()),
    )?;
    let mut configs = config_files.to_vec();
    configs.push(overlay);
    let console = start_console_recording(&configs, TOKEN, Some(&recordings))?;
    let cycles = |d: &serde_json::Value| d["loop"]["cycles"].as_u64().unwrap_or(0);
    let before = get_json(&console.addr, "/api/diagnostics", TOKEN)?;
    let started = Instant::now();
    let budget = (!args.one_pass).then_some(args.seconds);
    let mut command = std::process::Command::new(schemathesis);
    command
        .args([
            "run",
            &format!("http://{}/api/openapi.json", console.addr),
            "--checks",
            "all",
        ])
        .args(["--header", &format!("Authorization: Bearer {TOKEN}")])
        // A fixed number of examples per operation, one worker, a seed, and the budget.
        .args(["--max-examples", "20", "--workers", "1", "--seed", "1", "--no-color"])
        // A calibration takes seconds (longer on a busy machine): it is the slowest legitimate request.
        .args(["--request-timeout", "120", "--max-response-time", "120"])
        .arg("--report-dir")
        .arg(scratch.0.join("report"))
        .env("SCHEMATHESIS_TELEMETRY", "false");
    if let Some(seconds) = budget {
        command.args(["--max-time", &format!("{seconds:.0}")]);
    }
    let out = command.output()?;
    let took_s = started.elapsed().as_secs_f64();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let after = get_json(&console.addr, "/api/diagnostics", TOKEN).map_err(|e| console.explain(e))?;
    let unreached: Vec<String> = NAMED_ROUTES
        .iter()
        .filter(|r| text.contains(&format!("- {r}\n")))
        .map(|r| r.to_string())
        .collect();
    let loop_rate_hz = after["loop"]["rate_hz"].as_f64().unwrap_or(0.0);
    let server_errors = text.contains("Server error");
    let mut report = ApiReport {
        seconds: budget,
        schemathesis_ok: out.status.success(),
        server_errors,
        test_cases: number_before(&text, "generated,"),
        links_covered: number_before(&text, "covered /"),
        links_total: number_before(&text, "total ("),
        unreached,
        loop_cycles: cycles(&after).saturating_sub(cycles(&before)),
        loop_rate_hz,
        took_s,
        passed: false,
    };
    report.passed = report.schemathesis_ok
        && !report.server_errors
        && report.unreached.is_empty()
        && report.loop_cycles > 0
        && loop_rate_hz > MIN_LOOP_HZ;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "schemathesis, all checks, {}: {} test cases, {} of {} links covered, {}; the loop ran at {loop_rate_hz:.0} Hz",
            budget.map_or(format!("each phase once, {took_s:.0} s"), |s| format!("{s:.0} s budget")),
            report.test_cases.map_or("?".into(), |n| n.to_string()),
            report.links_covered.map_or("?".into(), |n| n.to_string()),
            report.links_total.map_or("?".into(), |n| n.to_string()),
            if report.passed { "nothing found" } else { "FAILED" },
        );
    }
    if !report.passed {
        eprintln!("{text}");
        anyhow::bail!(
            "schemathesis found something (exit ok: {}, a server error: {}, routes never reached past a 404: {:?}), or the loop ran at {loop_rate_hz:.0} Hz",
            report.schemathesis_ok,
            report.server_errors,
            report.unreached
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::number_before;

    #[test]
    fn the_report_lines_are_read() {
        let text = "     API Links:    13 covered / 15 selected / 15 total (13 inferred)\n  4802 generated, 4802 passed, 52 skipped\n";
        assert_eq!(number_before(text, "covered /"), Some(13));
        assert_eq!(number_before(text, "total ("), Some(15));
        assert_eq!(number_before(text, "generated,"), Some(4802));
        assert_eq!(number_before(text, "missing"), None);
    }
}
