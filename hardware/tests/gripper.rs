//! The vacuum gripper on the simulated robot, on the virtual clock: the cup seals only square
//! and close to a lid, a carried box and the cup stop at solids, and a soft backbone buckles
//! (at the paper's formula on the arc, where a section collapses on the rod).
#![allow(clippy::unwrap_used)]

mod common;

use common::{default_sim, model, new_sim, only, run};
use nalgebra::Vector3;
use softarm_hardware::rig::{Chamber, Gripper, ValveCommand, VirtualClock};
use softarm_hardware::sim::config::BodyTruth;
use softarm_hardware::sim::SimHandle;
use std::sync::Arc;

/// Puts the arm at rest in a pose and the box's lid `gap` m under the vacuum cup. Returns the
/// angle (deg) between the cup's axis and straight down.
fn box_under_cup(sim: &SimHandle, pressures: [f64; 4], gap: f64) -> f64 {
    let mut w = sim.lock();
    w.set_static(pressures);
    let pose = w.tip_pose();
    let cup = pose.cup_world(w.scene.config.gripper_reach_m);
    let b = &mut w.scene.boxes[0];
    b.position = cup - Vector3::new(0.0, 0.0, b.size[2] + gap);
    // Hold it up there (it would fall to the table below otherwise): a table of its own.
    let mut stand = w.scene.tables[0];
    let p = w.scene.boxes[0].position;
    (stand.min, stand.max) = (
        Vector3::new(p[0] - 0.05, p[1] - 0.05, 0.0),
        Vector3::new(p[0] + 0.05, p[1] + 0.05, p[2]),
    );
    w.scene.tables = vec![stand];
    (-pose.axis_world()[2]).acos().to_degrees()
}

/// The cup's angle off straight down (deg), with the arm at rest under `pressures`.
fn cup_angle(sim: &SimHandle, pressures: [f64; 4]) -> f64 {
    let mut w = sim.lock();
    w.set_static(pressures);
    (-w.tip_pose().axis_world()[2]).acos().to_degrees()
}

/// The pressures with sPAM 1 pulling alone (the others at 1.5 kPa) that turn the cup to `deg`
/// off straight down at the backbone pressure `backbone_pa`, found on the truth body (a
/// stronger or weaker sPAM moves them), not fixed in pascals. `deg` 0: the pose nearest
/// straight down. As sPAM 1 fills, the cup turns down from the straight arm's 90 degrees.
fn pulling_to(backbone_pa: f64, deg: f64) -> [f64; 4] {
    pulling_to_on(new_sim, backbone_pa, deg)
}

