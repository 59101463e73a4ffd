//! `softarm reproduce FIGURE --out DIR`: regenerates a figure's experiment (in the simulator
//! where it needs the robot) and writes the plots and a `summary.json` of the headline numbers.

use super::plot;
use crate::lab::experiment::step_response;
use anyhow::{bail, Context};
use opencv::prelude::*;
use serde_json::json;
use softarm_hardware::model::{RobotModel, SpamGeometry};
use std::io::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Figure {
    Fig6,
    Fig8,
    Fig10,
    Fig11,
    Fig12,
    /// Every figure in turn, each in DIR/figN, with a final table.
    All,
}

impl Figure {
    const EACH: [Figure; 5] = [Figure::Fig6, Figure::Fig8, Figure::Fig10, Figure::Fig11, Figure::Fig12];

    fn name(self) -> &'static str {
        match self {
            Figure::Fig6 => "fig6",
            Figure::Fig8 => "fig8",
            Figure::Fig10 => "fig10",
            Figure::Fig11 => "fig11",
            Figure::Fig12 => "fig12",
            Figure::All => "all",
        }
    }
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
    /// Reduced sample counts (fewer spacings and tracked poses), for the test suite.
    #[arg(long)]
    pub quick: bool,
}

pub fn run(config_files: &[PathBuf], args: &ReproduceArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let figures: Vec<Figure> = if args.figure == Figure::All {
        Figure::EACH.to_vec()
    } else {
        vec![args.figure]
    };
    let bar = crate::progress::bar(figures.len() as u64, "figures");
    let mut results = Vec::new();
    for &figure in &figures {
        let dir = if args.figure == Figure::All {
            args.out.join(figure.name())
        } else {
            args.out.clone()
        };
        bar.set_message(figure.name());
        let result = std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))
            .and_then(|()| one(&config, config_files, figure, args, &dir))
            .and_then(|(summary, mut files)| {
                let path = dir.join("summary.json");
                std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
                    .with_context(|| format!("cannot write {}", path.display()))?;
                files.push(path);
                Ok((summary, files))
            });
        bar.inc(1);
        results.push((figure, result));
    }
    bar.finish_and_clear();
    let mut out = std::io::stdout();
    if args.figure != Figure::All {
        let (_, result) = results.pop().context("no figure ran")?;
        let (summary, files) = result?;
        writeln!(out, "{}", serde_json::to_string_pretty(&summary)?)?;
        for f in &files {
            writeln!(out, "wrote {}", f.display())?;
        }
        return Ok(());
    }
    // `all`: one table, and every summary in DIR/summary.json.
    let mut all = serde_json::Map::new();
    let mut failed = Vec::new();
    writeln!(out, "{:<6}  headline (ours against the paper's)", "figure")?;
    for (figure, result) in &results {
        match result {
            Ok((summary, _)) => {
                writeln!(out, "{:<6}  {}", figure.name(), headline(*figure, summary))?;
                all.insert(figure.name().into(), summary.clone());
            }
            Err(e) => {
                writeln!(out, "{:<6}  FAILED: {e:#}", figure.name())?;
                all.insert(figure.name().into(), json!({"error": format!("{e:#}")}));
                failed.push(figure.name());
            }
        }
    }
    let path = args.out.join("summary.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&serde_json::Value::Object(all))? + "\n",
    )
    .with_context(|| format!("cannot write {}", path.display()))?;
    writeln!(out, "wrote {} and one directory per figure", path.display())?;
    if !failed.is_empty() {
        bail!("{} did not reproduce", failed.join(", "));
    }
    Ok(())
}

