//! `softarm bench calibrate`: the image-Jacobian calibration at a pose, seed after seed, by its
//! votes against the single nearest feature (what it did before), and a servo move with each.

use crate::control::Source;
use crate::lab::lockstep::LockstepRobot;
use crate::servo::calibrate::{calibrate_with, CalibrationRig, ShiftMethod};
use crate::servo::ServoState;
use crate::vision::tracker::TrackerKind;
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct CalibrateBenchArgs {
    /// Simulator seeds (sensor and camera noise) to calibrate with, 1 to N.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(2..=200))]
    pub seeds: u64,
    /// The sPAM pressures to calibrate around, Pa (default: the pick and place's look pose on
    /// the default robot, the camera on the table).
    #[arg(long, value_name = "P1,P2,P3", value_parser = crate::args::parse_floats::<3>, default_value = "13500,1500,1500")]
    pub around_pa: [f64; 3],
    /// The scene object to servo onto after each calibration (its pixel from the simulator).
    #[arg(long, default_value = "place")]
    pub target: String,
    #[arg(long)]
    pub json: bool,
}

/// One method over the seeds.
#[derive(Debug, Serialize)]
pub struct MethodReport {
    pub method: ShiftMethod,
    /// Per sPAM: the largest angle between a seed's column and the columns' median, degrees.
    pub worst_column_angle_deg: [f64; 3],
    /// Per sPAM: the longest seed's column over the shortest.
    pub column_length_spread: [f64; 3],
    /// Servo moves onto the target that settled, of the seeds.
    pub settled: usize,
    /// Their median time to settle, s (None when none did).
    pub median_settle_s: Option<f64>,
    /// Each seed's J, px/kPa (rows u and v), and how its move ended.
    pub runs: Vec<SeedRun>,
}

#[derive(Debug, Serialize)]
pub struct SeedRun {
    pub seed: u64,
    pub jacobian_px_per_kpa: [[f64; 3]; 2],
    pub outcome: ServoState,
    pub elapsed_s: f64,
}

#[derive(Debug, Serialize)]
pub struct CalibrateBenchReport {
    pub around_pa: [f64; 3],
    pub target: String,
    pub seeds: u64,
    /// The votes first, then the baseline.
    pub methods: Vec<MethodReport>,
}

impl super::Report for CalibrateBenchReport {
    fn text(&self) -> String {
        let mut out = format!(
            "calibration around {:.0?} Pa over {} seeds, then a servo move onto {}\n  {:<16} {:>26} {:>22} {:>9} {:>9}\n",
            self.around_pa, self.seeds, self.target, "method", "worst column angle, deg", "column length spread", "settled", "median s"
        );
        for m in &self.methods {
            let angles = m.worst_column_angle_deg.map(|a| format!("{a:.0}")).join(" / ");
            let spread = m.column_length_spread.map(|s| format!("{s:.2}x")).join(" / ");
            out += &format!(
                "  {:<16} {angles:>26} {spread:>22} {:>9} {:>9}\n",
                format!("{:?}", m.method),
                format!("{}/{}", m.settled, self.seeds),
                m.median_settle_s.map_or("-".to_string(), |s| format!("{s:.2}"))
            );
        }
        out.trim_end().to_string()
    }
}

/// The robot of `seed`, its backbone up, held at `around_pa` for 3 s.
fn at_pose(config: &crate::config::Config, seed: u64, around_pa: [f64; 3]) -> anyhow::Result<LockstepRobot> {
    let mut config = config.clone();
    config.sim.seed = seed;
    let mut r = LockstepRobot::new(&config)?;
    let backbone = r.model.nominal_backbone_pa();
    r.set(backbone, [config.servo.min_pressure_pa; 3], Source::Manual);
    r.wait_s(7.0);
    r.set(backbone, around_pa, Source::Manual);
    r.wait_s(3.0);
    Ok(r)
}

/// The column angles from their median and their length spread, per sPAM.
fn spread(js: &[[[f64; 3]; 2]]) -> ([f64; 3], [f64; 3]) {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        super::percentile(&v, 0.5)
    };
    let mut angles = [0.0; 3];
    let mut lengths = [0.0; 3];
    for i in 0..3 {
        let (mu, mv) = (
            median(js.iter().map(|j| j[0][i]).collect()),
            median(js.iter().map(|j| j[1][i]).collect()),
        );
        let centre = mv.atan2(mu);
        angles[i] = js
            .iter()
            .map(|j| {
                let d = (j[1][i].atan2(j[0][i]) - centre).rem_euclid(std::f64::consts::TAU);
                d.min(std::f64::consts::TAU - d).to_degrees()
            })
            .fold(0.0, f64::max);
        let norms: Vec<f64> = js.iter().map(|j| j[0][i].hypot(j[1][i])).collect();
        lengths[i] = norms.iter().copied().fold(0.0, f64::max) / norms.iter().copied().fold(f64::INFINITY, f64::min);
    }
    (angles, lengths)
}

pub fn run(config_files: &[PathBuf], args: &CalibrateBenchArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    let methods = [ShiftMethod::Votes, ShiftMethod::NearestFeature];
    let mut runs: Vec<Vec<SeedRun>> = methods.iter().map(|_| Vec::new()).collect();
    let bar = crate::progress::bar(args.seeds * methods.len() as u64, "bench calibrate");
    for seed in 1..=args.seeds {
        // Every method from the same world: a fork of the robot at the pose.
        let robot = at_pose(&config, seed, args.around_pa)?;
        for (m, method) in methods.iter().enumerate() {
            bar.inc(1);
            let mut r = robot.fork()?;
            let cal = calibrate_with(&mut r, &config.servo, args.around_pa, *method)?;
            r.set_spam_pa(args.around_pa);
            r.wait_s(2.0);
            let [u, v] = r
                .pixel_of(&args.target)
                .ok_or_else(|| anyhow::anyhow!("{} is not in view at {:?} Pa", args.target, args.around_pa))?;
            let run = r.servo(cal, u, v, TrackerKind::Template, 8.0, |_, _| {})?;
            let j = cal.jacobian.rows();
            runs[m].push(SeedRun {
                seed,
                jacobian_px_per_kpa: j.map(|row| row.map(|x| x * 1000.0)),
                outcome: run.outcome,
                elapsed_s: run.elapsed_s,
            });
        }
    }
    bar.finish_and_clear();
    let methods = methods
        .into_iter()
        .zip(runs)
        .map(|(method, runs)| {
            let js: Vec<[[f64; 3]; 2]> = runs.iter().map(|r| r.jacobian_px_per_kpa).collect();
            let (worst_column_angle_deg, column_length_spread) = spread(&js);
            let mut settled: Vec<f64> = runs
                .iter()
                .filter(|r| r.outcome == ServoState::Settled)
                .map(|r| r.elapsed_s)
                .collect();
            settled.sort_by(f64::total_cmp);
            MethodReport {
                method,
                worst_column_angle_deg,
                column_length_spread,
                settled: settled.len(),
                median_settle_s: (!settled.is_empty()).then(|| super::percentile(&settled, 0.5)),
                runs,
            }
        })
        .collect();
    super::emit(
        &CalibrateBenchReport {
            around_pa: args.around_pa,
            target: args.target.clone(),
            seeds: args.seeds,
            methods,
        },
        args.json,
    )
}
