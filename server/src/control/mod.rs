//! The 500 Hz control core: on its own OS thread, it reads the four pressures, lets the safety
//! supervisor judge them, runs the pressure controllers and writes the valves.
//!
//! Everything crosses to the async side through sequence locks (latest value wins; a reader
//! never blocks the loop, see `softarm_hardware::seqlock`) or a bounded queue that drops and
//! counts; a cycle never allocates, logs, or takes a lock shared with async code. Every
//! setpoint writer goes through the [`setpoints::SetpointArbiter`].

mod config;
pub mod identify;
pub mod noise;
pub mod observer;
pub mod pid;
pub mod rt;
pub mod setpoints;
mod shared;
pub use shared::{fault_list, ControlState, IdentifyAnswer, LoopHandle, LoopStats, Mode, ResetOutcome, Sample};
pub mod stats;
pub mod supervisor;

pub use config::ControlConfig;
use pid::PressurePid;
pub use setpoints::{Claim, SetpointArbiter, Setpoints, Source};
use softarm_hardware::model::{ArmParams, ModelError, RobotModel};
use softarm_hardware::rig::{Chamber, Clock, Gripper, Pneumatics, PressureReading, ValveCommand};
use std::sync::Arc;
use supervisor::{Action, Supervisor, MAX_FAULTS};

/// How old a remote DAQ's readings may get: older than `stale_after_s` the loop holds the
/// chambers; older than `link_timeout_s` it raises `sensor_link` and vents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkLimits {
    pub stale_after_s: f64,
    pub link_timeout_s: f64,
}

/// The control loop. `process` is the hot path; `run` schedules it in real time.
pub struct ControlLoop<R: Pneumatics + Gripper> {
    rig: R,
    clock: Arc<dyn Clock>,
    cfg: ControlConfig,
    shared: Arc<LoopHandle>,
    model: ArmParams,
    max_pa: [f64; 4],
    pids: [PressurePid; 4],
    supervisor: Supervisor,
    last_commands: [ValveCommand; 4],
    last_readings: Option<[PressureReading; 4]>,
    stats: LoopStats,
    heartbeat_seen: u64,
    heartbeat_at: f64,
    reset_seen: u64,
    vacuum: bool,
    /// The supply valve as last commanded (none yet: the first cycle writes it).
    supply_open: Option<bool>,
    link: Option<LinkLimits>,
    last_time: Option<f64>,
    /// The newest identification request the loop has taken.
    identify_seen: u64,
}

impl<R: Pneumatics + Gripper> std::fmt::Debug for ControlLoop<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlLoop")
            .field("cfg", &self.cfg)
            .field("cycles", &self.stats.cycles)
            .finish_non_exhaustive()
    }
}

impl<R: Pneumatics + Gripper> ControlLoop<R> {
    /// The loop for `model`'s robot, the one wiring every caller uses: the tip from the kinematic
    /// parameters at the nominal backbone pressure, and each chamber's configured limit.
    pub fn for_model(
        rig: R,
        clock: Arc<dyn Clock>,
        cfg: ControlConfig,
        shared: Arc<LoopHandle>,
        model: &RobotModel,
    ) -> Result<Self, ModelError> {
        let params = model.params_at(model.nominal_backbone_pa())?;
        Ok(Self::new(rig, clock, cfg, shared, params, model.max_pa()))
    }

    /// This loop's whole state (PI integrators, supervisor, last commands and readings) on
    /// another rig, clock and shared block: a what-if copy for the lab, from the same instant.
    pub fn fork_onto(&self, rig: R, clock: Arc<dyn Clock>, shared: Arc<LoopHandle>) -> Self {
        shared.state.store(self.shared.state.load());
        shared.stats.store(self.shared.stats.load());
        Self {
            rig,
            clock,
            cfg: self.cfg.clone(),
            shared,
            model: self.model,
            max_pa: self.max_pa,
            pids: self.pids,
            supervisor: self.supervisor.clone(),
            last_commands: self.last_commands,
            last_readings: self.last_readings,
            stats: self.stats,
            heartbeat_seen: 0,
            heartbeat_at: self.heartbeat_at,
            reset_seen: 0,
            vacuum: self.vacuum,
            supply_open: self.supply_open,
            link: self.link,
            last_time: self.last_time,
            identify_seen: 0,
        }
    }

