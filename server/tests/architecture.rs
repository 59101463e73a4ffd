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
