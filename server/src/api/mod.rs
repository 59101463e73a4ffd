//! The HTTP side of the console: routes, auth, static files and graceful shutdown.
//!
//! Every route of the contract (README "API in brief"; `GET /api/openapi.json` describes them
//! all, generated from these handlers). Every route but health needs
//! `Authorization: Bearer TOKEN`; every client mistake is a 4xx with
//! `{"error": {"code", "message"}}`. The simulator's routes answer 404 `not_simulated` on any
//! other backend.

pub mod access;
pub mod connections;
pub mod control;
pub mod edges;
mod error;
pub use error::{ApiError, ErrorBody, ErrorCode, ErrorDetail};
pub mod goto;
pub mod login;
pub mod recordings;
mod router;
pub use router::router;
pub mod openapi;
pub mod payload;
pub mod poses;
mod serve;
pub mod servo;
pub mod settings;
pub use serve::{serve, shutdown_signal};
pub mod sim;
pub mod tracker;
pub mod watch;
pub mod web;
pub mod ws;

use crate::control::{fault_list, ControlState, Mode, ResetOutcome, Setpoints, Shared};
use crate::events::Level;
use crate::record::RecorderInputs;
use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use serde::Deserialize;
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use tower_http::services::ServeDir;

/// What `serve` needs to start.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub addr: SocketAddr,
    /// Where the operator token was written, when `serve` generated it.
    pub token_file: Option<PathBuf>,
    /// Serve the page from this directory instead of the embedded copy.
    pub web_dir: Option<PathBuf>,
    pub backend: &'static str,
    /// The server's edges: body and message caps, viewers, origins, timeouts.
    pub edges: edges::Edges,
}

/// Everything the handlers share.
#[derive(Debug, Clone)]
pub struct AppState {
    pub shared: Arc<Shared>,
    pub recorder: Option<RecorderInputs>,
    /// The operator's and the viewer's tokens.
    pub tokens: access::Tokens,
    /// Who holds control.
    pub lease: Arc<access::Lease>,
    /// The page's login codes and sessions.
    pub sessions: Arc<access::session::Sessions>,
    /// The caps a websocket checks (origins, message size, viewers).
    pub edges: edges::Edges,
    pub backend: &'static str,
    pub camera: Arc<crate::camera::CameraShared>,
    /// The simulated world, with the sim backend: its routes exist only then.
    pub sim: Option<Arc<dyn sim::Simulator>>,
    /// The DAQ link, with the Modbus backend.
    pub link: Option<softarm_modbus::LinkMonitor>,
    /// Where the observer's curves came from at start.
    pub curves: crate::control::identify::CurvesOrigin,
    pub servo: Arc<crate::servo::service::ServoShared>,
    /// The loop's state and reset answers, to await (`serve` runs its pump).
    pub loop_watch: watch::LoopWatch,
    /// Connected websocket viewers.
    pub clients: Arc<std::sync::atomic::AtomicUsize>,
    /// Events for the viewers, as finished JSON text.
    pub events: crate::events::Events,
    /// Per frame and viewer: capture to sent, microseconds.
    pub video_latency_us: Arc<std::sync::Mutex<crate::control::stats::Histogram>>,
    /// The live settings (`[servo]` and `[console]`).
    pub settings: Arc<settings::Settings>,
    /// The recordings directory and its viewer links.
    pub recordings: Arc<recordings::Recordings>,
    /// The payload limit and the declared load.
    pub payload: Arc<payload::Payload>,
    /// The paper's model: the pressure limits, and the IK of `POST /api/goto`.
    pub model: Arc<softarm_hardware::model::RobotModel>,
    /// The named poses, kept in `server.data_dir`.
    pub poses: Arc<poses::Poses>,
    /// The costly routes' rate limits, per token and per connection.
    pub rate: Arc<access::rate::RateLimits>,
}

impl AppState {
    /// Tells every viewer, the recording and the log ([`crate::events::Events`]).
    pub fn event(&self, level: crate::events::Level, message: impl Into<String>) {
        self.events.send(level, message);
    }
}

async fn method_not_allowed(method: axum::http::Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(ErrorCode::MethodNotAllowed, format!("{} has no {method}", uri.path()))
}

async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::new(ErrorCode::NotFound, format!("no route {}", uri.path()))
}

