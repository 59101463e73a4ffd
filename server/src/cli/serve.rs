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
    from_env
        .or_else(|| configured.filter(|t| !t.trim().is_empty()).map(str::to_string))
        .unwrap_or_else(|| {
            use rand::Rng;
            let bytes: [u8; 16] = rand::rng().random();
            bytes.iter().map(|b| format!("{b:02x}")).collect()
        })
}

/// The viewer token: SOFTARM_VIEWER_TOKEN, else `server.viewer_token`, else none (no viewers
/// without the operator's token).
fn viewer_token(configured: Option<&str>) -> Option<String> {
    std::env::var("SOFTARM_VIEWER_TOKEN")
        .ok()
        .filter(|t| !t.trim().is_empty())
        .or_else(|| configured.map(str::to_string))
}

pub fn run(config_files: &[PathBuf], args: ServeArgs) -> anyhow::Result<()> {
    let (config, table) = crate::config::load_with_table(config_files)?;
    let operator = token(config.server.token.as_deref());
    let viewer = viewer_token(config.server.viewer_token.as_deref());
    if viewer.as_deref() == Some(operator.as_str()) {
        anyhow::bail!(
            "the viewer token must differ from the operator token (SOFTARM_VIEWER_TOKEN or server.viewer_token)"
        );
    }
    let addr = match args.bind {
        Some(addr) => addr,
        None => config.server.bind_addr()?,
    };
    let recordings_dir = args.record.clone().unwrap_or_else(|| PathBuf::from("recordings"));
    let recording = (!args.no_record).then(|| Recording {
        dir: recordings_dir.clone(),
        viewer: args.viewer.as_deref(),
    });
    let robot = Robot::start(&config, args.backend, recording, None)?;
    let backend = robot.backend.name();
    let edges = crate::api::edges::Edges::from_config(&config.server);
    let options = ServeOptions {
        addr,
        token: operator.clone(),
        web_dir: config.server.web_dir.clone(),
        backend,
        edges: edges.clone(),
    };
    let app = AppState {
        shared: robot.shared.clone(),
        recorder: robot.inputs.clone(),
        tokens: crate::api::access::Tokens {
            operator: operator.into(),
            viewer: viewer.map(Into::into),
        },
        lease: Arc::new(crate::api::access::Lease::new(config.server.lease_timeout_s)),
        edges,
        backend,
        sim: robot
            .simulated
            .clone()
            .map(|s| s as std::sync::Arc<dyn crate::api::sim::Simulator>),
        link: robot.link.clone(),
        curves: robot.curves.clone(),
        camera: robot.camera.clone(),
        servo: robot.servo.clone(),
        loop_watch: crate::api::watch::LoopWatch::new(robot.shared.clone(), config.control.period_s()),
        clients: Arc::default(),
        events: robot.events.clone(),
        video_latency_us: Arc::default(),
        settings: Arc::new(crate::api::settings::Settings::new(
            &config,
            table,
            &crate::config::data_dir(&config.server),
        )),
        payload: Arc::new(crate::api::payload::Payload::new(&robot.model)),
        model: Arc::new(robot.model.clone()),
        recordings: Arc::new(crate::api::recordings::Recordings::new(recordings_dir)),
        poses: Arc::new(crate::api::poses::Poses::load(
            &crate::config::data_dir(&config.server),
            &robot.events,
        )),
        rate: Arc::default(),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let served = runtime.block_on(crate::api::serve(options, app));
    robot.stop()?;
    served?;
    let _ = writeln!(std::io::stdout(), "softarm: stopped; chambers vented");
    Ok(())
}
