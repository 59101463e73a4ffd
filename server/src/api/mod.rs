//! The HTTP side of the console: routes, static files and graceful shutdown.
//!
//! For now the console serves the web page and `GET /api/health`; the rest of
//! ../shared/CONTRACT.md's routes arrive with the control core and console issues.

use anyhow::Context;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde_json::json;
use std::net::SocketAddr;
use std::path::PathBuf;
use tower_http::services::ServeDir;

/// What `serve` needs to start.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub addr: SocketAddr,
    pub token: String,
    pub web_dir: PathBuf,
    pub backend: &'static str,
}

/// A client mistake, answered as `{"error": {"code", "message"}}`.
#[derive(Debug, Clone)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.status, Json(json!({"error": {"code": self.code, "message": self.message}}))).into_response()
    }
}

async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError { status: StatusCode::NOT_FOUND, code: "not_found", message: format!("no route {}", uri.path()) }
}

/// The console's routes.
pub fn router(options: &ServeOptions) -> Router {
    let backend = options.backend;
    let api = Router::new()
        .route("/health", get(move || async move { Json(json!({"status": "ok", "backend": backend, "version": env!("CARGO_PKG_VERSION")})) }))
        .fallback(not_found);
    Router::new().nest("/api", api).fallback_service(ServeDir::new(&options.web_dir))
}

async fn shutdown_signal() {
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

/// Binds, prints the URL to open and serves until SIGINT or SIGTERM.
pub async fn serve(options: ServeOptions) -> anyhow::Result<()> {
    let listener = tokio::net::TcpListener::bind(options.addr).await.with_context(|| format!("cannot listen on {}", options.addr))?;
    let local = listener.local_addr().context("no local address")?;
    if !local.ip().is_loopback() {
        tracing::warn!("listening on {local}, which is reachable from other machines: keep the token secret");
    }
    println!("softarm console ({} backend): http://{local}/?token={}", options.backend, options.token);
    axum::serve(listener, router(&options)).with_graceful_shutdown(shutdown_signal()).await.context("server failed")?;
    println!("softarm: stopped");
    Ok(())
}
