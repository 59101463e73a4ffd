//! The safety supervisor: between the sensors and the valves, inside the control cycle.
//!
//! It decides each chamber's fate each cycle: controlled, held, or vented. Overpressure and
//! sensor faults vent their chamber and latch; the e-stop vents everything and latches; a stale
//! setpoint source holds; overruns in a row latch a fault. Only `reset` releases latches, and
//! only once no fault condition remains.

use super::noise::SensorRuns;
use super::observer::delay::ReadingDelay;
use super::observer::{ChamberModel, ChamberObserver, Verdict};
use super::ControlConfig;
use softarm_hardware::rig::{Chamber, PressureReading, ValveCommand};

/// A fault the supervisor raised. `Copy` and fixed-size, so it crosses to the async side without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultCode {
    Overpressure(Chamber),
    SensorInvalid(Chamber),
    SensorStuck(Chamber),
    SensorRate(Chamber),
    RigError,
    /// The DAQ's readings are older than the link timeout.
    SensorLink,
    SetpointStale,
    Overruns,
    /// A chamber cannot rise with its inlet open: the supply has failed.
    Supply(Chamber),
    /// A chamber rises while its exhaust is open and its inlet closed: the inlet is stuck open.
    ValveStuck(Chamber),
    /// The pneumatic observer: less air than the valves explain (a leak, or a sensor drifting low).
    Leak(Chamber),
    /// More air than the valves explain (an exhaust stuck closed or blocked, an inlet leaking
    /// by, or a sensor drifting high).
    ExhaustBlocked(Chamber),
}

impl FaultCode {
    pub fn code(&self) -> &'static str {
        match self {
            FaultCode::Overpressure(_) => "overpressure",
            FaultCode::SensorInvalid(_) => "sensor_invalid",
            FaultCode::SensorStuck(_) => "sensor_stuck",
            FaultCode::SensorRate(_) => "sensor_rate",
            FaultCode::RigError => "rig_error",
            FaultCode::SensorLink => "sensor_link",
            FaultCode::SetpointStale => "setpoint_stale",
            FaultCode::Overruns => "overruns",
            FaultCode::Supply(_) => "supply",
            FaultCode::ValveStuck(_) => "valve_stuck",
            FaultCode::Leak(_) => "leak",
            FaultCode::ExhaustBlocked(_) => "exhaust_blocked",
        }
    }

    pub fn message(&self) -> String {
        match self {
            FaultCode::Overpressure(c) => format!("{} over its pressure limit: vented", c.name()),
            FaultCode::SensorInvalid(c) => format!("{} pressure sensor out of range or NaN: chamber vented", c.name()),
            FaultCode::SensorStuck(c) => format!("{} pressure sensor stuck while its valves move: chamber vented", c.name()),
            FaultCode::SensorRate(c) => format!("{} pressure changing faster than physically possible: chamber vented", c.name()),
            FaultCode::RigError => "the I/O device stopped answering: all chambers vented".into(),
            FaultCode::SensorLink => "no fresh reading from the DAQ: the link is lost, all chambers vented".into(),
            FaultCode::SetpointStale => "no fresh setpoints from the console: holding pressures".into(),
            FaultCode::Overruns => "the control loop overran repeatedly: all chambers vented".into(),
            FaultCode::ValveStuck(c) => format!("{} rises with its inlet closed and its exhaust open: the inlet is stuck open: supply valve closed, chamber vented", c.name()),
            FaultCode::Supply(c) => format!("{} cannot rise with its inlet open: the air supply has failed (or that inlet is stuck closed): supply valve closed, pressures held", c.name()),
            FaultCode::Leak(c) => format!("{} loses air its valves do not let out: a leak, or its sensor drifting low: chamber vented", c.name()),
            FaultCode::ExhaustBlocked(c) => format!("{} keeps air its valves should let out: its exhaust stuck closed or blocked, an inlet leaking by, or its sensor drifting high: supply valve closed, pressures held", c.name()),
        }
    }

    /// Faults that vent every chamber, not only their own.
    fn global(&self) -> bool {
        matches!(self, FaultCode::RigError | FaultCode::SensorLink | FaultCode::Overruns)
    }
}

/// A latched fault and when it began.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveFault {
    pub code: FaultCode,
    pub since_s: f64,
}

