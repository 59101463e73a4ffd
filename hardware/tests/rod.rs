//! The rod as the running simulator's truth (`sim.body.truth = "rod"`), on the virtual clock: the
//! world rests where the rod does, a pressure step overshoots and settles there, and gravity and
//! wrinkling put it where the arc truth is not.
#![allow(clippy::unwrap_used)]

mod common;

use softarm_hardware::rig::{ValveCommand, VirtualClock};
use softarm_hardware::sim::body::TruthModel;
use softarm_hardware::sim::config::BodyTruth;
use softarm_hardware::sim::rod::{Rod, RodLoad};
use softarm_hardware::sim::SimHandle;

use common::{default_sim, model, run};

fn rod_sim() -> (SimHandle, std::sync::Arc<VirtualClock>) {
    let mut config = default_sim();
    config.body.truth = BodyTruth::Rod;
    let clock = VirtualClock::new();
    (SimHandle::new(&model(), &config, clock.clone()), clock)
}

/// The rod's rest tip (robot base frame) for these gauge pressures (backbone, sPAM 1-3).
fn rod_tip(pressures: [f64; 4]) -> nalgebra::Vector3<f64> {
    let mut config = default_sim();
    config.body.truth = BodyTruth::Rod;
    let truth = TruthModel::new(&model(), &config.body);
    let mut rod = Rod::new(config.body.rod_segments);
    assert!(rod.solve(
        &truth,
        &RodLoad {
            spam_pa: [pressures[1], pressures[2], pressures[3]],
            backbone_pa: pressures[0],
            payload_kg: 0.0,
            friction: [0.0; 3],
        }
    ));
    rod.tip().0
}

#[test]
fn set_static_puts_the_world_where_the_rod_rests_and_the_arc_truth_does_not() {
    let pressures = [10_000.0, 16_000.0, 0.0, 0.0];
    let (sim, _clock) = rod_sim();
    sim.lock().set_static(pressures);
    let tip = nalgebra::Vector3::from(sim.lock().true_tip_m());
    let rod = rod_tip(pressures);
    // The live rod solves to 1e-5 N m (1e-4 rad of bend).
    assert!((tip - rod).norm() < 1e-4, "{tip} against the rod's {rod}");
    // The arc truth at the same pressures: the rod's wrinkled sections bend it further.
    let (arc, _clock) = common::new_sim();
    arc.lock().set_static(pressures);
    let arc_tip = nalgebra::Vector3::from(arc.lock().true_tip_m());
    assert!(tip[2] < arc_tip[2] - 0.03, "rod {tip} against arc {arc_tip}");
}

#[test]
fn a_step_overshoots_and_settles_where_the_rod_rests() {
    let (mut sim, clock) = rod_sim();
    {
        let mut w = sim.lock();
        w.set_static([10_000.0, 0.0, 0.0, 0.0]);
        let atm = w.config.pneumatics.atmosphere_pa;
        w.chambers[1].pressure_abs = atm + 10_000.0;
    }
    let mut peak: f64 = 0.0;
    for _ in 0..2500 {
        run(&mut sim, &clock, 0.002, [ValveCommand::HOLD; 4]);
        peak = peak.max(sim.lock().body.state.bend[0]);
    }
    let w = sim.lock();
    let final_bend = w.body.state.bend[0];
    assert!(peak > final_bend * 1.02, "peak {peak}, final {final_bend}");
    let p = w.true_pressures();
    let tip = nalgebra::Vector3::from(w.true_tip_m());
    let rod = rod_tip(p);
    // At rest within the friction band: the returning sPAM holds up to h less tension.
    assert!((tip - rod).norm() < 0.01, "{tip} against the rod's {rod} at {p:?}");
    assert!(w.body.state.bend_rate[0].abs() < 1e-3, "{:?}", w.body.state);
}
