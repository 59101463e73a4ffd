//! `GET /api/diagnostics`: the loop's, the camera's, the servo's and the clients' timing, the
//! recorder, the observer's curves and the DAQ link.

use super::wire::{self, Quantiles};
use super::{AppState, ErrorBody};
use crate::control::stats::Histogram;
use crate::record::RecorderInputs;
use axum::extract::State;
use axum::Json;
use std::sync::atomic::Ordering;

/// A histogram of microseconds as `{p50, p99, max}` in milliseconds (nulls before a sample),
/// its max as `max` says.
fn quantiles_ms(h: &Histogram, max: impl Fn(&Histogram) -> f64) -> Quantiles {
    let ms = |us: f64| (h.count() > 0).then_some(us * 1e-3);
    Quantiles {
        p50: ms(h.quantile(0.5)),
        p99: ms(h.quantile(0.99)),
        max: ms(max(h)),
    }
}

/// The pneumatic observer's model of each chamber: its fill and vent curves as `[pressure Pa,
/// rate at full opening Pa/s]` over the bins it has learned, and its residual now.
fn observer(
    models: &[crate::control::observer::ChamberModel; 4],
) -> std::collections::BTreeMap<String, wire::ChamberObserver> {
    let curve = |centres: &[f64], rates: &[Option<f64>]| -> Vec<[f64; 2]> {
        centres
            .iter()
            .zip(rates)
            .filter_map(|(p, r)| r.map(|r| [*p, r]))
            .collect()
    };
    softarm_hardware::rig::Chamber::ALL
        .iter()
        .zip(models)
        .map(|(c, m)| {
            (
                c.name().to_string(),
                wire::ChamberObserver {
                    fill: curve(&m.centre_pa, &m.fill),
                    vent: curve(&m.centre_pa, &m.vent),
                    residual_pa: m.residual_pa,
                    tolerance_pa: m.tolerance_pa,
                    ratio: m.ratio,
                    judged: m.judged,
                    stuck_rule: m.stuck_rule.name().to_string(),
                    stuck_after_repeats: m.stuck_rule.repeats(),
                },
            )
        })
        .collect()
}

/// The recorder's account, with the samples the loop's full queue dropped.
fn recorder(r: &RecorderInputs, loop_dropped: u64) -> wire::RecorderStatus {
    let flushes = r.flush_times().durations_us;
    wire::RecorderStatus {
        samples: r.samples.load(Ordering::Relaxed),
        dropped: loop_dropped + r.dropped.load(Ordering::Relaxed),
        bytes: std::fs::metadata(&r.path).map_or(0, |m| m.len()),
        path: r.path.display().to_string(),
        stopped: r.stopped().map(|(why, _)| why),
        flushes: flushes.count(),
        flush_us: flushes.summary(),
    }
}

#[utoipa::path(get, path = "/api/diagnostics", tag = "robot", security(("bearer" = [])), responses((status = 200, description = "loop, camera, servo and client timing", body = wire::Diagnostics), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
pub(super) async fn get_diagnostics(State(app): State<AppState>) -> Json<wire::Diagnostics> {
    let st = app.shared.stats.load();
    let span = st.last_s - st.started_s;
    let rate = if span > 0.0 && st.cycles > 1 {
        (st.cycles - 1) as f64 / span
    } else {
        0.0
    };
    let dropped = app.shared.dropped_samples();
    let servo_latency = app.servo.latency();
    let video = *app
        .video_latency_us
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    Json(wire::Diagnostics {
        control_loop: wire::LoopTiming {
            rate_hz: rate,
            lateness_us: st.lateness_us.summary(),
            compute_us: st.compute_us.summary(),
            overruns: st.overruns,
            cycles: st.cycles,
            dropped_samples: dropped,
        },
        camera: wire::CameraClock {
            fps: app.camera.fps(),
            // What a frame's capture stamp is, which the glass-to-valve latency starts from.
            stamp: if app.sim.is_some() {
                "mid-exposure (the simulated camera)"
            } else {
                "the capture driver's (V4L2), else when the frame was read"
            }
            .into(),
        },
        servo: wire::ServoTiming {
            latency_ms: quantiles_ms(&servo_latency, Histogram::max),
            glass_to_valve_ms: quantiles_ms(&app.servo.glass_to_valve(), Histogram::max),
            frames: servo_latency.count(),
        },
        clients: app.clients.load(Ordering::Relaxed),
        recorder: app.recorder.as_ref().map(|r| recorder(r, dropped)),
        video: wire::VideoTiming {
            latency_ms: quantiles_ms(&video, |h| h.quantile(1.0)),
            frames_sent: video.count(),
        },
        observer: observer(&app.shared.observer.load()),
        observer_curves: app.observer_curves.origin(),
        observer_identifying: app.shared.identify_running().then(|| {
            app.shared
                .identifying_chamber()
                .map_or("between chambers", |c| c.name())
                .to_string()
        }),
        rig: app.link.as_ref().map(|l| {
            let s = l.status();
            wire::RigLink {
                connected: s.connected,
                io_hz: s.io_hz,
                round_trip_ms: wire::RoundTrip {
                    p50: s.round_trip_ms_p50,
                    p99: s.round_trip_ms_p99,
                },
                transactions: s.transactions,
                errors: s.errors,
                last_error: s.last_error,
            }
        }),
    })
}
