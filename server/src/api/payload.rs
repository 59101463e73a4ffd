//! The payload limit (paper Section V): the inflated backbone buckles transversely under
//! F = pi P R^3 / L, so the heaviest load the cup may carry grows with the measured backbone
//! pressure. The operator (or a script) says what a load weighs with `PUT /api/gripper
//! {"vacuum": true, "load_kg"}`; the console warns once when a gripped load exceeds the limit,
//! and again only after it has been back within it. Nothing here reads the scene.

use super::AppState;
use crate::events::Level;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

/// The heaviest load a client may declare, kg (the robot lifts a few hundred grams at most).
pub const MAX_DECLARED_KG: f64 = 10.0;

/// The limit's coefficient and the declared load.
#[derive(Debug)]
pub struct Payload {
    /// The payload limit per pascal of backbone pressure, kg/Pa.
    per_pa_kg: f64,
    /// The load the client declared for what the cup holds, kg; forgotten when the vacuum goes off.
    load_kg: Mutex<Option<f64>>,
    /// Whether the last check found a gripped load above the limit.
    over: AtomicBool,
}

/// What the state's `gripper` adds: the limit, the declared load, and whether it is exceeded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PayloadView {
    pub limit_kg: f64,
    pub load_kg: Option<f64>,
    pub overloaded: bool,
}

impl Payload {
    pub fn new(model: &softarm_hardware::model::RobotModel) -> Self {
        Self {
            per_pa_kg: model.payload_limit_kg(1.0),
            load_kg: Mutex::new(None),
            over: AtomicBool::new(false),
        }
    }

    pub fn declare(&self, load_kg: Option<f64>) {
        *self.load_kg.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = load_kg;
    }

    /// At a measured backbone pressure, with the gripper holding (or, without a vacuum switch,
    /// with the vacuum on).
    pub fn view(&self, backbone_pa: f64, gripping: bool) -> PayloadView {
        let limit_kg = self.per_pa_kg * backbone_pa.max(0.0);
        let load_kg = *self.load_kg.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        PayloadView {
            limit_kg,
            load_kg,
            overloaded: gripping && load_kg.is_some_and(|m| m > limit_kg),
        }
    }
}

/// Whether the state counts as gripping: the vacuum switch says so, or there is none and the
/// vacuum is on.
pub fn gripping(s: &crate::control::ControlState) -> bool {
    s.holding.unwrap_or(s.vacuum)
}

/// Warns in the events when a gripped load goes over the limit, once per excursion (the
/// console's sweeper calls this a few times a second).
pub fn check(app: &AppState) {
    let Some(s) = app.shared.state.load() else { return };
    let v = app.payload.view(s.pressure_pa[0], gripping(&s));
    let was = app.payload.over.swap(v.overloaded, Ordering::AcqRel);
    if v.overloaded && !was {
        let load = v.load_kg.unwrap_or(0.0);
        app.event(Level::Warn, format!("the load ({:.0} g) exceeds the payload limit ({:.0} g at backbone {:.1} kPa): the backbone may buckle; raise the backbone or set the load down", load * 1e3, v.limit_kg * 1e3, s.pressure_pa[0] / 1e3));
    } else if was && !v.overloaded && gripping(&s) {
        app.event(
            Level::Info,
            format!("the load is within the payload limit again ({:.0} g)", v.limit_kg * 1e3),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn payload() -> Payload {
        let config = crate::config::load(&[]).unwrap();
        Payload::new(&softarm_hardware::model::RobotModel::new(&config.robot).unwrap())
    }

    #[test]
    fn the_limit_is_the_papers_buckling_load_and_only_a_gripped_declared_load_exceeds_it() {
        let p = payload();
        // pi P R^3 / (L g) for R = 2.4 cm and L = 42 cm: about 105 g at 10 kPa, 211 g at 20 kPa.
        assert!((p.view(10_000.0, false).limit_kg - 0.1054).abs() < 1e-3);
        assert!((p.view(20_000.0, false).limit_kg - 0.2109).abs() < 1e-3);
        assert_eq!(p.view(-50.0, false).limit_kg, 0.0);
        assert!(!p.view(10_000.0, true).overloaded, "no declared load, no warning");
        p.declare(Some(0.15));
        assert!(p.view(10_000.0, true).overloaded);
        assert!(!p.view(10_000.0, false).overloaded, "not gripped");
        assert!(!p.view(20_000.0, true).overloaded, "a stiffer backbone carries it");
        p.declare(None);
        assert_eq!(p.view(10_000.0, true).load_kg, None);
    }
}
