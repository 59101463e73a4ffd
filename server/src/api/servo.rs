//! The servo's routes: `POST /api/target` (with `?wait_s`), `DELETE /api/target` and
//! `POST /api/calibrate`. A target is checked here once (in the image, not halted, calibrated);
//! the servo thread takes it with its next frame.

use super::wire;
use super::{check_limit, clear_target, wait_for, ApiError, AppState, ErrorBody, ErrorCode};
use crate::control::Mode;
use crate::vision::ImagePoint;
use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use std::time::Duration;

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct TargetBody {
    u: f64,
    v: f64,
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub(crate) struct TargetQuery {
    /// Answer once the servo settles or loses the target, or after this many seconds (at most 120).
    wait_s: Option<f64>,
}

/// The longest `wait_s` a request may ask for.
pub(crate) const MAX_WAIT_S: f64 = 120.0;

/// Checks a click, once for its whole way: inside the frame, and a servo ready to take it.
fn check_target(app: &AppState, u: f64, v: f64) -> Result<ImagePoint, ApiError> {
    let at = ImagePoint::inside(u, v, app.camera.width, app.camera.height)?;
    check_ready(app)?;
    Ok(at)
}

/// Not halted, not calibrating, and calibrated: what a target and a jog need.
fn check_ready(app: &AppState) -> Result<(), ApiError> {
    super::commands::check_not_halted(app)?;
    super::observer::check_not_identifying(app)?;
    let status = app.servo.status();
    if status.calibrating {
        return Err(ApiError::new(
            ErrorCode::Calibrating,
            "the image Jacobian is being calibrated; try again in a few seconds",
        ));
    }
    if status.jacobian_px_per_pa.is_none() {
        return Err(ApiError::new(
            ErrorCode::NotCalibrated,
            "the image Jacobian is not calibrated: POST /api/calibrate first",
        ));
    }
    Ok(())
}

/// Sets a target; the servo thread starts on the next frame.
pub fn set_target(app: &AppState, u: f64, v: f64) -> Result<u64, ApiError> {
    let at = check_target(app, u, v)?;
    let id = app.servo.request_target(at)?;
    Ok(id)
}

#[utoipa::path(post, path = "/api/target", tag = "servo", security(("bearer" = [])), params(TargetQuery), request_body = TargetBody, responses((status = 202, description = "the new target's number", body = wire::TargetAccepted), (status = 200, description = "with wait_s: how the move ended (settled, lost or timeout), after how long, and the error then", body = wire::TargetOutcome), (status = 400, description = "bad JSON or query", body = ErrorBody), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 409, description = "halted, calibrating or not calibrated", body = ErrorBody), (status = 422, description = "outside the image, or a bad wait_s", body = ErrorBody)))]
pub(super) async fn post_target(
    State(app): State<AppState>,
    query: Result<axum::extract::Query<TargetQuery>, axum::extract::rejection::QueryRejection>,
    body: Result<Json<TargetBody>, JsonRejection>,
) -> Result<Response, ApiError> {
    let axum::extract::Query(query) = query.map_err(|e| ApiError::new(ErrorCode::BadQuery, e.body_text()))?;
    let Json(body) = body?;
    if let Some(w) = query.wait_s {
        if !(w.is_finite() && (0.0..=MAX_WAIT_S).contains(&w)) {
            return Err(ApiError::new(
                ErrorCode::OutOfRange,
                format!("wait_s must lie within 0..={MAX_WAIT_S} s (got {w})"),
            ));
        }
    }
    let id = set_target(&app, body.u, body.v)?;
    let Some(wait_s) = query.wait_s else {
        return Ok((StatusCode::ACCEPTED, Json(wire::TargetAccepted { target_id: id })).into_response());
    };
    let start = tokio::time::Instant::now();
    let deadline = start + softarm_hardware::rig::wait(wait_s);
    // The servo's status as it changes: settled, or lost (lost, refused, cleared, stopped by an
    // e-stop or a manual command, or replaced by a newer target); else the deadline.
    let verdict = |s: &crate::servo::service::ServoStatus| {
        let mine = s.target_id == id;
        if mine && s.state == crate::servo::ServoState::Settled {
            Some(wire::Outcome::Settled)
        } else if (mine && matches!(s.state, crate::servo::ServoState::Lost | crate::servo::ServoState::Idle))
            || s.target_id > id
        {
            Some(wire::Outcome::Lost)
        } else {
            None
        }
    };
    let mut status = app.servo.watch_status();
    let waited = tokio::time::timeout_at(deadline, status.wait_for(|s| verdict(s).is_some())).await;
    let outcome = match waited {
        Ok(Ok(s)) => (verdict(&s).unwrap_or(wire::Outcome::Lost), s.clone()),
        _ => (wire::Outcome::Timeout, app.servo.status()),
    };
    let (outcome, s) = outcome;
    Ok(Json(wire::TargetOutcome {
        target_id: id,
        outcome,
        elapsed_s: start.elapsed().as_secs_f64(),
        error_px: s.error_px,
    })
    .into_response())
}

#[utoipa::path(delete, path = "/api/target", tag = "servo", security(("bearer" = [])), responses((status = 200, description = "servo stopped; the pressures hold", body = wire::ServoCleared), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
pub(super) async fn delete_target(State(app): State<AppState>) -> Result<Json<wire::ServoCleared>, ApiError> {
    clear_target(&app);
    // Answer once the loop has taken the release, so a state read next says manual.
    wait_for(&app, |s| s.mode != Mode::Servo).await;
    Ok(Json(wire::ServoCleared { servo: "idle".into() }))
}

/// Optional: where to calibrate. `around_pa`: these sPAM pressures; `around: "current"`: the
/// pose held now (the server's rule: the sPAM setpoints in force, at least the servo's minimum).
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct CalibrateBody {
    around_pa: Option<[f64; 3]>,
    /// `"current"`, the only word.
    around: Option<String>,
}

#[utoipa::path(post, path = "/api/calibrate", tag = "servo", security(("bearer" = [])), request_body(content = Option<CalibrateBody>, description = "optional; no body calibrates at the servo's rest pose (straight, every sPAM at servo.min_pressure_pa; the paper's zero pressure when that is 0)"), responses((status = 400, description = "bad JSON", body = ErrorBody), (status = 422, description = "unknown field or pressures out of range", body = ErrorBody), (status = 200, description = "the image Jacobian, where it holds, and the body identified", body = wire::Calibrated), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 409, description = "halted, or the calibration failed", body = ErrorBody), (status = 429, description = "rate_limited: this route is limited per token and per connection (Retry-After says when to try again)", body = ErrorBody)))]
pub(super) async fn post_calibrate(
    State(app): State<AppState>,
    body: axum::body::Bytes,
) -> Result<Json<wire::Calibrated>, ApiError> {
    // No body: the calibration at the servo's rest pose (the paper's zero pressure when
    // servo.min_pressure_pa is 0). `{"around_pa": [f,f,f]}` calibrates around other sPAM
    // pressures, for servoing far from straight.
    use crate::servo::service::Around;
    let around = if body.iter().all(u8::is_ascii_whitespace) || body.trim_ascii() == b"null" {
        Around::Rest
    } else {
        let parsed: CalibrateBody = serde_json::from_slice(&body).map_err(|e| {
            let code = if e.is_syntax() || e.is_eof() {
                ErrorCode::BadJson
            } else {
                ErrorCode::InvalidBody
            };
            ApiError::new(code, e.to_string())
        })?;
        match (parsed.around_pa, parsed.around) {
            (Some(_), Some(_)) => {
                return Err(ApiError::new(
                    ErrorCode::InvalidBody,
                    "give around_pa or around, not both",
                ))
            }
            (Some(pressures), None) => {
                for (i, p) in pressures.iter().enumerate() {
                    // Room for the perturbation on top.
                    check_limit(
                        &format!("around_pa[{i}]"),
                        *p,
                        app.model.max_spam_pa() - app.settings.servo().calibration_step_pa,
                    )?;
                }
                Around::Pressures(pressures)
            }
            (None, Some(word)) if word == "current" => Around::Current,
            (None, Some(word)) => {
                return Err(ApiError::new(
                    ErrorCode::InvalidBody,
                    format!("around must be \"current\" (got {word:?})"),
                ))
            }
            (None, None) => Around::Rest,
        }
    };
    super::commands::check_not_halted(&app)?;
    super::observer::check_not_identifying(&app)?;
    // A calibration already running (the one at start): wait for its answer.
    let (tx, rx) = tokio::sync::oneshot::channel();
    // Checked again when it starts: the lease must still be where it was now (the guard has
    // checked this caller against it).
    let lease = app.lease.subscribe();
    let then = lease.borrow().clone();
    let allowed = crate::servo::service::StillAllowed(Box::new(move || *lease.borrow() == then));
    app.servo
        .request(crate::servo::service::Request::Calibrate {
            around,
            reply: tx,
            allowed,
        })
        .map_err(ApiError::from)?;
    let answer = tokio::time::timeout(Duration::from_secs(180), rx)
        .await
        .map_err(|_| ApiError::new(ErrorCode::Timeout, "calibration did not finish in 180 s"))?
        .map_err(|_| ApiError::new(ErrorCode::ServoStopped, "the servo thread stopped"))?;
    match answer {
        Ok(c) => Ok(Json(wire::Calibrated {
            jacobian_px_per_pa: c.jacobian.rows(),
            at_pa: c.jacobian.at_pa,
            body: c.body,
        })),
        Err(e) => Err(ApiError::new(ErrorCode::CalibrationFailed, e.to_string())),
    }
}

/// A jog: where the view should go, each component in [-1, 1] (right and down are positive),
/// scaled by `console.jog_px_s`; it holds for `for_s` (default 0.3 s, at most 1 s), so a client
/// sends it again while a key is held. `[0, 0]` stops at once; the pose holds.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct JogBody {
    direction: [f64; 2],
    for_s: Option<f64>,
}

