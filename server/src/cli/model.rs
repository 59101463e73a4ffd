//! `softarm model ...`: the paper's models from the command line, as the contract
//! specifies their arguments and JSON keys.

use super::{parse_finite, parse_floats, ModelCommand};
use anyhow::{bail, Context};
use clap::{ArgGroup, Args};
use serde_json::{json, Value};
use softarm_hardware::model::{
    identify, workspace, ArmParams, Equilibrium, IkSolution, RobotModel, Sample, SpamGeometry,
};
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct SpamArgs {
    /// Flat width W of the tube, m.
    #[arg(long, value_name = "W", allow_hyphen_values = true, value_parser = parse_finite)]
    pub width: f64,
    /// O-ring radius R, m.
    #[arg(long, value_name = "R", allow_hyphen_values = true, value_parser = parse_finite)]
    pub oring_radius: f64,
    /// Deflated o-ring spacing l0, m.
    #[arg(long, value_name = "L0", allow_hyphen_values = true, value_parser = parse_finite)]
    pub spacing: f64,
    /// Gauge pressure for the tension, Pa (with --contraction).
    #[arg(long, value_name = "P", allow_hyphen_values = true, value_parser = parse_finite, requires = "contraction")]
    pub pressure: Option<f64>,
    /// Segment contraction eps = 1 - l/l0 for the tension (with --pressure).
    #[arg(long, value_name = "EPS", allow_hyphen_values = true, value_parser = parse_finite, requires = "pressure")]
    pub contraction: Option<f64>,
    #[arg(long)]
    pub json: bool,
    /// Write the paper's Fig. 6 (a)-(d) for this geometry, as PNG and SVG, into DIR.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct FkArgs {
    /// sPAM gauge pressures P1,P2,P3 in Pa.
    #[arg(long, value_name = "P1,P2,P3", allow_hyphen_values = true, value_parser = parse_floats::<3>)]
    pub pressures: [f64; 3],
    /// Backbone gauge pressure, Pa (default: the configured nominal pressure).
    #[arg(long, value_name = "P", allow_hyphen_values = true, value_parser = parse_finite)]
    pub backbone: Option<f64>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
#[command(group(ArgGroup::new("target").required(true).args(["tip", "bend"])))]
pub struct IkArgs {
    /// Tip position X,Y,Z in m (base frame).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = parse_floats::<3>)]
    pub tip: Option<[f64; 3]>,
    /// Bend angle and bending-plane angle THETA,PHI in rad.
    #[arg(long, value_name = "THETA,PHI", allow_hyphen_values = true, value_parser = parse_floats::<2>)]
    pub bend: Option<[f64; 2]>,
    /// Hold the backbone at this pressure, Pa (default: free for --tip, nominal for --bend).
    #[arg(long, value_name = "P", allow_hyphen_values = true, value_parser = parse_finite)]
    pub backbone: Option<f64>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["data", "from_recording"])))]
pub struct IdentifyArgs {
    /// CSV with header p1,p2,p3,x,y,z and an optional backbone column (Pa and m).
    #[arg(long, value_name = "FILE.csv")]
    pub data: Option<PathBuf>,
    /// A console recording with a tracker on the tip (`tracker/tip`): one sample per rest of
    /// the arm, at the backbone pressure most of the rests share.
    #[arg(long, value_name = "FILE.rrd")]
    pub from_recording: Option<PathBuf>,
    /// Also write the fit as an overlay config (pass it to any command with --config).
    #[arg(long, value_name = "FILE.toml")]
    pub write_config: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct WorkspaceArgs {
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub samples: u32,
    /// Upper end of each sPAM's pressure range, Pa (default: the configured sPAM limit).
    #[arg(long, value_name = "P", allow_hyphen_values = true, value_parser = parse_finite)]
    pub max_pressure: Option<f64>,
    /// Backbone gauge pressure, Pa (default: nominal).
    #[arg(long, value_name = "P", allow_hyphen_values = true, value_parser = parse_finite)]
    pub backbone: Option<f64>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write a Fig. 10 style picture (.png or .svg).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

pub fn run(config_files: &[PathBuf], command: ModelCommand) -> anyhow::Result<()> {
    match command {
        ModelCommand::Spam(args) => spam(&args),
        ModelCommand::Fk(args) => fk(&load_model(config_files)?, &args),
        ModelCommand::Ik(args) => ik(&load_model(config_files)?, &args),
        ModelCommand::Identify(args) => identify_cmd(&load_model(config_files)?, &args),
        ModelCommand::Workspace(args) => workspace_cmd(&load_model(config_files)?, &args),
    }
}

fn load_model(config_files: &[PathBuf]) -> anyhow::Result<RobotModel> {
    let config = crate::config::load(config_files)?;
    Ok(RobotModel::new(&config.robot)?)
}

fn print(value: &Value, json: bool, human: impl FnOnce() -> String) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(value)?);
    } else {
        println!("{}", human());
    }
    Ok(())
}

