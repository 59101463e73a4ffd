//! `softarm reproduce FIGURE --out DIR`: regenerates a figure's experiment (in the simulator
//! where it needs the robot) and writes the plots and a `summary.json` of the headline numbers.

use super::plot;
use crate::lab::experiment::step_response;
use anyhow::{bail, Context};
use opencv::prelude::*;
use serde_json::json;
use softarm_hardware::model::{workspace, RobotModel, SpamGeometry};
use std::io::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Figure {
    Fig6,
    Fig8,
    Fig10,
    Fig11,
    Fig12,
}

#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    #[arg(value_enum)]
    pub figure: Figure,
    /// Directory for the plots and summary.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// fig11: the wall target to settle on before the step (red, blue, yellow, orange, green),
    /// or `all`: each in turn, in a directory of its own, with a table of the ratios.
    #[arg(long, default_value = "red")]
    pub target: String,
    /// fig11: once settled, calibrate J around that pose before the step (what
    /// `POST /api/calibrate {"around_pa"}` does), instead of keeping the rest-pose J.
    #[arg(long)]
    pub calibrate_at_pose: bool,
}

pub fn run(config_files: &[PathBuf], args: &ReproduceArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let model = RobotModel::new(&config.robot)?;
    let (summary, files) = match args.figure {
        Figure::Fig6 => {
            let s = &config.robot.spam;
            let g = SpamGeometry::new(s.flat_width_m, s.oring_radius_m(), s.oring_spacing_m)?;
            let files = plot::fig6(&g, 10_000.0, &args.out)?;
            (json!({"figure": "fig6", "spam": g.analyse()?}), files)
        }
        Figure::Fig10 => {
            let backbone = model.nominal_backbone_pa();
            let ws = workspace(&model.params_at(backbone)?, 2000, model.max_spam_pa(), 1)?;
            let file = args.out.join("fig10_workspace.png");
            plot::workspace(&ws, backbone, None, &file)?;
            (json!({"figure": "fig10", "samples": 2000, "tip_min_m": ws.tip_min_m, "tip_max_m": ws.tip_max_m, "max_bend_rad": ws.max_bend_rad}), vec![file])
        }
        Figure::Fig11 => fig11(&config, &args.target, args.calibrate_at_pose, &args.out)?,
        Figure::Fig12 => fig12(config_files, &args.out)?,
        Figure::Fig8 => bail!("fig8 is not reproduced yet (fig6, fig10, fig11 and fig12 are)"),
    };
    let path = args.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n").with_context(|| format!("cannot write {}", path.display()))?;
    let mut out = std::io::stdout();
    writeln!(out, "{}", serde_json::to_string_pretty(&summary)?)?;
    for f in files.iter().chain(std::iter::once(&path)) {
        writeln!(out, "wrote {}", f.display())?;
    }
    Ok(())
}

/// The step-response experiment: the servo against the time-optimal input, on one target or
/// on every target of the scene.
fn fig11(config: &crate::config::Config, target: &str, calibrate_at_pose: bool, dir: &Path) -> anyhow::Result<(serde_json::Value, Vec<PathBuf>)> {
    if target != "all" {
        return fig11_on(config, target, calibrate_at_pose, dir);
    }
    let mut rows = Vec::new();
    let mut files = Vec::new();
    for t in &config.sim.scene.targets {
        let sub = dir.join(&t.name);
        std::fs::create_dir_all(&sub).with_context(|| format!("cannot create {}", sub.display()))?;
        match fig11_on(config, &t.name, calibrate_at_pose, &sub) {
            Ok((summary, f)) => {
                let path = sub.join("summary.json");
                std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n").with_context(|| format!("cannot write {}", path.display()))?;
                files.extend(f);
                files.push(path);
                rows.push(json!({"target": t.name, "servo": summary["servo"], "optimum": summary["optimum"], "pi_step": summary["pi_step"], "paper_law": summary["paper_law"], "settling_ratio": summary["settling_ratio"], "rise_ratio": summary["rise_ratio"]}));
            }
            Err(e) => rows.push(json!({"target": t.name, "error": format!("{e:#}")})),
        }
    }
    Ok((json!({"figure": "fig11", "targets": rows}), files))
}

/// How long each Fig. 11 run is observed after the step, s.
const FIG11_WINDOW_S: f64 = 4.0;

