//! `softarm bench servo --ablate`.

use super::*;

/// `bench servo --ablate` runs the planning law's moves from a vented arm with everything
/// identified, then with each identified input nominal: every variant settles every target, the
/// identified run is its own baseline, and flat valve curves change the moves (the planner plans
/// with the curves; their slow-down is the benchmark's to report, not a threshold here).
#[test]
fn the_ablation_runs_each_identified_input_replaced_and_the_curves_change_the_moves() {
    let out = softarm(&["bench", "servo", "--ablate", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let variants = r["variants"].as_array().unwrap();
    let names: Vec<&str> = variants.iter().map(|v| v["replaced"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 5, "{names:?}");
    assert!(
        names[0].starts_with("nothing") && names[1].starts_with("valve curves"),
        "{names:?}"
    );
    assert_eq!(variants[0]["slow_down"].as_f64(), Some(1.0), "{r}");
    for v in variants {
        let settled = v["from_vented"]["settled_s"].as_array().unwrap();
        assert_eq!(settled.len(), 4, "{v}");
        assert!(settled.iter().all(|s| s.is_f64()), "a move did not settle: {v}");
    }
    assert_ne!(
        variants[0]["from_vented"]["settled_s"], variants[1]["from_vented"]["settled_s"],
        "flat curves left every move as it was: {r}"
    );
}
