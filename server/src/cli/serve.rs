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

/// The fewest characters a token (operator or viewer) may have.
pub const MIN_TOKEN_CHARS: usize = 16;

/// A token from the environment variable `var`, else from the config key `key`: None when
/// neither gives one; an error naming where it came from when it is too short to guess at.
fn chosen_token(var: &str, key: &str, configured: Option<&str>) -> anyhow::Result<Option<String>> {
    let from_env = std::env::var(var).ok().filter(|t| !t.trim().is_empty());
    let (token, from) = match (from_env, configured.filter(|t| !t.trim().is_empty())) {
        (Some(t), _) => (t, var),
        (None, Some(t)) => (t.to_string(), key),
        (None, None) => return Ok(None),
    };
    let n = token.chars().count();
    if n < MIN_TOKEN_CHARS {
        anyhow::bail!("{from} has {n} characters; a token needs at least {MIN_TOKEN_CHARS}");
    }
    Ok(Some(token))
}

/// The API token: SOFTARM_TOKEN, else `server.token`, else a fresh random one, written for the
/// user's scripts to `token` in `data_dir` (mode 0600: never printed). With the file's path when
/// it was generated.
fn token(configured: Option<&str>, data_dir: &std::path::Path) -> anyhow::Result<(String, Option<PathBuf>)> {
    if let Some(token) = chosen_token("SOFTARM_TOKEN", "server.token", configured)? {
        return Ok((token, None));
    }
    use rand::Rng;
    let bytes: [u8; 16] = rand::rng().random();
    let token: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    let path = data_dir.join("token");
    crate::durable::replace(&path, format!("{token}\n").as_bytes())
        .with_context(|| format!("cannot write the generated token to {}", path.display()))?;
    Ok((token, Some(path)))
}

/// The viewer token: SOFTARM_VIEWER_TOKEN, else `server.viewer_token`, else none (no viewers
/// without the operator's token).
fn viewer_token(configured: Option<&str>) -> anyhow::Result<Option<String>> {
    chosen_token("SOFTARM_VIEWER_TOKEN", "server.viewer_token", configured)
}

pub fn run(config_files: &[PathBuf], args: ServeArgs) -> anyhow::Result<()> {
    let (config, table) = crate::config::load_with_table(config_files)?;
    let (operator, token_file) = token(config.server.token.as_deref(), &crate::config::data_dir(&config.server))?;
    let viewer = viewer_token(config.server.viewer_token.as_deref())?;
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
        token_file,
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
        sessions: Arc::default(),
        edges,
        backend,
        sim: robot
            .simulated
            .clone()
            .map(|s| s as std::sync::Arc<dyn crate::api::sim::Simulator>),
        link: robot.link.clone(),
        observer_curves: Arc::new(crate::api::observer::ObserverCurvesState::new(
            robot.curves.clone(),
            &crate::config::data_dir(&config.server),
        )),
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
