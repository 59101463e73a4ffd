//! `GET /api/openapi.json`: the OpenAPI 3 description, generated from the handlers' annotations.

use super::control::TakeBody;
use super::goto::GotoBody;
use super::handlers::{GripperBody, SetpointsBody};
use super::login::{CodeLogin, LoginBody, TokenLogin};
use super::poses::SavePoseBody;
use super::recordings::MarkerBody;
use super::servo::{CalibrateBody, JogBody, TargetBody};
use super::tracker::TrackerBody;
use super::AppState;
use super::{ErrorBody, ErrorDetail};
use axum::extract::State;
use axum::Json;
use serde_json::{json, Value};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

#[derive(OpenApi)]
#[openapi(
    info(title = "softarm console API", description = "The operator console of the sPAM soft continuum robot. SI units: metres, pascals (gauge), seconds, radians. Every route but /api/health and /api/login needs `Authorization: Bearer TOKEN` (the page uses the session cookie POST /api/login sets instead); the websocket /ws takes `?token=` or the cookie. A viewer token only reads (403 on commands); while a client holds the control lease (POST /api/control), others' commands get 409 control_held."),
    paths(
        super::state::get_state,
        super::handlers::put_setpoints,
        super::servo::post_target,
        super::servo::delete_target,
        super::servo::post_calibrate,
        super::observer::post_identify,
        super::handlers::put_gripper,
        super::handlers::post_estop,
        super::handlers::post_reset,
        super::handlers::get_camera_jpg,
        super::handlers::get_features,
        super::diagnostics::get_diagnostics,
        super::sim::get_sim_objects,
        super::sim::get_sim_truth,
        super::sim::get_sim_tracker,
        super::tracker::post_tracker,
        super::goto::post_goto,
        super::servo::post_jog,
        super::settings::get_settings,
        super::settings::patch_settings,
        super::settings::save_settings,
        super::recordings::list_recordings,
        super::recordings::get_recording,
        super::recordings::link_recording,
        super::recordings::post_marker,
        super::poses::list_poses,
        super::poses::get_pose,
        super::poses::put_pose,
        super::poses::delete_pose,
        super::poses::apply_pose,
        super::sim::post_sim_faults,
        super::sim::delete_sim_faults,
        super::sim::post_sim_scene_reset,
        super::control::get_control,
        super::control::post_control,
        super::control::delete_control,
        super::login::post_login,
        super::login::get_session,
        super::login::post_logout,
        health,
    ),
    components(schemas(SetpointsBody, TargetBody, JogBody, MarkerBody, GripperBody, TrackerBody, GotoBody, SavePoseBody, CalibrateBody, TakeBody, LoginBody, CodeLogin, TokenLogin, ErrorBody, ErrorDetail, super::wire::State, super::wire::LeaseHolder, super::wire::Diagnostics)),
    modifiers(&BearerAuth)
)]
#[derive(Debug)]
pub struct ApiDoc;

#[derive(Debug)]
struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

/// Liveness, without a token.
#[utoipa::path(get, path = "/api/health", tag = "robot", responses((status = 200, description = "the console is up", body = super::wire::Health)))]
#[allow(dead_code)]
fn health() {}

/// The robot's limits, as the routes check them: the schema states them as maxima.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub backbone_pa: f64,
    pub spam_pa: f64,
    /// The highest sPAM pressure a calibration may be centred on (room for its steps).
    pub calibrate_around_pa: f64,
    pub width_px: u32,
    pub height_px: u32,
}

pub async fn get_openapi(State(app): State<AppState>) -> Json<Value> {
    let limits = Limits {
        backbone_pa: app.model.max_backbone_pa(),
        spam_pa: app.model.max_spam_pa(),
        calibrate_around_pa: app.model.max_spam_pa() - app.settings.servo().calibration_step_pa,
        width_px: app.camera.width,
        height_px: app.camera.height,
    };
    Json(document(&limits))
}

