//! The HTTP side of the console: routes, auth, static files and graceful shutdown.
//!
//! Every route of the contract (README "API in brief"; `GET /api/openapi.json` describes them
//! all, generated from these handlers). Every route but health needs
//! `Authorization: Bearer TOKEN`; every client mistake is a 4xx with
//! `{"error": {"code", "message"}}`. The simulator's routes answer 404 `not_simulated` on any
//! other backend.

pub mod access;
mod app;
pub use app::{AppState, ServeOptions};
mod commands;
pub(crate) use commands::check_limit;
pub(crate) use commands::wait_for;
pub use commands::{apply_setpoints, check_limit_setpoints, clear_target, estop, set_gripper, set_vacuum};
pub mod connections;
pub mod control;
mod diagnostics;
pub mod edges;
mod error;
pub use error::{ApiError, ErrorBody, ErrorCode, ErrorDetail};
pub mod goto;
mod handlers;
pub mod login;
pub mod observer;
pub mod recordings;
mod router;
pub use router::router;
pub mod openapi;
pub mod payload;
pub mod poses;
mod serve;
pub mod servo;
pub mod settings;
pub use serve::{serve, shutdown_signal};
pub mod sim;
mod state;
pub use state::state;
pub mod tracker;
pub mod watch;
pub mod web;
pub mod wire;
pub mod ws;

use crate::record::RecorderInputs;
use axum::extract::rejection::JsonRejection;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use std::time::Duration;
use tower_http::services::ServeDir;

async fn method_not_allowed(method: axum::http::Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(ErrorCode::MethodNotAllowed, format!("{} has no {method}", uri.path()))
}

async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::new(ErrorCode::NotFound, format!("no route {}", uri.path()))
}

/// Longer than the longest legitimate request (calibration, a target's `wait_s`).
const REQUEST_TIMEOUT: Duration = Duration::from_secs(200);
