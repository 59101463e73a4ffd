//! The simulated robot behind the same traits as the real one: pneumatics, body, room, tip
//! camera, gripper and injectable faults.
//!
//! Physics advances lazily to the clock's time, in fixed steps, whenever the rig is used: with a
//! [`crate::rig::VirtualClock`] a run is deterministic for its seed and as fast as the CPU allows.

pub mod blocks;
pub mod body;
pub mod camera;
pub mod config;
pub mod faults;
mod paint;
pub mod pipeline;
pub mod pneumatics;
pub mod rod;
pub mod scene;
mod tip_camera;
pub mod tracker;

use crate::model::RobotModel;
use crate::rig::{Chamber, Clock, Gripper, Pneumatics, PressureReading, RigError, ValveCommand};
use crate::sensor;
use body::{Body, TruthModel};
use camera::Fisheye;
use config::SimConfig;
use faults::{ActiveFaults, Fault, Valve};
use pneumatics::ChamberSim;
use rand::Rng;
use rand::SeedableRng;
use rand_distr::StandardNormal;
use scene::{GripEvent, ObjectInfo, Scene, TipPose};
pub use tip_camera::{SimCamera, CAMERA_TIMEOUT_S};

/// Damping of the penalty contact, N s/m: it takes the bounce out of a cup landing on a lid.
const CONTACT_DAMPING_NS_PER_M: f64 = 2.0;
use std::sync::{Arc, Mutex, MutexGuard};

/// The world keeps at most this many events that nobody has taken.
pub const MAX_EVENTS: usize = 256;

/// Something that happened in the simulated world, for the event log.
#[derive(Debug, Clone, PartialEq)]
pub struct SimEvent {
    pub time_s: f64,
    pub message: String,
}

/// The whole simulated world. Shared by the rig handles behind one mutex, held for microseconds.
#[derive(Debug, Clone)]
pub struct SimWorld {
    pub config: SimConfig,
    pub chambers: [ChamberSim; 4],
    pub body: Body,
    pub scene: Scene,
    pub vacuum: bool,
    /// The master supply valve upstream of every inlet. Open until a console closes it, so
    /// that a world driven without one behaves as a rig without a supply valve.
    pub supply_open: bool,
    pub faults: ActiveFaults,
    /// Physics time, s.
    pub time_s: f64,
    /// Readings a stuck sensor keeps returning.
    stuck: [Option<f64>; 4],
    /// When each sensor's drift began (a `SensorDrift` fault), s.
    drift_since: [f64; 4],
    last_reading: [f64; 4],
    rng: rand::rngs::StdRng,
    /// Sensor noise, V (1 sigma).
    noise_v: f64,
    pub events: Vec<SimEvent>,
    buckling_radius_m: f64,
    /// The EM tracker near the tip (Fig. 10), seeded from the world's seed.
    tracker: tracker::EmTracker,
    /// The physics step's sag of the true shape, and when it was computed.
    sag: Option<body::Sag>,
    /// With `sim.body.truth = "rod"`: the rod's rest shape, which the arc's dynamics follow.
    rod: Option<rod::live::LiveRod>,
}

impl SimWorld {
    pub fn new(model: &RobotModel, config: &SimConfig) -> Self {
        let p = &config.pneumatics;
        let chambers = std::array::from_fn(|i| ChamberSim::new(p.chamber_volume_m3[i], p.atmosphere_pa));
        // Noise in Pa maps to volts through the sensor's gain.
        let sigma_v = p.sensor_noise_pa * sensor::volts_per_pa(p.sensor_supply_v);
        Self {
            config: config.clone(),
            chambers,
            body: Body::new(TruthModel::new(model, &config.body)),
            scene: Scene::new(&config.scene),
            vacuum: false,
            supply_open: true,
            faults: ActiveFaults::default(),
            time_s: 0.0,
            stuck: [None; 4],
            drift_since: [0.0; 4],
            last_reading: [0.0; 4],
            rng: rand::rngs::StdRng::seed_from_u64(config.seed),
            noise_v: sigma_v.max(0.0),
            events: Vec::new(),
            buckling_radius_m: 0.5 * model.config.backbone.diameter_m,
            tracker: tracker::EmTracker::new(config.seed.wrapping_add(10)),
            sag: None,
            rod: (config.body.truth == config::BodyTruth::Rod)
                .then(|| rod::live::LiveRod::new(config.body.rod_segments, config.body.rod_period_s)),
        }
    }