fn spam(args: &SpamArgs) -> anyhow::Result<()> {
    let geometry = SpamGeometry::new(args.width, args.oring_radius, args.spacing)?;
    let analysis = geometry.analyse()?;
    let mut value = serde_json::to_value(analysis)?;
    let spring = geometry.spring_fit()?;
    value["spring_stiffness_n_per_m_pa"] = json!(spring.stiffness_n_per_m_pa);
    value["spring_rest_length_m"] = json!(spring.rest_length_m);
    if let (Some(p), Some(eps)) = (args.pressure, args.contraction) {
        value["tension_n"] = json!(geometry.tension(p, eps)?);
    }
    if let Some(dir) = &args.plot {
        let written = crate::lab::plot::fig6(&geometry, args.pressure.unwrap_or(10_000.0), dir)?;
        value["plots"] = json!(written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>());
    }
    print(&value, args.json, || {
        let mut s = format!(
            "d_tube {:.2} mm; PPAM zero-tension contraction {:.4} with bulge {:.2} mm ({})\n\
             optimal spacing {:.2} mm (eps_max {:.4}); this sPAM's eps_max {:.4}\n\
             spring fit per segment over contractions {}-{}: k = {:.4e} N/(m Pa), rest length {:.2} mm (r^2 {:.4})",
            analysis.d_tube_m * 1e3,
            analysis.ppam_eps_max,
            analysis.bulge_diameter_m * 1e3,
            if analysis.ppam_valid {
                "fits the tube"
            } else {
                "wider than the tube: near zero tension the tube holds the bulge"
            },
            analysis.optimal_spacing_m * 1e3,
            analysis.optimal_eps_max,
            analysis.eps_max,
            softarm_hardware::model::spam::SPRING_FIT_EPS.0,
            softarm_hardware::model::spam::SPRING_FIT_EPS.1,
            spring.stiffness_n_per_m_pa,
            spring.rest_length_m * 1e3,
            spring.r_squared,
        );
        if let Some(t) = value.get("tension_n") {
            s.push_str(&format!("\ntension {t:.4} N"));
        }
        s
    })
}

fn params_json(p: &ArmParams) -> Value {
    json!({
        "spam_offset_m": p.spam_offset_m,
        "spam_angles_rad": p.spam_angles_rad,
        "spam_stiffness_n_per_m_pa": p.spam_stiffness_n_per_m_pa,
        "spam_rest_length_m": p.spam_rest_length_m,
        "backbone_axial_stiffness_n_per_m": p.backbone_axial_stiffness_n_per_m,
        "backbone_rest_length_m": p.backbone_rest_length_m,
        "backbone_bending_stiffness_nm_per_rad": p.backbone_bending_stiffness_nm_per_rad,
    })
}

/// The contract's fk object.
fn fk_json(params: &ArmParams, e: &Equilibrium, backbone_pa: f64) -> Value {
    json!({
        "params": params_json(params),
        "backbone_pa": backbone_pa,
        "arc": e.arc(),
        "spam_lengths_m": e.spam_lengths_m,
        "tension_n": e.tension_n,
        "tip_m": e.tip_m,
    })
}

fn fk_human(e: &Equilibrium) -> String {
    let arc = e.arc();
    format!(
        "tip ({:.4}, {:.4}, {:.4}) m; bend {:.2} deg toward {:.2} deg; backbone {:.4} m\n\
         sPAM lengths {:.4?} m; tensions {:.3?} N",
        e.tip_m[0],
        e.tip_m[1],
        e.tip_m[2],
        arc.theta_rad.to_degrees(),
        arc.phi_rad.to_degrees(),
        arc.length_m,
        e.spam_lengths_m,
        e.tension_n
    )
}

