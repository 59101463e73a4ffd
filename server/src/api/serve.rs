//! Serving the console: the listener, the router with its timeouts and compression, the
//! state sweeper, and a shutdown on SIGINT or SIGTERM.

use super::*;
use crate::events::Level;

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! { () = ctrl_c => {}, () = terminate => {} }
}

/// Binds, prints the URL to open and serves until SIGINT or SIGTERM. The heartbeat task keeps
/// the loop's setpoint watchdog fed while the async side is alive.
pub async fn serve(options: ServeOptions, app: AppState) -> anyhow::Result<()> {
    let listener = tokio::net::TcpListener::bind(options.addr)
        .await
        .with_context(|| format!("cannot listen on {}", options.addr))?;
    let local = listener.local_addr().context("no local address")?;
    if !local.ip().is_loopback() {
        tracing::warn!("listening on {local}, which is reachable from other machines: keep the token secret");
    }
    let pump = tokio::spawn(app.loop_watch.clone().pump());
    // A silent lease holder lapses even when nobody asks, so that every page hears of it; a
    // recording that stopped early is announced.
    let sweeper = {
        let app = app.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(250));
            let mut recorder_stopped = false;
            loop {
                tick.tick().await;
                if let Some(change) = app.lease.sweep() {
                    app.event(Level::Info, change);
                }
                payload::check(&app);
                // Said once to every page (the recorder thread has ended).
                if let Some((why, _)) = app
                    .recorder
                    .as_ref()
                    .and_then(RecorderInputs::stopped)
                    .filter(|_| !recorder_stopped)
                {
                    recorder_stopped = true;
                    app.events.to_viewers(crate::events::Level::Error, &why);
                }
            }
        })
    };
    // The simulator's EM tracker is always on the tip: recorded at 20 Hz, as a lab's would be.
    let tracking = app.sim.clone().filter(|_| app.recorder.is_some()).map(|sim| {
        let app = app.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(50));
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                tick.tick().await;
                let sim = sim.clone();
                if let Ok((_, position)) = tokio::task::spawn_blocking(move || sim.tracker()).await {
                    tracker::record(&app, position);
                }
            }
        })
    });
    let shared = app.shared.clone();
    let heartbeat = tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        loop {
            tick.tick().await;
            shared.beat();
        }
    });
    {
        use std::io::Write as _;
        let mut out = std::io::stdout();
        // The URL to open: a login code, valid for a minute and once, never the token.
        let code = app.sessions.login_code(access::Role::Operator);
        let _ = writeln!(
            out,
            "softarm console ({} backend): http://{local}/#login={code}",
            options.backend
        );
        let _ = writeln!(
            out,
            "  (the link logs one browser in, within {} s; after that, type the token on the page)",
            access::session::LOGIN_CODE_VALID.as_secs()
        );
        match &options.token_file {
            Some(path) => {
                let _ = writeln!(
                    out,
                    "  scripts: the API token is in {} (set SOFTARM_TOKEN to choose one)",
                    path.display()
                );
            }
            None => {
                let _ = writeln!(out, "  scripts: the API token is SOFTARM_TOKEN's (or server.token's)");
            }
        }
        if app.tokens.viewer.is_some() {
            let _ = writeln!(
                out,
                "  viewers: http://{local}/ with the viewer token typed (read-only)"
            );
        }
        let _ = out.flush();
    }
    let edges = options.edges.clone();
    edges::serve_http(listener, router(&options, app), &edges, shutdown_signal()).await;
    heartbeat.abort();
    pump.abort();
    if let Some(t) = tracking {
        t.abort();
    }
    sweeper.abort();
    Ok(())
}

use anyhow::Context as _;
