//! The robot's, the safety and the camera's routes: setpoints, the gripper, the e-stop and
//! reset, the newest frame and its features.

use super::commands::{apply_setpoints, check_limit_setpoints, estop, set_gripper, wait_for, LOOP_ANSWER};
use super::wire;
use super::{ApiError, AppState, ErrorBody, ErrorCode};
use crate::control::{Mode, ResetOutcome};
use crate::events::Level;
use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;

/// Manual setpoints, Pa (gauge). Either or both.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct SetpointsBody {
    backbone_pa: Option<f64>,
    spam_pa: Option<[f64; 3]>,
}

#[utoipa::path(put, path = "/api/setpoints", tag = "robot", security(("bearer" = [])), request_body = SetpointsBody, responses((status = 200, description = "the setpoints now in force", body = wire::Setpoints), (status = 400, description = "bad JSON", body = ErrorBody), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 422, description = "out of range or an unknown field", body = ErrorBody)))]
pub(super) async fn put_setpoints(
    State(app): State<AppState>,
    body: Result<Json<SetpointsBody>, JsonRejection>,
) -> Result<Json<wire::Setpoints>, ApiError> {
    let Json(body) = body?;
    check_limit_setpoints(&app, body.backbone_pa, body.spam_pa)?;
    let sp = apply_setpoints(&app, body.backbone_pa, body.spam_pa);
    Ok(Json(sp.into()))
}

#[utoipa::path(post, path = "/api/estop", tag = "safety", security(("bearer" = [])), responses((status = 200, description = "latched: every chamber vented", body = wire::ModeNow), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
pub(super) async fn post_estop(State(app): State<AppState>) -> Result<Json<wire::ModeNow>, ApiError> {
    estop(&app);
    let s = wait_for(&app, |s| s.mode == Mode::Estop).await;
    Ok(Json(wire::ModeNow {
        mode: s.map_or(Mode::Estop, |s| s.mode),
    }))
}

#[utoipa::path(post, path = "/api/reset", tag = "safety", security(("bearer" = [])), responses((status = 200, description = "latches released", body = wire::ModeNow), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 409, description = "a fault persists", body = ErrorBody)))]
pub(super) async fn post_reset(State(app): State<AppState>) -> Result<Json<wire::ModeNow>, ApiError> {
    let id = app.shared.request_reset();
    match app.loop_watch.reset_answer(id, 5 * LOOP_ANSWER).await {
        Some(ResetOutcome::Done) => {
            // Manual control resumes from the pressures the arm has now.
            app.event(Level::Info, "reset: latches released");
            let s = wait_for(&app, |s| s.mode != Mode::Estop && s.mode != Mode::Fault).await;
            Ok(Json(wire::ModeNow {
                mode: s.map_or(Mode::Manual, |s| s.mode),
            }))
        }
        Some(ResetOutcome::Refused(code)) => Err(ApiError::new(
            ErrorCode::FaultPersists,
            format!("cannot reset while {} persists: {}", code.code(), code.message()),
        )),
        Some(ResetOutcome::Pending) | None => Err(ApiError::new(
            ErrorCode::LoopUnresponsive,
            "the control loop did not answer the reset",
        )),
    }
}

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct GripperBody {
    vacuum: bool,
    /// What the gripped load weighs, kg, when known: the console warns when it exceeds the
    /// payload limit. Forgotten when the vacuum goes off.
    #[schema(minimum = 0.0, maximum = 10.0)]
    load_kg: Option<f64>,
}

#[utoipa::path(put, path = "/api/gripper", tag = "robot", security(("bearer" = [])), request_body = GripperBody, responses((status = 200, description = "the vacuum command", body = wire::VacuumCommand), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 422, description = "not a boolean, or a load out of range", body = ErrorBody)))]
pub(super) async fn put_gripper(
    State(app): State<AppState>,
    body: Result<Json<GripperBody>, JsonRejection>,
) -> Result<Json<wire::VacuumCommand>, ApiError> {
    let Json(body) = body?;
    set_gripper(&app, body.vacuum, body.load_kg)?;
    Ok(Json(wire::VacuumCommand {
        vacuum: body.vacuum,
        load_kg: body.load_kg,
    }))
}

#[utoipa::path(get, path = "/api/camera.jpg", tag = "camera", security(("bearer" = [])), responses((status = 200, description = "the newest frame", content_type = "image/jpeg"), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 503, description = "no frame yet", body = ErrorBody), (status = 429, description = "rate_limited: this route is limited per token and per connection (Retry-After says when to try again)", body = ErrorBody)))]
pub(super) async fn get_camera_jpg(State(app): State<AppState>) -> Result<Response, ApiError> {
    let frame = app
        .camera
        .latest()
        .ok_or_else(|| ApiError::new(ErrorCode::NoFrame, "the camera has not delivered a frame yet"))?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/jpeg".to_string()),
            (header::CACHE_CONTROL, "no-store".to_string()),
            (header::HeaderName::from_static("x-frame-seq"), frame.seq.to_string()),
        ],
        frame.jpeg,
    )
        .into_response())
}

#[utoipa::path(get, path = "/api/features", tag = "camera", security(("bearer" = [])), responses((status = 200, description = "salient features, in the newest frame", body = Vec<crate::vision::features::Feature>), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 429, description = "rate_limited: this route is limited per token and per connection (Retry-After says when to try again)", body = ErrorBody)))]
pub(super) async fn get_features(
    State(app): State<AppState>,
) -> Result<Json<Vec<crate::vision::features::Feature>>, ApiError> {
    let frame = app
        .camera
        .latest_rgb()
        .ok_or_else(|| ApiError::new(ErrorCode::NoFrame, "the camera has not delivered a frame yet"))?;
    // OpenCV work off the async threads.
    let features = tokio::task::spawn_blocking(move || crate::vision::features::detect(&frame, 30))
        .await
        .map_err(ApiError::internal)?
        .map_err(|e| ApiError::new(ErrorCode::VisionFailed, e.to_string()))?;
    Ok(Json(features))
}