    /// `max_pa` is each chamber's configured limit (backbone, sPAM 1-3); `model` gives the tip.
    fn new(
        rig: R,
        clock: Arc<dyn Clock>,
        cfg: ControlConfig,
        shared: Arc<LoopHandle>,
        model: ArmParams,
        max_pa: [f64; 4],
    ) -> Self {
        let mut supervisor = Supervisor::new(max_pa);
        if let Some(rates) = cfg.sensor_repeat_rate {
            supervisor.start_sensor_runs(rates);
        }
        Self {
            rig,
            clock,
            cfg,
            shared,
            model,
            max_pa,
            pids: [PressurePid::default(); 4],
            supervisor,
            last_commands: [ValveCommand::HOLD; 4],
            last_readings: None,
            stats: LoopStats::default(),
            heartbeat_seen: 0,
            heartbeat_at: 0.0,
            reset_seen: 0,
            vacuum: false,
            supply_open: None,
            link: None,
            last_time: None,
            identify_seen: 0,
        }
    }

    /// The observer starts from an identification run's curves (`control.observer_curves`),
    /// and the stuck rule from the sensors' repeat rates that run measured at rest, unless
    /// `control.sensor_repeat_rate` gives them.
    pub fn start_observer_from(
        &mut self,
        curves: &observer::curves::ObserverCurves,
    ) -> Result<(), identify::IdentifyError> {
        self.supervisor
            .start_observers(curves.observers(&self.cfg, self.max_pa)?);
        if let (None, Some(rates)) = (self.cfg.sensor_repeat_rate, curves.sensor_repeat_rate) {
            self.supervisor.start_sensor_runs(rates);
        }
        Ok(())
    }

    /// A rig whose readings arrive over a link judges their age (see [`LinkLimits`]).
    pub fn with_link_limits(mut self, limits: LinkLimits) -> Self {
        self.link = Some(limits);
        self
    }

    pub fn shared(&self) -> &Arc<LoopHandle> {
        &self.shared
    }

    /// One control cycle at the clock's current time. Returns the valve commands written.
    /// What the pneumatic observer knows of each chamber now.
    pub fn observer_models(&self) -> [observer::ChamberModel; 4] {
        self.supervisor.observer_models(&self.cfg)
    }

