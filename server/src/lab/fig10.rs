//! `softarm reproduce fig10`: the kinematic model's identification as the paper did it
//! (Section IV-B). Random pressure triples are commanded on the simulator's truth body in
//! lockstep; once the arm has come to rest, the measured pressures and a simulated EM tracker's
//! reading of the tip are logged; the paper's parameters are fitted to those samples; and the
//! fitted model is judged on them (the paper's 5.5 cm) and on poses it has not seen.

use super::lockstep::LockstepRobot;
use super::plot;
use crate::control::Source;
use rand::{Rng, SeedableRng};
use serde_json::json;
use softarm_hardware::model::{identify, workspace, ArmParams, Sample};
use softarm_hardware::sim::tracker::{EmTracker, NOISE_RMS_M};
use std::path::{Path, PathBuf};

/// The paper's mean error over its tracked poses, m.
const PAPER_MEAN_ERROR_M: f64 = 0.055;
/// How long each pose is held before the tracker is read: the valves fill, the first bending
/// mode rings down and the friction settles, s of virtual time.
const SETTLE_S: f64 = 3.0;

/// The tracked poses: (measured pressures, tracker reading), and the truth for reference.
struct Tracked {
    samples: Vec<Sample>,
    truth_m: Vec<[f64; 3]>,
}

/// Commands `n` random triples in [0, max]^3 at the nominal backbone pressure and logs each
/// pose at rest.
fn track(robot: &mut LockstepRobot, n: usize, seed: u64, bar: &indicatif::ProgressBar) -> Tracked {
    let backbone = robot.model.nominal_backbone_pa();
    let max = robot.model.max_spam_pa();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut tracker = EmTracker::new(seed);
    let cycles = (SETTLE_S / robot.config.control.period_s()).ceil() as usize;
    let mut out = Tracked {
        samples: Vec::with_capacity(n),
        truth_m: Vec::with_capacity(n),
    };
    for _ in 0..n {
        let p: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.0..=max));
        robot.set(backbone, p, Source::Manual);
        for _ in 0..cycles {
            robot.cycle_blind();
        }
        let truth = robot.sim.lock().true_tip_m();
        out.samples.push(Sample {
            pressures_pa: robot.spam_pa(),
            tip_m: tracker.read(truth),
        });
        out.truth_m.push(truth);
        bar.inc(1);
    }
    out
}

/// The model's tip errors against `tips` at the samples' pressures: (mean, max), m.
fn errors(params: &ArmParams, samples: &[Sample], tips: &[[f64; 3]]) -> (f64, f64) {
    let e: Vec<f64> = samples
        .iter()
        .zip(tips)
        .map(|(s, tip)| {
            params.solve(s.pressures_pa).map_or(f64::INFINITY, |q| {
                (0..3).map(|k| (q.tip_m[k] - tip[k]).powi(2)).sum::<f64>().sqrt()
            })
        })
        .collect();
    (
        e.iter().sum::<f64>() / e.len().max(1) as f64,
        e.iter().copied().fold(0.0, f64::max),
    )
}

pub fn fig10(
    config: &crate::config::Config,
    quick: bool,
    dir: &Path,
) -> anyhow::Result<(serde_json::Value, Vec<PathBuf>)> {
    let (n, held_out) = if quick { (20, 10) } else { (50, 25) };
    let mut robot = LockstepRobot::new(config)?;
    let bar = crate::progress::bar((n + held_out) as u64, "tracked poses");
    let fit_set = track(&mut robot, n, 10, &bar);
    let test_set = track(&mut robot, held_out, 11, &bar);
    bar.finish_and_clear();

    let backbone = robot.model.nominal_backbone_pa();
    let start = robot.model.params_at(backbone)?;
    let fit = identify(&fit_set.samples, &start)?;
    let tracked = |set: &Tracked| set.samples.iter().map(|s| s.tip_m).collect::<Vec<_>>();
    let nominal = errors(&start, &fit_set.samples, &tracked(&fit_set));
    let unseen = errors(&fit.params, &test_set.samples, &tracked(&test_set));
    let unseen_truth = errors(&fit.params, &test_set.samples, &test_set.truth_m);

    // The workspace at two backbone pressures, the paper's dark and light sets, from the
    // configured model (the fit above holds at the nominal backbone only).
    let count = if quick { 300 } else { 2000 };
    let ws = workspace(&start, count, robot.model.max_spam_pa(), 1)?;
    let ws_soft = workspace(&robot.model.params_at(0.0)?, count, robot.model.max_spam_pa(), 1)?;
    let file = dir.join("fig10_workspace.png");
    plot::workspace(&ws, backbone, Some(&ws_soft), &file)?;
    // The tracked poses, in the identification CSV (`softarm model identify --data` refits them).
    let csv = dir.join("fig10_tracked.csv");
    let mut text = String::from("p1,p2,p3,x,y,z,backbone\n");
    for s in &fit_set.samples {
        let (p, t) = (s.pressures_pa, s.tip_m);
        text.push_str(&format!(
            "{},{},{},{},{},{},{backbone}\n",
            p[0], p[1], p[2], t[0], t[1], t[2]
        ));
    }
    std::fs::write(&csv, text).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", csv.display()))?;

    let summary = json!({
        "figure": "fig10",
        "samples": fit.samples,
        "mean_error_m": fit.mean_error_m,
        "max_error_m": fit.max_error_m,
        "paper_mean_error_m": PAPER_MEAN_ERROR_M,
        "tracker_noise_rms_m": NOISE_RMS_M,
        "backbone_pa": backbone,
        "settle_s": SETTLE_S,
        "before_identification": {"mean_error_m": nominal.0, "max_error_m": nominal.1},
        "unseen_poses": {"samples": test_set.samples.len(), "mean_error_m": unseen.0, "max_error_m": unseen.1, "mean_error_to_truth_m": unseen_truth.0},
        "iterations": fit.iterations,
        "params": {
            "spam_angles_rad": fit.params.spam_angles_rad,
            "spam_stiffness_n_per_m_pa": fit.params.spam_stiffness_n_per_m_pa,
            "spam_rest_length_m": fit.params.spam_rest_length_m,
            "backbone_axial_stiffness_n_per_m": fit.params.backbone_axial_stiffness_n_per_m,
            "backbone_rest_length_m": fit.params.backbone_rest_length_m,
        },
        "workspace": {"model": "configured", "tip_min_m": ws.tip_min_m, "tip_max_m": ws.tip_max_m, "max_bend_rad": ws.max_bend_rad},
    });
    Ok((summary, vec![file, csv]))
}
