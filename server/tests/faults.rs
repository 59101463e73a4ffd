//! The fault campaign (`softarm bench faults --quick`), its two phases as two tests
//! (`--phase`), each on a recording console of its own on the simulator, so that the runner can
//! put them beside each other and beside the rest of the suite:
//!
//! - **servo moves**: every fault kind the console detects is injected mid-move, with the page
//!   open in Chromium; then a whole pick and place on the same console must run to its end and
//!   raise nothing (no false alarm);
//! - **pick and place**: into the backbone during a pick and place (`examples/pick_and_place.py`,
//!   as the cup takes hold of the box), the kinds the loaded backbone changes: the pneumatic
//!   observer's and the valves'. The kinds told by the signal alone (sensor and camera: the same
//!   rule on every chamber) are injected there only by the full run, `softarm bench faults
//!   --browser` (about 15 minutes: each such scenario is a whole approach to the box); here they
//!   are held to their budget in the servo moves. This phase runs without the page: its banner
//!   is the same code path as in a servo move.
//!
//! Each fault must be seen within its budget, the true pressure must stay below the chamber's
//! limit plus margin, the event must be in the `.rrd`, and (where the page is watched) the page
//! must show the banner. Leaks, drifting sensors and a blocked exhaust are the pneumatic
//! observer's. Both phases run the console as it ships.
#![allow(clippy::unwrap_used)]

mod support;

use support::ROOT;

/// Runs one phase of the suite's campaign, the page watched in Chromium or not; answers its
/// report and its outcomes.
fn campaign(phase: &str, browser: bool) -> (serde_json::Value, Vec<serde_json::Value>) {
    let mut args = vec!["bench", "faults", "--quick", "--json", "--phase", phase];
    if browser {
        args.push("--browser");
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(&args)
        .current_dir(ROOT)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_str(&text).unwrap();
    let outcomes = report["outcomes"].as_array().unwrap().clone();
    held_to_their_budgets(&outcomes, browser);
    assert_eq!(report["all_passed"], true);
    (report, outcomes)
}

/// Every outcome: no chamber past its limit, no false alarm, in the recording (and on the page,
/// if it was watched), and within its budget.
fn held_to_their_budgets(outcomes: &[serde_json::Value], browser: bool) {
    for o in outcomes {
        assert!(o["worst_over_limit_pa"].as_f64().unwrap() <= 0.0, "{o}");
        let detected = o["detection_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("never detected: {o}"));
        assert!(detected >= -0.05, "raised before it was injected, a false alarm: {o}");
        assert_eq!(o["in_recording"], true, "{o}");
        assert_eq!(
            o["banner"],
            if browser { true.into() } else { serde_json::Value::Null },
            "{o}"
        );
        assert!(detected <= o["budget_s"].as_f64().unwrap(), "{o}");
    }
}

/// Each of `codes` is raised by some outcome.
fn raised(outcomes: &[serde_json::Value], codes: &[&str]) {
    let seen: Vec<&str> = outcomes.iter().filter_map(|o| o["code"].as_str()).collect();
    for code in codes {
        assert!(seen.contains(code), "{code} is never raised: {seen:?}");
    }
}

#[test]
fn every_fault_in_a_servo_move_is_seen_within_its_budget_recorded_and_shown() {
    let (report, outcomes) = campaign("moves", true);
    assert!(outcomes
        .iter()
        .all(|o| o["during"].as_str().unwrap().starts_with("servo move")
            || o["during"].as_str().unwrap().starts_with("pressure step")));
    // Each code that is some scenario's only verdict. (An inlet stuck open may be told by
    // `valve_stuck`, `exhaust_blocked` or `overpressure`, whichever the supervisor sees first,
    // so which of them a run raises is not fixed.)
    raised(
        &outcomes,
        &[
            "sensor_invalid",
            "sensor_stuck",
            "sensor_rate",
            "supply",
            "camera",
            "exhaust_blocked",
            "leak",
        ],
    );
    let kinds: Vec<&str> = outcomes.iter().map(|o| o["fault"]["kind"].as_str().unwrap()).collect();
    for kind in [
        "sensor_nan",
        "sensor_out_of_range",
        "valve_stuck",
        "sensor_stuck",
        "sensor_offset",
        "supply_fail",
        "leak",
        "sensor_drift",
        "camera_freeze",
        "camera_dropout",
    ] {
        assert!(kinds.contains(&kind), "{kind} is not in the campaign");
    }
    let clean = &report["clean_pick_and_place"];
    assert_eq!(
        clean["completed"], true,
        "the pick and place after the faults did not finish: {clean}"
    );
    assert_eq!(
        clean["faults"],
        serde_json::json!([]),
        "the pick and place after the faults raised a false alarm: {clean}"
    );
    // A sensor drifting low as the servo lets sPAM 1 down to its 1.5 kPa floor was the last
    // known miss (#29), until the air balance judged a wide-open inlet below
    // `control.fill_check_from_pa` itself: `held_to_their_budgets` holds it to its budget.
    let let_down = outcomes
        .iter()
        .find(|o| o["during"] == "servo move (sPAM 1 let down)")
        .unwrap();
    assert_eq!(let_down["code"], "leak", "{let_down}");
}

#[test]
fn every_fault_the_loaded_backbone_changes_is_seen_during_a_pick_and_place() {
    // Without the page: the banner is the same code path for a fault in a pick and place as in
    // a servo move, where every code is watched for on the page, and a Chromium beside the
    // console doubles what this phase costs the machine for all of its six minutes.
    // (`softarm bench faults --browser` watches both phases.)
    let (report, outcomes) = campaign("pick", false);
    assert!(report["clean_pick_and_place"].is_null());
    let in_pick: Vec<&str> = outcomes
        .iter()
        .filter(|o| o["during"].as_str().unwrap().starts_with("pick and place"))
        .map(|o| o["fault"]["kind"].as_str().unwrap())
        .collect();
    assert_eq!(
        in_pick.len(),
        outcomes.len(),
        "a servo move in the pick-and-place phase"
    );
    raised(&outcomes, &["supply", "exhaust_blocked", "leak"]);
    for kind in ["valve_stuck", "supply_fail", "leak", "sensor_drift"] {
        assert!(
            in_pick.contains(&kind),
            "{kind} is not injected during a pick and place"
        );
    }
    // What --quick leaves to the full run: the faults told by the signal alone (the lib's
    // scenario tests check that each is injected in a servo move instead).
    let left_out: Vec<&str> = report["left_out"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        left_out.len(),
        7,
        "the suite's run leaves out more or less than the signal's faults: {left_out:?}"
    );
    for name in &left_out {
        let (_, during) = name.rsplit_once(" (").unwrap();
        assert!(during.starts_with("pick and place"), "{name}");
    }
    // The one time the backbone vents in a pick and place, as it is let down from the lift.
    assert!(
        outcomes
            .iter()
            .any(|o| o["during"] == "pick and place (set-down)" && o["fault"]["valve"] == "exhaust"),
        "an exhaust stuck closed is not injected during a pick and place"
    );
}