/// Room for every fault that can be active at once: 8 per chamber plus the global ones.
pub const MAX_FAULTS: usize = 8 * 4 + 4;

/// What a chamber does this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Control,
    Hold,
    Vent,
}

#[derive(Debug, Clone)]
pub struct Supervisor {
    pub estop: bool,
    faults: [Option<ActiveFault>; MAX_FAULTS],
    last: [Option<f64>; 4],
    /// When each last reading was sampled (the rig's clock), s.
    last_time: [f64; 4],
    same_count: [u32; 4],
    /// Each sensor's runs of identical fresh readings against its learned noise.
    runs: [SensorRuns; 4],
    pub consecutive_overruns: u32,
    /// Per chamber: since when its inlet has been open well below its setpoint, and the
    /// pressure then (the supply check).
    filling: [Option<(f64, f64)>; 4],
    /// Per chamber: the pressure, smoothed over 20 ms, and its highest value while the inlet
    /// has been open (an open inlet never lets a chamber fall while the supply is there).
    smooth_pa: [Option<f64>; 4],
    peak_with_inlet_open: [Option<f64>; 4],
    /// And its lowest while the inlet has been closed and the exhaust open.
    low_while_venting: [Option<f64>; 4],
    /// Since when each chamber's inlet has been open, and since when it has vented (a command
    /// counts once the readings can show it: the link's delay, measured).
    inlet_open_since: [Option<f64>; 4],
    venting_since: [Option<f64>; 4],
    /// Since when each sensor has read valid values (the checks wait out a start-up's or a
    /// recovered sensor's first readings).
    valid_since: [Option<f64>; 4],
    /// Whether the newest readings are fresh (always, for a rig in the same process).
    pub link_fresh: bool,
    max_pa: [f64; 4],
    /// Each chamber's flow model and residual, and how late the readings show the commands.
    observers: [ChamberObserver; 4],
    delay: ReadingDelay,
}

impl Supervisor {
    pub fn new(max_pa: [f64; 4]) -> Self {
        Self {
            estop: false,
            faults: [None; MAX_FAULTS],
            last: [None; 4],
            last_time: [0.0; 4],
            same_count: [0; 4],
            runs: [SensorRuns::default(); 4],
            consecutive_overruns: 0,
            filling: [None; 4],
            smooth_pa: [None; 4],
            peak_with_inlet_open: [None; 4],
            low_while_venting: [None; 4],
            inlet_open_since: [None; 4],
            venting_since: [None; 4],
            valid_since: [None; 4],
            link_fresh: true,
            max_pa,
            observers: max_pa.map(ChamberObserver::new),
            delay: ReadingDelay::default(),
        }
    }

    pub fn faults(&self) -> impl Iterator<Item = &ActiveFault> {
        self.faults.iter().flatten()
    }

    pub fn has_fault(&self, code: FaultCode) -> bool {
        self.faults().any(|f| f.code == code)
    }

    /// Latches `code`; returns true if it is new.
    fn raise(&mut self, code: FaultCode, now: f64) -> bool {
        if self.has_fault(code) {
            return false;
        }
        if let Some(slot) = self.faults.iter_mut().find(|f| f.is_none()) {
            *slot = Some(ActiveFault { code, since_s: now });
        }
        if code != FaultCode::SetpointStale {
            // What the observers learned in the moments before was perhaps the fault's doing
            // (a failing supply fills no chamber): it does not go into their curves.
            for o in &mut self.observers {
                o.discard_recent();
            }
        }
        true
    }

    fn clear(&mut self, code: FaultCode) {
        for slot in &mut self.faults {
            if slot.is_some_and(|f| f.code == code) {
                *slot = None;
            }
        }
    }

