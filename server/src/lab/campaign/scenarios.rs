//! The fault campaign's scenarios: each fault kind, when it is injected, what the console must
//! raise and how soon.

use serde_json::{json, Value};

/// When a fault is injected: during a servo move, or during a step of sPAM 1's setpoint, for a
/// valve that shows its fault only when its chamber must fill (or empty): the servo may bend
/// the tip by moving the other chambers instead.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum During {
    /// During a servo move to a target that sPAM 1 fills to reach.
    ServoMove,
    /// During a servo move to a target that the servo reaches by letting sPAM 1 down to its
    /// floor (`servo.min_pressure_pa`).
    ServoLetDown,
    /// Just before a servo move that sPAM 1 fills to reach: a failed supply shows only when a
    /// chamber must fill, and a move may be all but done 0.3 s in.
    ServoStart,
    StepUp,
    StepDown,
    /// As the cup takes hold of the box in a pick and place, before the lift.
    Carry,
    /// In a pick and place, once the backbone holds the box up: an inlet stuck open during the
    /// lift is a fill like any other until the chamber passes its setpoint.
    Lifted,
    /// In a pick and place, once the box is let go, as the backbone is let down from the lift:
    /// the one time in a pick and place that it vents.
    SetDown,
}

impl During {
    pub(super) fn name(self) -> &'static str {
        match self {
            During::ServoMove => "servo move",
            During::ServoLetDown => "servo move (sPAM 1 let down)",
            During::ServoStart => "servo move (from its start)",
            During::StepUp => "pressure step up",
            During::StepDown => "pressure step down",
            During::Carry => "pick and place",
            During::Lifted => "pick and place (lifted)",
            During::SetDown => "pick and place (set-down)",
        }
    }

    pub(super) fn in_pick_and_place(self) -> bool {
        matches!(self, During::Carry | During::Lifted | During::SetDown)
    }
}

/// One kind of fault: what is injected, what the console must raise, and how soon.
pub(super) struct Scenario {
    pub(super) name: &'static str,
    /// When the fault is injected.
    pub(super) during: During,
    /// The faulty chamber: 0 the backbone, 1 to 3 the sPAMs.
    pub(super) chamber: usize,
    pub(super) fault: Value,
    /// Any of these fault codes counts.
    pub(super) codes: &'static [&'static str],
    pub(super) budget_s: f64,
}

impl Scenario {
    /// Whether the console tells this fault by the signal alone (a reading out of range, too
    /// fast, without its noise; a camera without new frames): the same rule on every chamber
    /// and in every move, unlike the pneumatic observer's and the valves', which judge the
    /// chamber's air against its state.
    pub(super) fn told_by_the_signal(&self) -> bool {
        self.codes
            .iter()
            .all(|c| matches!(*c, "sensor_invalid" | "sensor_rate" | "sensor_stuck" | "camera"))
    }
}

pub(super) fn scenarios() -> Vec<Scenario> {
    let spam1 = "spam1";
    vec![
        Scenario {
            name: "sensor NaN",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "sensor_nan", "chamber": spam1}),
            codes: &["sensor_invalid"],
            budget_s: 0.2,
        },
        Scenario {
            name: "sensor open wire",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "sensor_out_of_range", "chamber": spam1, "high": false}),
            codes: &["sensor_invalid"],
            budget_s: 0.2,
        },
        Scenario {
            name: "sensor short",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "sensor_out_of_range", "chamber": spam1, "high": true}),
            codes: &["sensor_invalid"],
            budget_s: 0.2,
        },
        Scenario {
            name: "stuck inlet (open)",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "valve_stuck", "chamber": spam1, "valve": "inlet", "opening": 1.0}),
            codes: &["valve_stuck", "exhaust_blocked", "overpressure"],
            budget_s: 1.0,
        },
        Scenario {
            name: "stuck inlet (closed)",
            during: During::StepUp,
            chamber: 1,
            fault: json!({"kind": "valve_stuck", "chamber": spam1, "valve": "inlet", "opening": 0.0}),
            codes: &["supply"],
            budget_s: 1.0,
        },
        Scenario {
            name: "stuck sensor",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "sensor_stuck", "chamber": spam1}),
            codes: &["sensor_stuck"],
            budget_s: 1.0,
        },
        Scenario {
            name: "sensor offset (-10 kPa)",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "sensor_offset", "chamber": spam1, "offset_pa": -10000.0}),
            codes: &["sensor_rate"],
            budget_s: 3.0,
        },
        Scenario {
            name: "supply failure",
            during: During::ServoStart,
            chamber: 1,
            fault: json!({"kind": "supply_fail"}),
            codes: &["supply"],
            budget_s: 3.0,
        },
        // The camera's: the servo stops and the pressures hold (no budget in the contract: a
        // second, twice the half second either takes to show).
        Scenario {
            name: "camera frozen",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "camera_freeze"}),
            codes: &["camera"],
            budget_s: 1.0,
        },
        Scenario {
            name: "camera dropout",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "camera_dropout"}),
            codes: &["camera"],
            budget_s: 1.0,
        },
        // The pneumatic observer's.
        Scenario {
            name: "stuck exhaust (closed)",
            during: During::StepDown,
            chamber: 1,
            fault: json!({"kind": "valve_stuck", "chamber": spam1, "valve": "exhaust", "opening": 0.0}),
            codes: &["exhaust_blocked"],
            budget_s: 1.0,
        },
        // The backbone: the one chamber held pressurised throughout a move.
        Scenario {
            name: "backbone leak (20 % of a valve)",
            during: During::ServoMove,
            chamber: 0,
            fault: json!({"kind": "leak", "chamber": "backbone", "fraction": 0.2}),
            codes: &["leak"],
            budget_s: 5.0,
        },
        Scenario {
            name: "sensor drift (-2 kPa/s)",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "sensor_drift", "chamber": spam1, "rate_pa_per_s": -2000.0}),
            codes: &["leak"],
            budget_s: 3.0,
        },
        Scenario {
            name: "sensor drift (-2 kPa/s)",
            during: During::ServoLetDown,
            chamber: 1,
            fault: json!({"kind": "sensor_drift", "chamber": spam1, "rate_pa_per_s": -2000.0}),
            codes: &["leak"],
            budget_s: 3.0,
        },
        // A sensor drifting high makes the loop vent a chamber that seems to rise meanwhile:
        // from pressures alone, that is also what an inlet stuck open looks like.
        Scenario {
            name: "sensor drift (+2 kPa/s)",
            during: During::ServoMove,
            chamber: 1,
            fault: json!({"kind": "sensor_drift", "chamber": spam1, "rate_pa_per_s": 2000.0}),
            codes: &["exhaust_blocked", "valve_stuck"],
            budget_s: 3.0,
        },
    ]
}

