//! The simulator's side of the server: what only the simulated robot offers the console. The
//! camera thread hands each frame's scene objects here and applies queued fault requests
//! (through [`Simulated::beside_grab`], so async code never locks the world), and the API's
//! simulator routes reach it through [`crate::api::sim::Simulator`]. With [`crate::robot`] and
//! the lab, this is the only place in the server that names the simulator's types.
//!
//! [`device`] is the other way to reach it: the simulated robot as a Modbus device and an IP
//! camera (`softarm sim rig`).

pub mod device;

use crate::api::sim::{SimError, Simulator};
use crate::api::wire::{FaultInjected, SimObject, SimTruth, TruePressures};
use crate::control::identify::{CurvesOrigin, IdentifyError};
use crate::control::observer::curves::ObserverCurves;
use crossbeam_queue::ArrayQueue;
use serde_json::Value;
use softarm_hardware::sim::faults::Fault;
use softarm_hardware::sim::scene::ObjectInfo;
use softarm_hardware::sim::{SimCamera, SimHandle};
use std::sync::{Arc, Mutex, PoisonError};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Request {
    Inject(Fault),
    Clear,
    ResetScene,
}

#[derive(Debug)]
pub struct Simulated {
    handle: SimHandle,
    objects: Mutex<Vec<ObjectInfo>>,
    requests: ArrayQueue<Request>,
}

impl Simulated {
    pub fn new(handle: SimHandle) -> Arc<Self> {
        Arc::new(Self {
            handle,
            objects: Mutex::new(Vec::new()),
            requests: ArrayQueue::new(64),
        })
    }

    /// The camera thread's work beside each grab: queued fault requests, then the objects of a
    /// new frame.
    pub fn beside_grab(&self, camera: &SimCamera, grabbed: bool) {
        while let Some(request) = self.requests.pop() {
            let mut world = self.handle.lock();
            match request {
                Request::Inject(f) => {
                    if let Err(e) = world.inject(f) {
                        tracing::warn!("fault not injected: {e}");
                    }
                }
                Request::Clear => world.clear_faults(),
                Request::ResetScene => world.reset_scene(),
            }
        }
        if grabbed {
            *self.objects.lock().unwrap_or_else(PoisonError::into_inner) = camera.objects.clone();
        }
    }

    /// The scene's objects as of the last frame.
    pub fn object_list(&self) -> Vec<ObjectInfo> {
        self.objects.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }
}

impl Simulator for Simulated {
    fn objects(&self) -> Vec<SimObject> {
        self.object_list()
            .into_iter()
            .map(|o| SimObject {
                name: o.name,
                kind: o.kind.to_string(),
                position_m: o.position_m,
                pixel: o.pixel,
            })
            .collect()
    }

    fn truth(&self) -> SimTruth {
        let w = self.handle.lock();
        let p = w.true_pressures();
        SimTruth {
            time_s: w.time_s,
            pressure_pa: TruePressures {
                backbone: p[0],
                spam: softarm_hardware::rig::spams(&p),
            },
            supply_open: w.supply_open,
            tip_m: w.true_tip_m(),
        }
    }

    fn tracker(&self) -> (f64, [f64; 3]) {
        let mut w = self.handle.lock();
        let position = w.read_tracker();
        (w.time_s, position)
    }

    fn inject(&self, fault: Value) -> Result<FaultInjected, SimError> {
        let fault: Fault = serde_json::from_value(fault).map_err(|e| SimError::InvalidFault(e.to_string()))?;
        fault.validate().map_err(|e| SimError::InvalidFault(e.to_string()))?;
        self.requests.push(Request::Inject(fault)).map_err(|_| SimError::Busy)?;
        let injected = match serde_json::to_value(fault) {
            Ok(Value::Object(fields)) => fields,
            _ => serde_json::Map::new(),
        };
        Ok(FaultInjected { injected })
    }

    fn clear_faults(&self) -> Result<(), SimError> {
        self.requests.push(Request::Clear).map_err(|_| SimError::Busy)
    }

    fn reset_scene(&self) -> Result<(), SimError> {
        self.requests.push(Request::ResetScene).map_err(|_| SimError::Busy)
    }
}

