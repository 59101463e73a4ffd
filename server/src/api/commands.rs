//! The commands that REST and the websocket both run: setpoints, the e-stop, the gripper,
//! clearing the target, and waiting for the loop to show what was asked.

use super::{payload, ApiError, AppState, ErrorCode};
use crate::control::{ControlState, Setpoints};
use crate::events::Level;
use std::time::Duration;

pub(crate) fn check_limit(name: &str, value: f64, max: f64) -> Result<(), ApiError> {
    if value.is_finite() && (0.0..=max).contains(&value) {
        Ok(())
    } else {
        Err(ApiError::new(
            ErrorCode::OutOfRange,
            format!("{name} must lie within 0..={max} Pa (got {value})"),
        ))
    }
}

/// Refuses a command the robot cannot take while e-stopped or faulted.
pub(crate) fn check_not_halted(app: &AppState) -> Result<(), ApiError> {
    if matches!(
        app.shared.state.load().map(|s| s.mode),
        Some(crate::control::Mode::Estop | crate::control::Mode::Fault)
    ) {
        return Err(ApiError::new(
            ErrorCode::Halted,
            "the robot is e-stopped or faulted: POST /api/reset first",
        ));
    }
    Ok(())
}

/// Checks manual setpoints against the configured limits, and that no identification run has
/// the chambers.
pub fn check_limit_setpoints(
    app: &AppState,
    backbone_pa: Option<f64>,
    spam_pa: Option<[f64; 3]>,
) -> Result<(), ApiError> {
    super::observer::check_not_identifying(app)?;
    if let Some(b) = backbone_pa {
        check_limit("backbone_pa", b, app.model.max_backbone_pa())?;
    }
    if let Some(s) = spam_pa {
        for (i, p) in s.iter().enumerate() {
            check_limit(&format!("spam_pa[{i}]"), *p, app.model.max_spam_pa())?;
        }
    }
    Ok(())
}

/// Applies checked manual setpoints. sPAM setpoints take the arm back from the servo; the
/// backbone alone does not (it stays the operator's command for stiffness and lift while the
/// servo points the tip).
pub fn apply_setpoints(app: &AppState, backbone_pa: Option<f64>, spam_pa: Option<[f64; 3]>) -> Setpoints {
    let sp = match spam_pa {
        Some(spam) => app.shared.setpoints.manual(|sp| {
            sp.spam_pa = spam;
            if let Some(b) = backbone_pa {
                sp.backbone_pa = b;
            }
        }),
        None => match backbone_pa {
            Some(b) => app.shared.setpoints.backbone(b),
            None => app.shared.setpoints.load().0,
        },
    };
    app.event(
        Level::Info,
        format!(
            "setpoints: backbone {:.0} Pa, sPAMs {:.0?} Pa",
            sp.backbone_pa, sp.spam_pa
        ),
    );
    sp
}

/// Latches the e-stop: the loop vents every chamber, and any servo run ends. Said once, however
/// many presses arrive before a reset.
pub fn estop(app: &AppState) {
    app.servo.stop_jog();
    if app.shared.estop() {
        app.event(Level::Warn, "e-stop pressed: all chambers vented");
    }
}

/// Turns the vacuum on or off; off also forgets the declared load.
pub fn set_vacuum(app: &AppState, vacuum: bool) {
    if !vacuum {
        app.payload.declare(None);
    }
    app.shared.command_vacuum(vacuum);
    app.event(
        Level::Info,
        format!("gripper vacuum {}", if vacuum { "on" } else { "off" }),
    );
}

/// The gripper command of REST and the websocket: the vacuum, and what the load weighs when
/// the client knows (checked first: a bad load changes nothing).
pub fn set_gripper(app: &AppState, vacuum: bool, load_kg: Option<f64>) -> Result<(), ApiError> {
    if let Some(m) = load_kg.filter(|m| !(m.is_finite() && (0.0..=payload::MAX_DECLARED_KG).contains(m))) {
        return Err(ApiError::new(
            ErrorCode::OutOfRange,
            format!(
                "load_kg must be between 0 and {} kg (got {m})",
                payload::MAX_DECLARED_KG
            ),
        ));
    }
    set_vacuum(app, vacuum);
    if vacuum && load_kg.is_some() {
        app.payload.declare(load_kg);
    }
    Ok(())
}

/// Stops servoing; the pressures hold. The run sees its claim lapse at its next frame.
pub fn clear_target(app: &AppState) {
    app.servo.stop_jog();
    if app.shared.setpoints.release() {
        app.event(Level::Info, "target cleared: holding the pressures");
    }
    app.servo.clear_status();
}

/// How long a handler waits for the loop to show what it asked for (100 cycles at 500 Hz).
pub(super) const LOOP_ANSWER: Duration = Duration::from_millis(200);

/// The first state of the loop for which `done` holds, if the loop shows one soon.
pub(crate) async fn wait_for(app: &AppState, done: impl Fn(&ControlState) -> bool) -> Option<ControlState> {
    app.loop_watch.state_where(LOOP_ANSWER, done).await
}
