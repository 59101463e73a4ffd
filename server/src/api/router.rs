//! The console's routes: the REST API under `/api` (each method guarded by the token, the
//! role and the lease), the websocket, the viewer links and rerun's web viewer, and the page;
//! and the layers every request passes (compression, timeout, body caps, redacted tracing). A
//! route's guard checks the token before its body is read.

use super::diagnostics::get_diagnostics;
use super::handlers::{get_camera_jpg, get_features, post_estop, post_reset, put_gripper, put_setpoints};
use super::state::get_state;
use super::*;

/// The console's routes.
pub fn router(options: &ServeOptions, app: AppState) -> Router {
    let backend = options.backend;
    let app_for_ws = app.clone();
    // Each method's handler is guarded (token, role, lease); a method a route does not have is
    // a 405 before any of that, as the OpenAPI's "unsupported method" promises.
    // The token first, on the headers alone; only then is the body read (edges::read_body).
    let auth = || axum::middleware::from_fn_with_state(app.clone(), access::authorize);
    let protected = Router::new()
        .route("/state", get(get_state).route_layer(auth()))
        .route("/setpoints", put(put_setpoints).route_layer(auth()))
        .route("/diagnostics", get(get_diagnostics).route_layer(auth()))
        .route("/estop", post(post_estop).route_layer(auth()))
        .route("/reset", post(post_reset).route_layer(auth()))
        .route("/gripper", put(put_gripper).route_layer(auth()))
        .route("/camera.jpg", get(get_camera_jpg).route_layer(auth()))
        .route("/features", get(get_features).route_layer(auth()))
        .route(
            "/target",
            post(servo::post_target)
                .delete(servo::delete_target)
                .route_layer(auth()),
        )
        .route("/calibrate", post(servo::post_calibrate).route_layer(auth()))
        .route("/observer/identify", post(observer::post_identify).route_layer(auth()))
        .route("/openapi.json", get(openapi::get_openapi).route_layer(auth()))
        .route("/sim/objects", get(sim::get_sim_objects).route_layer(auth()))
        .route("/sim/truth", get(sim::get_sim_truth).route_layer(auth()))
        .route("/sim/tracker", get(sim::get_sim_tracker).route_layer(auth()))
        .route("/tracker", post(tracker::post_tracker).route_layer(auth()))
        .route("/goto", post(goto::post_goto).route_layer(auth()))
        .route("/jog", post(servo::post_jog).route_layer(auth()))
        .route(
            "/settings",
            get(settings::get_settings)
                .patch(settings::patch_settings)
                .route_layer(auth()),
        )
        .route("/settings/save", post(settings::save_settings).route_layer(auth()))
        .route("/recordings", get(recordings::list_recordings).route_layer(auth()))
        .route("/recordings/marker", post(recordings::post_marker).route_layer(auth()))
        .route("/recordings/{name}", get(recordings::get_recording).route_layer(auth()))
        .route(
            "/recordings/{name}/link",
            post(recordings::link_recording).route_layer(auth()),
        )
        .route("/poses", get(poses::list_poses).route_layer(auth()))
        .route(
            "/poses/{name}",
            get(poses::get_pose)
                .put(poses::put_pose)
                .delete(poses::delete_pose)
                .route_layer(auth()),
        )
        .route("/poses/{name}/apply", post(poses::apply_pose).route_layer(auth()))
        .route(
            "/sim/faults",
            post(sim::post_sim_faults)
                .delete(sim::delete_sim_faults)
                .route_layer(auth()),
        )
        .route("/sim/scene/reset", post(sim::post_sim_scene_reset).route_layer(auth()))
        .route("/session", get(login::get_session).route_layer(auth()))
        .route("/logout", post(login::post_logout).route_layer(auth()))
        .route(
            "/control",
            get(control::get_control)
                .post(control::post_control)
                .delete(control::delete_control)
                .route_layer(auth()),
        )
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed);
    let api = Router::new()
        .route(
            "/health",
            get(move || async move {
                Json(super::wire::Health {
                    status: "ok",
                    backend,
                    version: env!("CARGO_PKG_VERSION"),
                })
            }),
        )
        // The login exchange needs no token (it is how the page gets its session); its body is
        // read as the guarded routes' are, in time and capped.
        .route(
            "/login",
            post(login::post_login).route_layer(axum::middleware::from_fn_with_state(app.clone(), login::body_in_time)),
        )
        .merge(protected)
        .with_state(app);
    let ws = Router::new()
        .route("/ws", get(ws::upgrade))
        .route("/files/{ticket}/{name}", get(recordings::get_linked))
        .route("/viewer", get(recordings::get_viewer))
        .route("/viewer/", get(recordings::get_viewer))
        .route("/viewer/{*file}", get(recordings::get_viewer))
        .with_state(app_for_ws);
    let router = Router::new().nest("/api", api).merge(ws);
    let router = match &options.web_dir {
        Some(dir) => router.fallback_service(ServeDir::new(dir)),
        None => router.fallback(web::embedded),
    };
    router
        // Not the viewer's wasm or the recordings: big, and compressed already or costly to.
        .layer(tower_http::compression::CompressionLayer::new().compress_when({
            use tower_http::compression::predicate::{NotForContentType, Predicate};
            tower_http::compression::DefaultPredicate::new()
                .and(NotForContentType::const_new("application/wasm"))
                .and(NotForContentType::const_new("application/octet-stream"))
        }))
        .layer(tower_http::timeout::TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            REQUEST_TIMEOUT,
        ))
        .layer(axum::middleware::from_fn_with_state(
            options.edges.max_body_bytes,
            edges::refuse_declared_too_large,
        ))
        .layer(axum::extract::DefaultBodyLimit::max(options.edges.max_body_bytes))
        .layer(axum::middleware::from_fn(edges::security_headers))
        .layer(tower_http::trace::TraceLayer::new_for_http().make_span_with(edges::redacted_span))
}
