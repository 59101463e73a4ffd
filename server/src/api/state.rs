//! The contract's state object: what `GET /api/state` answers and the websocket's `state`
//! message carries.

use super::{payload, wire, ApiError, AppState, ErrorBody, ErrorCode};
use crate::control::{fault_list, ControlState};
use crate::record::RecorderInputs;
use axum::extract::State;
use axum::Json;

/// The contract's state object, from the loop's newest cycle and what the console keeps beside
/// it.
pub fn state(s: &ControlState, app: &AppState) -> wire::State {
    wire::State {
        time_s: s.time_s,
        mode: s.mode,
        pressure_pa: wire::Readings::from_loop(&s.pressure_pa),
        setpoint_pa: wire::Chambers::from_loop(&s.setpoint_pa),
        tip_m: s.tip_m,
        arm: wire::ArmArc {
            bend_rad: s.bend,
            length_m: s.length_m,
        },
        servo: wire::Servo::from(&app.servo.status()),
        gripper: gripper(s, app),
        faults: faults(s, app),
        camera: wire::Camera {
            width: app.camera.width,
            height: app.camera.height,
            fps: app.camera.fps(),
        },
    }
}

/// The state's `gripper`: the payload limit at the measured backbone pressure.
fn gripper(s: &ControlState, app: &AppState) -> wire::Gripper {
    let p = app.payload.view(s.pressure_pa[0], payload::gripping(s));
    wire::Gripper {
        vacuum: s.vacuum,
        holding: s.holding,
        payload_limit_kg: p.limit_kg,
        load_kg: p.load_kg,
        overloaded: p.overloaded,
    }
}

/// The loop's latched faults, then the recorder's, the camera's and the link's.
fn faults(s: &ControlState, app: &AppState) -> Vec<wire::Fault> {
    let mut faults: Vec<wire::Fault> = fault_list(s)
        .map(|f| {
            let mut message = f.code.message();
            // The link's own account, only when the link is what failed.
            if let (crate::control::supervisor::FaultCode::SensorLink, Some(why)) = (
                f.code,
                app.link.as_ref().and_then(softarm_modbus::LinkMonitor::last_error),
            ) {
                message = format!("{message} (last error: {why})");
            }
            wire::Fault {
                code: f.code.code().to_string(),
                message,
                since_s: f.since_s,
            }
        })
        .collect();
    if let Some((why, since)) = app.recorder.as_ref().and_then(RecorderInputs::stopped) {
        faults.push(wire::Fault {
            code: "recorder".into(),
            message: why,
            since_s: since,
        });
    }
    if let Some((why, since)) = app.camera.fault() {
        // The camera's clock starts with the console, as the loop's does.
        faults.push(wire::Fault {
            code: "camera".into(),
            message: format!("the camera delivers no frames: {why}"),
            since_s: since,
        });
    }
    faults
}

fn current(app: &AppState) -> Result<ControlState, ApiError> {
    app.shared
        .state
        .load()
        .ok_or_else(|| ApiError::new(ErrorCode::Starting, "the control loop has not run yet"))
}

#[utoipa::path(get, path = "/api/state", tag = "robot", security(("bearer" = [])), responses((status = 200, description = "the state object (docs/interface.md)", body = wire::State), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 503, description = "the loop has not run yet", body = ErrorBody)))]
pub(super) async fn get_state(State(app): State<AppState>) -> Result<Json<wire::State>, ApiError> {
    Ok(Json(state(&current(&app)?, &app)))
}