    pub fn process(&mut self) -> [ValveCommand; 4] {
        let now = self.clock.now_s();
        let dt = self.last_time.map_or(self.cfg.period_s(), |t| (now - t).max(1e-6));
        self.last_time = Some(now);
        let readings = self.rig.read_pressures().ok();
        if readings.is_some() {
            self.last_readings = readings;
        }

        // Requests from the async side.
        if self.shared.take_estop() {
            self.supervisor.estop = true;
        }
        let reset = self.shared.reset_requested();
        if reset != self.reset_seen {
            self.reset_seen = reset;
            let outcome = match self.supervisor.reset(readings.as_ref(), &self.cfg) {
                Ok(()) => {
                    for (pid, r) in self.pids.iter_mut().zip(readings.iter().flat_map(|r| r.iter())) {
                        pid.reset(r.pressure_pa);
                    }
                    ResetOutcome::Done
                }
                Err(code) => ResetOutcome::Refused(code),
            };
            self.shared.answer_reset(reset, outcome);
        }
        let beat = self.shared.heartbeat();
        if beat != self.heartbeat_seen || self.stats.cycles == 0 {
            self.heartbeat_seen = beat;
            self.heartbeat_at = now;
        }
        let fresh = now - self.heartbeat_at <= self.cfg.watchdog_s;
        let (setpoints, source) = self.shared.setpoints.load();
        let targets = setpoints.as_array();

        // A reading from a remote DAQ is only as good as its age.
        let age = match (self.link, readings) {
            (Some(_), Some(r)) => r.iter().map(|r| now - r.time_s).fold(0.0, f64::max),
            _ => 0.0,
        };
        let stale = self.link.is_some_and(|l| age > l.stale_after_s);
        self.supervisor.link_fresh = !stale;
        let actions = if stale {
            let lost = self.link.is_some_and(|l| age > l.link_timeout_s);
            self.supervisor.check_stale(now, lost)
        } else {
            self.supervisor.check(
                &self.cfg,
                now,
                readings.as_ref(),
                &self.last_commands,
                &targets,
                fresh,
                dt,
            )
        };
        let mut commands = [ValveCommand::VENT; 4];
        for chamber in Chamber::ALL {
            let i = chamber.index();
            let (measured, sampled_s) = readings.map_or((f64::NAN, now), |r| (r[i].pressure_pa, r[i].time_s));
            commands[i] = match actions[i] {
                Action::Control => {
                    let target = targets[i].clamp(0.0, self.max_pa[i]);
                    self.pids[i].update(&self.cfg, target, measured, sampled_s, dt)
                }
                Action::Hold => {
                    self.pids[i].reset(measured);
                    ValveCommand::HOLD
                }
                Action::Vent => {
                    self.pids[i].reset(0.0);
                    ValveCommand::VENT
                }
            };
        }
        // A failed write cannot be helped from here; the supervisor sees the rig fail on reads.
        let _ = self.rig.write_valves(&commands);
        self.last_commands = commands;

        let supply = self.supervisor.supply_allowed();
        if self.supply_open != Some(supply) && self.rig.set_supply(supply).is_ok() {
            self.supply_open = Some(supply);
        }

        let vacuum = self.shared.vacuum();
        if vacuum != self.vacuum && self.rig.set_vacuum(vacuum).is_ok() {
            self.vacuum = vacuum;
        }

        let r = readings.or(self.last_readings);
        let measured: [f64; 4] = std::array::from_fn(|i| r.map_or(f64::NAN, |r| r[i].pressure_pa));
        let valid: [bool; 4] = std::array::from_fn(|i| r.is_some_and(|r| r[i].valid && r[i].pressure_pa.is_finite()));
        let spam = softarm_hardware::rig::measured_spams(&measured);
        let (tip_m, bend, length_m) = match self.model.solve(spam) {
            Ok(e) => (e.tip_m, e.bend, e.length_m),
            Err(_) => ([f64::NAN; 3], [f64::NAN; 2], f64::NAN),
        };
        let mut faults = [None; MAX_FAULTS];
        for (slot, f) in faults.iter_mut().zip(self.supervisor.faults()) {
            *slot = Some(*f);
        }
        let mode = if self.supervisor.estop {
            Mode::Estop
        } else if self.supervisor.faults().next().is_some() {
            Mode::Fault
        } else if source == Source::Servo {
            Mode::Servo
        } else {
            Mode::Manual
        };
        self.stats.cycles += 1;
        self.shared.state.store(Some(ControlState {
            time_s: now,
            mode,
            pressure_pa: measured,
            valid,
            setpoint_pa: targets,
            valves: commands,
            faults,
            tip_m,
            bend,
            length_m,
            vacuum: self.vacuum,
            holding: self.rig.holding(),
            cycles: self.stats.cycles,
        }));
        let sample = Sample {
            time_s: now,
            measured_pa: measured,
            setpoint_pa: targets,
            valves: commands,
        };
        self.shared.record(sample);
        commands
    }

    /// Records one cycle's timing: wake lateness and compute time, both in microseconds.
    pub fn record_timing(&mut self, lateness_us: f64, compute_us: f64, now: f64) {
        self.stats.lateness_us.record(lateness_us);
        self.stats.compute_us.record(compute_us);
        if compute_us > 1e6 * self.cfg.period_s() {
            self.stats.overruns += 1;
            self.supervisor.consecutive_overruns += 1;
        } else {
            self.supervisor.consecutive_overruns = 0;
        }
        if self.stats.cycles <= 1 {
            self.stats.started_s = now;
        }
        self.stats.last_s = now;
        if self.stats.cycles % 25 == 0 {
            self.shared.stats.store(self.stats);
            self.shared.observer.store(self.observer_models());
        }
    }

    /// Vents every chamber: shut inlets, open exhausts.
    /// Off the hot path (the stop and drop paths), so a failure is logged: a rig that cannot
    /// vent must not fail silently.
    pub fn vent(&mut self) {
        if let Err(e) = self.rig.vent_all() {
            tracing::error!("venting failed: {e}: the chambers may still hold pressure");
        }
        if let Err(e) = self.rig.set_supply(false) {
            tracing::error!("closing the supply failed: {e}");
        }
        self.supply_open = Some(false);
        if let Err(e) = self.rig.set_vacuum(false) {
            tracing::warn!("turning the vacuum off failed: {e}");
        }
        self.last_commands = [ValveCommand::VENT; 4];
    }

    /// Runs the identification asked for since the loop last looked ([`LoopHandle::request_identify`]),
    /// if one was: between two cycles, [`Self::run`] calls it. True if it ran one.
    pub fn serve_identify_request(&mut self) -> bool {
        let asked = self.shared.identify_requested();
        if asked == self.identify_seen {
            return false;
        }
        self.identify_seen = asked;
        self.identify(asked);
        true
    }