    /// Checks the readings; returns each chamber's action and raises faults. `commands` are
    /// last cycle's valve commands (a sensor that never changes while its valves move is stuck).
    // The hot path's inputs of one cycle, each borrowed where it lives: a struct of them would
    // only be built to be taken apart again.
    #[allow(clippy::too_many_arguments)]
    pub fn check(
        &mut self,
        cfg: &ControlConfig,
        now: f64,
        readings: Option<&[PressureReading; 4]>,
        last_commands: &[ValveCommand; 4],
        targets: &[f64; 4],
        setpoints_fresh: bool,
        dt: f64,
    ) -> [Action; 4] {
        let Some(readings) = readings else {
            self.raise(FaultCode::RigError, now);
            return [Action::Vent; 4];
        };
        self.clear(FaultCode::RigError);
        for chamber in Chamber::ALL {
            let i = chamber.index();
            let r = readings[i];
            self.observers[i].command(last_commands[i], dt);
            if !r.valid || !r.pressure_pa.is_finite() {
                self.raise(FaultCode::SensorInvalid(chamber), now);
                self.last[i] = None;
                self.valid_since[i] = None;
                self.observers[i].restart();
                self.runs[i].restart();
                continue;
            }
            let new_reading = self.last[i].is_none() || r.time_s != self.last_time[i];
            if new_reading && self.last[i].is_some() {
                let gap = r.time_s - self.last_time[i];
                self.delay
                    .fresh(now, r.time_s, gap, cfg.period_s(), cfg.observer_window_s);
            }
            if r.pressure_pa > self.max_pa[i] + cfg.pressure_margin_pa {
                self.raise(FaultCode::Overpressure(chamber), now);
            }
            if let Some(last) = self.last[i] {
                // Between the readings' own sample times (a remote DAQ's come at its own rate),
                // over at least one nominal period: two reads that bunch up after a late cycle
                // are microseconds apart, and their sensor noise alone would look like an
                // impossible rate.
                let span = if r.time_s > self.last_time[i] {
                    r.time_s - self.last_time[i]
                } else {
                    dt
                };
                if ((r.pressure_pa - last) / span.max(cfg.period_s())).abs() > cfg.max_rate_pa_per_s {
                    self.raise(FaultCode::SensorRate(chamber), now);
                }
                let moving = last_commands[i].inlet > 0.3 || last_commands[i].exhaust > 0.3;
                if r.pressure_pa == last && moving {
                    self.same_count[i] += 1;
                } else if r.pressure_pa != last {
                    self.same_count[i] = 0;
                }
                if self.same_count[i] >= cfg.stuck_cycles {
                    self.raise(FaultCode::SensorStuck(chamber), now);
                }
            }
            if new_reading {
                // A live sensor's noise changes its reading: learned where only noise can (the
                // valves shut), a run of repeats longer than that noise makes is a stuck sensor,
                // whatever the valves do. (A noise-free sensor repeats at rest, and is judged
                // by `stuck_cycles` alone.)
                let at_rest = last_commands[i].inlet < 0.1 && last_commands[i].exhaust < 0.1;
                let learn = at_rest && !self.has_fault(FaultCode::SensorStuck(chamber));
                self.runs[i].observe(r.pressure_pa, r.time_s, learn);
                if self.runs[i].stuck() {
                    self.raise(FaultCode::SensorStuck(chamber), now);
                }
            }
            self.last[i] = Some(r.pressure_pa);
            self.last_time[i] = r.time_s;
            self.check_fill(cfg, chamber, now, r.pressure_pa, last_commands[i], targets[i], dt);
            if new_reading {
                // Judged only while everything runs normally, past a sensor's first readings.
                let settled = self.valid_since[i].is_some_and(|since| now - since >= cfg.fill_check_s);
                let clean = settled && self.supply_allowed();
                match self.observers[i].observe(cfg, r.pressure_pa, clean, self.delay.held_s()) {
                    _ if !cfg.observer_faults => {}
                    Verdict::Consistent => {}
                    Verdict::Low => {
                        self.raise(FaultCode::Leak(chamber), now);
                    }
                    Verdict::High => {
                        self.raise(FaultCode::ExhaustBlocked(chamber), now);
                    }
                }
            }
        }
        if setpoints_fresh {
            self.clear(FaultCode::SetpointStale);
        } else {
            self.raise(FaultCode::SetpointStale, now);
        }
        if self.consecutive_overruns >= cfg.overrun_fault_after {
            self.raise(FaultCode::Overruns, now);
        }
        if self.estop || self.faults().any(|f| f.code.global()) {
            return [Action::Vent; 4];
        }
        let mut actions = [Action::Control; 4];
        for chamber in Chamber::ALL {
            let own = self.faults().any(|f| match f.code {
                FaultCode::Overpressure(c)
                | FaultCode::SensorInvalid(c)
                | FaultCode::SensorStuck(c)
                | FaultCode::SensorRate(c)
                | FaultCode::ValveStuck(c)
                | FaultCode::Leak(c) => c == chamber,
                _ => false,
            });
            // Without air, venting would only drop what the arm holds; and a chamber that cannot
            // vent is kept where it is by closing the supply.
            let no_supply = self
                .faults()
                .any(|f| matches!(f.code, FaultCode::Supply(_) | FaultCode::ExhaustBlocked(_)));
            if own {
                actions[chamber.index()] = Action::Vent;
            } else if self.has_fault(FaultCode::SetpointStale) || no_supply {
                actions[chamber.index()] = Action::Hold;
            }
        }
        actions
    }

