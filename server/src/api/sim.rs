//! The simulator's routes: `/api/sim/objects`, `/api/sim/truth`, `/api/sim/tracker`, `/api/sim/faults`,
//! `/api/sim/scene/reset`. They reach
//! the simulated world only through [`Simulator`] (implemented beside the simulator, in
//! `crate::simulator`), so that the API names no simulator type; on any other backend they
//! answer 404 `not_simulated`.

use super::wire::{FaultInjected, SceneReset, SimCleared, SimObject, SimTruth, TrackerReading};
use super::{ApiError, AppState, ErrorBody, ErrorCode};
use axum::extract::State;
use axum::Json;
use serde_json::Value;

/// Why the simulated world refused a request.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{0}")]
    InvalidFault(String),
    #[error("too many fault requests queued")]
    Busy,
}

impl From<SimError> for ApiError {
    fn from(e: SimError) -> Self {
        match e {
            SimError::InvalidFault(m) => ApiError::new(ErrorCode::InvalidFault, m),
            SimError::Busy => ApiError::new(ErrorCode::Busy, e.to_string()),
        }
    }
}

/// What the simulator's routes may ask of the simulated world. Answers are the wire's types.
pub trait Simulator: Send + Sync + std::fmt::Debug {
    /// The scene's objects as of the last frame.
    fn objects(&self) -> Vec<SimObject>;
    /// What no sensor can lie about. Locks the world for microseconds: call it off the async
    /// workers.
    fn truth(&self) -> SimTruth;
    /// A reading of the simulated EM tracker near the tip: (simulator time s, position in the
    /// robot frame m), noisy like a real one. Locks the world: call it off the async workers.
    fn tracker(&self) -> (f64, [f64; 3]);
    /// Queues a fault, given as its JSON; answers the fault as understood.
    fn inject(&self, fault: Value) -> Result<FaultInjected, SimError>;
    /// Queues the removal of every fault.
    fn clear_faults(&self) -> Result<(), SimError>;
    /// Queues putting the scene's objects back where they started.
    fn reset_scene(&self) -> Result<(), SimError>;
}

fn require_sim(app: &AppState) -> Result<std::sync::Arc<dyn Simulator>, ApiError> {
    app.sim.clone().ok_or_else(|| {
        ApiError::new(
            ErrorCode::NotSimulated,
            "this route exists only with the simulator backend",
        )
    })
}

#[utoipa::path(get, path = "/api/sim/objects", tag = "simulator", security(("bearer" = [])), responses((status = 200, description = "the scene's objects as of the last frame", body = Vec<SimObject>), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 404, description = "not the simulator backend", body = ErrorBody)))]
pub(super) async fn get_sim_objects(State(app): State<AppState>) -> Result<Json<Vec<SimObject>>, ApiError> {
    Ok(Json(require_sim(&app)?.objects()))
}

#[utoipa::path(get, path = "/api/sim/truth", tag = "simulator", security(("bearer" = [])), responses((status = 200, description = "what no sensor can lie about", body = SimTruth), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 404, description = "not the simulator backend", body = ErrorBody)))]
pub(super) async fn get_sim_truth(State(app): State<AppState>) -> Result<Json<SimTruth>, ApiError> {
    let sim = require_sim(&app)?;
    let truth = tokio::task::spawn_blocking(move || sim.truth())
        .await
        .map_err(ApiError::internal)?;
    Ok(Json(truth))
}

#[utoipa::path(get, path = "/api/sim/tracker", tag = "simulator", security(("bearer" = [])), responses((status = 200, description = "the simulated EM tracker near the tip (1.4 mm RMS), recorded as tracker/tip", body = TrackerReading), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 404, description = "not the simulator backend", body = ErrorBody)))]
pub(super) async fn get_sim_tracker(State(app): State<AppState>) -> Result<Json<TrackerReading>, ApiError> {
    let sim = require_sim(&app)?;
    let (_, position_m) = tokio::task::spawn_blocking(move || sim.tracker())
        .await
        .map_err(ApiError::internal)?;
    // On the control clock, as everything else in the recording.
    let time_s = super::tracker::record(&app, position_m);
    Ok(Json(TrackerReading { time_s, position_m }))
}

#[utoipa::path(post, path = "/api/sim/faults", tag = "simulator", security(("bearer" = [])), request_body(content = Value, description = "a fault: {\"kind\": \"valve_stuck\"|\"sensor_stuck\"|\"sensor_out_of_range\"|\"sensor_nan\"|\"leak\"|\"camera_freeze\", ...}"), responses((status = 200, description = "injected", body = FaultInjected), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 422, description = "not a valid fault", body = ErrorBody)))]
pub(super) async fn post_sim_faults(
    State(app): State<AppState>,
    body: Result<Json<Value>, axum::extract::rejection::JsonRejection>,
) -> Result<Json<FaultInjected>, ApiError> {
    let sim = require_sim(&app)?;
    let Json(fault) = body?;
    Ok(Json(sim.inject(fault)?))
}

#[utoipa::path(delete, path = "/api/sim/faults", tag = "simulator", security(("bearer" = [])), responses((status = 200, description = "cleared", body = SimCleared), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
pub(super) async fn delete_sim_faults(State(app): State<AppState>) -> Result<Json<SimCleared>, ApiError> {
    require_sim(&app)?.clear_faults()?;
    Ok(Json(SimCleared { cleared: true }))
}

#[utoipa::path(post, path = "/api/sim/scene/reset", tag = "simulator", security(("bearer" = [])), responses((status = 200, description = "the scene's objects are back where they started (the next frame shows them)", body = SceneReset), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 403, description = "a viewer's token", body = ErrorBody), (status = 404, description = "not the simulator backend", body = ErrorBody), (status = 429, description = "too many requests queued", body = ErrorBody)))]
pub(super) async fn post_sim_scene_reset(State(app): State<AppState>) -> Result<Json<SceneReset>, ApiError> {
    require_sim(&app)?.reset_scene()?;
    Ok(Json(SceneReset { reset: true }))
}
