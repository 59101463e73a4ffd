//! The fault campaign (`softarm bench faults --browser --quick`): every fault kind the console
//! detects is injected mid-move into a recording console on the simulator, and again into the
//! backbone during a pick and place (`examples/pick_and_place.py`, as the cup takes hold of the
//! box) where the loaded backbone changes the verdict: the pneumatic observer's and the valves'
//! kinds. The kinds told by the signal alone (sensor and camera: the same rule on every chamber)
//! are injected in a pick and place only by the full run, `softarm bench faults --browser`
//! (about 15 minutes: each such scenario is a whole approach to the box); here they are held to
//! their budget in the servo moves. The page is open in Chromium. Each must be seen within its budget, the true pressure must
//! stay below the chamber's limit plus margin, the event must be in the `.rrd`, and the page
//! must show the banner. Leaks, drifting sensors and a blocked exhaust are the pneumatic
//! observer's. Both phases run the console as it ships. After the servo-move faults, a whole
//! pick and place on the same console must run to its end and raise nothing: no false alarm.
#![allow(clippy::unwrap_used)]

mod support;

use support::ROOT;

#[test]
fn every_fault_is_seen_within_its_budget_recorded_and_shown() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["bench", "faults", "--browser", "--quick", "--json"])
        .current_dir(ROOT)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_str(&text).unwrap();
    let outcomes = report["outcomes"].as_array().unwrap();
    let codes: Vec<&str> = outcomes.iter().filter_map(|o| o["code"].as_str()).collect();
    for code in ["leak", "exhaust_blocked", "supply", "valve_stuck", "camera"] {
        assert!(codes.contains(&code), "{code} is never raised");
    }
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
    let in_pick: Vec<&str> = outcomes
        .iter()
        .filter(|o| o["during"].as_str().unwrap().starts_with("pick and place"))
        .map(|o| o["fault"]["kind"].as_str().unwrap())
        .collect();
    for kind in ["valve_stuck", "supply_fail", "leak", "sensor_drift"] {
        assert!(
            in_pick.contains(&kind),
            "{kind} is not injected during a pick and place"
        );
    }
    // What --quick leaves to the full run: the faults told by the signal alone, each of them
    // injected (and held to its budget below) in a servo move instead.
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
        let (kind, during) = name.rsplit_once(" (").unwrap();
        assert!(during.starts_with("pick and place"), "{name}");
        assert!(
            outcomes
                .iter()
                .any(|o| o["kind"] == kind && o["during"].as_str().unwrap().starts_with("servo move")),
            "{name} is left out of the pick and place, and not injected in a servo move either"
        );
    }
    // The one time the backbone vents in a pick and place, as it is let down from the lift.
    assert!(
        outcomes
            .iter()
            .any(|o| o["during"] == "pick and place (set-down)" && o["fault"]["valve"] == "exhaust"),
        "an exhaust stuck closed is not injected during a pick and place"
    );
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
    // The known miss (the campaign names why): a sensor drifting low as the servo lets sPAM 1
    // down to its 1.5 kPa floor (#29). It is still held to no false alarm and no chamber past
    // its limit; every other fault to its budget too. (A sensor stuck in a servo move was one
    // until its rule became the sensor's own noise.)
    let misses: Vec<String> = outcomes
        .iter()
        .filter(|o| !o["known_miss"].is_null())
        .map(|o| format!("{} ({})", o["kind"].as_str().unwrap(), o["during"].as_str().unwrap()))
        .collect();
    assert_eq!(misses, ["sensor drift (-2 kPa/s) (servo move (sPAM 1 let down))"]);
    for o in outcomes {
        assert!(o["worst_over_limit_pa"].as_f64().unwrap() <= 0.0, "{o}");
        let Some(detected) = o["detection_s"].as_f64() else {
            assert!(!o["known_miss"].is_null(), "never detected: {o}");
            continue;
        };
        assert!(detected >= -0.05, "raised before it was injected, a false alarm: {o}");
        assert_eq!(o["in_recording"], true, "{o}");
        assert_eq!(o["banner"], true, "{o}");
        if o["known_miss"].is_null() {
            assert!(detected <= o["budget_s"].as_f64().unwrap(), "{o}");
        }
    }
    assert_eq!(report["all_passed"], true);
}