    /// True gauge pressures (backbone, sPAM 1-3), Pa.
    pub fn true_pressures(&self) -> [f64; 4] {
        std::array::from_fn(|i| self.chambers[i].gauge_pa(&self.config.pneumatics))
    }

    /// The tip as it was `dt` s ago, extrapolated back along the body's present rates (for
    /// the camera's exposure, which began a frame period before it ends).
    pub fn tip_pose_before(&self, dt: f64) -> TipPose {
        let mut s = self.body.state;
        s.bend = [s.bend[0] - dt * s.bend_rate[0], s.bend[1] - dt * s.bend_rate[1]];
        s.length_m -= dt * s.length_rate;
        self.pose_of(&s)
    }

    /// The tip on the body's true shape (sagging under its weight and what it carries).
    pub fn tip_pose(&self) -> TipPose {
        self.pose_of(&self.body.state)
    }

    /// The tip for a body state, on the true shape at the present pressures and load.
    fn pose_of(&self, state: &body::BodyState) -> TipPose {
        let shape = self.true_shape(state);
        TipPose::from_robot(self.config.scene.base_position_m, shape.tip_m, shape.robot_from_tip)
    }

    /// The true shape's tip for a body state: the rod's (moved with the arc since its solve), or
    /// the arc sagging under its weight and load.
    fn true_shape(&self, state: &body::BodyState) -> body::TipShape {
        if let Some(shape) = self.rod.as_ref().and_then(|r| r.shape(state)) {
            return shape;
        }
        let truth = &self.body.truth;
        truth.shape(
            &truth.params(self.true_pressures()[0]),
            state,
            self.scene.carried_mass_kg(),
        )
    }

    /// The tip on the true shape, for the physics step: the sag is recomputed every
    /// [`body::SAG_PERIOD_S`] of robot time (or after a jump), and moved with the arc between.
    fn step_pose(&mut self) -> TipPose {
        let (state, backbone, payload) = (self.body.state, self.true_pressures()[0], self.scene.carried_mass_kg());
        if let Some(shape) = self.rod.as_ref().and_then(|r| r.shape(&state)) {
            return TipPose::from_robot(self.config.scene.base_position_m, shape.tip_m, shape.robot_from_tip);
        }
        let sag = match self.sag {
            Some(sag) if sag.holds(&state, self.time_s, backbone, payload) => sag,
            _ => {
                let truth = &self.body.truth;
                let shape = truth.shape(&truth.params(backbone), &state, payload);
                let sag = body::Sag::of(&shape, &state, self.time_s, backbone, payload);
                self.sag = Some(sag);
                sag
            }
        };
        let shape = sag.apply(&state);
        TipPose::from_robot(self.config.scene.base_position_m, shape.tip_m, shape.robot_from_tip)
    }

    /// The transverse buckling load of the inflated backbone, F = pi P R^3 / L (paper Section V).
    pub fn buckling_load_n(&self) -> f64 {
        let p = self.true_pressures()[0].max(0.0);
        std::f64::consts::PI * p * self.buckling_radius_m.powi(3) / self.body.state.length_m.max(1e-3)
    }

    /// Why the backbone gives way under a carried payload, if it does. With the rod as truth, a
    /// section of the rod solved with the payload has collapsed: the moment at each section comes
    /// from the load's place and the arm's pose, and the sPAMs' pull lowers what the wall carries
    /// (#31). The arc has no sections, so it gives way at the paper's formula.
    fn buckled_under(&self, payload_kg: f64) -> Option<String> {
        if payload_kg <= 0.0 {
            return None;
        }
        match &self.rod {
            Some(rod) => rod
                .collapsed_under(payload_kg)
                .then(|| format!("{payload_kg:.3} kg: a section of the rod collapsed")),
            None => {
                let (weight, load) = (payload_kg * body::G, self.buckling_load_n());
                (weight > load).then(|| format!("{weight:.2} N > {load:.2} N"))
            }
        }
    }

