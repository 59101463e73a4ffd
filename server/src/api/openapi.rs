//! `GET /api/openapi.json`: the OpenAPI 3 description, generated from the handlers' annotations.

use super::control::TakeBody;
use super::servo::{CalibrateBody, TargetBody};
use super::{ErrorBody, ErrorDetail, GripperBody, SetpointsBody};
use axum::Json;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

#[derive(OpenApi)]
#[openapi(
    info(title = "softarm console API", description = "The operator console of the sPAM soft continuum robot. SI units: metres, pascals (gauge), seconds, radians. Every route but /api/health needs `Authorization: Bearer TOKEN`; the websocket /ws takes `?token=`. A viewer token only reads (403 on commands); while a client holds the control lease (POST /api/control), others' commands get 409 control_held."),
    paths(
        super::get_state,
        super::put_setpoints,
        super::servo::post_target,
        super::servo::delete_target,
        super::servo::post_calibrate,
        super::put_gripper,
        super::post_estop,
        super::post_reset,
        super::get_camera_jpg,
        super::get_features,
        super::get_diagnostics,
        super::sim::get_sim_objects,
        super::sim::get_sim_truth,
        super::sim::post_sim_faults,
        super::sim::delete_sim_faults,
        super::control::get_control,
        super::control::post_control,
        super::control::delete_control,
        health,
    ),
    components(schemas(SetpointsBody, TargetBody, GripperBody, CalibrateBody, TakeBody, ErrorBody, ErrorDetail)),
    modifiers(&BearerAuth)
)]
#[derive(Debug)]
pub struct ApiDoc;

#[derive(Debug)]
struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme("bearer", SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()));
    }
}

/// Liveness, without a token: `{"status": "ok", "backend", "version"}`.
#[utoipa::path(get, path = "/api/health", tag = "robot", responses((status = 200, description = "the console is up", body = serde_json::Value)))]
#[allow(dead_code)]
fn health() {}

pub async fn get_openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}