/// The OpenAPI document: the handlers' annotations, with what every route shares (its error
/// statuses) and the robot's limits filled in, so that what the schema allows the routes accept.
pub fn document(limits: &Limits) -> Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).unwrap_or(Value::Null);
    if let Some(paths) = doc.get_mut("paths").and_then(Value::as_object_mut) {
        for (path, item) in paths.iter_mut() {
            let Some(item) = item.as_object_mut() else { continue };
            for (method, op) in item.iter_mut() {
                if let Some(op) = op.as_object_mut() {
                    standard_responses(path, method, op);
                }
            }
        }
    }
    let number = |min: f64, max: f64| json!({"type": "number", "minimum": min, "maximum": max});
    let pressures =
        |max: f64| json!({"type": ["array", "null"], "items": number(0.0, max), "minItems": 3, "maxItems": 3});
    let schemas = "/components/schemas";
    set(
        &mut doc,
        &format!("{schemas}/SetpointsBody/properties/backbone_pa"),
        json!({"type": ["number", "null"], "minimum": 0.0, "maximum": limits.backbone_pa}),
    );
    set(
        &mut doc,
        &format!("{schemas}/SetpointsBody/properties/spam_pa"),
        pressures(limits.spam_pa),
    );
    set(
        &mut doc,
        &format!("{schemas}/CalibrateBody/properties/around_pa"),
        pressures(limits.calibrate_around_pa),
    );
    set(
        &mut doc,
        &format!("{schemas}/CalibrateBody/properties/around"),
        json!({"type": ["string", "null"], "enum": ["current", null]}),
    );
    // One or the other, not both.
    if let Some(body) = doc
        .pointer_mut(&format!("{schemas}/CalibrateBody"))
        .and_then(Value::as_object_mut)
    {
        body.insert("not".into(), json!({"properties": {"around_pa": {"type": "array"}, "around": {"type": "string"}}, "required": ["around_pa", "around"]}));
    }
    set(
        &mut doc,
        &format!("{schemas}/GripperBody/properties/load_kg"),
        json!({"type": ["number", "null"], "minimum": 0.0, "maximum": super::payload::MAX_DECLARED_KG}),
    );
    let reach = super::tracker::MAX_REACH_M;
    set(
        &mut doc,
        &format!("{schemas}/TrackerBody/properties/position_m"),
        json!({"type": "array", "items": number(-reach, reach), "minItems": 3, "maxItems": 3}),
    );
    // One of a tip and a bend.
    let tip = super::goto::MAX_TIP_M;
    set(
        &mut doc,
        &format!("{schemas}/GotoBody"),
        json!({
            "type": "object",
            "oneOf": [
                {"properties": {"tip_m": {"type": "array", "items": number(-tip, tip), "minItems": 3, "maxItems": 3}}, "required": ["tip_m"], "additionalProperties": false},
                {"properties": {"bend_rad": {"type": "array", "prefixItems": [number(0.0, std::f64::consts::PI), number(-10.0, 10.0)], "items": false, "minItems": 2, "maxItems": 2}}, "required": ["bend_rad"], "additionalProperties": false},
            ],
        }),
    );
    // A pixel of the frame: 0 <= u < width, 0 <= v < height.
    set(
        &mut doc,
        &format!("{schemas}/TargetBody/properties/u"),
        json!({"type": "number", "minimum": 0.0, "exclusiveMaximum": f64::from(limits.width_px)}),
    );
    set(
        &mut doc,
        &format!("{schemas}/TargetBody/properties/v"),
        json!({"type": "number", "minimum": 0.0, "exclusiveMaximum": f64::from(limits.height_px)}),
    );
    // Printable, and not blank once trimmed.
    // A jog: each component of the direction in [-1, 1], held for at most MAX_FOR_S.
    set(
        &mut doc,
        &format!("{schemas}/JogBody/properties/direction"),
        json!({"type": "array", "items": number(-1.0, 1.0), "minItems": 2, "maxItems": 2}),
    );
    set(
        &mut doc,
        &format!("{schemas}/JogBody/properties/for_s"),
        json!({"type": ["number", "null"], "exclusiveMinimum": 0.0, "maximum": crate::servo::jog::MAX_FOR_S}),
    );
    // A note: printable, not blank, at most MAX_NOTE_CHARS.
    set(
        &mut doc,
        &format!("{schemas}/MarkerBody/properties/text"),
        json!({"type": "string", "minLength": 1, "maxLength": super::recordings::MAX_NOTE_CHARS, "pattern": "^[^\\x00-\\x1f\\x7f-\\x9f]*[^\\s\\x00-\\x1f\\x7f-\\x9f][^\\x00-\\x1f\\x7f-\\x9f]*$"}),
    );
    // A settings patch: the live tables (their keys' own rules are the config's, answered 422 by name).
    set(
        &mut doc,
        "/paths/~1api~1settings/patch/requestBody/content/application~1json/schema",
        json!({"type": "object", "properties": {"servo": {"type": "object"}, "console": {"type": "object", "properties": {"jog_px_s": {"type": "number", "exclusiveMinimum": 0.0, "maximum": super::settings::MAX_JOG_PX_S}}, "additionalProperties": false}}, "additionalProperties": false}),
    );
    set(
        &mut doc,
        &format!("{schemas}/TakeBody/properties/client"),
        json!({"type": "string", "minLength": 1, "maxLength": 64, "pattern": "^[^\\x00-\\x1f\\x7f-\\x9f]*[^\\s\\x00-\\x1f\\x7f-\\x9f][^\\x00-\\x1f\\x7f-\\x9f]*$"}),
    );
    if let Some(params) = doc
        .pointer_mut("/paths/~1api~1target/post/parameters")
        .and_then(Value::as_array_mut)
    {
        for p in params.iter_mut().filter(|p| p["name"] == "wait_s") {
            p["schema"] = json!({"type": ["number", "null"], "minimum": 0.0, "maximum": super::servo::MAX_WAIT_S});
        }
    }
    set(
        &mut doc,
        "/paths/~1api~1sim~1faults/post/requestBody/content/application~1json/schema",
        fault_schema(),
    );
    // A pose's name: what `check_name` accepts.
    for path in ["/api/poses/{name}", "/api/poses/{name}/apply"] {
        let Some(item) = doc
            .pointer_mut(&format!("/paths/{}", path.replace('/', "~1")))
            .and_then(Value::as_object_mut)
        else {
            continue;
        };
        for op in item.values_mut() {
            for p in op
                .get_mut("parameters")
                .and_then(Value::as_array_mut)
                .into_iter()
                .flatten()
                .filter(|p| p["name"] == "name")
            {
                p["schema"] = json!({"type": "string", "pattern": "^[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}$"});
            }
        }
    }
    recording_links(&mut doc);
    doc
}