    /// The supply checks, both on the pressure smoothed over 20 ms:
    /// - a chamber that falls by `fill_min_rise_pa` while its inlet is open (and its exhaust
    ///   closed) is emptying backwards into a line with no air: at once;
    /// - an inlet open (half or more) while the chamber is well below its setpoint must fill
    ///   it: one that has not risen by `fill_min_rise_pa` in `fill_check_s` means no air.
    #[allow(clippy::too_many_arguments)]
    fn check_fill(
        &mut self,
        cfg: &ControlConfig,
        chamber: Chamber,
        now: f64,
        raw: f64,
        command: ValveCommand,
        target: f64,
        dt: f64,
    ) {
        /// Well below the setpoint: the PI's inlet is then open for the error, not for noise.
        const BELOW_PA: f64 = 1500.0;
        const SMOOTH_S: f64 = 0.02;
        let i = chamber.index();
        let since = *self.valid_since[i].get_or_insert(now);
        if now - since < cfg.fill_check_s {
            // A DAQ's first readings can jump (registers before their first conversion).
            self.smooth_pa[i] = Some(raw);
            self.filling[i] = None;
            self.peak_with_inlet_open[i] = None;
            self.low_while_venting[i] = None;
            self.inlet_open_since[i] = None;
            self.venting_since[i] = None;
            return;
        }
        let alpha = (dt.max(cfg.period_s()) / SMOOTH_S).min(1.0);
        let pressure = self.smooth_pa[i].map_or(raw, |s| s + alpha * (raw - s));
        self.smooth_pa[i] = Some(pressure);
        let late = self.delay.held_s();
        let inlet_open = command.inlet >= 0.3 && command.exhaust < 0.1 && pressure >= cfg.fill_check_from_pa;
        let inlet_open = held_s(&mut self.inlet_open_since[i], inlet_open, now).is_some_and(|h| h >= late);
        self.peak_with_inlet_open[i] =
            inlet_open.then(|| self.peak_with_inlet_open[i].map_or(pressure, |p| p.max(pressure)));
        // With the supply closed by the console (another fault), no chamber can fill: that is
        // not the supply failing.
        let supply_open = self.supply_allowed();
        if supply_open && self.peak_with_inlet_open[i].is_some_and(|peak| peak - pressure > cfg.fill_min_rise_pa) {
            self.raise(FaultCode::Supply(chamber), now);
        }
        // The other way round: rising while it vents is air coming in through a stuck inlet.
        // (A squeeze of the body moves a chamber's pressure too, so the bar is higher.)
        let venting = command.inlet < 0.1 && command.exhaust >= 0.5;
        let venting = held_s(&mut self.venting_since[i], venting, now).is_some_and(|h| h >= late);
        self.low_while_venting[i] = venting.then(|| self.low_while_venting[i].map_or(pressure, |p| p.min(pressure)));
        if self.low_while_venting[i].is_some_and(|low| pressure - low > cfg.vent_max_rise_pa) {
            self.raise(FaultCode::ValveStuck(chamber), now);
        }
        let demanding = command.inlet >= 0.5
            && command.exhaust < 0.1
            && target - pressure > BELOW_PA
            && pressure >= cfg.fill_check_from_pa;
        self.filling[i] = match self.filling[i] {
            _ if !demanding => None,
            None => Some((now, pressure)),
            Some((since, from)) if now - since >= cfg.fill_check_s => {
                if supply_open && pressure - from < cfg.fill_min_rise_pa {
                    // Bit-identical readings all through the window are not a supply without
                    // air (a real sensor's noise still shows) but a sensor stuck while its
                    // chamber fills: named so now, not `stuck_cycles` later.
                    let identical_s = f64::from(self.same_count[i]) * cfg.period_s();
                    self.raise(
                        if identical_s >= 0.9 * cfg.fill_check_s {
                            FaultCode::SensorStuck(chamber)
                        } else {
                            FaultCode::Supply(chamber)
                        },
                        now,
                    );
                }
                Some((now, pressure))
            }
            window => window,
        };
    }

