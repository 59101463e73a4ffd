//! The contract's state object: what `GET /api/state` answers and the websocket's `state`
//! message carries.

use super::{payload, ApiError, AppState, ErrorBody, ErrorCode};
use crate::control::{fault_list, ControlState};
use crate::record::RecorderInputs;
use axum::extract::State;
use axum::Json;
use serde_json::{json, Value};

/// The contract's state object.
pub fn state_json(s: &ControlState, app: &AppState) -> Value {
    json!({
        "time_s": s.time_s,
        "mode": s.mode,
        "pressure_pa": {"backbone": s.pressure_pa[0], "spam": softarm_hardware::rig::spams(&s.pressure_pa)},
        "setpoint_pa": {"backbone": s.setpoint_pa[0], "spam": softarm_hardware::rig::spams(&s.setpoint_pa)},
        "tip_m": s.tip_m,
        // The model's arc (Eq. 8's bend vector and the arc length), for the page's 3D view.
        "arm": {"bend_rad": s.bend, "length_m": s.length_m},
        "servo": servo_json(&app.servo.status()),
        "gripper": gripper_json(s, app),
        "faults": faults_json(s, app),
        "camera": {"width": app.camera.width, "height": app.camera.height, "fps": app.camera.fps()},
    })
}

/// The state's `gripper`: the vacuum, the switch's answer, the payload limit at the measured
/// backbone pressure, the declared load and whether it exceeds the limit.
fn gripper_json(s: &ControlState, app: &AppState) -> Value {
    let p = app.payload.view(s.pressure_pa[0], payload::gripping(s));
    json!({"vacuum": s.vacuum, "holding": s.holding, "payload_limit_kg": p.limit_kg, "load_kg": p.load_kg, "overloaded": p.overloaded})
}

/// The loop's latched faults, then the camera's and the link's, each `{code, message, since_s}`.
fn faults_json(s: &ControlState, app: &AppState) -> Vec<Value> {
    let mut faults: Vec<Value> = fault_list(s)
        .map(|f| {
            let mut message = f.code.message();
            // The link's own account, only when the link is what failed.
            if let (crate::control::supervisor::FaultCode::SensorLink, Some(why)) = (
                f.code,
                app.link.as_ref().and_then(softarm_modbus::LinkMonitor::last_error),
            ) {
                message = format!("{message} (last error: {why})");
            }
            json!({"code": f.code.code(), "message": message, "since_s": f.since_s})
        })
        .collect();
    if let Some((why, since)) = app.recorder.as_ref().and_then(RecorderInputs::stopped) {
        faults.push(json!({"code": "recorder", "message": why, "since_s": since}));
    }
    if let Some((why, since)) = app.camera.fault() {
        // The camera's clock starts with the console, as the loop's does.
        faults.push(
            json!({"code": "camera", "message": format!("the camera delivers no frames: {why}"), "since_s": since}),
        );
    }
    faults
}

/// The state object's `servo` member, with the overlay extras the page uses.
fn servo_json(s: &crate::servo::service::ServoStatus) -> Value {
    json!({
        "state": s.state,
        "target_px": s.target_px,
        "error_px": s.error_px,
        "target_id": s.target_id,
        "box_px": s.box_px,
        "jacobian_px_per_pa": s.jacobian_px_per_pa,
        "body": s.body,
        "calibrating": s.calibrating,
        "jogging": s.jogging,
    })
}

fn current(app: &AppState) -> Result<ControlState, ApiError> {
    app.shared
        .state
        .load()
        .ok_or_else(|| ApiError::new(ErrorCode::Starting, "the control loop has not run yet"))
}

#[utoipa::path(get, path = "/api/state", tag = "robot", security(("bearer" = [])), responses((status = 200, description = "the state object (docs/interface.md)", body = Value), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 503, description = "the loop has not run yet", body = ErrorBody)))]
pub(super) async fn get_state(State(app): State<AppState>) -> Result<Json<Value>, ApiError> {
    Ok(Json(state_json(&current(&app)?, &app)))
}