    fn log(&mut self, message: String) {
        if self.events.len() >= MAX_EVENTS {
            self.events.remove(0);
        }
        self.events.push(SimEvent {
            time_s: self.time_s,
            message,
        });
    }

    /// What the world did since the last call (at most [`MAX_EVENTS`], the newest), oldest first.
    pub fn take_events(&mut self) -> Vec<SimEvent> {
        std::mem::take(&mut self.events)
    }

    /// One physics step.
    fn step(&mut self, dt: f64) {
        let line = if self.faults.supply_failed() {
            0.0
        } else {
            self.config.pneumatics.supply_pressure_pa
        };
        let supply = self.supply_open.then_some(line);
        for c in &mut self.chambers {
            c.step(dt, &self.config.pneumatics, supply);
        }
        let (payload, pressures) = (self.scene.carried_mass_kg(), self.true_pressures());
        if let Some(rod) = &mut self.rod {
            rod.update(
                &self.body.truth,
                self.time_s,
                pressures,
                payload,
                self.body.state.friction,
            );
        }
        let pose = self.step_pose();
        let rest = self.rod.as_ref().map_or(nalgebra::Vector3::zeros(), |r| r.correction());
        let contact = self.contact_generalised_force(&pose);
        self.body.step(dt, pressures, payload, contact + rest);
        let pose = self.step_pose();
        if let Some(GripEvent::Picked(name)) = self.scene.step_gripper(dt, &pose, self.vacuum) {
            self.log(format!("gripper sealed on {name} and holds it"));
        }
        let payload = self.scene.carried_mass_kg();
        if let Some(why) = self.buckled_under(payload) {
            if let Some(name) = self.scene.release() {
                self.log(format!("backbone buckled under {name} ({why}): load dropped"));
            }
        }
        self.scene.step(dt, &pose);
        self.time_s += dt;
    }

    /// The contact force on the cup (the scene's solids pressing back), as a generalised force
    /// on the body's coordinates (bend x, bend y, length): J^T F with the cup's Jacobian on the
    /// constant-curvature arc, and a little damping along the push.
    fn contact_generalised_force(&self, pose: &TipPose) -> nalgebra::Vector3<f64> {
        let force = self.scene.contact_force(pose);
        if force == nalgebra::Vector3::zeros() {
            return force;
        }
        let (base, reach, s) = (
            self.config.scene.base_position_m,
            self.config.scene.gripper_reach_m,
            self.body.state,
        );
        let cup =
            |d: [f64; 3]| TipPose::new(base, [s.bend[0] + d[0], s.bend[1] + d[1]], s.length_m + d[2]).cup_world(reach);
        let h = 1e-6;
        let jac = nalgebra::Matrix3::from_fn(|r, c| {
            let mut dp = [0.0; 3];
            dp[c] = h;
            let mut dm = [0.0; 3];
            dm[c] = -h;
            (cup(dp)[r] - cup(dm)[r]) / (2.0 * h)
        });
        let velocity = jac * nalgebra::Vector3::new(s.bend_rate[0], s.bend_rate[1], s.length_rate);
        let n = force.normalize();
        let damped = force - CONTACT_DAMPING_NS_PER_M * velocity.dot(&n) * n;
        jac.transpose() * damped
    }

    /// Integrates up to time `t` in whole physics steps.
    pub fn advance_to(&mut self, t: f64) {
        let dt = self.config.physics_step_s;
        // Bound the work of one call so that a stalled caller cannot make the next one hang.
        let steps = (((t - self.time_s) / dt).floor().max(0.0) as u64).min((10.0 / dt) as u64);
        for _ in 0..steps {
            self.step(dt);
        }
    }