/// The pneumatic observer's identification run (see [`crate::control::identify`]) on a simulated
/// robot of `config`'s, as `softarm doctor --identify-observer` runs it on a rig: on a virtual
/// clock of its own (two minutes of the robot's time in about a second). The observer sees the
/// robot's readings only.
pub fn identify_observer(
    config: &crate::config::Config,
) -> Result<crate::control::identify::Identification, crate::control::identify::IdentifyError> {
    let model = softarm_hardware::model::RobotModel::new(&config.robot)?;
    let clock = softarm_hardware::rig::VirtualClock::new();
    let mut sim = SimHandle::new(&model, &config.sim, clock.clone());
    crate::control::identify::run(
        &mut sim,
        clock.as_ref(),
        &config.control,
        model.max_pa(),
        &mut |_| {},
        &mut |_, _| true,
    )
}

/// The observer's curves for a start on the sim backend without `control.observer_curves`:
/// [`identify_observer`] on a simulated robot of `config`'s, kept in `dir` by a hash of the
/// config's `[robot]`, `[sim]` and `[control]` and of the build, and read back from there by the
/// next start of the same config. A cache that cannot be read is identified again; one that
/// cannot be written is only logged.
pub fn observer_curves_at_start(
    config: &crate::config::Config,
    dir: &std::path::Path,
) -> Result<(ObserverCurves, CurvesOrigin), IdentifyError> {
    let began = std::time::Instant::now();
    let path = dir
        .join(CURVES_DIR)
        .join(format!("sim-{:016x}.json", curves_key(config)));
    let limits = softarm_hardware::model::RobotModel::new(&config.robot)?.max_pa();
    let usable = |c: &ObserverCurves| c.observers(&config.control, limits).map(|_| ());
    if let Ok(curves) = ObserverCurves::read(&path) {
        match usable(&curves) {
            Ok(()) => {
                let origin = CurvesOrigin::Identified {
                    path: path.display().to_string(),
                    cached: true,
                    took_s: began.elapsed().as_secs_f64(),
                };
                return Ok((curves, origin));
            }
            Err(e) => tracing::warn!("{}: {e}; identifying the observer again", path.display()),
        }
    }
    let curves = identify_observer(config)?.curves;
    usable(&curves)?;
    let written = serde_json::to_vec_pretty(&curves)
        .map_err(std::io::Error::other)
        .and_then(|json| crate::durable::replace(&path, &json));
    if let Err(e) = written {
        tracing::warn!("cannot keep the identified observer curves in {}: {e}", path.display());
    }
    prune(&path.with_file_name(""), CURVES_KEPT);
    let origin = CurvesOrigin::Identified {
        path: path.display().to_string(),
        cached: false,
        took_s: began.elapsed().as_secs_f64(),
    };
    Ok((curves, origin))
}

/// Where in `server.data_dir` the identified curves are kept, and how many configs' worth.
const CURVES_DIR: &str = "observer-curves";
const CURVES_KEPT: usize = 16;

/// FNV-1a over what the identification depends on: the robot, its simulation and the observer's
/// settings as the config gives them (`Debug` prints every float exactly), the curves' format,
/// and this build (an edit of the simulator changes what it identifies, not the config).
fn curves_key(config: &crate::config::Config) -> u64 {
    let build = std::env::current_exe()
        .and_then(std::fs::metadata)
        .map(|m| format!("{} {:?}", m.len(), m.modified().ok()))
        .unwrap_or_default();
    let text = format!(
        "{}\n{build}\n{:?}\n{:?}\n{:?}\n{}",
        env!("CARGO_PKG_VERSION"),
        config.robot,
        config.sim,
        config.control,
        crate::control::observer::curves::FORMAT
    );
    text.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Removes all but the `keep` newest `sim-*.json` files of `dir`.
fn prune(dir: &std::path::Path, keep: usize) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let mut files: Vec<_> = entries
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with("sim-"))
        .filter_map(|e| Some((e.metadata().ok()?.modified().ok()?, e.path())))
        .collect();
    files.sort_by_key(|f| std::cmp::Reverse(f.0));
    for (_, path) in files.into_iter().skip(keep) {
        let _ = std::fs::remove_file(path);
    }
}