/// One figure's experiment: its summary and the files it wrote.
fn one(
    config: &crate::config::Config,
    config_files: &[PathBuf],
    figure: Figure,
    args: &ReproduceArgs,
    dir: &Path,
) -> anyhow::Result<(serde_json::Value, Vec<PathBuf>)> {
    let model = RobotModel::new(&config.robot)?;
    match figure {
        Figure::Fig6 => {
            let s = &config.robot.spam;
            let g = SpamGeometry::new(s.flat_width_m, s.oring_radius_m(), s.oring_spacing_m)?;
            let files = plot::fig6(&g, 10_000.0, dir)?;
            Ok((
                json!({"figure": "fig6", "spacing_m": s.oring_spacing_m, "spam": g.analyse()?}),
                files,
            ))
        }
        Figure::Fig8 => super::fig8::fig8(config, args.quick, dir),
        Figure::Fig10 => super::fig10::fig10(config, args.quick, dir),
        Figure::Fig11 => fig11(config, &args.target, args.calibrate_at_pose, dir),
        Figure::Fig12 => fig12(config_files, &model, dir),
        Figure::All => bail!("`all` is not one figure"),
    }
}

/// The line of the final table for one figure.
fn headline(figure: Figure, s: &serde_json::Value) -> String {
    let f = |v: &serde_json::Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.3}"));
    match figure {
        Figure::Fig6 => format!("the robot's sPAM: eps_max {} at its {} m spacing (optimal {} m, {} there)", f(&s["spam"]["eps_max"]), f(&s["spacing_m"]), f(&s["spam"]["optimal_spacing_m"]), f(&s["spam"]["optimal_eps_max"])),
        Figure::Fig8 => format!("peak contraction {} (paper 0.45 predicted, 0.40 measured); pouch {} (paper 0.36, 0.34 measured); knee at l0/W {} or 2 l0/W {} (paper ~1.5)", f(&s["predicted_eps_max"]), f(&s["pouch_eps_max"]), f(&s["knee_l0_over_w"]), f(&s["knee_2l0_over_w"])),
        Figure::Fig10 => match s.get("mean_error_m") {
            Some(mean) => format!("identified: mean error {} m, max {} m over {} tracked poses (paper: mean 0.055 m)", f(mean), f(&s["max_error_m"]), s["samples"]),
            None => format!("workspace of {} samples", s["samples"]),
        },
        Figure::Fig11 => format!("settling: servo {} s, time-optimal {} s, paper's law {} s (paper: under 2 s)", f(&s["servo"]["settle_s"]), f(&s["optimum"]["settle_s"]), f(&s["paper_law"]["settle_s"])),
        Figure::Fig12 => format!("placed {}: {} m off the mat's centre in {} s; payload limit {} kg at the nominal backbone (paper: about 0.2 kg)", s["placed"], f(&s["error_m"]), f(&s["duration_s"]), f(&s["payload_limit_kg_at_nominal"])),
        Figure::All => String::new(),
    }
}

/// The step-response experiment: the servo against the time-optimal input, on one target or
/// on every target of the scene.
fn fig11(
    config: &crate::config::Config,
    target: &str,
    calibrate_at_pose: bool,
    dir: &Path,
) -> anyhow::Result<(serde_json::Value, Vec<PathBuf>)> {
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
                std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
                    .with_context(|| format!("cannot write {}", path.display()))?;
                files.extend(f);
                files.push(path);
                rows.push(json!({"target": t.name, "servo": summary["servo"], "optimum": summary["optimum"], "pi_step": summary["pi_step"], "paper_law": summary["paper_law"], "settling_ratio": summary["settling_ratio"], "rise_ratio": summary["rise_ratio"]}));
            }
            Err(e) => rows.push(json!({"target": t.name, "error": format!("{e:#}")})),
        }
    }
    Ok((json!({"figure": "fig11", "targets": rows}), files))
}

/// How far from the mat's centre the box may end and count as placed (the pick and place
/// script's own default tolerance), m.
const PLACE_TOLERANCE_M: f64 = 0.04;

/// How long each Fig. 11 run is observed after the step, s.
const FIG11_WINDOW_S: f64 = 4.0;