fn fig11_on(config: &crate::config::Config, target: &str, calibrate_at_pose: bool, dir: &Path) -> anyhow::Result<(serde_json::Value, Vec<PathBuf>)> {
    if config.sim.scene.targets.iter().all(|t| t.name != target) {
        bail!("--target {target:?} is not a target of the scene");
    }
    let offset = [40.0, 30.0];
    let exp = step_response(config, target, offset, FIG11_WINDOW_S, calibrate_at_pose)?;
    let step = exp.step_px();
    // The contract's keys. A run that ends early (the paper's law losing the target) has not
    // settled, whatever its last frames say.
    let figures = |t: &crate::lab::experiment::StepTrace| {
        let whole = t.time_s.last().is_some_and(|&last| last >= FIG11_WINDOW_S - 0.1);
        json!({"rise_s": t.rise_s(step, 0.1), "settle_s": if whole { t.settle_s(step, 0.05) } else { None }})
    };
    let (servo, optimum, pi_step, paper_law) = (figures(&exp.servo), figures(&exp.optimum), figures(&exp.pi_step), figures(&exp.paper_law));
    let ratio_to = |other: &serde_json::Value, key: &str| match (servo[key].as_f64(), other[key].as_f64()) {
        (Some(a), Some(b)) if b > 0.0 => json!(a / b),
        _ => serde_json::Value::Null,
    };
    let ratio = |key: &str| ratio_to(&optimum, key);
    let summary = json!({
        "figure": "fig11",
        "target": exp.target,
        "jacobian": if calibrate_at_pose { "calibrated around the settled pose" } else { "calibrated at the rest pose, scheduled by the model" },
        "step_px": step,
        "offset_px": exp.offset_px,
        "criterion": "rise: error below 10 % of the step; settling: below 5 % and staying there (the paper's); the open-loop runs (optimum, pi_step) measured against the pose they end at",
        "servo": servo,
        "optimum": optimum,
        "pi_step": pi_step,
        "paper_law": paper_law,
        "paper_law_gain": exp.paper_law_gain,
        "settling_ratio": ratio("settle_s"),
        "rise_ratio": ratio("rise_s"),
        "settling_ratio_to_pi_step": ratio_to(&pi_step, "settle_s"),
        "settling_ratio_to_paper_law": ratio_to(&paper_law, "settle_s"),
        "optimum_is": "the time-optimal open-loop input to the servo's final pressures: each sPAM's valve fully open, then switched to the pressure loop; switch times searched on copies of the same start",
        "optimum_input": exp.optimum_search.input,
        "optimum_search": {"rollouts": exp.optimum_search.rollouts, "settle_s_on_projection": exp.optimum_search.settle_s, "pi_step_settle_s_on_projection": exp.optimum_search.pi_step_settle_s},
        "final_pressures_pa": exp.final_pa,
        "jacobian_px_per_pa": exp.jacobian_px_per_pa,
    });
    let files = plot::fig11(&exp, dir)?;
    let trace = dir.join("fig11_traces.json");
    std::fs::write(&trace, serde_json::to_string(&json!({"servo": exp.servo, "optimum": exp.optimum, "pi_step": exp.pi_step, "paper_law": exp.paper_law}))?).with_context(|| format!("cannot write {}", trace.display()))?;
    Ok((summary, files.into_iter().chain(std::iter::once(trace)).collect()))
}

/// Fig. 12, pick and place: runs `examples/pick_and_place.py` (REST only, as a user would)
/// against a console on the simulator, saving the tip camera's view at contact, lift and
/// release, and checks where the box ended from `/api/sim/objects`.
fn fig12(config_files: &[PathBuf], out: &Path) -> anyhow::Result<(serde_json::Value, Vec<PathBuf>)> {
    let script = Path::new("examples/pick_and_place.py");
    if !script.exists() {
        bail!("{} not found: run this from the repository root", script.display());
    }
    let token = "reproduce-fig12";
    let console = crate::lab::console::start_console(config_files, token)?;
    let started = std::time::Instant::now();
    let status = std::process::Command::new("python3")
        .arg(script)
        .args(["--url", &format!("http://{}", console.addr), "--snapshots"])
        .arg(out)
        .env("SOFTARM_TOKEN", token)
        .status()
        .context("cannot run python3")?;
    if !status.success() {
        bail!("the pick and place failed ({status})");
    }
    let seconds = started.elapsed().as_secs_f64();
    let objects = crate::lab::console::get_json(&console.addr, "/api/sim/objects", token)?;
    let find = |kind: &str| objects.as_array().and_then(|a| a.iter().find(|o| o["kind"] == kind)).map(|o| o["position_m"].clone());
    let (Some(placed), Some(mat)) = (find("box"), find("marker")) else { bail!("the scene has no box or no place marker") };
    let xy = |v: &serde_json::Value, i: usize| v[i].as_f64().unwrap_or(f64::NAN);
    let off = (xy(&placed, 0) - xy(&mat, 0)).hypot(xy(&placed, 1) - xy(&mat, 1));
    let mut files: Vec<PathBuf> = ["a-contact", "b-lifted", "c-released"].iter().map(|n| out.join(format!("{n}.jpg"))).collect();
    files.push(side_by_side(&files, &out.join("fig12.jpg"))?);
    Ok((json!({"figure": "fig12", "seconds": seconds, "box_top_m": placed, "place_m": mat, "off_center_m": off}), files))
}

/// The images side by side, in one JPEG (OpenCV).
fn side_by_side(images: &[PathBuf], path: &Path) -> anyhow::Result<PathBuf> {
    use opencv::core::{Mat, Vector};
    let mut row = Vector::<Mat>::new();
    for image in images {
        let m = opencv::imgcodecs::imread(image, opencv::imgcodecs::IMREAD_COLOR)?;
        if m.empty() {
            bail!("cannot read {}", image.display());
        }
        row.push(m);
    }
    let mut joined = Mat::default();
    opencv::core::hconcat(&row, &mut joined)?;
    let params = Vector::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, 85]);
    if !opencv::imgcodecs::imwrite(path, &joined, &params)? {
        bail!("cannot write {}", path.display());
    }
    Ok(path.to_path_buf())
}