    /// The sensor chain: transfer function, noise, ADC, then the faults.
    pub fn read_sensors(&mut self) -> [PressureReading; 4] {
        let p = self.config.pneumatics.clone();
        let truth = self.true_pressures();
        let levels = f64::from((1u32 << p.adc_bits) - 1);
        std::array::from_fn(|i| {
            let chamber = Chamber::ALL[i];
            let z: f64 = self.rng.sample(StandardNormal);
            let mut volts = sensor::volts(truth[i], p.sensor_supply_v) + self.noise_v * z;
            let mut nan = false;
            let mut offset = 0.0;
            for f in self.faults.sensor(chamber) {
                match *f {
                    Fault::SensorOutOfRange { high, .. } => volts = if high { p.sensor_supply_v } else { 0.0 },
                    Fault::SensorNan { .. } => nan = true,
                    Fault::SensorOffset { offset_pa, .. } => offset += offset_pa,
                    Fault::SensorDrift { rate_pa_per_s, .. } => {
                        offset += rate_pa_per_s * (self.time_s - self.drift_since[i])
                    }
                    _ => {}
                }
            }
            let code = (volts.clamp(0.0, p.adc_full_scale_v) / p.adc_full_scale_v * levels).round();
            let measured_v = code / levels * p.adc_full_scale_v;
            let valid = sensor::valid(measured_v, p.sensor_supply_v);
            let mut pa = sensor::pascals(measured_v, p.sensor_supply_v) + offset;
            if let Some(held) = self.stuck[i] {
                pa = held;
            }
            if nan {
                pa = f64::NAN;
            }
            self.last_reading[i] = pa;
            PressureReading {
                pressure_pa: pa,
                time_s: self.time_s,
                valid,
            }
        })
    }

    pub fn set_valves(&mut self, commands: &[ValveCommand; 4]) {
        for (c, cmd) in self.chambers.iter_mut().zip(commands) {
            c.commanded = cmd.clamped();
        }
    }

    pub fn set_supply(&mut self, open: bool) {
        if open != self.supply_open {
            self.log(format!("supply valve {}", if open { "opened" } else { "closed" }));
        }
        self.supply_open = open;
    }

    /// A reading of the EM tracker near the tip: the true tip plus the sensor's noise.
    pub fn read_tracker(&mut self) -> [f64; 3] {
        let truth = self.true_tip_m();
        self.tracker.read(truth)
    }

    /// The tip in the robot's base frame, from the truth body (what a perfect tracker sees).
    pub fn true_tip_m(&self) -> [f64; 3] {
        self.true_shape(&self.body.state).tip_m.into()
    }

    pub fn set_vacuum(&mut self, on: bool) {
        if self.vacuum && !on {
            if let Some(name) = self.scene.release() {
                self.log(format!("gripper released {name}"));
            }
        }
        self.vacuum = on;
    }

    pub fn inject(&mut self, fault: Fault) -> Result<(), faults::FaultOutOfRange> {
        fault.validate()?;
        match fault {
            Fault::ValveStuck {
                chamber,
                valve,
                opening,
            } => {
                let c = &mut self.chambers[chamber.index()];
                match valve {
                    Valve::Inlet => c.inlet_stuck = Some(opening),
                    Valve::Exhaust => c.exhaust_stuck = Some(opening),
                }
            }
            Fault::SensorStuck { chamber } => self.stuck[chamber.index()] = Some(self.last_reading[chamber.index()]),
            Fault::SensorDrift { chamber, .. } => self.drift_since[chamber.index()] = self.time_s,
            Fault::Leak { chamber, fraction } => {
                self.chambers[chamber.index()].leak_conductance =
                    fraction * self.config.pneumatics.valve_sonic_conductance;
            }
            _ => {}
        }
        self.faults.list.push(fault);
        self.log(format!("fault injected: {fault:?}"));
        Ok(())
    }

    /// Puts the scene's objects back where the configuration places them (a box the cup holds
    /// is back on its table, and the cup lets go of it), so that a task can be run again.
    pub fn reset_scene(&mut self) {
        self.scene = Scene::new(&self.config.scene);
        self.log("scene reset".into());
    }

