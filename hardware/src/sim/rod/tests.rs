//! The rod against the constant-curvature truth, and gravity's shape.

use super::*;

fn truth(weightless: bool) -> TruthModel {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/default.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let table: toml::Table = text.parse().unwrap_or_else(|e| panic!("{e}"));
    let robot: crate::config::RobotConfig = table["robot"].clone().try_into().unwrap_or_else(|e| panic!("{e}"));
    let mut sim: super::super::config::SimConfig = table["sim"].clone().try_into().unwrap_or_else(|e| panic!("{e}"));
    if weightless {
        sim.body.arm_mass_kg = 0.0;
        sim.body.tip_mass_kg = 0.0;
    }
    TruthModel::new(
        &crate::model::RobotModel::new(&robot).unwrap_or_else(|e| panic!("{e}")),
        &sim.body,
    )
}

#[test]
fn weightless_and_taut_the_rod_is_the_constant_curvature_truth() {
    // Without gravity every section carries the sPAMs' moment alone, so below wrinkling the
    // rod is one arc: the constant-curvature truth's equilibrium, up to the backbone's
    // strain (the rod's moment is EI times the deformed arc's curvature, the arc model's
    // kappa times the bend, which differ by the strain's per cent or so).
    let truth = truth(true);
    let mut rod = Rod::new(12);
    for spam in [[6000.0, 0.0, 0.0], [2000.0, 9000.0, 0.0], [3000.0, 3000.0, 8000.0]] {
        let load = RodLoad {
            spam_pa: spam,
            backbone_pa: 30_000.0,
            payload_kg: 0.0,
            friction: [0.0; 3],
        };
        rod.forget();
        rod.solve(&truth, &load);
        let rest = rod.statics(&truth, 30_000.0);
        assert!(rest.converged && !rest.wrinkled(), "{spam:?}: {rest:?}");
        let pcc = truth.equilibrium(spam, 30_000.0, 0.0);
        let pcc_tip = Vector3::from(tip_from_arc(pcc.bend, pcc.length_m));
        assert!(
            (rest.tip_m() - pcc_tip).norm() < 1e-3,
            "{spam:?}: {} against {pcc_tip}",
            rest.tip_m()
        );
        let bend = rest.rotations.iter().fold([0.0; 2], |a, r| [a[0] + r[1], a[1] - r[0]]);
        let ratio = bend[0].hypot(bend[1]) / pcc.bend[0].hypot(pcc.bend[1]);
        // Stiffer by at most the strain (the sPAMs' tension, falling as they shorten, makes up
        // part of it).
        assert!(
            ratio < 1.0 && ratio > 1.0 + rest.axial_strain - 1e-3,
            "{spam:?}: bend {bend:?} against {:?}, strain {}",
            pcc.bend,
            rest.axial_strain
        );
        let first = rest.rotations[0];
        assert!(rest
            .rotations
            .iter()
            .all(|r| (r[0] - first[0]).hypot(r[1] - first[1]) < 1e-9));
        // A warm start from the answer converges at once.
        assert!(rod.solve(&truth, &load) && rod.iterations == 0, "{}", rod.iterations);
    }
}

#[test]
fn gravity_bends_the_root_more_than_the_tip() {
    let truth = truth(false);
    let mut rod = Rod::new(24);
    rod.solve(
        &truth,
        &RodLoad {
            spam_pa: [0.0; 3],
            backbone_pa: 20_000.0,
            payload_kg: 0.02,
            friction: [0.0; 3],
        },
    );
    let rest = rod.statics(&truth, 20_000.0);
    let k = rest.curvatures_per_m();
    assert!(rest.converged && k[0] > 3.0 * k[23] && rest.tip_m()[0] > 0.0, "{k:?}");
}
