//! Parameter identification recovers a robot from noisy tip measurements.
#![allow(clippy::unwrap_used)]

mod common;

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use softarm_hardware::model::{identify, ArmParams, Sample};

/// A "true" robot that differs from the nominal one in every fitted parameter, and in kappa.
fn truth() -> ArmParams {
    let mut t = common::nominal_params();
    t.spam_angles_rad = [0.05, 2.0944 + 0.08, 4.1888 - 0.06];
    t.spam_stiffness_n_per_m_pa = [
        t.spam_stiffness_n_per_m_pa[0] * 1.25,
        t.spam_stiffness_n_per_m_pa[1] * 0.85,
        t.spam_stiffness_n_per_m_pa[2] * 1.1,
    ];
    t.spam_rest_length_m = [
        t.spam_rest_length_m[0] + 0.01,
        t.spam_rest_length_m[1] - 0.008,
        t.spam_rest_length_m[2] + 0.004,
    ];
    t.backbone_axial_stiffness_n_per_m *= 1.3;
    t.backbone_rest_length_m -= 0.005;
    t.backbone_bending_stiffness_nm_per_rad *= 1.2;
    t
}

fn samples(params: &ArmParams, n: usize, noise_m: f64, seed: u64) -> Vec<Sample> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_m).unwrap();
    (0..n)
        .map(|_| {
            let p: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.0..20_000.0));
            let tip = params.solve(p).unwrap().tip_m;
            Sample {
                pressures_pa: p,
                tip_m: tip.map(|v| v + noise.sample(&mut rng)),
            }
        })
        .collect()
}

#[test]
fn recovers_known_parameters_from_50_noisy_samples() {
    let truth = truth();
    let noise = 0.002;
    let data = samples(&truth, 50, noise, 7);
    let start = common::nominal_params();
    let before: f64 = data
        .iter()
        .map(|s| {
            let t = start.solve(s.pressures_pa).unwrap().tip_m;
            ((t[0] - s.tip_m[0]).powi(2) + (t[1] - s.tip_m[1]).powi(2) + (t[2] - s.tip_m[2]).powi(2)).sqrt()
        })
        .sum::<f64>()
        / 50.0;
    let fit = identify(&data, &start).unwrap();
    // The mean length of 3-D Gaussian noise of sigma 2 mm is 2 sqrt(8/pi) = 3.19 mm; the fit
    // explains the data down to about that, from far worse.
    assert!(before > 0.01, "the start should be clearly wrong: {before}");
    assert!(
        (0.002..0.0042).contains(&fit.mean_error_m),
        "mean error {} (before {before})",
        fit.mean_error_m
    );
    // On fresh, noise-free poses it predicts the true robot to well under the noise.
    let test = samples(&truth, 100, 0.0, 99);
    let mean_pred: f64 = test
        .iter()
        .map(|s| {
            let t = fit.params.solve(s.pressures_pa).unwrap().tip_m;
            ((t[0] - s.tip_m[0]).powi(2) + (t[1] - s.tip_m[1]).powi(2) + (t[2] - s.tip_m[2]).powi(2)).sqrt()
        })
        .sum::<f64>()
        / 100.0;
    assert!(mean_pred < 0.002, "prediction error {mean_pred}");
    // Angles come back; stiffnesses come back relative to kappa, the scale the data cannot see.
    for i in 0..3 {
        assert!(
            (fit.params.spam_angles_rad[i] - truth.spam_angles_rad[i]).abs() < 0.03,
            "psi_{i}"
        );
        let ratio_fit = fit.params.spam_stiffness_n_per_m_pa[i] / fit.params.backbone_bending_stiffness_nm_per_rad;
        let ratio_true = truth.spam_stiffness_n_per_m_pa[i] / truth.backbone_bending_stiffness_nm_per_rad;
        assert!(
            (ratio_fit / ratio_true - 1.0).abs() < 0.15,
            "k_{i}/kappa {ratio_fit} vs {ratio_true}"
        );
    }
    assert_eq!(
        fit.params.backbone_bending_stiffness_nm_per_rad,
        start.backbone_bending_stiffness_nm_per_rad
    );
}

#[test]
fn refuses_too_few_or_bad_samples() {
    let start = common::nominal_params();
    assert!(identify(&samples(&start, 3, 0.0, 1), &start).is_err());
    let mut bad = samples(&start, 10, 0.0, 1);
    bad[4].tip_m[1] = f64::NAN;
    assert!(identify(&bad, &start).unwrap_err().to_string().contains("sample 4"));
}