/// How long a jog command holds when it does not say, s.
pub const DEFAULT_JOG_FOR_S: f64 = 0.3;

/// Starts, renews or (with a zero direction) stops a jog; answers what it set.
pub fn jog(app: &AppState, direction: [f64; 2], for_s: Option<f64>) -> Result<wire::Jogging, ApiError> {
    use crate::servo::jog::{JogCommand, MAX_FOR_S};
    if direction.iter().any(|d| !(d.is_finite() && d.abs() <= 1.0)) {
        return Err(ApiError::new(
            ErrorCode::OutOfRange,
            format!("direction must be [x, y], each within [-1, 1] (got {direction:?})"),
        ));
    }
    let for_s = for_s.unwrap_or(DEFAULT_JOG_FOR_S);
    if !(for_s.is_finite() && for_s > 0.0 && for_s <= MAX_FOR_S) {
        return Err(ApiError::new(
            ErrorCode::OutOfRange,
            format!("for_s must lie in (0, {MAX_FOR_S}] s (got {for_s})"),
        ));
    }
    if direction == [0.0, 0.0] {
        app.servo.stop_jog();
        return Ok(wire::Jogging {
            velocity_px_s: [0.0, 0.0],
            for_s: 0.0,
        });
    }
    check_ready(app)?;
    // A diagonal is no faster than a straight jog.
    let norm = direction[0].hypot(direction[1]).max(1.0);
    let speed = app.settings.console().jog_px_s;
    let velocity = direction.map(|d| d / norm * speed);
    app.servo.jog(JogCommand {
        velocity_px_s: velocity,
        until: std::time::Instant::now() + softarm_hardware::rig::wait(for_s),
    });
    Ok(wire::Jogging {
        velocity_px_s: velocity,
        for_s,
    })
}

#[utoipa::path(post, path = "/api/jog", tag = "servo", security(("bearer" = [])), request_body = JogBody, responses((status = 202, description = "the jog set (a zero direction stops it: the pose holds)", body = wire::Jogging), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 409, description = "halted, calibrating or not calibrated", body = ErrorBody), (status = 422, description = "a direction component outside [-1, 1], or a bad for_s", body = ErrorBody)))]
pub(super) async fn post_jog(
    State(app): State<AppState>,
    body: Result<Json<JogBody>, JsonRejection>,
) -> Result<Response, ApiError> {
    let Json(body) = body?;
    let set = jog(&app, body.direction, body.for_s)?;
    Ok((StatusCode::ACCEPTED, Json(set)).into_response())
}