/// [`pulling_to`] on the simulator that `new` makes.
fn pulling_to_on(new: fn() -> (SimHandle, Arc<VirtualClock>), backbone_pa: f64, deg: f64) -> [f64; 4] {
    let (sim, _) = new();
    let at = |p: f64| [backbone_pa, p, 1_500.0, 1_500.0];
    let angle = |p: f64| cup_angle(&sim, at(p));
    let scan: Vec<(f64, f64)> = (0..=114)
        .map(|k| 1_500.0 + 250.0 * f64::from(k))
        .map(|p| (p, angle(p)))
        .collect();
    let best = scan
        .iter()
        .enumerate()
        .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
        .map_or(0, |(k, _)| k);
    let (mut lo, mut hi) = if deg <= 0.0 {
        (scan[best.saturating_sub(1)].0, scan[(best + 1).min(scan.len() - 1)].0)
    } else {
        let k = scan[..=best]
            .iter()
            .position(|s| s.1 <= deg)
            .expect("the cup turns that far");
        (scan[k.saturating_sub(1)].0, scan[k].0)
    };
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        let down = if deg <= 0.0 {
            angle(mid - 1.0) > angle(mid + 1.0)
        } else {
            angle(mid) > deg
        };
        if down {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    at(0.5 * (lo + hi))
}

/// The backbone pressure the pick and place's approach softens to.
const SOFT_BACKBONE_PA: f64 = 5_000.0;

#[test]
fn the_cup_seals_when_square_and_close_and_the_vacuum_takes_time() {
    let (mut sim, clock) = new_sim();
    let angle = box_under_cup(&sim, pulling_to(SOFT_BACKBONE_PA, 0.0), 0.002);
    assert!(angle < 2.0, "{angle} deg");
    let support = sim.lock().scene.boxes[0].position[2];
    sim.set_vacuum(true).unwrap();
    run(&mut sim, &clock, 0.1, [ValveCommand::HOLD; 4]);
    assert_eq!(sim.holding(), Some(false), "the vacuum needs time to build");
    run(&mut sim, &clock, 0.4, [ValveCommand::HOLD; 4]);
    assert_eq!(sim.holding(), Some(true));
    assert!(sim.lock().events.iter().any(|e| e.message.contains("sealed on box")));
    // Raise the tip by venting sPAM 1: the box follows.
    run(&mut sim, &clock, 1.5, only(Chamber::Spam1, ValveCommand::VENT));
    let carried = sim.lock().scene.boxes[0].position;
    assert!(carried[2] > support + 0.03, "the box rose with the tip: {carried:?}");
    sim.set_vacuum(false).unwrap();
    run(&mut sim, &clock, 1.0, [ValveCommand::HOLD; 4]);
    let w = sim.lock();
    assert!(!w.scene.holding());
    let b = &w.scene.boxes[0];
    assert!(
        (b.position[2] - w.scene.support_height(0)).abs() < 1e-9 && b.fall_speed == 0.0,
        "it fell onto what is below: {:?}",
        b.position
    );
}

#[test]
fn the_cup_does_not_seal_askew_or_from_afar() {
    // 34 degrees off the lid's normal, touching it.
    let (mut sim, clock) = new_sim();
    let angle = box_under_cup(&sim, pulling_to(10_000.0, 34.0), 0.001);
    assert!(angle > 25.0, "{angle} deg");
    sim.set_vacuum(true).unwrap();
    run(&mut sim, &clock, 1.0, [ValveCommand::HOLD; 4]);
    assert_eq!(sim.holding(), Some(false), "askew at {angle:.0} deg");
    // Square, but a centimetre short of the lid.
    let (mut sim, clock) = new_sim();
    box_under_cup(&sim, pulling_to(SOFT_BACKBONE_PA, 0.0), 0.01);
    sim.set_vacuum(true).unwrap();
    run(&mut sim, &clock, 1.0, [ValveCommand::HOLD; 4]);
    assert_eq!(sim.holding(), Some(false), "1 cm short");
}

#[test]
fn a_carried_box_and_the_cup_stop_at_solids() {
    // Pick the box up square, then raise its stand 1 cm into it: the stand pushes the box and
    // the arm up, to within the penalty contact's few mm.
    let (mut sim, clock) = new_sim();
    box_under_cup(&sim, pulling_to(SOFT_BACKBONE_PA, 0.0), 0.002);
    sim.set_vacuum(true).unwrap();
    run(&mut sim, &clock, 0.5, [ValveCommand::HOLD; 4]);
    assert_eq!(sim.holding(), Some(true));
    let top = {
        let mut w = sim.lock();
        let top = w.scene.boxes[0].position[2] + 0.01;
        w.scene.tables[0].max[2] = top;
        top
    };
    run(&mut sim, &clock, 1.0, [ValveCommand::HOLD; 4]);
    let w = sim.lock();
    let b = &w.scene.boxes[0];
    assert!(b.carried_offset.is_some());
    assert!(
        b.position[2] > top - 0.004,
        "the box is {:.1} mm into its stand",
        1e3 * (top - b.position[2])
    );
    drop(w);
    // An empty cup 1 cm into a lid is pushed out onto it.
    let (mut sim, clock) = new_sim();
    box_under_cup(&sim, pulling_to(SOFT_BACKBONE_PA, 0.0), -0.01);
    let lid = sim.lock().scene.boxes[0].top_center()[2];
    run(&mut sim, &clock, 1.0, [ValveCommand::HOLD; 4]);
    let w = sim.lock();
    let cup = w.tip_pose().cup_world(w.scene.config.gripper_reach_m);
    assert!(
        cup[2] > lid - 0.004,
        "the cup is {:.1} mm into the lid",
        1e3 * (lid - cup[2])
    );
}

#[test]
fn a_soft_backbone_buckles_and_drops_its_load() {
    let (mut sim, clock) = new_sim();
    box_under_cup(&sim, pulling_to(SOFT_BACKBONE_PA, 0.0), 0.002);
    sim.set_vacuum(true).unwrap();
    run(&mut sim, &clock, 0.5, [ValveCommand::HOLD; 4]);
    assert_eq!(sim.holding(), Some(true));
    // Vent the backbone: below pi P R^3 / L = 0.49 N (about 4.5 kPa) it buckles.
    run(&mut sim, &clock, 2.0, only(Chamber::Backbone, ValveCommand::VENT));
    assert_eq!(sim.holding(), Some(false));
    assert!(sim.lock().events.iter().any(|e| e.message.contains("buckled")));
}

/// The simulator with the rod as its truth body (`sim.body.truth = "rod"`).
fn rod_sim() -> (SimHandle, Arc<VirtualClock>) {
    let mut config = default_sim();
    config.body.truth = BodyTruth::Rod;
    let clock = VirtualClock::new();
    (SimHandle::new(&model(), &config, clock.clone()), clock)
}

#[test]
fn with_the_rod_as_truth_the_load_drops_where_a_section_collapses() {
    // At 20 kPa the rod holds the 50 g box with the cup straight down: its sections wrinkle,
    // none collapses.
    let (mut sim, clock) = rod_sim();
    let angle = box_under_cup(&sim, pulling_to_on(rod_sim, 20_000.0, 0.0), 0.002);
    assert!(angle < 5.0, "{angle} deg");
    sim.set_vacuum(true).unwrap();
    run(&mut sim, &clock, 0.5, [ValveCommand::HOLD; 4]);
    let (events, pressures) = {
        let w = sim.lock();
        (w.events.clone(), w.true_pressures())
    };
    assert_eq!(sim.holding(), Some(true), "{events:?} {pressures:?}");
    run(&mut sim, &clock, 0.5, [ValveCommand::HOLD; 4]);
    assert_eq!(sim.holding(), Some(true), "{:?}", sim.lock().events);
    // Soften the backbone: the sPAMs' pull takes the wall's tension, and a section collapses
    // under the box well above the paper's formula (pi P R^3 / L, about 4.5 kPa for it).
    let mut dropped_at = None;
    for _ in 0..100 {
        run(&mut sim, &clock, 0.02, only(Chamber::Backbone, ValveCommand::VENT));
        if sim.holding() == Some(false) {
            dropped_at = Some(sim.lock().true_pressures()[0]);
            break;
        }
    }
    let dropped_at = dropped_at.expect("the box stays held to a vented backbone");
    // (15.4 kPa when written: to turn the cup down, sPAM 1 pulls hard, and its tension is most
    // of what the wall's axial tension has to carry.)
    assert!(dropped_at > 8_000.0, "dropped at {dropped_at:.0} Pa");
    let events = sim.lock().events.clone();
    assert!(
        events
            .iter()
            .any(|e| e.message.contains("a section of the rod collapsed")),
        "{events:?}"
    );
}