fn fk(model: &RobotModel, args: &FkArgs) -> anyhow::Result<()> {
    let backbone = args.backbone.unwrap_or(model.nominal_backbone_pa());
    let params = model.params_at(backbone)?;
    let e = params.solve(args.pressures)?;
    print(&fk_json(&params, &e, backbone), args.json, || fk_human(&e))
}

fn ik(model: &RobotModel, args: &IkArgs) -> anyhow::Result<()> {
    let solution: IkSolution = match (args.tip, args.bend) {
        (Some(tip), _) => model.ik_tip(tip, args.backbone)?,
        (None, Some([theta, phi])) => {
            model.ik_bend(theta, phi, args.backbone.unwrap_or(model.nominal_backbone_pa()))?
        }
        (None, None) => bail!("give --tip X,Y,Z or --bend THETA,PHI"),
    };
    let mut value = fk_json(&solution.params, &solution.equilibrium, solution.backbone_pa);
    value["pressures_pa"] = json!(solution.pressures_pa);
    value["residual_m"] = json!(solution.residual_m);
    value["reachable"] = json!(solution.reachable);
    print(&value, args.json, || {
        format!(
            "pressures {:.1?} Pa, backbone {:.1} Pa; residual {:.3e} m{}\n{}",
            solution.pressures_pa,
            solution.backbone_pa,
            solution.residual_m,
            if solution.reachable {
                ""
            } else {
                " (not reachable within the limits: closest point)"
            },
            fk_human(&solution.equilibrium)
        )
    })
}

/// Reads the identification CSV: header p1,p2,p3,x,y,z and optionally backbone, in any order.
fn read_samples(path: &Path) -> anyhow::Result<(Vec<Sample>, Option<f64>)> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let headers = reader
        .headers()
        .with_context(|| format!("{}: no header", path.display()))?
        .clone();
    let column = |name: &str| headers.iter().position(|h| h.eq_ignore_ascii_case(name));
    let mut index = [0usize; 6];
    for (slot, name) in ["p1", "p2", "p3", "x", "y", "z"].iter().enumerate() {
        index[slot] = column(name).with_context(|| {
            format!(
                "{}: the header has no column {name:?} (it needs p1,p2,p3,x,y,z)",
                path.display()
            )
        })?;
    }
    let backbone_col = column("backbone");
    let mut samples = Vec::new();
    let mut backbone: Option<f64> = None;
    for (row, record) in reader.records().enumerate() {
        let line = row + 2;
        let record = record.with_context(|| format!("{}:{line}: malformed row", path.display()))?;
        let get = |i: usize| -> anyhow::Result<f64> {
            let text = record.get(i).unwrap_or("");
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| format!("{}:{line}: {text:?} is not a finite number", path.display()))
        };
        let v: Vec<f64> = index.iter().map(|&i| get(i)).collect::<anyhow::Result<_>>()?;
        if v[..3].iter().any(|p| *p < 0.0) {
            bail!("{}:{line}: pressures must be >= 0 Pa", path.display());
        }
        if let Some(col) = backbone_col {
            let pb = get(col)?;
            match backbone {
                None => backbone = Some(pb),
                Some(first) if (pb - first).abs() > 1.0 => {
                    bail!(
                        "{}:{line}: every sample must share one backbone pressure (got {pb} and {first} Pa)",
                        path.display()
                    )
                }
                Some(_) => {}
            }
        }
        samples.push(Sample {
            pressures_pa: [v[0], v[1], v[2]],
            tip_m: [v[3], v[4], v[5]],
        });
    }
    Ok((samples, backbone))
}

