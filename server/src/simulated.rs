//! The simulator's side of the server: what only the simulated robot offers the console. The
//! camera thread hands each frame's scene objects here and applies queued fault requests
//! (through [`Simulated::beside_grab`], so async code never locks the world), and the API's
//! simulator routes reach it through [`crate::api::sim::Simulator`]. With [`crate::robot`] and
//! the lab, this is the only place in the server that names the simulator's types.

use crate::api::sim::{SimError, Simulator};
use crossbeam_queue::ArrayQueue;
use serde_json::{json, Value};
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
    fn objects(&self) -> Value {
        serde_json::to_value(self.object_list()).unwrap_or(Value::Null)
    }

    fn truth(&self) -> Value {
        let w = self.handle.lock();
        let p = w.true_pressures();
        json!({"time_s": w.time_s, "pressure_pa": {"backbone": p[0], "spam": [p[1], p[2], p[3]]}, "supply_open": w.supply_open, "tip_m": w.true_tip_m()})
    }

    fn tracker(&self) -> (f64, [f64; 3]) {
        let mut w = self.handle.lock();
        let position = w.read_tracker();
        (w.time_s, position)
    }

    fn inject(&self, fault: Value) -> Result<Value, SimError> {
        let fault: Fault = serde_json::from_value(fault).map_err(|e| SimError::InvalidFault(e.to_string()))?;
        fault.validate().map_err(|e| SimError::InvalidFault(e.to_string()))?;
        self.requests.push(Request::Inject(fault)).map_err(|_| SimError::Busy)?;
        Ok(serde_json::to_value(fault).unwrap_or(Value::Null))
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
    crate::control::identify::run(&mut sim, clock.as_ref(), &config.control, model.max_pa(), &mut |_| {})
}
