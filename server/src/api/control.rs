//! `/api/control`: who holds the control lease, taking it and giving it back (see
//! [`super::access`] for the rules).

use super::access::{Owner, Presenter, LEASE_HEADER};
use super::wire;
use super::{ApiError, AppState, ErrorBody, ErrorCode};
use crate::events::Level;
use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::http::HeaderMap;
use axum::Json;
use serde::Deserialize;

/// The longest client name, in characters.
const MAX_CLIENT_CHARS: usize = 64;

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct TakeBody {
    /// Who takes control, for the others and the events log (1 to 64 characters).
    #[schema(min_length = 1, max_length = 64)]
    client: String,
    /// Take it even from another holder.
    #[serde(default)]
    force: bool,
}

fn lease_of(headers: &HeaderMap) -> Option<&str> {
    headers.get(LEASE_HEADER).and_then(|v| v.to_str().ok())
}

/// The control clock now, s (the loop's; 0 before its first cycle).
pub(crate) fn now_s(app: &AppState) -> f64 {
    app.shared.state.load().map_or(0.0, |s| s.time_s)
}

/// Checks a client's name: printable, 1 to 64 characters.
pub(crate) fn check_client(client: &str) -> Result<&str, ApiError> {
    if client.chars().count() > MAX_CLIENT_CHARS {
        return Err(ApiError::new(
            ErrorCode::InvalidBody,
            format!("client must be 1 to {MAX_CLIENT_CHARS} printable characters"),
        ));
    }
    let client = client.trim();
    if client.is_empty() || client.chars().any(char::is_control) {
        return Err(ApiError::new(
            ErrorCode::InvalidBody,
            format!("client must be 1 to {MAX_CLIENT_CHARS} printable characters"),
        ));
    }
    Ok(client)
}

#[utoipa::path(get, path = "/api/control", tag = "control", security(("bearer" = [])), responses((status = 200, description = "who holds the control lease", body = wire::LeaseHolder), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
pub(super) async fn get_control(State(app): State<AppState>) -> Json<wire::LeaseHolder> {
    let (holder, lapsed) = app.lease.holder();
    if let Some(change) = lapsed {
        app.event(Level::Info, change);
    }
    Json(wire::LeaseHolder {
        holder: holder.as_ref().map(wire::Holder::from),
    })
}

#[utoipa::path(post, path = "/api/control", tag = "control", security(("bearer" = [])), request_body = TakeBody, params(("X-Softarm-Lease" = Option<String>, Header, description = "the holder's lease id: renews it")), responses((status = 200, description = "the lease id to present in X-Softarm-Lease", body = wire::LeaseGranted), (status = 400, description = "bad JSON", body = ErrorBody), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 403, description = "a viewer token", body = ErrorBody), (status = 409, description = "control_held: another client holds it", body = ErrorBody), (status = 413, description = "body too large", body = ErrorBody), (status = 415, description = "not JSON", body = ErrorBody), (status = 422, description = "a bad client name or an unknown field", body = ErrorBody)))]
pub(super) async fn post_control(
    State(app): State<AppState>,
    headers: HeaderMap,
    body: Result<Json<TakeBody>, JsonRejection>,
) -> Result<Json<wire::LeaseGranted>, ApiError> {
    let Json(body) = body?;
    let client = check_client(&body.client)?;
    let (lease, change) = app.lease.take(
        client,
        body.force,
        Presenter {
            lease: lease_of(&headers),
            socket: None,
        },
        Owner::Rest,
        now_s(&app),
    )?;
    if let Some(change) = change {
        app.event(Level::Info, change);
    }
    Ok(Json(wire::LeaseGranted { lease }))
}

#[utoipa::path(delete, path = "/api/control", tag = "control", security(("bearer" = [])), params(("X-Softarm-Lease" = Option<String>, Header, description = "the holder's lease id")), responses((status = 200, description = "released, or nobody held it: the holder is null", body = wire::LeaseHolder), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 403, description = "a viewer token", body = ErrorBody), (status = 409, description = "control_held: another client holds it", body = ErrorBody)))]
pub(super) async fn delete_control(
    State(app): State<AppState>,
    headers: HeaderMap,
) -> Result<Json<wire::LeaseHolder>, ApiError> {
    if let Some(change) = app.lease.release(Presenter {
        lease: lease_of(&headers),
        socket: None,
    })? {
        app.event(Level::Info, change);
    }
    Ok(Json(wire::LeaseHolder { holder: None }))
}
