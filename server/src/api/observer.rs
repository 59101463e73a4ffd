//! `POST /api/observer/identify`: the page's "Identify now". The pneumatic observer's
//! identification run (`softarm doctor --identify-observer`'s procedure) on the console's own
//! robot, announced first: the servo stops, the arm vents, and the loop drives each chamber in
//! turn open loop through its range. The e-stop stops it. The curves it learns take over at
//! once and are written to `server.data_dir`, for `control.observer_curves` at the next start.

use super::wire;
use super::{ApiError, AppState, ErrorBody, ErrorCode};
use crate::control::identify::{self, CurvesOrigin};
use crate::events::Level;
use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;
use std::path::PathBuf;
use std::sync::{Mutex, PoisonError};
use std::time::Duration;

/// The file an identification asked for here writes, in `server.data_dir`.
pub const CURVES_FILE: &str = "observer-curves.json";

/// Where the observer's curves came from, and where a run asked for here writes them.
#[derive(Debug)]
pub struct ObserverCurvesState {
    origin: Mutex<CurvesOrigin>,
    path: PathBuf,
}

impl ObserverCurvesState {
    pub fn new(origin: CurvesOrigin, data_dir: &std::path::Path) -> Self {
        Self {
            origin: Mutex::new(origin),
            path: data_dir.join(CURVES_FILE),
        }
    }

    pub fn origin(&self) -> CurvesOrigin {
        self.origin.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }

    fn set(&self, origin: CurvesOrigin) {
        *self.origin.lock().unwrap_or_else(PoisonError::into_inner) = origin;
    }
}

/// Refuses a command that would drive the chambers while the identification run has them.
pub(crate) fn check_not_identifying(app: &AppState) -> Result<(), ApiError> {
    if app.shared.identify_running() {
        return Err(ApiError::new(
            ErrorCode::Identifying,
            "the observer's identification run has the chambers: wait for it to end, or press the e-stop",
        ));
    }
    Ok(())
}

#[utoipa::path(post, path = "/api/observer/identify", tag = "safety", security(("bearer" = [])), responses((status = 202, description = "announced and started: the servo stops, the arm vents, and each chamber in turn fills to its limit and vents; the events say when it ends and `GET /api/diagnostics` `observer_identifying` where it is", body = wire::IdentifyStarted), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 403, description = "a viewer token", body = ErrorBody), (status = 409, description = "another client holds control, the robot is halted or calibrating, or a run is under way", body = ErrorBody)))]
pub(super) async fn post_identify(
    State(app): State<AppState>,
) -> Result<(StatusCode, Json<wire::IdentifyStarted>), ApiError> {
    super::commands::check_not_halted(&app)?;
    if app.servo.status().calibrating {
        return Err(ApiError::new(
            ErrorCode::Calibrating,
            "the image Jacobian is being calibrated; try again in a few seconds",
        ));
    }
    super::clear_target(&app);
    let Some(request) = app.shared.request_identify() else {
        return Err(ApiError::new(
            ErrorCode::Identifying,
            "an identification run is under way already",
        ));
    };
    let longest_s = identify::longest_s();
    let message = format!(
        "identifying the observer's curves: the servo stops and the arm vents, then each chamber in turn fills to its limit and vents, open loop, at {} openings (a few minutes, at most {longest_s:.0} s); the e-stop stops it",
        identify::OPENINGS.len()
    );
    app.event(Level::Warn, message.clone());
    tokio::spawn(await_answer(app.clone(), request));
    Ok((StatusCode::ACCEPTED, Json(wire::IdentifyStarted { longest_s, message })))
}

/// Waits for the run's answer; then the curves are written and said, or why it ended is.
async fn await_answer(app: AppState, request: u64) {
    let answer = loop {
        if let Some(answer) = app.shared.take_identify_answer(request) {
            break answer;
        }
        if app.shared.stopping() {
            return;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    match answer {
        Ok((curves, took_s)) => {
            let path = app.observer_curves.path.clone();
            // Durably: a temporary file, fsynced, renamed into place.
            let written = tokio::task::spawn_blocking({
                let path = path.clone();
                move || curves.write(&path).map_err(|e| e.to_string())
            })
            .await
            .map_err(|e| e.to_string())
            .and_then(|r| r);
            let shown = path.display().to_string();
            match written {
                Ok(()) => app.event(
                    Level::Info,
                    format!("observer curves identified in {took_s:.0} s, in use now, and written to {shown} (set control.observer_curves to it to start from them)"),
                ),
                Err(e) => app.event(
                    Level::Warn,
                    format!("observer curves identified in {took_s:.0} s and in use now, but not written to {shown}: {e}"),
                ),
            }
            app.observer_curves
                .set(CurvesOrigin::IdentifiedNow { path: shown, took_s });
        }
        Err(why) => app.event(
            Level::Warn,
            format!("the observer's identification ended without curves: {why}; the observer keeps the curves it had"),
        ),
    }
}
