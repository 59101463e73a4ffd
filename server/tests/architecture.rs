//! Checks that keep the map true and the boundaries visible (see `docs/architecture.md`):
//! every module is named on the map, no source file passes 600 lines, and only the
//! simulator's side of the server names a simulator type.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

fn files(dir: &Path, ext: &str, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files(&path, ext, out);
        } else if path.extension().is_some_and(|e| e == ext) {
            out.push(path);
        }
    }
}

/// The text of the map's section for a crate's source root: from its `### \`root\`` heading
/// to the next heading.
fn section<'a>(map: &'a str, root: &str) -> &'a str {
    let start = map
        .find(&format!("### `{root}`"))
        .unwrap_or_else(|| panic!("docs/architecture.md has no section for {root}"));
    let rest = &map[start + 4..];
    &rest[..rest.find("\n#").unwrap_or(rest.len())]
}

#[test]
fn the_map_names_every_module() {
    let map = std::fs::read_to_string(format!("{ROOT}/docs/architecture.md")).unwrap();
    let mut missing = Vec::new();
    for root in ["hardware/src", "hardware/modbus/src", "server/src"] {
        let text = section(&map, root);
        let mut sources = Vec::new();
        files(&Path::new(ROOT).join(root), "rs", &mut sources);
        for file in sources {
            let rel = file
                .strip_prefix(Path::new(ROOT).join(root))
                .unwrap()
                .to_string_lossy()
                .replace('\\', "/");
            // A directory's mod.rs is named by the directory.
            let name = rel.strip_suffix("mod.rs").map_or(rel.clone(), str::to_owned);
            if !text.contains(&name) {
                missing.push(format!("{root}/{rel}"));
            }
        }
    }
    assert!(missing.is_empty(), "docs/architecture.md does not name: {missing:?}");
}

#[test]
fn no_source_file_passes_600_lines() {
    let mut sources = Vec::new();
    for (dir, ext) in [
        ("hardware", "rs"),
        ("server/src", "rs"),
        ("server/tests", "rs"),
        ("web", "js"),
        ("tests", "mjs"),
        ("tests", "py"),
        ("examples", "py"),
    ] {
        files(&Path::new(ROOT).join(dir), ext, &mut sources);
    }
    let long: Vec<_> = sources
        .iter()
        .filter(|f| !f.components().any(|c| c.as_os_str() == "vendor"))
        .map(|f| {
            (
                f.strip_prefix(ROOT).unwrap().display().to_string(),
                std::fs::read_to_string(f).unwrap().lines().count(),
            )
        })
        .filter(|(_, n)| *n > 600)
        .collect();
    assert!(long.is_empty(), "over 600 lines: {long:?}");
}

#[test]
fn only_the_simulators_side_names_simulator_types() {
    // The simulator's side (simulator/: the server's side of it, and the simulator as a device), the composition root, the lab and the CLI
    // may; config.rs parses [sim] for the composition root and hands it on unread.
    let allowed = [
        "server/src/simulator/",
        "server/src/robot.rs",
        "server/src/config.rs",
        "server/src/lab/",
        "server/src/cli/",
    ];
    let mut sources = Vec::new();
    files(&Path::new(ROOT).join("server/src"), "rs", &mut sources);
    files(&Path::new(ROOT).join("hardware/modbus/src"), "rs", &mut sources);
    let mut offenders = Vec::new();
    for file in sources {
        let rel = file
            .strip_prefix(ROOT)
            .unwrap()
            .to_string_lossy()
            .trim_start_matches('/')
            .to_string();
        if allowed.iter().any(|a| rel.starts_with(a)) {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        for needle in [
            "softarm_hardware::sim",
            "SimHandle",
            "SimCamera",
            "SimWorld",
            "SimConfig",
        ] {
            if text.contains(needle) {
                offenders.push(format!("{rel} names {needle}"));
            }
        }
    }
    assert!(offenders.is_empty(), "{offenders:?}");
}

fn committed_summary(figure: &str) -> serde_json::Value {
    let path = format!("{ROOT}/docs/images/{figure}/summary.json");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap_or_else(|e| panic!("{path}: {e}"))
}

#[test]
fn the_reproduction_page_cites_the_committed_summaries() {
    // Each figure that docs/reproduction.md gives in bold, and where `softarm reproduce all --out
    // docs/images` writes it: the page is held to the committed summaries, so it cannot drift
    // from them. (figure, JSON pointer, scale, decimals, unit)
    let cited: &[(&str, &str, f64, usize, &str)] = &[
        ("fig8", "/predicted_eps_max", 1.0, 4, ""),
        ("fig8", "/pouch_eps_max", 1.0, 4, ""),
        ("fig8", "/knee_l0_over_w", 1.0, 3, ""),
        ("fig8", "/knee_2l0_over_w", 1.0, 3, ""),
        ("fig8", "/force/return_over_stretch_at_mid", 1.0, 3, ""),
        ("fig8", "/force/stretch_over_model_at_mid", 1.0, 2, ""),
        ("fig8", "/force/loop_work_mj", 1.0, 2, " mJ"),
        ("fig10", "/mean_error_m", 100.0, 2, " cm"),
        ("fig10", "/unseen_poses/mean_error_m", 100.0, 2, " cm"),
        ("fig11", "/servo/settle_s", 1.0, 2, " s"),
        ("fig12", "/payload_limit/2/payload_limit_kg", 1000.0, 0, " g"),
        ("fig12", "/payload_limit/4/payload_limit_kg", 1000.0, 0, " g"),
        ("fig12", "/backbone_pa_for_paper_payload", 1e-3, 1, " kPa"),
        ("fig12", "/error_m", 100.0, 1, " cm"),
    ];
    let page = std::fs::read_to_string(format!("{ROOT}/docs/reproduction.md")).unwrap();
    let mut missing = Vec::new();
    for (figure, pointer, scale, decimals, unit) in cited {
        let summary = committed_summary(figure);
        let value = summary
            .pointer(pointer)
            .and_then(serde_json::Value::as_f64)
            .unwrap_or_else(|| panic!("docs/images/{figure}/summary.json has no number at {pointer}"));
        let shown = format!("**{:.*}{unit}**", decimals, value * scale);
        if !page.contains(&shown) {
            missing.push(format!("{figure}{pointer}: {shown}"));
        }
    }
    assert!(missing.is_empty(), "docs/reproduction.md does not show: {missing:?}");
    // The Fig. 12 rows agree with fig12's summary in plain text too (the duration).
    let fig12 = committed_summary("fig12");
    let duration = format!("in {:.0} s", fig12["duration_s"].as_f64().unwrap());
    assert!(page.contains(&duration), "docs/reproduction.md does not say {duration}");
}
