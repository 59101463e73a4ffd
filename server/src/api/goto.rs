//! `POST /api/goto`: the arm to a tip position or a bend through the paper's inverse kinematics
//! (`softarm model ik`), as setpoints. `{"tip_m": [x, y, z]}` frees the backbone pressure to
//! give the arc its length; `{"bend_rad": [theta, phi]}` keeps the backbone where it is. The
//! answer is the pressures set; a target the model cannot reach within the limits is a 422 that
//! says why, and changes nothing. Setting the sPAMs stops a servo run, as any setpoint does.

use super::{ApiError, AppState, ErrorBody, ErrorCode};
use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::Json;
use serde::Deserialize;
use softarm_hardware::model::{IkSolution, RobotModel};
use std::sync::Arc;

/// How far a tip target may be from the base, m (the arm is 42 cm long).
pub const MAX_TIP_M: f64 = 1.0;

/// One of a tip position (robot frame, m) or a bend (theta, phi; rad).
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GotoBody {
    tip_m: Option<[f64; 3]>,
    bend_rad: Option<[f64; 2]>,
}

fn unreachable(why: impl Into<String>) -> ApiError {
    ApiError::new(ErrorCode::Unreachable, why)
}

/// Solves the target at the current backbone setpoint (a bend) or over the backbone's range (a tip).
fn solve(model: &RobotModel, body: &GotoBody, backbone_pa: f64) -> Result<IkSolution, ApiError> {
    let solution = match (body.tip_m, body.bend_rad) {
        (Some(tip), None) => {
            if tip.iter().any(|v| !(v.is_finite() && v.abs() <= MAX_TIP_M)) {
                return Err(ApiError::new(
                    ErrorCode::OutOfRange,
                    format!("tip_m must be three finite coordinates within {MAX_TIP_M} m of the base (got {tip:?})"),
                ));
            }
            model.ik_tip(tip, None)
        }
        (None, Some([theta, phi])) => {
            if !(theta.is_finite() && phi.is_finite() && (0.0..=std::f64::consts::PI).contains(&theta)) {
                return Err(ApiError::new(
                    ErrorCode::OutOfRange,
                    format!("bend_rad must be [theta, phi] with theta in [0, pi] (got [{theta}, {phi}])"),
                ));
            }
            model.ik_bend(theta, phi, backbone_pa)
        }
        _ => {
            return Err(ApiError::new(
                ErrorCode::InvalidBody,
                "give exactly one of tip_m and bend_rad",
            ))
        }
    }
    .map_err(|e| unreachable(e.to_string()))?;
    if !solution.reachable {
        let over = solution.pressures_pa.iter().copied().fold(0.0, f64::max);
        return Err(unreachable(if over > model.max_spam_pa() {
            format!(
                "it needs an sPAM at {over:.0} Pa, over the {:.0} Pa limit",
                model.max_spam_pa()
            )
        } else {
            format!("the model's closest tip is {:.1} mm from it", solution.residual_m * 1e3)
        }));
    }
    Ok(solution)
}

#[utoipa::path(post, path = "/api/goto", tag = "robot", security(("bearer" = [])), request_body = GotoBody, responses((status = 200, description = "the setpoints set and the model's tip there", body = super::wire::GotoAnswer), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 422, description = "not one valid target, or one the model cannot reach within the limits (unreachable)", body = ErrorBody), (status = 429, description = "rate_limited: this route is limited per token and per connection (Retry-After says when to try again)", body = ErrorBody)))]
pub async fn post_goto(
    State(app): State<AppState>,
    body: Result<Json<GotoBody>, JsonRejection>,
) -> Result<Json<super::wire::GotoAnswer>, ApiError> {
    let Json(body) = body?;
    super::observer::check_not_identifying(&app)?;
    let model: Arc<RobotModel> = app.model.clone();
    let backbone = app.shared.setpoints.load().0.backbone_pa;
    let solution = tokio::task::spawn_blocking(move || solve(&model, &body, backbone))
        .await
        .map_err(ApiError::internal)??;
    let sp = super::apply_setpoints(&app, Some(solution.backbone_pa), Some(solution.pressures_pa));
    Ok(Json(super::wire::GotoAnswer {
        backbone_pa: sp.backbone_pa,
        spam_pa: sp.spam_pa,
        tip_m: solution.equilibrium.tip_m,
    }))
}
