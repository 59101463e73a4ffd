//! `softarm serve`: loads the config, starts the robot on the chosen backend (see
//! [`crate::robot`]) and the HTTP API; on SIGINT or SIGTERM it stops them in order: API, servo,
//! loop (vents), camera, recorder (flushes the file).

use super::ServeArgs;
use crate::api::{AppState, ServeOptions};
use crate::robot::{Recording, Robot};
use anyhow::Context;
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

/// The API token: SOFTARM_TOKEN, else `server.token`, else a fresh random one.
fn token(configured: Option<&str>) -> String {
    let from_env = std::env::var("SOFTARM_TOKEN").ok().filter(|t| !t.trim().is_empty());
    from_env.or_else(|| configured.filter(|t| !t.trim().is_empty()).map(str::to_string)).unwrap_or_else(|| {
        use rand::Rng;
        let bytes: [u8; 16] = rand::rng().random();
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    })
}

pub fn run(config_files: &[PathBuf], args: ServeArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    let addr = match args.bind {
        Some(addr) => addr,
        None => config.server.bind_addr()?,
    };
    let recording = (!args.no_record).then(|| Recording { dir: args.record.clone().unwrap_or_else(|| PathBuf::from("recordings")), viewer: args.viewer.as_deref() });
    let robot = Robot::start(&config, args.backend, recording, None)?;
    let backend = robot.backend.name();
    let options = ServeOptions { addr, token: token(config.server.token.as_deref()), web_dir: config.server.web_dir.clone(), backend };
    let app = AppState {
        shared: robot.shared.clone(),
        recorder: robot.inputs.clone(),
        token: options.token.clone().into(),
        backend,
        sim: robot.simulated.clone().map(|s| s as std::sync::Arc<dyn crate::api::sim::Simulator>),
        link: robot.link.clone(),
        max_backbone_pa: robot.model.max_backbone_pa(),
        max_spam_pa: robot.model.max_spam_pa(),
        camera: robot.camera.clone(),
        servo: robot.servo.clone(),
        loop_watch: crate::api::watch::LoopWatch::new(robot.shared.clone(), config.control.period_s()),
        clients: Arc::default(),
        events: robot.events.clone(),
        video_latency_us: Arc::default(),
        servo_calibration_step_pa: config.servo.calibration_step_pa,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("cannot start the async runtime")?;
    let served = runtime.block_on(crate::api::serve(options, app));
    robot.stop()?;
    served?;
    let _ = writeln!(std::io::stdout(), "softarm: stopped; chambers vented");
    Ok(())
}
