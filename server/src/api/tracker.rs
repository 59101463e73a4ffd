//! `POST /api/tracker`: a tip position from an external tracker (an EM sensor near the tip, as
//! the paper's Fig. 10 used), recorded as `tracker/tip` on the control clock. A lab's script
//! feeds it at each pose it holds; `softarm model identify --from-recording` fits the robot to
//! the file afterwards. The simulator's own tracker (`GET /api/sim/tracker`) records the same way.

use super::{ApiError, AppState, ErrorBody, ErrorCode};
use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::Json;
use serde::Deserialize;

/// The farthest a tracked tip may be from the robot's base, m (the arm is 42 cm long).
pub const MAX_REACH_M: f64 = 5.0;

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TrackerBody {
    /// The tip in the robot's base frame, m.
    position_m: [f64; 3],
}

/// Records a tracked tip position now (the control clock, s), and answers that time.
pub fn record(app: &AppState, position_m: [f64; 3]) -> f64 {
    let time_s = app.shared.state.load().map_or(0.0, |s| s.time_s);
    if let Some(r) = &app.recorder {
        r.tracker(crate::record::TrackerSample { time_s, position_m });
    }
    time_s
}

#[utoipa::path(post, path = "/api/tracker", tag = "robot", security(("bearer" = [])), request_body = TrackerBody, responses((status = 200, description = "recorded as tracker/tip", body = super::wire::TrackerReading), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 422, description = "not three finite coordinates within reach", body = ErrorBody)))]
pub async fn post_tracker(
    State(app): State<AppState>,
    body: Result<Json<TrackerBody>, JsonRejection>,
) -> Result<Json<super::wire::TrackerReading>, ApiError> {
    let Json(body) = body?;
    if let Some(v) = body
        .position_m
        .iter()
        .find(|v| !(v.is_finite() && v.abs() <= MAX_REACH_M))
    {
        return Err(ApiError::new(
            ErrorCode::OutOfRange,
            format!("position_m must be three finite coordinates within {MAX_REACH_M} m of the base (got {v})"),
        ));
    }
    let time_s = record(&app, body.position_m);
    Ok(Json(super::wire::TrackerReading {
        time_s,
        position_m: body.position_m,
    }))
}