/// The fit as an overlay config: the sPAMs' angles, spring constants and rest lengths, and the
/// backbone's axial stiffness and rest length. The backbone's laws keep their dependence on
/// pressure: the stiffness is scaled and the rest length shifted so that each takes its fitted
/// value at the pressure the samples share. (Its bending stiffness is the scale the fit is
/// relative to, so it stays.)
fn overlay_config(
    model: &RobotModel,
    fit: &softarm_hardware::model::Identified,
    backbone_pa: f64,
    source: &Value,
) -> String {
    let b = &model.config.backbone;
    let p = &fit.params;
    let scale = p.backbone_axial_stiffness_n_per_m / b.axial_stiffness.at(backbone_pa);
    let shift = p.backbone_rest_length_m - b.rest_length.at(backbone_pa);
    let list = |v: [f64; 3]| format!("[{:e}, {:e}, {:e}]", v[0], v[1], v[2]);
    format!(
        "# Identified by softarm model identify from {source}\n# {} samples at backbone {backbone_pa:.0} Pa: mean tip error {:.4} m, max {:.4} m.\n\n[robot.spam]\nangles_rad = {}\nstiffness_n_per_m_pa = {}\nrest_length_m = {}\n\n[robot.backbone]\naxial_stiffness = {{ at_zero = {:e}, per_pa = {:e} }}\nrest_length = {{ at_zero = {:e}, per_pa = {:e} }}\n",
        fit.samples,
        fit.mean_error_m,
        fit.max_error_m,
        list(p.spam_angles_rad),
        list(p.spam_stiffness_n_per_m_pa),
        list(p.spam_rest_length_m),
        b.axial_stiffness.at_zero * scale,
        b.axial_stiffness.per_pa * scale,
        b.rest_length.at_zero + shift,
        b.rest_length.per_pa,
    )
}

/// The rests of a recording as samples, at the backbone pressure most of them share (within
/// 1 kPa of their median): (samples, that backbone pressure, how many rests there were).
fn recorded_samples(path: &Path) -> anyhow::Result<(Vec<Sample>, f64, usize)> {
    let session = crate::record::read::read_session(path)?;
    if session.tracker.is_empty() {
        bail!(
            "{} has no tracker/tip: record a session with a tracker on the tip (POST /api/tracker, or the simulator's)",
            path.display()
        );
    }
    let rests = crate::record::read::rest_samples(&session, &crate::record::read::Rest::default());
    if rests.is_empty() {
        bail!(
            "{} has {} tracker readings but no rest of the arm (pressures and tip still for 1 s)",
            path.display(),
            session.tracker.len()
        );
    }
    let mut backbones: Vec<f64> = rests.iter().map(|r| r.1).collect();
    backbones.sort_by(f64::total_cmp);
    let median = backbones[backbones.len() / 2];
    let samples = rests
        .iter()
        .filter(|r| (r.1 - median).abs() <= 1000.0)
        .map(|r| r.0)
        .collect();
    Ok((samples, median, rests.len()))
}