    /// A cycle whose readings are stale: nothing new to judge. Holds every chamber, or vents
    /// them all after `link_lost` (the readings are older than the link timeout), on the e-stop
    /// or on any global fault.
    pub fn check_stale(&mut self, now: f64, link_lost: bool) -> [Action; 4] {
        if link_lost {
            self.raise(FaultCode::SensorLink, now);
        }
        // The next fresh reading may be far from the last one judged: not a sensor's jump, nor
        // a chamber's.
        self.last = [None; 4];
        self.valid_since = [None; 4];
        for o in &mut self.observers {
            o.restart();
        }
        if self.estop || self.faults().any(|f| f.code.global()) {
            [Action::Vent; 4]
        } else {
            [Action::Hold; 4]
        }
    }

    /// Whether the master supply may be open: regulating, with no latched fault but a stale
    /// setpoint source (which only holds).
    pub fn supply_allowed(&self) -> bool {
        !self.estop && self.link_fresh && self.faults().all(|f| f.code == FaultCode::SetpointStale)
    }

    /// Whether the condition behind a fault still holds, judged from the latest readings.
    fn persists(&self, f: &ActiveFault, readings: Option<&[PressureReading; 4]>, cfg: &ControlConfig) -> bool {
        let Some(r) = readings else { return true };
        match f.code {
            FaultCode::Overpressure(c) => r[c.index()].pressure_pa > self.max_pa[c.index()] + cfg.pressure_margin_pa,
            FaultCode::SensorInvalid(c) => !r[c.index()].valid || !r[c.index()].pressure_pa.is_finite(),
            // A stuck sensor is proven healthy only by changing: it must have moved since.
            FaultCode::SensorStuck(c) => {
                let runs = &self.runs[c.index()];
                self.same_count[c.index()] > 0 || runs.stuck_after().is_some_and(|k| runs.run() >= k / 2)
            }
            FaultCode::SensorLink => !self.link_fresh,
            FaultCode::SensorRate(_) | FaultCode::RigError | FaultCode::Overruns => false,
            FaultCode::SetpointStale
            | FaultCode::Supply(_)
            | FaultCode::ValveStuck(_)
            | FaultCode::Leak(_)
            | FaultCode::ExhaustBlocked(_) => false,
        }
    }

    /// Releases the e-stop and every latched fault, unless a fault's condition persists: then
    /// nothing is released and the first persisting fault is returned. Never allocates.
    pub fn reset(&mut self, readings: Option<&[PressureReading; 4]>, cfg: &ControlConfig) -> Result<(), FaultCode> {
        if let Some(f) = self.faults().find(|f| self.persists(f, readings, cfg)) {
            return Err(f.code);
        }
        self.faults = [None; MAX_FAULTS];
        self.estop = false;
        self.consecutive_overruns = 0;
        self.same_count = [0; 4];
        for r in &mut self.runs {
            r.restart();
        }
        self.filling = [None; 4];
        self.peak_with_inlet_open = [None; 4];
        self.low_while_venting = [None; 4];
        for o in &mut self.observers {
            o.restart();
        }
        Ok(())
    }

    /// The observers start from these (identified) curves.
    pub fn start_observers(&mut self, observers: [ChamberObserver; 4]) {
        self.observers = observers;
    }

    /// The stuck rule starts from each sensor's repeat rate at rest (`control.sensor_repeat_rate`).
    pub fn start_sensor_runs(&mut self, repeat_rates: [f64; 4]) {
        self.runs = repeat_rates.map(SensorRuns::with_prior);
    }

