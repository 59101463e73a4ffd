//! `softarm serve`: loads the config, picks the backend and runs the console until SIGINT/SIGTERM.

use super::{Backend, ServeArgs};
use anyhow::{bail, Context};
use std::path::PathBuf;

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
    if args.backend == Backend::Modbus {
        bail!("the modbus backend is not built yet; run with --backend sim");
    }
    let addr = match args.bind {
        Some(addr) => addr,
        None => config.server.bind_addr()?,
    };
    if args.record.is_some() {
        tracing::warn!("recording is not built yet: --record is accepted but nothing is written");
    }
    let options = crate::api::ServeOptions { addr, token: token(config.server.token.as_deref()), web_dir: config.server.web_dir.clone(), backend: "sim" };
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("cannot start the async runtime")?;
    runtime.block_on(crate::api::serve(options))
}