/// Each kind again, in a pick and place: on the backbone, which lifts and carries the box, as
/// the cup takes hold of it; an exhaust stuck closed as the backbone is let down from the lift
/// (it does not vent while it carries the box).
pub(super) fn carry_scenarios() -> Vec<Scenario> {
    let carry = |name, fault: Value, codes, budget_s| Scenario {
        name,
        during: During::Carry,
        chamber: 0,
        fault,
        codes,
        budget_s,
    };
    let bb = "backbone";
    vec![
        carry(
            "sensor NaN",
            json!({"kind": "sensor_nan", "chamber": bb}),
            &["sensor_invalid"],
            0.2,
        ),
        carry(
            "sensor open wire",
            json!({"kind": "sensor_out_of_range", "chamber": bb, "high": false}),
            &["sensor_invalid"],
            0.2,
        ),
        carry(
            "sensor short",
            json!({"kind": "sensor_out_of_range", "chamber": bb, "high": true}),
            &["sensor_invalid"],
            0.2,
        ),
        Scenario {
            during: During::Lifted,
            ..carry(
                "stuck inlet (open)",
                json!({"kind": "valve_stuck", "chamber": bb, "valve": "inlet", "opening": 1.0}),
                &["valve_stuck", "exhaust_blocked", "overpressure"],
                1.0,
            )
        },
        carry(
            "stuck inlet (closed)",
            json!({"kind": "valve_stuck", "chamber": bb, "valve": "inlet", "opening": 0.0}),
            &["supply"],
            1.0,
        ),
        Scenario {
            during: During::SetDown,
            ..carry(
                "stuck exhaust (closed)",
                json!({"kind": "valve_stuck", "chamber": bb, "valve": "exhaust", "opening": 0.0}),
                &["exhaust_blocked"],
                1.0,
            )
        },
        carry(
            "stuck sensor",
            json!({"kind": "sensor_stuck", "chamber": bb}),
            &["sensor_stuck"],
            1.0,
        ),
        // At the approach's 6 kPa, a 10 kPa offset reads below zero: out of range, or the jump.
        carry(
            "sensor offset (-10 kPa)",
            json!({"kind": "sensor_offset", "chamber": bb, "offset_pa": -10000.0}),
            &["sensor_rate", "sensor_invalid"],
            3.0,
        ),
        carry("supply failure", json!({"kind": "supply_fail"}), &["supply"], 3.0),
        carry("camera frozen", json!({"kind": "camera_freeze"}), &["camera"], 1.0),
        carry("camera dropout", json!({"kind": "camera_dropout"}), &["camera"], 1.0),
        // The pneumatic observer's, while the backbone holds the box up.
        Scenario {
            during: During::Lifted,
            ..carry(
                "backbone leak (20 % of a valve)",
                json!({"kind": "leak", "chamber": bb, "fraction": 0.2}),
                &["leak"],
                5.0,
            )
        },
        Scenario {
            during: During::Lifted,
            ..carry(
                "sensor drift (-2 kPa/s)",
                json!({"kind": "sensor_drift", "chamber": bb, "rate_pa_per_s": -2000.0}),
                &["leak"],
                3.0,
            )
        },
        Scenario {
            during: During::Lifted,
            ..carry(
                "sensor drift (+2 kPa/s)",
                json!({"kind": "sensor_drift", "chamber": bb, "rate_pa_per_s": 2000.0}),
                &["exhaust_blocked", "valve_stuck"],
                3.0,
            )
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--quick` leaves the faults told by the signal alone out of the pick and place: each of
    /// them must be injected in a servo move instead (the same rule on every chamber).
    #[test]
    fn each_fault_quick_leaves_out_of_the_pick_and_place_is_injected_in_a_servo_move() {
        let moves = scenarios();
        let left_out: Vec<Scenario> = carry_scenarios()
            .into_iter()
            .filter(Scenario::told_by_the_signal)
            .collect();
        assert_eq!(left_out.len(), 7, "the signal's faults in a pick and place changed");
        for s in left_out {
            assert!(
                moves.iter().any(|m| m.name == s.name && !m.during.in_pick_and_place()),
                "{} is left out of the quick pick and place, and not injected in a servo move",
                s.name
            );
        }
        assert!(carry_scenarios().iter().all(|s| s.during.in_pick_and_place()));
    }
}