    /// The observer's identification run, asked for by the operator (`POST
    /// /api/observer/identify`): the loop hands its rig to [`identify::run`], which drives
    /// each chamber open loop through its range at the loop's own period, publishes the state
    /// and the records of every cycle meanwhile, and stops at the e-stop or a stop. Then the loop
    /// takes the rig back: vented, the setpoints at zero (what was asked meanwhile is not what
    /// the operator wants now), the supervisor's checks started afresh, and the observer on the
    /// new curves if the run learned them. The answer goes to `shared`.
    fn identify(&mut self, request: u64) {
        let started = self.clock.now_s();
        let shared = Arc::clone(&self.shared);
        shared.setpoints.set(Setpoints::default());
        let Some(before) = shared.state.load() else {
            shared.answer_identify(request, Err("the loop has not run a cycle yet".into()));
            return;
        };
        let stats = &mut self.stats;
        let mut watch = |readings: &[PressureReading; 4], commands: &[ValveCommand; 4]| {
            let now = readings.iter().map(|r| r.time_s).fold(before.time_s, f64::max);
            stats.cycles += 1;
            stats.last_s = now;
            let measured = readings.map(|r| r.pressure_pa);
            let mut state = before;
            state.time_s = now;
            state.mode = Mode::Manual;
            state.pressure_pa = measured;
            state.valid = readings.map(|r| r.valid);
            state.setpoint_pa = [0.0; 4];
            state.valves = *commands;
            state.cycles = stats.cycles;
            shared.state.store(Some(state));
            if stats.cycles % 25 == 0 {
                shared.stats.store(*stats);
            }
            shared.record(Sample {
                time_s: now,
                measured_pa: measured,
                setpoint_pa: [0.0; 4],
                valves: *commands,
            });
            !(shared.estop_pressed() || shared.stopping())
        };
        let result = identify::run(
            &mut self.rig,
            self.clock.as_ref(),
            &self.cfg,
            self.max_pa,
            &mut |c| shared.set_identifying(Some(c)),
            &mut watch,
        );
        // The run leaves the chambers vented and the supply shut (and the vacuum as it was: a
        // held load is not dropped).
        self.last_commands = [ValveCommand::VENT; 4];
        self.supply_open = Some(false);
        self.supervisor.resume();
        let answer = result
            .and_then(|id| {
                let observers = id.curves.observers(&self.cfg, self.max_pa)?;
                self.supervisor.start_observers(observers);
                Ok((id.curves, self.clock.now_s() - started))
            })
            .map_err(|e| e.to_string());
        for pid in &mut self.pids {
            pid.reset(0.0);
        }
        shared.setpoints.set(Setpoints::default());
        self.last_time = None;
        self.heartbeat_at = self.clock.now_s();
        // The diagnostics show the new curves before the answer says they are in use (the loop
        // publishes its observers only every 25 cycles otherwise).
        shared.observer.store(self.observer_models());
        shared.answer_identify(request, answer);
    }

    /// Runs on the calling thread until `shared.stop`, sleeping to absolute deadlines.
    pub fn run(mut self) {
        let period = self.cfg.period_s();
        let spin = self.cfg.spin_us * 1e-6;
        let mut deadline = self.clock.now_s() + period;
        while !self.shared.stopping() {
            if spin > 0.0 {
                self.clock.sleep_until(deadline - spin);
                while self.clock.now_s() < deadline {
                    std::hint::spin_loop();
                }
            } else {
                self.clock.sleep_until(deadline);
            }
            if self.serve_identify_request() {
                deadline = self.clock.now_s() + period;
                continue;
            }
            let woke = self.clock.now_s();
            let start = std::time::Instant::now();
            self.process();
            let compute_us = start.elapsed().as_secs_f64() * 1e6;
            self.record_timing((woke - deadline) * 1e6, compute_us, woke);
            deadline += period;
            // After a long stall, skip the missed deadlines rather than run a burst of cycles.
            let now = self.clock.now_s();
            if now > deadline + period {
                deadline = now + period;
            }
        }
        self.shared.stats.store(self.stats);
        self.vent();
    }
}

impl<R: Pneumatics + Gripper> Drop for ControlLoop<R> {
    fn drop(&mut self) {
        self.vent();
    }
}
