//! Property tests of forward and inverse kinematics on the paper's robot.
#![allow(clippy::unwrap_used)]

mod common;

use proptest::prelude::*;
use std::f64::consts::TAU;

/// sPAM pressures up to the configured limit, 25 kPa.
fn pressure() -> impl Strategy<Value = f64> {
    0.0..25_000.0f64
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(TAU);
    d.min(TAU - d)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn equilibrium_satisfies_eqs_8_15_16(p1 in pressure(), p2 in pressure(), p3 in pressure(), backbone in 0.0..30_000.0f64) {
        let m = common::model();
        let params = m.params_at(backbone).unwrap();
        let e = params.solve([p1, p2, p3]).unwrap();
        let arc = e.arc();
        // Eq. (8), corrected sign: l_i = l - theta d cos(psi_i - phi).
        for i in 0..3 {
            let li = arc.length_m - arc.theta_rad * params.spam_offset_m * (params.spam_angles_rad[i] - arc.phi_rad).cos();
            prop_assert!((li - e.spam_lengths_m[i]).abs() < 1e-9, "Eq. 8 residual {}", li - e.spam_lengths_m[i]);
        }
        // Eqs. (15) and (16): force in N, moment in N m.
        let r = params.residual([p1, p2, p3], e.bend, e.length_m);
        prop_assert!(r.iter().all(|v| v.abs() < 1e-9), "residual {r:?}");
        // And the slack rule: a sPAM shorter than its rest length carries nothing.
        for i in 0..3 {
            if e.spam_lengths_m[i] <= params.spam_rest_length_m[i] {
                prop_assert_eq!(e.tension_n[i], 0.0);
            }
        }
    }

    #[test]
    fn one_spam_bends_toward_its_angle(i in 0usize..3, p in 100.0..25_000.0f64) {
        let params = common::nominal_params();
        let mut pressures = [0.0; 3];
        pressures[i] = p;
        let e = params.solve(pressures).unwrap();
        let arc = e.arc();
        prop_assert!(arc.theta_rad > 0.0);
        prop_assert!(angle_diff(arc.phi_rad, params.spam_angles_rad[i]) < 1e-9);
        let tip_angle = e.tip_m[1].atan2(e.tip_m[0]);
        prop_assert!(angle_diff(tip_angle, params.spam_angles_rad[i]) < 1e-9);
    }

    #[test]
    fn rotating_the_pressures_rotates_the_tip_by_120_degrees(p1 in pressure(), p2 in pressure(), p3 in pressure()) {
        let params = common::nominal_params();
        let a = params.solve([p1, p2, p3]).unwrap().tip_m;
        // sPAM 2 now gets sPAM 1's pressure, and so on: the whole state turns by +120 degrees.
        let b = params.solve([p3, p1, p2]).unwrap().tip_m;
        let (s, c) = (TAU / 3.0).sin_cos();
        let rotated = [c * a[0] - s * a[1], s * a[0] + c * a[1], a[2]];
        for k in 0..3 {
            prop_assert!((rotated[k] - b[k]).abs() < 1e-9, "{rotated:?} vs {b:?}");
        }
    }

    #[test]
    fn equal_pressures_do_not_bend(p in pressure(), backbone in 0.0..30_000.0f64) {
        let params = common::model().params_at(backbone).unwrap();
        let e = params.solve([p, p, p]).unwrap();
        prop_assert!(e.arc().theta_rad < 1e-12, "theta {}", e.arc().theta_rad);
        prop_assert!(e.length_m <= params.backbone_rest_length_m);
    }

    #[test]
    fn ik_bend_then_fk_returns_to_the_target(theta in 0.0..1.5f64, phi in 0.0..TAU) {
        let m = common::model();
        let s = m.ik_bend(theta, phi, m.nominal_backbone_pa()).unwrap();
        prop_assert!(s.pressures_pa.iter().all(|&p| p >= 0.0));
        prop_assert!(s.pressures_pa.contains(&0.0), "least pressure leaves one sPAM at zero: {:?}", s.pressures_pa);
        let e = s.params.solve(s.pressures_pa).unwrap();
        prop_assert!((e.arc().theta_rad - theta).abs() < 1e-9);
        if theta > 1e-6 {
            prop_assert!(angle_diff(e.arc().phi_rad, phi) < 1e-8);
        }
        prop_assert!(s.residual_m < 1e-9);
    }

    #[test]
    fn ik_tip_then_fk_returns_to_the_target(p1 in pressure(), p2 in pressure(), backbone in 2_000.0..28_000.0f64) {
        let m = common::model();
        // A tip the robot reaches: one made by fk, with one sPAM at zero as least pressure has it.
        let tip = m.params_at(backbone).unwrap().solve([p1, p2, 0.0]).unwrap().tip_m;
        let s = m.ik_tip(tip, None).unwrap();
        prop_assert!(s.residual_m < 1e-6, "residual {} for {tip:?}", s.residual_m);
        prop_assert!(s.pressures_pa.iter().all(|&p| p >= 0.0));
        let fixed = m.ik_tip(tip, Some(backbone)).unwrap();
        prop_assert!(fixed.residual_m < 1e-6);
        for i in 0..3 {
            prop_assert!((fixed.pressures_pa[i] - [p1, p2, 0.0][i]).abs() < 1e-3 * (1.0 + p1.max(p2)));
        }
    }
}

#[test]
fn straight_configuration_has_no_singularity() {
    let params = common::nominal_params();
    let tiny = params.solve([1e-9, 0.0, 0.0]).unwrap();
    assert!(tiny.arc().theta_rad > 0.0 && tiny.tip_m.iter().all(|v| v.is_finite()));
    let zero = params.solve([0.0; 3]).unwrap();
    assert_eq!(zero.tip_m, [0.0, 0.0, params.backbone_rest_length_m]);
    let s = common::model().ik_tip(zero.tip_m, None).unwrap();
    assert!(s.residual_m < 1e-6 && s.pressures_pa == [0.0; 3], "{s:?}");
}

#[test]
fn lower_backbone_pressure_gives_a_larger_workspace() {
    let m = common::model();
    let bend = |pb: f64| {
        m.params_at(pb)
            .unwrap()
            .solve([20_000.0, 0.0, 0.0])
            .unwrap()
            .arc()
            .theta_rad
    };
    assert!(bend(0.0) > bend(10_000.0) && bend(10_000.0) > bend(30_000.0));
    let wide = softarm_hardware::model::workspace(&m.params_at(0.0).unwrap(), 300, 25_000.0, 3).unwrap();
    let narrow = softarm_hardware::model::workspace(&m.params_at(30_000.0).unwrap(), 300, 25_000.0, 3).unwrap();
    assert!(wide.max_bend_rad > narrow.max_bend_rad);
    assert!(wide.tip_max_m[0] - wide.tip_min_m[0] > narrow.tip_max_m[0] - narrow.tip_min_m[0]);
}

#[test]
fn unreachable_targets_report_a_residual() {
    let m = common::model();
    // Far above the arm: longer than the backbone can ever be.
    let s = m.ik_tip([0.0, 0.0, 1.0], None).unwrap();
    assert!(!s.reachable && s.residual_m > 0.5);
    assert!(m.ik_tip([f64::NAN, 0.0, 0.3], None).is_err());
    assert!(m.ik_bend(-1.0, 0.0, 10_000.0).is_err());
    assert!(m.params_at(-5.0).is_err() && m.params_at(1e9).is_err());
}
