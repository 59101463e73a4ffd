//! The reproduction from the command line: the scipy peer, and `reproduce all --quick`.

use super::*;

/// `benches/compare_scipy.py`, the peer for `bench fk`: fsolve, given the analytic Jacobian,
/// solves exactly the triples softarm solved, converges on every one, and lands on the same
/// tips. (Its speed ratio is a benchmark's business; this checks only that the race is fair.)
#[test]
fn the_scipy_peer_solves_the_same_triples_and_agrees() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let out = Command::new(format!("{root}/.venv/bin/python"))
        .args([
            "benches/compare_scipy.py",
            "--softarm",
            env!("CARGO_BIN_EXE_softarm"),
            "--samples",
            "200",
        ])
        .current_dir(root)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_str(&stdout[..=stdout.rfind('}').unwrap()]).unwrap();
    assert_eq!(report["samples"], 200);
    assert_eq!(report["fsolve_failures"], 0, "{report}");
    assert!(report["max_tip_disagreement_m"].as_f64().unwrap() < 1e-6, "{report}");
}

/// `reproduce all --quick` runs every figure and writes the contract's keys, with one table.
///
/// Fig. 8: the peak contraction of the paper's test sPAM (0.4734 by Eq. 3), the pouch model's
/// 1 - 2/pi, and the bench's friction loop (the return below the stretch). Fig. 10: the fit on
/// tracked poses explains them better than the configured model did, and to within the tracker
/// noise on poses it has not seen. Fig. 11 is deterministic in lockstep, so its figures can hold
/// thresholds: the servo settles; it settles before the paper's law does (or the paper's law
/// never settles); and nothing beats the time-optimal input by more than noise (three frames):
/// not the servo, which would mean the baseline was broken rather than beaten, and not the
/// plain PI step, which is one of the inputs the search starts from. Fig. 12: the box is placed.
#[test]
fn reproduce_all_quick_writes_every_figure_and_keeps_their_figures() {
    let dir = scratch("all");
    let out = softarm(&["reproduce", "all", "--quick", "--out", dir.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    for figure in ["fig6", "fig8", "fig10", "fig11", "fig12"] {
        assert!(
            stdout.lines().any(|l| l.starts_with(figure) && !l.contains("FAILED")),
            "{figure} in the table: {stdout}"
        );
    }
    let read = |figure: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(figure).join("summary.json")).unwrap()).unwrap()
    };
    let all: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(all["fig8"], read("fig8"));
    // The committed full runs (docs/images, which docs/reproduction.md cites) have the keys that
    // the code writes today: a summary from older code would not.
    for figure in ["fig8", "fig10", "fig11", "fig12"] {
        let committed: Value = serde_json::from_str(
            &std::fs::read_to_string(format!(
                "{}/../docs/images/{figure}/summary.json",
                env!("CARGO_MANIFEST_DIR")
            ))
            .unwrap(),
        )
        .unwrap();
        let (mut now, mut then) = (std::collections::BTreeSet::new(), std::collections::BTreeSet::new());
        key_paths(&read(figure), "", &mut now);
        key_paths(&committed, "", &mut then);
        assert_eq!(
            then.symmetric_difference(&now).collect::<Vec<_>>(),
            Vec::<&String>::new(),
            "docs/images/{figure}/summary.json against the keys written now"
        );
    }

    let fig8 = read("fig8");
    assert!(
        (fig8["predicted_eps_max"].as_f64().unwrap() - 0.4734).abs() < 1e-3,
        "{fig8}"
    );
    assert!(
        (fig8["pouch_eps_max"].as_f64().unwrap() - (1.0 - 2.0 / std::f64::consts::PI)).abs() < 1e-9,
        "{fig8}"
    );
    assert!(
        (fig8["knee_2l0_over_w"].as_f64().unwrap() - 1.444).abs() < 0.01,
        "{fig8}"
    );
    // The loop's size is the configured sim.body.hysteresis (0.08), a parameter, not a result:
    // (1 - h) / (1 + h) at mid-stroke, and the stretch h above Eq. (4).
    let back = fig8["force"]["return_over_stretch_at_mid"].as_f64().unwrap();
    let stretch = fig8["force"]["stretch_over_model_at_mid"].as_f64().unwrap();
    assert!(
        (back - 0.858).abs() < 0.005 && fig8["force"]["loop_work_mj"].as_f64().unwrap() > 0.0,
        "{fig8}"
    );
    assert!((stretch - 1.08).abs() < 0.005, "{fig8}");
    for png in [
        "fig8a_l0_over_w.png",
        "fig8a_2l0_over_w.png",
        "fig8b_pouch.png",
        "fig8c_force.png",
    ] {
        assert!(
            std::fs::metadata(dir.join("fig8").join(png)).unwrap().len() > 1000,
            "{png}"
        );
    }

    let fig10 = read("fig10");
    assert_eq!(fig10["samples"], 20, "{fig10}");
    assert_eq!(fig10["paper_mean_error_m"], 0.055);
    let (mean, before, unseen) = (
        fig10["mean_error_m"].as_f64().unwrap(),
        fig10["before_identification"]["mean_error_m"].as_f64().unwrap(),
        fig10["unseen_poses"]["mean_error_m"].as_f64().unwrap(),
    );
    assert!(mean < 0.5 * before, "identification halves the error at least: {fig10}");
    assert!(
        fig10["max_error_m"].as_f64().unwrap() >= mean && unseen < 0.03,
        "{fig10}"
    );
    // The tracked poses refit from their CSV to the same figure.
    let csv = dir.join("fig10").join("fig10_tracked.csv");
    let refit = json(&["model", "identify", "--data", csv.to_str().unwrap(), "--json"]);
    assert_eq!(refit["samples"], 20);
    assert!(
        (f(&refit["mean_error_m"]) - mean).abs() < 1e-3,
        "{refit} against {fig10}"
    );

    let summary = read("fig11");
    for key in ["servo", "optimum", "pi_step", "paper_law"] {
        for figure in ["rise_s", "settle_s"] {
            assert!(summary[key].get(figure).is_some(), "{key}.{figure}: {summary}");
        }
    }
    let settle = |key: &str| {
        summary[key]["settle_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} settles: {summary}"))
    };
    let (servo, optimum, pi_step) = (settle("servo"), settle("optimum"), settle("pi_step"));
    if let Some(paper) = summary["paper_law"]["settle_s"].as_f64() {
        assert!(servo < paper, "the servo settles before the paper's law: {summary}");
    }
    let noise = 3.0 / 30.0;
    assert!(servo >= optimum - noise, "the servo beats the optimum: {summary}");
    assert!(pi_step >= optimum - noise, "the PI step beats the optimum: {summary}");
    assert!(
        summary["optimum_search"]["rollouts"].as_u64().unwrap_or(0) >= 10,
        "the optimum was searched: {summary}"
    );

    let fig12 = read("fig12");
    assert_eq!(fig12["placed"], true, "{fig12}");
    assert!(
        fig12["error_m"].as_f64().unwrap() < 0.04 && fig12["duration_s"].as_f64().unwrap() > 0.0,
        "{fig12}"
    );
    let at_20 = fig12["payload_limit"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["backbone_pa"] == 20_000.0)
        .unwrap()["payload_limit_kg"]
        .as_f64()
        .unwrap();
    assert!((at_20 - 0.211).abs() < 0.002, "{fig12}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A path through a summary's keys, array elements merged, with the type at its end.
fn key_paths(value: &serde_json::Value, at: &str, out: &mut std::collections::BTreeSet<String>) {
    match value {
        serde_json::Value::Object(map) => {
            for (k, v) in map {
                key_paths(v, &format!("{at}/{k}"), out);
            }
        }
        serde_json::Value::Array(items) => {
            for v in items {
                key_paths(v, &format!("{at}/[]"), out);
            }
        }
        _ => {
            out.insert(at.to_string());
        }
    }
}