/// Links from the list of recordings to the routes that take a listed name (the first file's),
/// so that a client, and schemathesis's stateful phase, can follow a name the console gave.
fn recording_links(doc: &mut Value) {
    let id = |doc: &Value, route: &str, method: &str| {
        doc.pointer(&format!("/paths/{}/{method}/operationId", route.replace('/', "~1")))
            .cloned()
    };
    let (Some(get), Some(link)) = (
        id(doc, "/api/recordings/{name}", "get"),
        id(doc, "/api/recordings/{name}/link", "post"),
    ) else {
        return;
    };
    let name = json!({"name": "$response.body#/0/name"});
    if let Some(ok) = doc
        .pointer_mut("/paths/~1api~1recordings/get/responses/200")
        .and_then(Value::as_object_mut)
    {
        ok.insert(
            "links".into(),
            json!({
                "GetRecording": {"operationId": get, "parameters": name, "description": "the first recording listed, its bytes"},
                "LinkRecording": {"operationId": link, "parameters": name, "description": "a viewer link to the first recording listed"},
            }),
        );
    }
}

/// Replaces the value at a JSON pointer, when it is there.
fn set(doc: &mut Value, pointer: &str, value: Value) {
    if let Some(slot) = doc.pointer_mut(pointer) {
        *slot = value;
    }
}

