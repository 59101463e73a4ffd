//! `softarm reproduce fig8`: the paper's sPAM validation (Section IV-A, Fig. 8).
//!
//! (a) zero-tension contraction against o-ring spacing for the paper's test sPAM, sPAM and PPAM
//! models, drawn against l0/W (Eq. 3 as written) and against 2 l0/W (the reading that puts the
//! knee where the paper's text says, near 1.5); (b) the pouch motor, the model's constant
//! 1 - 2/pi and softarm's side-seam model; (c) one sPAM stretched and returned on a bench, with
//! the simulator's Dahl friction.

use super::plot::{dotted_vertical, render_chart, Chart, Series, PALETTE};
use plotters::style::BLACK;
use serde_json::json;
use softarm_hardware::model::spam::{pouch_eps_max, pouch_sealed_eps_max};
use softarm_hardware::model::SpamGeometry;
use softarm_hardware::sim::body::stretch_test;
use std::path::{Path, PathBuf};

/// The paper's contraction experiment (Section IV-A 1): o-ring radius and flat width.
const EXPERIMENT_RADIUS_M: f64 = 0.0025;
const EXPERIMENT_WIDTH_M: f64 = 0.0444;
/// The paper's numbers: contraction predicted and measured (Fig. 8a), the pouch motor measured
/// (Fig. 8b), and its deflated length.
const PAPER_PREDICTED: f64 = 0.45;
const PAPER_MEASURED: f64 = 0.40;
const PAPER_POUCH_MEASURED: f64 = 0.34;
const POUCH_LENGTH_M: f64 = 0.05;
/// The force experiment (Section IV-A 2): 10.34 kPa, o-ring radius 2.5 mm and a 2 cm deflated
/// length (the text swaps the last two: a 2 cm o-ring would not fit a 2.8 cm tube).
const FORCE_PRESSURE_PA: f64 = 10_340.0;
const FORCE_SPACING_M: f64 = 0.02;
/// How far the bench stretches, as a fraction of the zero-tension contraction it undoes
/// (Eq. 4 diverges at full extension, where the film would tear).
const FORCE_STRETCH_OF_EPS_MAX: f64 = 0.8;

