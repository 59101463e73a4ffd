//! `GET /api/diagnostics`: the loop's, the camera's, the servo's and the clients' timing, the
//! recorder, the observer's curves and the DAQ link.

use super::{AppState, ErrorBody};
use axum::extract::State;
use axum::Json;
use serde_json::{json, Value};
use std::sync::atomic::Ordering;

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

#[utoipa::path(get, path = "/api/diagnostics", tag = "robot", security(("bearer" = [])), responses((status = 200, description = "loop, camera, servo and client timing", body = Value), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
pub(super) async fn get_diagnostics(State(app): State<AppState>) -> Json<Value> {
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
            "dropped_samples": app.shared.dropped_samples(),
        },
        // What a frame's capture stamp is, which the glass-to-valve latency starts from.
        "camera": {"fps": app.camera.fps(), "stamp": if app.sim.is_some() { "mid-exposure (the simulated camera)" } else { "the capture driver's (V4L2), else when the frame was read" }},
        "servo": servo_latency_json(&app.servo.latency(), &app.servo.glass_to_valve()),
        "clients": app.clients.load(Ordering::Relaxed),
        "recorder": app.recorder.as_ref().map(|r| r.diagnostics(app.shared.dropped_samples())),
        "video": video_latency_json(&app.video_latency_us.lock().unwrap_or_else(std::sync::PoisonError::into_inner)),
        "observer": observer_json(&app.shared.observer.load()),
        "observer_curves": serde_json::to_value(&app.curves).unwrap_or(Value::Null),
        "rig": app.link.as_ref().map(|l| {
            let s = l.status();
            json!({"connected": s.connected, "io_hz": s.io_hz, "round_trip_ms": {"p50": s.round_trip_ms_p50, "p99": s.round_trip_ms_p99}, "transactions": s.transactions, "errors": s.errors, "last_error": s.last_error})
        }),
    }))
}
