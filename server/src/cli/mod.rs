//! The `softarm` command line: argument parsing and dispatch to the subcommands.
//!
//! Every mistake in the arguments ends with one human line on stderr and a non-zero exit.

mod calibrate;
mod doctor;
pub(crate) mod model;
pub use crate::args::{parse_finite, parse_floats};
pub use crate::progress;
pub mod serve;
pub mod sim;

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(
    name = "softarm",
    version,
    about = "Operator console for the sPAM soft continuum robot"
)]
pub struct Cli {
    /// A TOML config file layered over the built-in config/default.toml (repeatable; later files win).
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Vec<PathBuf>,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the console: the robot (simulated by default), the web page and the API.
    Serve(ServeArgs),
    /// The paper's models: sPAM, forward and inverse kinematics, identification, workspace.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Benchmarks that print their figures against a baseline measured in the same run.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// The simulated robot: tip-camera snapshots.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Calibrate the rig: `camera` fits the tip camera's fisheye intrinsics to checkerboard views.
    #[command(subcommand)]
    Calibrate(calibrate::CalibrateCommand),
    /// Regenerate one of the paper's figures (in the simulator where it needs the robot).
    Reproduce(crate::lab::reproduce::ReproduceArgs),
    /// Check the installation: config, web page, OpenCV, rerun, the Python verifier; with
    /// `--backend modbus`, the rig too.
    Doctor(doctor::DoctorArgs),
}

pub use crate::robot::Backend;

#[derive(Debug, Args)]
pub struct ServeArgs {
    #[arg(long, value_enum, default_value = "sim")]
    pub backend: Backend,
    /// ADDRESS:PORT to listen on (default: server.bind from the config, 127.0.0.1:8080).
    #[arg(long, value_name = "ADDR:PORT")]
    pub bind: Option<std::net::SocketAddr>,
    /// Directory for the .rrd recordings (default recordings/).
    #[arg(long, value_name = "DIR", conflicts_with = "no_record")]
    pub record: Option<PathBuf>,
    /// Do not record.
    #[arg(long)]
    pub no_record: bool,
    /// Also stream the recording to a rerun viewer: `spawn`, `connect` (the default local
    /// viewer) or a URL like rerun+http://127.0.0.1:9876/proxy.
    #[arg(long, value_name = "spawn|connect|URL", conflicts_with = "no_record")]
    pub viewer: Option<String>,
}

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// The sPAM actuator model (Eqs. 1-4) for one geometry.
    Spam(model::SpamArgs),
    /// Forward kinematics: the equilibrium at given sPAM pressures.
    Fk(model::FkArgs),
    /// Inverse kinematics: least pressures for a tip position or a bend.
    Ik(model::IkArgs),
    /// Fit the kinematic parameters to measured (pressures, tip) samples.
    Identify(model::IdentifyArgs),
    /// The reachable tip set for random pressure triples (Fig. 10).
    Workspace(model::WorkspaceArgs),
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Time one forward-kinematics solve (compare with benches/compare_scipy.py).
    Fk(crate::lab::physics::FkBenchArgs),
    /// The control loop's wake-up lateness with the console loaded, against a bare loop; the observer's cost, against the regulator's.
    Loop(crate::lab::timing::LoopBenchArgs),
    /// Pressure step responses of the tuned controllers (virtual clock).
    Step(crate::lab::physics::StepBenchArgs),
    /// Feature trackers (template, KCF, CSRT) on the same rendered frames: time and accuracy.
    Track(crate::lab::servo_bench::TrackBenchArgs),
    /// The image-Jacobian calibration at a pose over seeds: its votes against the single nearest
    /// feature, the columns' spread and a servo move with each.
    Calibrate(crate::lab::calibration::CalibrateBenchArgs),
    /// The live servo thread's frame-to-setpoint latency, against its compute alone.
    Servo(crate::lab::servo_bench::ServoBenchArgs),
    /// The console with N websocket viewers against none: CPU, frame latency, loop lateness.
    Viewers(crate::lab::viewers::ViewersBenchArgs),
    /// The fault campaign: each fault kind injected mid servo move; detection time, peak true
    /// pressure, the event in the recording and the page's banner, against the budgets.
    Faults(crate::lab::campaign::FaultsBenchArgs),
    /// schemathesis (all of its checks) against a console on the simulator, for a time budget
    /// or each phase once: no 5xx, every status documented, the loop at its rate throughout.
    Api(crate::lab::api_fuzz::ApiBenchArgs),
    /// Long mixed use (viewers, a pick and place, servo moves, faults): RSS growth, overruns,
    /// recorder drops, viewer frame rates, and the recording verified.
    Soak(crate::lab::soak::SoakBenchArgs),
    /// Simulator: render time per frame, headless lockstep speed, sPAM fill and vent times.
    Sim(crate::lab::physics::SimBenchArgs),
    /// The Modbus link against pymodbus and the sim rig: transactions/s, round trip; loop lateness.
    Modbus(crate::lab::modbus::ModbusBenchArgs),
    /// The camera in a recording: JPEG frames against the H.264 stream (MB/min, ms/frame,
    /// PSNR), the stream read back from its file and decoded by FFmpeg.
    Video(crate::lab::video::VideoBenchArgs),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Serve(args) => serve::run(&cli.config, args),
        Command::Model(command) => model::run(&cli.config, command),
        Command::Bench(BenchCommand::Fk(args)) => crate::lab::physics::fk(&cli.config, &args),
        Command::Bench(BenchCommand::Sim(args)) => crate::lab::physics::sim(&cli.config, &args),
        Command::Bench(BenchCommand::Loop(args)) => crate::lab::timing::loop_bench(&cli.config, &args),
        Command::Bench(BenchCommand::Step(args)) => crate::lab::physics::step(&cli.config, &args),
        Command::Bench(BenchCommand::Track(args)) => crate::lab::servo_bench::track(&cli.config, &args),
        Command::Bench(BenchCommand::Calibrate(args)) => crate::lab::calibration::run(&cli.config, &args),
        Command::Bench(BenchCommand::Servo(args)) => crate::lab::servo_bench::servo(&cli.config, &args),
        Command::Bench(BenchCommand::Viewers(args)) => crate::lab::viewers::viewers(&cli.config, &args),
        Command::Bench(BenchCommand::Faults(args)) => crate::lab::campaign::run(&cli.config, &args),
        Command::Bench(BenchCommand::Api(args)) => crate::lab::api_fuzz::run(&cli.config, &args),
        Command::Bench(BenchCommand::Soak(args)) => crate::lab::soak::run(&cli.config, &args),
        Command::Bench(BenchCommand::Modbus(args)) => crate::lab::modbus::run(&cli.config, &args),
        Command::Bench(BenchCommand::Video(args)) => crate::lab::video::run(&cli.config, &args),
        Command::Sim(command) => sim::run(&cli.config, command),
        Command::Calibrate(command) => calibrate::run(command),
        Command::Reproduce(args) => crate::lab::reproduce::run(&cli.config, &args),
        Command::Doctor(args) => doctor::run(&cli.config, &args),
    }
}