pub fn fig8(
    config: &crate::config::Config,
    quick: bool,
    dir: &Path,
) -> anyhow::Result<(serde_json::Value, Vec<PathBuf>)> {
    let n = if quick { 60 } else { 300 };
    let mut files = Vec::new();

    // (a) Contraction against spacing.
    let at = |l0: f64| SpamGeometry::new(EXPERIMENT_WIDTH_M, EXPERIMENT_RADIUS_M, l0).and_then(|g| g.analyse());
    let w = EXPERIMENT_WIDTH_M;
    let spacings: Vec<f64> = (1..=n).map(|i| 3.0 * w * i as f64 / n as f64).collect();
    let curves: Vec<(f64, f64, f64)> = spacings
        .iter()
        .filter_map(|&l0| at(l0).ok().map(|a| (l0 / w, a.eps_max, a.ppam_eps_max)))
        .collect();
    let optimum = at(w)?;
    let knee = optimum.optimal_spacing_m / w;
    for (stem, scale, axis) in [
        ("fig8a_l0_over_w", 1.0, "l0 / W (Eq. 3 as written)"),
        (
            "fig8a_2l0_over_w",
            2.0,
            "2 l0 / W (the knee near 1.5, as the paper's text reads)",
        ),
    ] {
        let series = vec![
            Series {
                label: "sPAM model".into(),
                points: curves.iter().map(|c| (scale * c.0, c.1)).collect(),
                color: PALETTE[0],
                dashed: false,
            },
            Series {
                label: "PPAM model".into(),
                points: curves.iter().map(|c| (scale * c.0, c.2)).collect(),
                color: PALETTE[1],
                dashed: true,
            },
            Series {
                label: format!("paper: predicted {PAPER_PREDICTED}, measured {PAPER_MEASURED}"),
                points: vec![(0.0, PAPER_MEASURED), (3.0 * scale, PAPER_MEASURED)],
                color: PALETTE[2],
                dashed: true,
            },
            dotted_vertical(scale * knee, (0.0, optimum.optimal_eps_max), BLACK),
        ];
        let title = format!(
            "(a) contraction, R = 2.5 mm, W = 44.4 mm: bulge fills the tube at {:.2}",
            scale * knee
        );
        files.extend(render_chart(
            &Chart {
                title,
                x_label: axis.into(),
                y_label: "eps_max".into(),
                series,
            },
            dir,
            stem,
        )?);
    }

    // (b) The pouch motor, the model's constant and the side-seam model.
    let ratios: Vec<f64> = (1..=n).map(|i| 3.0 * i as f64 / n as f64).collect();
    let sealed: Vec<(f64, f64)> = ratios
        .iter()
        .filter_map(|&r| pouch_sealed_eps_max(r).ok().map(|e| (r, e)))
        .collect();
    let series = vec![
        Series {
            label: format!("model of [10]: 1 - 2/pi = {:.3}", pouch_eps_max()),
            points: vec![(0.0, pouch_eps_max()), (3.0, pouch_eps_max())],
            color: PALETTE[1],
            dashed: true,
        },
        Series {
            label: "with side seams (softarm)".into(),
            points: sealed,
            color: PALETTE[0],
            dashed: false,
        },
        Series {
            label: format!("paper: measured at most {PAPER_POUCH_MEASURED}"),
            points: vec![(0.0, PAPER_POUCH_MEASURED), (3.0, PAPER_POUCH_MEASURED)],
            color: PALETTE[2],
            dashed: true,
        },
    ];
    let title = format!("(b) pouch motor, l0 = {:.0} cm", POUCH_LENGTH_M * 100.0);
    files.extend(render_chart(
        &Chart {
            title,
            x_label: "width / deflated length, D / l0".into(),
            y_label: "eps_max (mid-width)".into(),
            series,
        },
        dir,
        "fig8b_pouch",
    )?);

    // (c) Force against displacement on the bench, stretch and return.
    let g = SpamGeometry::new(EXPERIMENT_WIDTH_M, EXPERIMENT_RADIUS_M, FORCE_SPACING_M)?;
    let eps_max = g.analyse()?.eps_max;
    let max_stretch = FORCE_STRETCH_OF_EPS_MAX * eps_max * FORCE_SPACING_M;
    let steps = if quick { 40 } else { 200 };
    let bench = stretch_test(&config.sim.body, &g, FORCE_PRESSURE_PA, max_stretch, steps)?;
    let model: Vec<(f64, f64)> = (0..=steps)
        .map(|k| {
            let x = max_stretch * k as f64 / steps as f64;
            let eps = eps_max - x / FORCE_SPACING_M;
            Ok((
                x * 1e3,
                if k == 0 {
                    0.0
                } else {
                    g.tension(FORCE_PRESSURE_PA, eps)?
                },
            ))
        })
        .collect::<Result<_, softarm_hardware::model::SpamError>>()?;
    let (out, back): (Vec<_>, Vec<_>) = bench.iter().partition(|p| p.2);
    let mm = |v: Vec<&(f64, f64, bool)>| v.into_iter().map(|p| (p.0 * 1e3, p.1)).collect::<Vec<_>>();
    let (out, back) = (mm(out), mm(back));
    // The loop's area (work lost to friction per cycle) and the return's share at mid-stretch.
    let area: f64 = out
        .windows(2)
        .map(|w| 0.5 * (w[0].1 + w[1].1) * (w[1].0 - w[0].0))
        .sum::<f64>()
        - back
            .windows(2)
            .map(|w| 0.5 * (w[0].1 + w[1].1) * (w[0].0 - w[1].0))
            .sum::<f64>();
    let mid_mm = 0.5 * max_stretch * 1e3;
    let mid = |v: &[(f64, f64)]| {
        v.iter()
            .min_by(|a, b| (a.0 - mid_mm).abs().total_cmp(&(b.0 - mid_mm).abs()))
            .map_or(f64::NAN, |p| p.1)
    };
    let return_ratio = mid(&back) / mid(&out);
    let stretch_over_model = mid(&out) / mid(&model);
    let series = vec![
        Series {
            label: "Eq. (4), no friction".into(),
            points: model,
            color: BLACK,
            dashed: true,
        },
        Series {
            label: "bench, stretching (sim friction)".into(),
            points: out,
            color: PALETTE[1],
            dashed: false,
        },
        Series {
            label: "bench, returning".into(),
            points: back,
            color: PALETTE[0],
            dashed: false,
        },
    ];
    let title = format!(
        "(c) one sPAM segment at {:.2} kPa: force against stretch",
        FORCE_PRESSURE_PA / 1e3
    );
    files.extend(render_chart(
        &Chart {
            title,
            x_label: "stretch from zero tension (mm)".into(),
            y_label: "tension (N)".into(),
            series,
        },
        dir,
        "fig8c_force",
    )?);

    let pouch_table: Vec<_> = [0.25, 0.5, 0.75, 1.0, 2.0]
        .iter()
        .map(|&r| json!({"width_over_length": r, "eps_max": pouch_sealed_eps_max(r).ok()}))
        .collect();
    let summary = json!({
        "figure": "fig8",
        "predicted_eps_max": optimum.optimal_eps_max,
        "paper_predicted_eps_max": PAPER_PREDICTED,
        "paper_measured_eps_max": PAPER_MEASURED,
        "optimal_spacing_m": optimum.optimal_spacing_m,
        "knee_l0_over_w": knee,
        "knee_2l0_over_w": 2.0 * knee,
        "knee_l0_over_d_tube": optimum.optimal_spacing_m / optimum.d_tube_m,
        "pouch_eps_max": pouch_eps_max(),
        "paper_pouch_measured_eps_max": PAPER_POUCH_MEASURED,
        "pouch_with_side_seams": pouch_table,
        "force": {
            "pressure_pa": FORCE_PRESSURE_PA,
            "spacing_m": FORCE_SPACING_M,
            "max_stretch_m": max_stretch,
            "max_tension_n": bench.iter().map(|p| p.1).fold(0.0, f64::max),
            "return_over_stretch_at_mid": return_ratio,
            "stretch_over_model_at_mid": stretch_over_model,
            "loop_work_mj": area,
        },
    });
    Ok((summary, files))
}
