//! The simulator's rod (#31) from the command line: `softarm sim statics`, against PyElastica
//! (a Cosserat-rod solver that no one here wrote) below wrinkling and against the analytic law
//! of an inflated beam above it (`tests/peers/elastica_rod.py`), and its refusals.
#![allow(clippy::unwrap_used)]

use std::process::Command;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
const SOFTARM: &str = env!("CARGO_BIN_EXE_softarm");

/// The default robot with the rod as its truth (`sim.body.truth = "rod"`).
fn rod_config() -> String {
    format!("{ROOT}/config/robots/rod.toml")
}

fn statics_on(config: &[&str], args: &[&str]) -> std::process::Output {
    Command::new(SOFTARM)
        .args(config)
        .args(["sim", "statics"])
        .args(args)
        .output()
        .unwrap()
}

fn statics(args: &[&str]) -> std::process::Output {
    statics_on(&["--config", &rod_config()], args)
}

fn json(args: &[&str]) -> serde_json::Value {
    let out = statics(&[args, &["--json"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_rod_matches_pyelastica_below_wrinkling_and_the_inflated_beam_law_above() {
    // Numba compiles PyElastica's kernels once per machine (about 20 s) into this cache.
    let out = Command::new(format!("{ROOT}/.venv/bin/python"))
        .arg(format!("{ROOT}/tests/peers/elastica_rod.py"))
        .arg(SOFTARM)
        .args(["--config", &rod_config()])
        .env("NUMBA_CACHE_DIR", format!("{ROOT}/.venv/numba-cache"))
        .output()
        .expect("the peer needs .venv with pyelastica: run scripts/setup.sh");
    let said = String::from_utf8_lossy(&out.stdout);
    println!("{said}");
    assert!(out.status.success(), "{said}\n{}", String::from_utf8_lossy(&out.stderr));
    // Eleven shapes compared, two wrinkled arms checked.
    assert_eq!(said.lines().filter(|l| l.starts_with("case ")).count(), 11, "{said}");
    assert_eq!(said.lines().filter(|l| l.starts_with("wrinkled ")).count(), 2, "{said}");
}

#[test]
fn the_loaded_spam_bends_the_arm_about_two_radians_at_16_kpa_and_the_antagonists_are_straps() {
    // #31: at 16 kPa the sPAM's tension under load bends the arm about 1.9 rad; the flat
    // antagonists, pulled past their 0.42 m flat length, carry the film's tension and limit it.
    let v = json(&["--pressures", "16000,0,0"]);
    let axis: Vec<f64> = v["tip_axis"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_f64().unwrap())
        .collect();
    let bend = axis[2].clamp(-1.0, 1.0).acos();
    assert!((1.6..2.3).contains(&bend), "bend {bend} rad: {v}");
    let lengths = v["spam_length_m"].as_array().unwrap();
    let tensions = v["tension_n"].as_array().unwrap();
    for i in [1, 2] {
        let (l, t) = (lengths[i].as_f64().unwrap(), tensions[i].as_f64().unwrap());
        assert!(l > 0.42 && l < 0.4225, "antagonist {i} at {l} m: {v}");
        assert!(t > 0.5, "antagonist {i} carries {t} N as a strap: {v}");
    }
    // Far past the wrinkling moment at the working backbone pressure.
    assert_eq!(v["wrinkled"], true, "{v}");
    assert_eq!(v["collapsed"], false, "{v}");
    let shape = v["shape_m"].as_array().unwrap();
    assert_eq!(shape.len(), 25, "24 segments by default: {v}");
}

#[test]
fn on_the_default_robot_it_prints_the_arc_truth_which_models_no_wrinkling() {
    // The default config's truth is the sagging arc: `sim statics` prints that body, not the
    // rod, and says which.
    let out = statics_on(&[], &["--pressures", "16000,0,0", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let arc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rod = json(&["--pressures", "16000,0,0"]);
    assert_eq!(
        (arc["truth"].as_str(), rod["truth"].as_str()),
        (Some("arc"), Some("rod"))
    );
    assert_eq!(arc["converged"], true, "{arc}");
    assert!(arc["wrinkled"].is_null() && arc["collapsed"].is_null(), "{arc}");
    let bend = |v: &serde_json::Value| v["tip_axis"][2].as_f64().unwrap().clamp(-1.0, 1.0).acos();
    // The rod's straps and tendons bend it further than the arc's one curvature (1.9 and 1.5 rad).
    assert!((1.2..1.8).contains(&bend(&arc)), "arc bend {}: {arc}", bend(&arc));
    assert!(
        bend(&rod) > bend(&arc) + 0.1,
        "rod {} against arc {}",
        bend(&rod),
        bend(&arc)
    );
    // Its shape runs from the base to its tip.
    let shape = arc["shape_m"].as_array().unwrap();
    assert!(shape.len() >= 2, "{arc}");
    assert_eq!(shape[0], serde_json::json!([0.0, 0.0, 0.0]), "{arc}");
    assert_eq!(shape[shape.len() - 1], arc["tip_m"], "{arc}");
}

#[test]
fn a_load_past_what_a_soft_backbone_holds_is_a_collapse() {
    let light = json(&["--pressures", "0,0,0", "--backbone", "4000", "--load-kg", "0.0"]);
    assert_eq!(light["collapsed"], false, "{light}");
    let heavy = json(&["--pressures", "0,0,0", "--backbone", "4000", "--load-kg", "0.3"]);
    assert_eq!(heavy["collapsed"], true, "{heavy}");
}

#[test]
fn bad_statics_input_is_a_one_line_error() {
    for (args, says) in [
        (vec!["--pressures", "-1,0,0"], "sPAM pressures"),
        (vec!["--pressures", "NaN,0,0"], "not a finite number"),
        (vec!["--pressures", "0,0"], "expected 3"),
        (vec!["--pressures", "0,0,0", "--backbone", "-5"], "--backbone"),
        (vec!["--pressures", "0,0,0", "--load-kg", "-0.1"], "--load-kg"),
        (vec!["--pressures", "0,0,0", "--segments", "1"], "--segments"),
    ] {
        let out = statics(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(
            out.stdout.is_empty(),
            "{args:?} printed {}",
            String::from_utf8_lossy(&out.stdout)
        );
    }
}