fn identify_cmd(model: &RobotModel, args: &IdentifyArgs) -> anyhow::Result<()> {
    let mut stages = super::progress::Stages::new(
        &["reading the samples", "fitting the model", "writing"],
        "model identify",
    );
    let (samples, backbone, source) = match (&args.data, &args.from_recording) {
        (Some(csv), _) => {
            let (samples, backbone) = read_samples(csv)?;
            (samples, backbone, json!({"csv": csv.display().to_string()}))
        }
        (None, Some(rrd)) => {
            let (samples, backbone, rests) = recorded_samples(rrd)?;
            let source = json!({"recording": rrd.display().to_string(), "rests": rests, "at_other_backbone_pressures": rests - samples.len()});
            (samples, Some(backbone), source)
        }
        (None, None) => bail!("give --data FILE.csv or --from-recording FILE.rrd"),
    };
    let backbone = backbone.unwrap_or(model.nominal_backbone_pa());
    let start = model.params_at(backbone)?;
    stages.next();
    let fit = identify(&samples, &start)?;
    stages.next();
    if let Some(path) = &args.write_config {
        let text = overlay_config(model, &fit, backbone, &source);
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    stages.finish();
    let value = json!({
        "params": params_json(&fit.params),
        "backbone_pa": backbone,
        "mean_error_m": fit.mean_error_m,
        "max_error_m": fit.max_error_m,
        "samples": fit.samples,
        "iterations": fit.iterations,
        "source": source,
        "fixed": ["spam_offset_m", "backbone_bending_stiffness_nm_per_rad"],
    });
    print(&value, args.json, || {
        format!(
            "{} samples: mean tip error {:.2} mm, max {:.2} mm ({} iterations)\n{}",
            fit.samples,
            fit.mean_error_m * 1e3,
            fit.max_error_m * 1e3,
            fit.iterations,
            serde_json::to_string_pretty(&value["params"]).unwrap_or_default()
        )
    })
}

fn workspace_cmd(model: &RobotModel, args: &WorkspaceArgs) -> anyhow::Result<()> {
    let max = args.max_pressure.unwrap_or(model.max_spam_pa());
    // Written so that NaN is refused too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(max > 0.0) {
        bail!("--max-pressure must be > 0 Pa (got {max})");
    }
    let backbone = args.backbone.unwrap_or(model.nominal_backbone_pa());
    let params = model.params_at(backbone)?;
    let ws = workspace(&params, args.samples as usize, max, args.seed)?;
    let mut value = json!({
        "samples": args.samples,
        "backbone_pa": backbone,
        "max_pressure_pa": max,
        "tip_min_m": ws.tip_min_m,
        "tip_max_m": ws.tip_max_m,
        "max_bend_rad": ws.max_bend_rad,
    });
    if let Some(file) = &args.plot {
        // The paper's light grey set: the same pressures with the backbone softened (Fig. 10).
        let soft = if backbone > 0.0 {
            Some(workspace(
                &model.params_at(0.0)?,
                args.samples as usize,
                max,
                args.seed,
            )?)
        } else {
            None
        };
        crate::lab::plot::workspace(&ws, backbone, soft.as_ref(), file)?;
        value["plot"] = json!(file.display().to_string());
    }
    print(&value, args.json, || {
        format!(
            "{} samples in [0, {max}]^3 Pa at backbone {backbone} Pa: tip x {:.3}..{:.3}, y {:.3}..{:.3}, z {:.3}..{:.3} m; max bend {:.1} deg",
            args.samples,
            ws.tip_min_m[0],
            ws.tip_max_m[0],
            ws.tip_min_m[1],
            ws.tip_max_m[1],
            ws.tip_min_m[2],
            ws.tip_max_m[2],
            ws.max_bend_rad.to_degrees()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn with_file<T>(text: &str, f: impl FnOnce(&Path) -> T) -> T {
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("softarm-csv-{}-{n}.csv", std::process::id()));
        std::fs::write(&path, text).unwrap();
        let out = f(&path);
        let _ = std::fs::remove_file(&path);
        out
    }

    /// A cell: a number, an extreme or broken one, or junk.
    fn cell() -> impl Strategy<Value = String> {
        prop_oneof![
            (-1e5f64..1e5).prop_map(|v| v.to_string()),
            Just("NaN".to_string()),
            Just("inf".to_string()),
            Just("-0".to_string()),
            Just("1e999".to_string()),
            Just(String::new()),
            Just("\"12\"".to_string()),
            "[ -~]{0,8}",
        ]
    }

    proptest! {
        #![proptest_config(proptest::test_runner::Config { cases: 256, ..Default::default() })]

        /// Fuzzing the identification CSV reader: shuffled or missing columns, ragged rows, junk
        /// cells. It reads the file or refuses it with one line naming the file; whatever it
        /// reads is finite, with pressures >= 0.
        #[test]
        fn any_csv_reads_or_is_refused_on_one_line(
            header in proptest::sample::subsequence(vec!["p1", "p2", "p3", "x", "y", "z", "backbone", "extra"], 0..=8).prop_shuffle(),
            rows in proptest::collection::vec(proptest::collection::vec(cell(), 0..10), 0..8),
        ) {
            let mut text = header.join(",");
            text.push('\n');
            for row in &rows {
                text.push_str(&row.join(","));
                text.push('\n');
            }
            with_file(&text, |path| {
                match read_samples(path) {
                    Ok((samples, backbone)) => {
                        for s in &samples {
                            prop_assert!(s.pressures_pa.iter().chain(&s.tip_m).all(|v| v.is_finite()));
                            prop_assert!(s.pressures_pa.iter().all(|p| *p >= 0.0));
                        }
                        prop_assert!(backbone.is_none_or(f64::is_finite));
                    }
                    Err(e) => {
                        let line = format!("{e:#}");
                        prop_assert!(line.contains(&path.display().to_string()), "{line}");
                        prop_assert!(!line.contains('\n'), "{line}");
                    }
                }
                Ok(())
            })?;
        }

        /// And any bytes at all.
        #[test]
        fn any_bytes_never_panic_the_reader(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let path = std::env::temp_dir().join(format!("softarm-csv-bytes-{}.csv", std::process::id()));
            std::fs::write(&path, &bytes).unwrap();
            let _ = read_samples(&path);
            let _ = std::fs::remove_file(&path);
        }
    }
}