/// The contract's state object.
pub fn state_json(s: &ControlState, app: &AppState) -> Value {
    json!({
        "time_s": s.time_s,
        "mode": s.mode,
        "pressure_pa": {"backbone": s.pressure_pa[0], "spam": [s.pressure_pa[1], s.pressure_pa[2], s.pressure_pa[3]]},
        "setpoint_pa": {"backbone": s.setpoint_pa[0], "spam": [s.setpoint_pa[1], s.setpoint_pa[2], s.setpoint_pa[3]]},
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
async fn get_state(State(app): State<AppState>) -> Result<Json<Value>, ApiError> {
    Ok(Json(state_json(&current(&app)?, &app)))
}

/// Manual setpoints, Pa (gauge). Either or both.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct SetpointsBody {
    backbone_pa: Option<f64>,
    spam_pa: Option<[f64; 3]>,
}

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

/// Checks manual setpoints against the configured limits.
pub fn check_limit_setpoints(
    app: &AppState,
    backbone_pa: Option<f64>,
    spam_pa: Option<[f64; 3]>,
) -> Result<(), ApiError> {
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

#[utoipa::path(put, path = "/api/setpoints", tag = "robot", security(("bearer" = [])), request_body = SetpointsBody, responses((status = 200, description = "the setpoints now in force", body = Value), (status = 400, description = "bad JSON", body = ErrorBody), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 422, description = "out of range or an unknown field", body = ErrorBody)))]
async fn put_setpoints(
    State(app): State<AppState>,
    body: Result<Json<SetpointsBody>, JsonRejection>,
) -> Result<Json<Value>, ApiError> {
    let Json(body) = body?;
    check_limit_setpoints(&app, body.backbone_pa, body.spam_pa)?;
    let sp = apply_setpoints(&app, body.backbone_pa, body.spam_pa);
    Ok(Json(json!({"backbone_pa": sp.backbone_pa, "spam_pa": sp.spam_pa})))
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
    app.shared.vacuum.store(vacuum);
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

/// Waits (briefly) for the loop to show a state that satisfies `done`.
/// How long a handler waits for the loop to show what it asked for (100 cycles at 500 Hz).
const LOOP_ANSWER: Duration = Duration::from_millis(200);

/// The first state of the loop for which `done` holds, if the loop shows one soon.
pub(crate) async fn wait_for(app: &AppState, done: impl Fn(&ControlState) -> bool) -> Option<ControlState> {
    app.loop_watch.state_where(LOOP_ANSWER, done).await
}

#[utoipa::path(post, path = "/api/estop", tag = "safety", security(("bearer" = [])), responses((status = 200, description = "latched: every chamber vented", body = Value), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
async fn post_estop(State(app): State<AppState>) -> Result<Json<Value>, ApiError> {
    estop(&app);
    let s = wait_for(&app, |s| s.mode == Mode::Estop).await;
    Ok(Json(json!({"mode": s.map_or(Mode::Estop, |s| s.mode)})))
}

#[utoipa::path(post, path = "/api/reset", tag = "safety", security(("bearer" = [])), responses((status = 200, description = "latches released", body = Value), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 409, description = "a fault persists", body = ErrorBody)))]
async fn post_reset(State(app): State<AppState>) -> Result<Json<Value>, ApiError> {
    let id = app.shared.reset_request.fetch_add(1, Ordering::AcqRel) + 1;
    match app.loop_watch.reset_answer(id, 5 * LOOP_ANSWER).await {
        Some(ResetOutcome::Done) => {
            // Manual control resumes from the pressures the arm has now.
            app.event(Level::Info, "reset: latches released");
            let s = wait_for(&app, |s| s.mode != Mode::Estop && s.mode != Mode::Fault).await;
            Ok(Json(json!({"mode": s.map_or(Mode::Manual, |s| s.mode)})))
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
struct GripperBody {
    vacuum: bool,
    /// What the gripped load weighs, kg, when known: the console warns when it exceeds the
    /// payload limit. Forgotten when the vacuum goes off.
    #[schema(minimum = 0.0, maximum = 10.0)]
    load_kg: Option<f64>,
}

#[utoipa::path(put, path = "/api/gripper", tag = "robot", security(("bearer" = [])), request_body = GripperBody, responses((status = 200, description = "the vacuum command", body = Value), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 422, description = "not a boolean, or a load out of range", body = ErrorBody)))]
async fn put_gripper(
    State(app): State<AppState>,
    body: Result<Json<GripperBody>, JsonRejection>,
) -> Result<Json<Value>, ApiError> {
    let Json(body) = body?;
    set_gripper(&app, body.vacuum, body.load_kg)?;
    Ok(Json(json!({"vacuum": body.vacuum, "load_kg": body.load_kg})))
}

#[utoipa::path(get, path = "/api/camera.jpg", tag = "camera", security(("bearer" = [])), responses((status = 200, description = "the newest frame", content_type = "image/jpeg"), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 503, description = "no frame yet", body = ErrorBody), (status = 429, description = "rate_limited: this route is limited per token and per connection (Retry-After says when to try again)", body = ErrorBody)))]
async fn get_camera_jpg(State(app): State<AppState>) -> Result<Response, ApiError> {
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

#[utoipa::path(get, path = "/api/features", tag = "camera", security(("bearer" = [])), responses((status = 200, description = "salient features: [{u, v, size_px, label}]", body = Value), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 429, description = "rate_limited: this route is limited per token and per connection (Retry-After says when to try again)", body = ErrorBody)))]
async fn get_features(State(app): State<AppState>) -> Result<Json<Value>, ApiError> {
    let frame = app
        .camera
        .latest_rgb()
        .ok_or_else(|| ApiError::new(ErrorCode::NoFrame, "the camera has not delivered a frame yet"))?;
    // OpenCV work off the async threads.
    let features = tokio::task::spawn_blocking(move || crate::vision::features::detect(&frame, 30))
        .await
        .map_err(ApiError::internal)?
        .map_err(|e| ApiError::new(ErrorCode::VisionFailed, e.to_string()))?;
    Ok(Json(serde_json::to_value(features).unwrap_or(Value::Null)))
}

fn video_latency_json(h: &crate::control::stats::Histogram) -> Value {
    let ms = |q: f64| {
        if h.count() == 0 {
            Value::Null
        } else {
            json!(h.quantile(q) * 1e-3)
        }
    };
    json!({"latency_ms": {"p50": ms(0.5), "p99": ms(0.99), "max": ms(1.0)}, "frames_sent": h.count()})
}

/// Each of the servo's latencies as `{p50, p99, max}` in milliseconds (nulls before a frame).
fn servo_latency_json(
    frame_to_setpoint: &crate::control::stats::Histogram,
    glass_to_valve: &crate::control::stats::Histogram,
) -> Value {
    let ms = |h: &crate::control::stats::Histogram| {
        if h.count() == 0 {
            json!({"p50": null, "p99": null, "max": null})
        } else {
            json!({"p50": h.quantile(0.5) * 1e-3, "p99": h.quantile(0.99) * 1e-3, "max": h.max() * 1e-3})
        }
    };
    json!({"latency_ms": ms(frame_to_setpoint), "glass_to_valve_ms": ms(glass_to_valve), "frames": frame_to_setpoint.count()})
}

/// The pneumatic observer's model of each chamber: its fill and vent curves as `[pressure Pa,
/// rate at full opening Pa/s]` over the bins it has learned, and its residual now.
fn observer_json(models: &[crate::control::observer::ChamberModel; 4]) -> Value {
    let curve = |centres: &[f64], rates: &[Option<f64>]| -> Vec<[f64; 2]> {
        centres
            .iter()
            .zip(rates)
            .filter_map(|(p, r)| r.map(|r| [*p, r]))
            .collect()
    };
    let mut out = serde_json::Map::new();
    for (c, m) in softarm_hardware::rig::Chamber::ALL.iter().zip(models) {
        out.insert(
            c.name().to_string(),
            json!({
                "fill": curve(&m.centre_pa, &m.fill),
                "vent": curve(&m.centre_pa, &m.vent),
                "residual_pa": m.residual_pa,
                "tolerance_pa": m.tolerance_pa,
                "ratio": m.ratio,
                "judged": m.judged,
            }),
        );
    }
    Value::Object(out)
}

/// A pixel of the full frame: u right, v down.
#[utoipa::path(get, path = "/api/diagnostics", tag = "robot", security(("bearer" = [])), responses((status = 200, description = "loop, camera, servo and client timing", body = Value), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
async fn get_diagnostics(State(app): State<AppState>) -> Json<Value> {
    let st = app.shared.stats.load();
    let span = st.last_s - st.started_s;
    let rate = if span > 0.0 && st.cycles > 1 {
        (st.cycles - 1) as f64 / span
    } else {
        0.0
    };
    Json(json!({
        "loop": {
            "rate_hz": rate,
            "lateness_us": st.lateness_us.summary(),
            "compute_us": st.compute_us.summary(),
            "overruns": st.overruns,
            "cycles": st.cycles,
            "dropped_samples": app.shared.dropped_samples.load(Ordering::Relaxed),
        },
        // What a frame's capture stamp is, which the glass-to-valve latency starts from.
        "camera": {"fps": app.camera.fps(), "stamp": if app.sim.is_some() { "mid-exposure (the simulated camera)" } else { "the capture driver's (V4L2), else when the frame was read" }},
        "servo": servo_latency_json(&app.servo.latency(), &app.servo.glass_to_valve()),
        "clients": app.clients.load(Ordering::Relaxed),
        "recorder": app.recorder.as_ref().map(|r| r.diagnostics(app.shared.dropped_samples.load(Ordering::Relaxed))),
        "video": video_latency_json(&app.video_latency_us.lock().unwrap_or_else(std::sync::PoisonError::into_inner)),
        "observer": observer_json(&app.shared.observer.load()),
        "observer_curves": serde_json::to_value(&app.curves).unwrap_or(Value::Null),
        "rig": app.link.as_ref().map(|l| {
            let s = l.status();
            json!({"connected": s.connected, "io_hz": s.io_hz, "round_trip_ms": {"p50": s.round_trip_ms_p50, "p99": s.round_trip_ms_p99}, "transactions": s.transactions, "errors": s.errors, "last_error": s.last_error})
        }),
    }))
}

/// Longer than the longest legitimate request (calibration, a target's `wait_s`).
const REQUEST_TIMEOUT: Duration = Duration::from_secs(200);