    pub fn clear_faults(&mut self) {
        for c in &mut self.chambers {
            c.inlet_stuck = None;
            c.exhaust_stuck = None;
            c.leak_conductance = 0.0;
        }
        self.stuck = [None; 4];
        self.faults.list.clear();
        self.log("faults cleared".into());
    }

    /// Puts the body at rest in the truth model's equilibrium for these pressures, and the
    /// chambers at them (for snapshots and for tests that start mid-task).
    pub fn set_static(&mut self, pressures_pa: [f64; 4]) {
        let atm = self.config.pneumatics.atmosphere_pa;
        for (c, p) in self.chambers.iter_mut().zip(pressures_pa) {
            c.pressure_abs = atm + p.max(0.0);
        }
        let spam = crate::rig::spams(&pressures_pa);
        let payload = self.scene.carried_mass_kg();
        self.body.state = self.body.truth.equilibrium(spam, pressures_pa[0], payload);
        if let Some(rod) = &mut self.rod {
            rod.forget();
            rod.update(&self.body.truth, self.time_s, pressures_pa, payload, [0.0; 3]);
            self.body.state = rod.rest().unwrap_or(self.body.state);
        }
    }
}

/// A handle on the shared world, cheap to clone: the rig side, the camera side and the API each hold one.
#[derive(Debug, Clone)]
pub struct SimHandle {
    world: Arc<Mutex<SimWorld>>,
    clock: Arc<dyn ClockDebug>,
}

/// A clock that can also be printed (for `Debug` on the handles).
pub trait ClockDebug: Clock + std::fmt::Debug {}
impl<T: Clock + std::fmt::Debug> ClockDebug for T {}

impl SimHandle {
    pub fn new(model: &RobotModel, config: &SimConfig, clock: Arc<dyn ClockDebug>) -> Self {
        Self {
            world: Arc::new(Mutex::new(SimWorld::new(model, config))),
            clock,
        }
    }

    /// The world, brought up to the clock's time. A poisoned lock (a panic elsewhere) still
    /// yields the world: the simulation state stays usable for venting.
    pub fn lock(&self) -> MutexGuard<'_, SimWorld> {
        let mut w = self.world.lock().unwrap_or_else(|e| e.into_inner());
        w.advance_to(self.clock.now_s());
        w
    }

    /// A copy of the world as it is now, on its own clock: a what-if from the same state
    /// (the lab's searches try many inputs from one start).
    pub fn fork(&self, clock: Arc<dyn ClockDebug>) -> Self {
        let world = self.lock().clone();
        Self {
            world: Arc::new(Mutex::new(world)),
            clock,
        }
    }

    pub fn clock(&self) -> &Arc<dyn ClockDebug> {
        &self.clock
    }

    /// Objects with their pixels in the current view. (Locks the world: not for async code,
    /// which reads [`SimCamera::objects`] through the camera thread instead.)
    /// Every named object, and the vacuum cup (kind "gripper"), with their pixels in this view.
    pub fn objects(&self, lens: &Fisheye) -> Vec<ObjectInfo> {
        let w = self.lock();
        scene::objects_seen(&w.scene, &w.tip_pose(), lens)
    }

    pub fn camera(&self) -> SimCamera {
        SimCamera::new(self.clone())
    }
}

impl Pneumatics for SimHandle {
    fn read_pressures(&mut self) -> Result<[PressureReading; 4], RigError> {
        Ok(self.lock().read_sensors())
    }

    fn write_valves(&mut self, commands: &[ValveCommand; 4]) -> Result<(), RigError> {
        self.lock().set_valves(commands);
        Ok(())
    }

    fn set_supply(&mut self, open: bool) -> Result<(), RigError> {
        self.lock().set_supply(open);
        Ok(())
    }
}

impl Gripper for SimHandle {
    fn set_vacuum(&mut self, on: bool) -> Result<(), RigError> {
        self.lock().set_vacuum(on);
        Ok(())
    }

    fn holding(&self) -> Option<bool> {
        Some(self.lock().scene.holding())
    }
}