/// The statuses every route of a kind can answer, added where its annotation leaves them out.
fn standard_responses(path: &str, method: &str, op: &mut serde_json::Map<String, Value>) {
    let protected = op.contains_key("security");
    let has_body = op.contains_key("requestBody");
    // E-stop is never refused; a read never meets the lease.
    let command = protected && method != "get" && path != "/api/estop";
    let leased = command
        && axum::http::Method::from_bytes(method.to_ascii_uppercase().as_bytes())
            .is_ok_and(|m| super::access::access(&m, path) == super::access::Access::Command);
    let mut add = |status: &str, description: &str| {
        let responses = op.entry("responses").or_insert_with(|| json!({}));
        if let Some(r) = responses.as_object_mut() {
            r.entry(status.to_string()).or_insert_with(|| json!({"description": description, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}}));
        }
    };
    if protected {
        add("401", "no or a wrong token");
    }
    if command {
        add("403", "a viewer token: it may only read and watch");
    }
    if leased {
        add(
            "409",
            "control_held (another client holds the control lease), halted, or identifying (the observer's identification run has the chambers)",
        );
    }
    if has_body {
        add("400", "bad JSON");
        add(
            "408",
            "body_timeout: the body did not arrive within server.body_read_timeout_s",
        );
        add("413", "the body is over server.max_body_bytes");
        add("415", "the body is not application/json");
        add("422", "a field out of range, missing, unknown or of the wrong type");
    }
}

/// The fault a simulator can inject (the simulator's `Fault`, as `POST /api/sim/faults` takes it), as a schema.
fn fault_schema() -> Value {
    let chambers = json!({"type": "string", "enum": ["backbone", "spam1", "spam2", "spam3"]});
    let kind = |name: &str, props: Value, required: &[&str]| {
        let mut properties = props.as_object().cloned().unwrap_or_default();
        properties.insert("kind".into(), json!({"type": "string", "enum": [name]}));
        let mut req: Vec<&str> = vec!["kind"];
        req.extend_from_slice(required);
        json!({"type": "object", "properties": properties, "required": req, "additionalProperties": false})
    };
    json!({"oneOf": [
        kind("valve_stuck", json!({"chamber": chambers, "valve": {"type": "string", "enum": ["inlet", "exhaust"]}, "opening": {"type": "number", "minimum": 0.0, "maximum": 1.0}}), &["chamber", "valve", "opening"]),
        kind("sensor_stuck", json!({"chamber": chambers}), &["chamber"]),
        kind("sensor_offset", json!({"chamber": chambers, "offset_pa": {"type": "number", "minimum": -1e6, "maximum": 1e6}}), &["chamber", "offset_pa"]),
        kind("sensor_drift", json!({"chamber": chambers, "rate_pa_per_s": {"type": "number", "minimum": -1e5, "maximum": 1e5}}), &["chamber", "rate_pa_per_s"]),
        kind("sensor_out_of_range", json!({"chamber": chambers, "high": {"type": "boolean"}}), &["chamber", "high"]),
        kind("sensor_nan", json!({"chamber": chambers}), &["chamber"]),
        kind("leak", json!({"chamber": chambers, "fraction": {"type": "number", "exclusiveMinimum": 0.0, "maximum": 10.0}}), &["chamber", "fraction"]),
        kind("camera_freeze", json!({}), &[]),
        kind("camera_dropout", json!({}), &[]),
        kind("supply_fail", json!({}), &[]),
    ]})
}