fn fig11_on(
    config: &crate::config::Config,
    target: &str,
    calibrate_at_pose: bool,
    dir: &Path,
) -> anyhow::Result<(serde_json::Value, Vec<PathBuf>)> {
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
    let (servo, optimum, pi_step, paper_law) = (
        figures(&exp.servo),
        figures(&exp.optimum),
        figures(&exp.pi_step),
        figures(&exp.paper_law),
    );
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
        "optimum_is": "the time-optimal open-loop input: each sPAM's valve fully open, then a braking pulse fully open the other way, then the pressure loop at the final pressures, which are free along J's null space from the servo's; the null-space point, the switch times and the brakes searched on copies of the same start",
        "optimum_input": exp.optimum_search.input,
        "optimum_search": {"rollouts": exp.optimum_search.rollouts, "null_shift_pa": exp.optimum_search.null_shift_pa, "settle_s_on_projection": exp.optimum_search.settle_s, "pi_step_settle_s_on_projection": exp.optimum_search.pi_step_settle_s},
        "final_pressures_pa": exp.final_pa,
        "jacobian_px_per_pa": exp.jacobian_px_per_pa,
    });
    let files = plot::fig11(&exp, dir)?;
    let trace = dir.join("fig11_traces.json");
    std::fs::write(
        &trace,
        serde_json::to_string(
            &json!({"servo": exp.servo, "optimum": exp.optimum, "pi_step": exp.pi_step, "paper_law": exp.paper_law}),
        )?,
    )
    .with_context(|| format!("cannot write {}", trace.display()))?;
    Ok((summary, files.into_iter().chain(std::iter::once(trace)).collect()))
}

/// Fig. 12, pick and place: runs `examples/pick_and_place.py` (REST only, as a user would)
/// against a console on the simulator, saving the tip camera's view at contact, lift and
/// release, and checks where the box ended from `/api/sim/objects`.
fn fig12(
    config_files: &[PathBuf],
    model: &RobotModel,
    out: &Path,
) -> anyhow::Result<(serde_json::Value, Vec<PathBuf>)> {
    let script = Path::new("examples/pick_and_place.py");
    if !script.exists() {
        bail!("{} not found: run this from the repository root", script.display());
    }
    let token = "reproduce-fig12-01";
    let console = crate::lab::console::start_console(config_files, token)?;
    let started = std::time::Instant::now();
    let status = crate::lab::console::pick_and_place_script(&console.addr, token)
        .arg("--snapshots")
        .arg(out)
        .status()
        .context("cannot run python3")?;
    if !status.success() {
        bail!("the pick and place failed ({status})");
    }
    let seconds = started.elapsed().as_secs_f64();
    let objects = crate::lab::console::get_json(&console.addr, "/api/sim/objects", token)?;
    let find = |kind: &str| {
        objects
            .as_array()
            .and_then(|a| a.iter().find(|o| o["kind"] == kind))
            .map(|o| o["position_m"].clone())
    };
    let (Some(placed), Some(mat)) = (find("box"), find("marker")) else {
        bail!("the scene has no box or no place marker")
    };
    let xy = |v: &serde_json::Value, i: usize| v[i].as_f64().unwrap_or(f64::NAN);
    let off = (xy(&placed, 0) - xy(&mat, 0)).hypot(xy(&placed, 1) - xy(&mat, 1));
    let mut files: Vec<PathBuf> = ["a-contact", "b-lifted", "c-released"]
        .iter()
        .map(|n| out.join(format!("{n}.jpg")))
        .collect();
    files.push(side_by_side(&files, &out.join("fig12.jpg"))?);
    // The payload limit against the backbone pressure (paper Section V: "about 200 g").
    let payload: Vec<_> = (0..=6)
        .map(|i| 5_000.0 * f64::from(i))
        .filter(|p| *p <= model.max_backbone_pa())
        .map(|p| json!({"backbone_pa": p, "payload_limit_kg": model.payload_limit_kg(p)}))
        .collect();
    let paper_kg = 0.2;
    let matches_paper_pa = paper_kg / model.payload_limit_kg(1.0);
    Ok((
        json!({
            "figure": "fig12",
            "placed": off <= PLACE_TOLERANCE_M,
            "error_m": off,
            "duration_s": seconds,
            "box_top_m": placed,
            "place_m": mat,
            "payload_limit": payload,
            "payload_limit_kg_at_nominal": model.payload_limit_kg(model.nominal_backbone_pa()),
            "paper_payload_kg": paper_kg,
            "backbone_pa_for_paper_payload": matches_paper_pa,
        }),
        files,
    ))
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