    /// Takes the chambers back after something else drove them (the identification run): the
    /// checks forget the moments before, as at a start; latches, e-stop, curves and noise stand.
    pub fn resume(&mut self) {
        let mut observers = self.observers;
        for o in &mut observers {
            o.restart();
        }
        *self = Self {
            estop: self.estop,
            faults: self.faults,
            runs: self.runs,
            observers,
            ..Self::new(self.max_pa)
        };
    }

    /// Each chamber's flow model and residual, for the diagnostics.
    pub fn observer_models(&self, cfg: &ControlConfig) -> [ChamberModel; 4] {
        std::array::from_fn(|i| {
            let mut model = self.observers[i].model(cfg);
            model.stuck_rule = self.runs[i].rule();
            model
        })
    }
}

/// How long `on` has held, s, with `since` keeping when it began (None: not now).
fn held_s(since: &mut Option<f64>, on: bool, now: f64) -> Option<f64> {
    if !on {
        *since = None;
        return None;
    }
    Some(now - *since.get_or_insert(now))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn readings(p: f64, t: f64) -> [PressureReading; 4] {
        [PressureReading {
            pressure_pa: p,
            time_s: t,
            valid: true,
        }; 4]
    }

    #[test]
    fn an_impossible_rate_is_a_fault_but_noise_between_bunched_reads_is_not() {
        let cfg = crate::config::load(&[]).unwrap().control;
        let hold = [ValveCommand::HOLD; 4];
        let mut s = Supervisor::new([30_000.0; 4]);
        let t = [5_000.0; 4];
        s.check(
            &cfg,
            0.0,
            Some(&readings(5_000.0, 0.0)),
            &hold,
            &t,
            true,
            cfg.period_s(),
        );
        // Two reads 2 us apart after a late cycle: 100 Pa of sensor noise is 5e7 Pa/s over 2 us.
        s.check(&cfg, 2e-6, Some(&readings(5_100.0, 2e-6)), &hold, &t, true, 2e-6);
        assert!(!s.has_fault(FaultCode::SensorRate(Chamber::Backbone)));
        // 15 kPa in one period is no valve's doing.
        s.check(
            &cfg,
            0.002,
            Some(&readings(20_100.0, 0.002)),
            &hold,
            &t,
            true,
            cfg.period_s(),
        );
        assert!(s.has_fault(FaultCode::SensorRate(Chamber::Backbone)));
    }

    /// A noise-free sensor (the Modbus tests' plant reads its model's pressure exactly) repeats
    /// itself at rest: its noise says nothing, so holding still after a move is no stuck sensor.
    /// A noisy one that stops changing is stuck within a few dozen readings.
    #[test]
    fn a_stuck_sensor_is_told_by_its_noise_and_a_noise_free_one_at_rest_is_not_stuck() {
        let cfg = crate::config::load(&[]).unwrap().control;
        let (hold, fill) = (
            [ValveCommand::HOLD; 4],
            [ValveCommand {
                inlet: 0.5,
                exhaust: 0.0,
            }; 4],
        );
        let t = [5_000.0; 4];
        let dt = cfg.period_s();
        let mut s = Supervisor::new([30_000.0; 4]);
        let mut now = 0.0;
        let mut p = 5_000.0;
        let mut run = |s: &mut Supervisor, seconds: f64, commands: &[ValveCommand; 4], step_pa: f64, noise: bool| {
            let mut x: u32 = 0x1234_5678;
            for _ in 0..(seconds / dt) as usize {
                now += dt;
                p += step_pa;
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                let n = if noise { 27.0 * (f64::from(x % 5) - 2.0) } else { 0.0 };
                s.check(&cfg, now, Some(&readings(p + n, now)), commands, &t, true, dt);
            }
        };
        run(&mut s, 3.0, &hold, 0.0, false);
        run(&mut s, 3.0, &fill, 1.0, false);
        run(&mut s, 10.0, &hold, 0.0, false);
        assert!(!s.has_fault(FaultCode::SensorStuck(Chamber::Backbone)));
        let mut noisy = Supervisor::new([30_000.0; 4]);
        run(&mut noisy, 4.0, &hold, 0.0, true);
        assert!(!noisy.has_fault(FaultCode::SensorStuck(Chamber::Backbone)));
        run(&mut noisy, 0.12, &hold, 0.0, false);
        assert!(noisy.has_fault(FaultCode::SensorStuck(Chamber::Backbone)));
    }
}
