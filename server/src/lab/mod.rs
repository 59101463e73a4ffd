//! The lab: benchmarks and experiments behind the CLI, never part of `serve`. Each bench prints
//! its figures against a baseline measured in the same run, from one typed report that
//! `--json` prints as it is.
//!
//! - [`physics`]: `bench fk`, `bench sim`, `bench step` (the models, the simulator, the
//!   pressure controllers; virtual clock where the figure allows);
//! - [`timing`]: `bench loop` (the 500 Hz loop loaded, against a bare loop);
//! - [`servo_bench`]: `bench track`, `bench servo` (trackers and the live servo thread);
//! - [`viewers`]: `bench viewers` (websocket viewers against none);
//! - [`modbus`]: `bench modbus` (the Modbus link against two peers);
//! - [`campaign`]: `bench faults` (every fault kind injected mid-move, against its budget);
//! - [`soak`]: `bench soak` (long mixed use: memory, overruns, drops, frame rates, the file);
//! - [`video`]: `bench video` (the camera in a recording: JPEG frames against H.264);
//! - [`reproduce`]: `softarm reproduce` (the paper's figures), drawn by [`plot`], with the
//!   Fig. 11 runs in [`experiment`];
//! - [`lockstep`]: the whole simulated robot cycle by cycle on the virtual clock;
//! - [`console`]: `softarm serve` as a child process, driven through its API.

pub mod ablate;
pub mod api_fuzz;
pub mod calibration;
pub mod campaign;
pub mod console;
pub mod evidence;
pub mod experiment;
pub mod fig10;
pub mod fig8;
pub mod lockstep;
pub mod modbus;
pub mod optimum;
pub mod physics;
pub mod plot;
pub mod reproduce;
pub mod servo_bench;
pub mod settles;
pub mod soak;
pub mod timing;
pub mod video;
pub mod viewers;

/// A bench's figures: serialisable for `--json`, and as text for a person.
pub trait Report: serde::Serialize {
    fn text(&self) -> String;
}

/// Prints `report` as pretty JSON or as its text.
pub fn emit(report: &impl Report, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
    } else {
        println!("{}", report.text());
    }
    Ok(())
}

/// The `q` quantile of sorted samples (nearest rank).
pub(crate) fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}
