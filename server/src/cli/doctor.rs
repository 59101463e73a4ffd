//! `softarm doctor`: checks that each piece the console needs is installed and works.

use anyhow::bail;
use std::path::{Path, PathBuf};

fn check(name: &str, result: Result<String, String>, failures: &mut usize) {
    match result {
        Ok(detail) => println!("ok    {name}: {detail}"),
        Err(reason) => {
            *failures += 1;
            println!("FAIL  {name}: {reason}");
        }
    }
}

pub fn run(config_files: &[PathBuf]) -> anyhow::Result<()> {
    let mut failures = 0;
    let config = crate::config::load(config_files);
    check("config", config.as_ref().map(|_| "loads and validates".to_string()).map_err(|e| e.to_string()), &mut failures);
    let model = config.as_ref().ok().map(|c| softarm_hardware::model::RobotModel::new(&c.robot));
    if let Some(model) = model {
        check(
            "models",
            model.map(|m| format!("sPAM k = {:.3e} N/(m Pa), rest length {:.3} m", m.spam_stiffness_n_per_m_pa, m.spam_rest_length_m)).map_err(|e| e.to_string()),
            &mut failures,
        );
    }
    if let Ok(c) = &config {
        let index = c.server.web_dir.join("index.html");
        check("web page", if index.is_file() { Ok(index.display().to_string()) } else { Err(format!("{} is missing (run from the repository root)", index.display())) }, &mut failures);
        let uplot = c.server.web_dir.join("vendor/uPlot.iife.min.js");
        check("charts (uPlot)", if uplot.is_file() { Ok(uplot.display().to_string()) } else { Err(format!("{} is missing: run scripts/setup.sh (it copies it from node_modules)", uplot.display())) }, &mut failures);
    }
    check("OpenCV", opencv::core::get_version_string().map_err(|e| e.to_string()), &mut failures);
    let rerun_ok = rerun::RecordingStreamBuilder::new("softarm-doctor")
        .memory()
        .map_err(|e| e.to_string())
        .and_then(|(rec, _storage)| rec.log("doctor", &rerun::TextLog::new("doctor check")).map_err(|e| e.to_string()))
        .map(|()| "SDK logs to a memory sink".to_string());
    check("rerun SDK", rerun_ok, &mut failures);
    let verifier = Path::new(".venv/bin/rerun");
    check(
        "rerun verifier",
        if verifier.is_file() { Ok(verifier.display().to_string()) } else { Err("no .venv/bin/rerun: run scripts/setup.sh".into()) },
        &mut failures,
    );
    let browser = Path::new("node_modules/playwright-core");
    check(
        "browser tests",
        if browser.is_dir() && Path::new("/usr/bin/chromium").is_file() { Ok("playwright-core and /usr/bin/chromium".into()) } else { Err("playwright-core or /usr/bin/chromium missing: run scripts/setup.sh".into()) },
        &mut failures,
    );
    if failures > 0 {
        bail!("{failures} check(s) failed");
    }
    Ok(())
}
