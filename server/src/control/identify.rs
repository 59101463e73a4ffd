//! The observer's identification run: each chamber in turn filled and vented through its range,
//! open loop, at a few openings, while an observer learns its fill and vent curves from the
//! readings exactly as the loop's observer learns them in use. `softarm doctor --backend modbus
//! --identify-observer FILE` runs it on the rig and writes the curves; `serve` starts from them
//! (`control.observer_curves`). Nothing of the robot is assumed: a chamber that does not fill or
//! vent ends the run with the reason.
//!
//! In use, a bin of a curve counts once its valve has moved the chamber by twice the bin's width
//! there (or `observer_learn_pa`): one pass teaches nothing. The run makes `OPENINGS.len()`
//! passes each way, the last ones slow, so that the narrow bins at the bottom see several
//! stretches, and more while the curves have gaps and the passes fill them.

use super::noise::Noise;
use super::observer::curves::{CurvesFileError, ObserverCurves, FORMAT};
use super::observer::ChamberObserver;
use super::ControlConfig;
use serde::Serialize;
use softarm_hardware::rig::{Chamber, Clock, Pneumatics, PressureReading, RigError, ValveCommand};

/// The valve openings of the passes, one fill and one vent each.
pub const OPENINGS: [f64; 4] = [1.0, 0.6, 0.35, 0.2];
/// Then, until each curve is learned in `COVERED` of the bins the passes crossed, more passes
/// at these openings in turn, for as long as each teaches a bin more (a chamber that fills fast
/// crosses a bin in less than a stretch: these are slow, just above what the observer counts as
/// a trickle, and they vary, so that the stretches fall across the bins differently each time).
const EXTRA_OPENINGS: [f64; 6] = [0.12, 0.15, 0.13, 0.17, 0.14, 0.16];
const COVERED: f64 = 0.8;
/// A fill stops at this fraction of the chamber's limit.
pub const TOP_OF_LIMIT: f64 = 1.0;
/// A vent stops at this fraction of the observer's floor.
const BOTTOM_OF_FLOOR: f64 = 0.9;
/// A pass ends once it has moved its chamber less than `fill_min_rise_pa` in this long, s, and
/// after this long in any case.
const STALL_S: f64 = 1.0;
/// A fill stops where this long more at its last rate would reach the top, s: a reading comes
/// this late, or the console stalls this long, and the chamber still stays under its limit.
const LOOKAHEAD_S: f64 = 0.015;
/// On a clock that can stall (`Clock::can_stall`: the wall clock, not a virtual one), a fill's
/// inlet is halved whenever the console stalling this long, s, with it open at the
/// fastest rate per unit opening the pass has seen, would carry the chamber past its limit plus
/// the margin: a loaded machine stalls a process (the console, or a device's simulator) for tens
/// of milliseconds and now and then for more, and a fast chamber read through a link fills a
/// kilopascal in a few (CI: the Modbus peer's sPAM, at 240 kPa/s, passed it by 41 Pa after a
/// stall of about 30 ms; with a 60 ms guard, by 63 Pa after one of about 80).
const STALL_GUARD_S: f64 = 0.2;
/// A fill's rate per unit opening is taken over this long at least, s (a rate from one
/// reading to the next is mostly the sensor's noise).
const RATE_WINDOW_S: f64 = 0.02;
/// The guard halves an inlet no further than this: below `observer::QUIET` (0.1) the observer
/// learns nothing from a stretch, and with 0.06 a loaded check's peer learned only 7.7 kPa of
/// an sPAM's fill curve (its test asks for 8).
const GUARDED_FLOOR: f64 = 0.12;
/// A pass holds its chamber (valves shut) once no fresh reading has come for this long, s, and
/// ends with no reading once none has for `NO_FRESH_READING_S`.
const STALE_S: f64 = 0.2;
/// How much of its peak the gap between fresh samples keeps from one sample to the next.
const GAP_HOLD: f64 = 0.9;
const NO_FRESH_READING_S: f64 = 5.0;
const PASS_TIMEOUT_S: f64 = 30.0;
/// How long the chambers rest, vented, before the run and between chambers, s.
const REST_S: f64 = 1.0;
/// How long each sensor's noise is sampled at rest, at the end of the run, s (as `softarm
/// doctor` samples it on a rig).
const NOISE_S: f64 = 2.0;

/// Why an identification run failed, or the curves file it reads or writes.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// The curves file, or curves that no observer can start from.
    #[error(transparent)]
    File(#[from] CurvesFileError),
    /// The rig refused: `doing` says what the run asked of it.
    #[error("{doing}: {source}")]
    Rig { doing: &'static str, source: RigError },
    #[error("{chamber}: {valve} {percent:.0} % open for {seconds:.1} s moved it only {moved_pa:.0} Pa (supply, valve driver or wiring)")]
    DidNotMove {
        chamber: &'static str,
        valve: &'static str,
        percent: f64,
        seconds: f64,
        moved_pa: f64,
    },
    #[error("{0}: the sensor reads no valid pressure")]
    NoReading(&'static str),
    #[error("{0}: no fresh reading for {NO_FRESH_READING_S:.0} s (the link or the DAQ stopped answering)")]
    NoFreshReading(&'static str),
    #[error("{chamber}: {pressure_pa:.0} Pa, past its limit plus margin ({limit_pa:.0} Pa)")]
    PastLimit {
        chamber: &'static str,
        pressure_pa: f64,
        limit_pa: f64,
    },
    #[error("a chamber was left out")]
    LeftOut,
    /// Its watcher ended it: the e-stop was pressed, or the console is stopping.
    #[error("stopped: the e-stop was pressed, or the console is stopping (the chambers are vented)")]
    Stopped,
    #[error("the robot's model: {0}")]
    Model(#[from] softarm_hardware::model::ModelError),
}

/// Where the observer's curves came from at this start, as `GET /api/diagnostics` (key
/// `observer_curves`) and the page say it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
#[serde(tag = "origin", rename_all = "snake_case")]
pub enum CurvesOrigin {
    /// Read from `control.observer_curves` (`doctor --identify-observer` wrote them on the rig).
    Loaded { path: String },
    /// Identified on the sim backend: this run on a simulated robot of the config's, on a
    /// virtual clock (it sees the robot's readings only), or an earlier start's run of the same
    /// config and build, read back from its cache in `server.data_dir`.
    Identified {
        path: String,
        /// From the cache (`took_s` is then the time to read it).
        cached: bool,
        /// What it added to the start, s.
        took_s: f64,
    },
    /// Identified on this console's robot since its start, as the operator asked
    /// (`POST /api/observer/identify`, the page's "Identify now"), and written to `path`.
    IdentifiedNow { path: String, took_s: f64 },
    /// None: the observer learns the curves from the chambers' own moves, from nothing.
    Missing { why: String },
}

/// What the run did with one chamber.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChamberRun {
    pub chamber: Chamber,
    /// The highest reading reached, Pa, and how long the chamber's passes took, s.
    pub top_pa: f64,
    pub took_s: f64,
    /// Bins of the fill and of the vent curve now in use.
    pub fill_bins: usize,
    pub vent_bins: usize,
}

/// The run's result: the curves, and what it did with each chamber.
#[derive(Debug, Clone)]
pub struct Identification {
    pub curves: ObserverCurves,
    pub runs: [ChamberRun; 4],
    /// Each sensor's noise at rest, measured at the end of the run (the curves keep its repeat
    /// rate: the loop's stuck rule starts from it).
    pub noise: [Noise; 4],
}

/// How long the run takes at most, s (for the announcement).
pub fn longest_s() -> f64 {
    REST_S + 4.0 * (REST_S + 2.0 * (OPENINGS.len() + EXTRA_OPENINGS.len()) as f64 * PASS_TIMEOUT_S) + NOISE_S
}

/// One open-loop run on `rig`: its chambers vented but the one under way, whose valves open by
/// turns. `progress` is told each chamber as it starts, and `watch` is shown each cycle's
/// readings and the commands written on them: the run ends ([`IdentifyError::Stopped`], the rig
/// vented) at the first cycle it answers false (the console's loop publishes its state through
/// it, and stops at the e-stop; `|_, _| true` watches nothing). The rig is left vented, the
/// supply shut.
pub fn run(
    rig: &mut dyn Pneumatics,
    clock: &dyn Clock,
    cfg: &ControlConfig,
    limits_pa: [f64; 4],
    progress: &mut dyn FnMut(Chamber),
    watch: &mut dyn FnMut(&[PressureReading; 4], &[ValveCommand; 4]) -> bool,
) -> Result<Identification, IdentifyError> {
    let at_s = clock.now_s();
    let mut run = Run {
        rig,
        clock,
        cfg,
        limits_pa,
        observers: limits_pa.map(ChamberObserver::new),
        per_unit: [0.0; 4],
        last_time: [f64::NEG_INFINITY; 4],
        pressures_pa: [0.0; 4],
        commands: [ValveCommand::VENT; 4],
        at_s,
        watch,
    };
    let result = run.all(progress);
    let _ = run.rig.vent_all();
    let _ = run.rig.set_supply(false);
    let (runs, noise) = result?;
    for o in &mut run.observers {
        o.settle();
    }
    let [backbone, spam1, spam2, spam3] = run.observers.map(|o| o.curves(cfg));
    let runs = std::array::from_fn(|i| {
        let (fill_bins, vent_bins) = run.observers[i].learned_bins(cfg);
        ChamberRun {
            fill_bins,
            vent_bins,
            ..runs[i]
        }
    });
    Ok(Identification {
        curves: ObserverCurves {
            format: FORMAT.into(),
            backbone,
            spam1,
            spam2,
            spam3,
            sensor_repeat_rate: Some(noise.map(|n| n.repeat_rate)),
        },
        runs,
        noise,
    })
}

struct Run<'a> {
    rig: &'a mut dyn Pneumatics,
    clock: &'a dyn Clock,
    cfg: &'a ControlConfig,
    limits_pa: [f64; 4],
    observers: [ChamberObserver; 4],
    /// Each chamber's fastest fill per unit opening yet, Pa/s (see `pass`).
    per_unit: [f64; 4],
    last_time: [f64; 4],
    /// Each chamber's newest fresh reading, Pa.
    pressures_pa: [f64; 4],
    commands: [ValveCommand; 4],
    /// When the last cycle began, s.
    at_s: f64,
    watch: &'a mut dyn FnMut(&[PressureReading; 4], &[ValveCommand; 4]) -> bool,
}

/// Where a pass ends: a fill at a pressure, a vent at one.
#[derive(Debug, Clone, Copy)]
enum Until {
    Above(f64),
    Below(f64),
}

impl Run<'_> {
    fn all(&mut self, progress: &mut dyn FnMut(Chamber)) -> Result<([ChamberRun; 4], [Noise; 4]), IdentifyError> {
        self.rig.set_supply(true).map_err(|source| IdentifyError::Rig {
            doing: "opening the supply",
            source,
        })?;
        self.rest(REST_S)?;
        let mut runs = Vec::with_capacity(4);
        for c in Chamber::ALL {
            progress(c);
            let started = self.clock.now_s();
            let (top, bottom) = (
                TOP_OF_LIMIT * self.limits_pa[c.index()],
                BOTTOM_OF_FLOOR * self.cfg.observer_floor_pa,
            );
            let mut top_pa: f64 = 0.0;
            let mut learned = 0;
            for (k, u) in OPENINGS.into_iter().chain(EXTRA_OPENINGS).enumerate() {
                top_pa = top_pa.max(self.pass(c, ValveCommand { inlet: u, exhaust: 0.0 }, Until::Above(top))?);
                self.pass(c, ValveCommand { inlet: 0.0, exhaust: u }, Until::Below(bottom))?;
                // The fewer of the two curves' bins learned, against the bins the passes crossed.
                let (now, crossed) = (self.learned(c), self.observers[c.index()].bins_to(self.cfg, top_pa));
                let enough = now as f64 >= COVERED * crossed as f64;
                if k + 1 >= OPENINGS.len() && (enough || (k >= OPENINGS.len() && now <= learned)) {
                    break;
                }
                learned = now;
            }
            runs.push(ChamberRun {
                chamber: c,
                top_pa,
                took_s: self.clock.now_s() - started,
                fill_bins: 0,
                vent_bins: 0,
            });
            self.rest(REST_S)?;
        }
        let runs = runs.try_into().map_err(|_| IdentifyError::LeftOut)?;
        Ok((runs, self.noise()?))
    }

    /// Every chamber vented for [`NOISE_S`], each sensor's fresh readings kept: its noise at
    /// rest, as `softarm doctor` measures it on a rig.
    fn noise(&mut self) -> Result<[Noise; 4], IdentifyError> {
        let mut readings: [Vec<f64>; 4] = Default::default();
        let end = self.clock.now_s() + NOISE_S;
        while self.clock.now_s() < end {
            let seen = self.last_time;
            self.cycle(None)?;
            for (i, r) in readings.iter_mut().enumerate() {
                if self.last_time[i] != seen[i] {
                    r.push(self.pressures_pa[i]);
                }
            }
        }
        Ok(readings.map(|r| Noise::measure(&r)))
    }

    /// How many bins of the less learned of chamber `c`'s two curves are learned, counting what
    /// is still provisional.
    fn learned(&self, c: Chamber) -> usize {
        let mut probe = self.observers[c.index()];
        probe.settle();
        let (fill, vent) = probe.learned_bins(self.cfg);
        fill.min(vent)
    }

    /// Every chamber vented for `seconds`.
    fn rest(&mut self, seconds: f64) -> Result<(), IdentifyError> {
        let end = self.clock.now_s() + seconds;
        while self.clock.now_s() < end {
            self.cycle(None)?;
        }
        Ok(())
    }

    /// Holds `command` on chamber `c` (a fill's inlet halved near the top as
    /// [`STALL_GUARD_S`] says) until `until`, or until it stalls (a fill nearing the
    /// supply, a vent nearing the atmosphere: it moved less than `fill_min_rise_pa` in the last
    /// `STALL_S`, the film tube unfolded), for at most `PASS_TIMEOUT_S`; the reading at the end (the highest, for a fill).
    fn pass(&mut self, c: Chamber, command: ValveCommand, until: Until) -> Result<f64, IdentifyError> {
        let start = self.clock.now_s();
        let min_move = self.cfg.fill_min_rise_pa;
        let (mut first, mut mark) = (None, None);
        // The last reading that changed (its pressure and sample time), the rise it brought and
        // the rate of that rise: a fill stops where two more such rises, or `LOOKAHEAD_S` more
        // at that rate, would take it past the top, so that a fast chamber read through a slow
        // link (a reading repeats until the next arrives), or a reading that comes late, does
        // not carry it past its limit meanwhile.
        let (mut last, mut rise, mut rate): (Option<(f64, f64)>, f64, f64) = (None, 0.0, 0.0);
        // When a fresh sample last came (the console's clock), and the time the pass has spent
        // held for want of one: a link or a device that stops answering leaves the chamber
        // held, valves shut, and the pass's clocks stopped, until its readings come back.
        let (mut sample_seen, mut fresh_at, mut held_s, mut before) = (f64::NAN, start, 0.0, start);
        // The gap between fresh samples, held at its recent peak: a fill also stops where twice
        // that gap at its last rate would reach the top (a peer that answers late now and then
        // will again).
        let mut gap_s: f64 = 0.0;
        // The fill's inlet as the stall guard leaves it, and the chamber's rate per unit opening,
        // Pa/s: the peak over `RATE_WINDOW_S` of its passes so far, learned while a pass's inlet
        // is as asked (past the film's unfolding a fill slows as it rises, so the peak errs
        // toward a faster chamber).
        let (mut open, mut window) = (command, None);
        let ceiling_pa = self.limits_pa[c.index()] + self.cfg.pressure_margin_pa;
        let guard_s = if self.clock.can_stall() { STALL_GUARD_S } else { 0.0 };
        loop {
            let stale_s = self.clock.now_s() - fresh_at;
            let held = stale_s > STALE_S;
            let (p, sampled_s) = self.cycle(Some((c, if held { ValveCommand::HOLD } else { open })))?;
            let wall = self.clock.now_s();
            if sampled_s != sample_seen {
                if sampled_s > sample_seen {
                    gap_s = (sampled_s - sample_seen).max(GAP_HOLD * gap_s);
                }
                (sample_seen, fresh_at) = (sampled_s, wall);
            }
            if held {
                held_s += wall - before;
                before = wall;
                if stale_s > NO_FRESH_READING_S {
                    return Err(IdentifyError::NoFreshReading(c.name()));
                }
                continue;
            }
            before = wall;
            let now = wall - held_s;
            match last {
                Some((q, q_s)) if q != p => {
                    rise = (p - q).max(0.0);
                    rate = if sampled_s > q_s { rise / (sampled_s - q_s) } else { 0.0 };
                    last = Some((p, sampled_s));
                }
                Some(_) => {}
                None => last = Some((p, sampled_s)),
            }
            // (Only where the guard works: on a virtual clock the rate is not needed.)
            if guard_s > 0.0 && matches!(until, Until::Above(_)) {
                let (w_pa, w_s) = *window.get_or_insert((p, sampled_s));
                if sampled_s - w_s >= RATE_WINDOW_S {
                    if open == command {
                        let rate = (p - w_pa) / (sampled_s - w_s) / command.inlet;
                        self.per_unit[c.index()] = self.per_unit[c.index()].max(rate);
                    }
                    window = Some((p, sampled_s));
                }
                let per_unit = self.per_unit[c.index()];
                while open.inlet > GUARDED_FLOOR && per_unit * open.inlet * guard_s > ceiling_pa - p {
                    open.inlet = (0.5 * open.inlet).max(GUARDED_FLOOR);
                }
            }
            let ahead = (2.0 * rise).max(rate * LOOKAHEAD_S.max(2.0 * gap_s));
            let from = *first.get_or_insert(p);
            let (mark_s, mark_pa) = *mark.get_or_insert((now, p));
            // (A film tube below `fill_check_from_pa` is still unfolding: it fills slowly at first.)
            let unfolding = matches!(until, Until::Above(_)) && p < self.cfg.fill_check_from_pa;
            let stalled = now - mark_s >= STALL_S && (p - mark_pa).abs() < min_move && !unfolding;
            if now - mark_s >= STALL_S {
                mark = Some((now, p));
            }
            let (reached, moved, what) = match until {
                Until::Above(top) => (p + ahead >= top, p - from, "the inlet"),
                Until::Below(bottom) => (p <= bottom, from - p, "the exhaust"),
            };
            if reached {
                return Ok(p);
            }
            if stalled || now - start >= PASS_TIMEOUT_S {
                if moved < min_move {
                    let u = command.inlet.max(command.exhaust);
                    return Err(IdentifyError::DidNotMove {
                        chamber: c.name(),
                        valve: what,
                        percent: u * 100.0,
                        seconds: now - start,
                        moved_pa: moved,
                    });
                }
                // Slower than it might be, but it moved: the curves cover what it reached.
                return Ok(p);
            }
        }
    }

    /// One period: the readings judged and learned from, the commands written (`active`'s on
    /// its chamber, every other vented); the active chamber's reading and its sample time, s.
    fn cycle(&mut self, active: Option<(Chamber, ValveCommand)>) -> Result<(f64, f64), IdentifyError> {
        let now = self.clock.now_s();
        let dt = (now - self.at_s).max(0.0);
        self.at_s = now;
        let readings = self.rig.read_pressures().map_err(|source| IdentifyError::Rig {
            doing: "reading the sensors",
            source,
        })?;
        for c in Chamber::ALL {
            let (i, r) = (c.index(), readings[c.index()]);
            if !r.valid || !r.pressure_pa.is_finite() {
                return Err(IdentifyError::NoReading(c.name()));
            }
            // Where the loop itself would vent: the chamber's limit plus the margin.
            let limit_pa = self.limits_pa[i] + self.cfg.pressure_margin_pa;
            if r.pressure_pa > limit_pa {
                return Err(IdentifyError::PastLimit {
                    chamber: c.name(),
                    pressure_pa: r.pressure_pa,
                    limit_pa,
                });
            }
            self.observers[i].command(self.commands[i], dt);
            if r.time_s != self.last_time[i] {
                self.last_time[i] = r.time_s;
                self.pressures_pa[i] = r.pressure_pa;
                // The lag as configured: a stall's measured delay, held for seconds, would leave a
                // starved identification's short fills unlearned (its own stall rules hold it).
                self.observers[i].observe(self.cfg, r.pressure_pa, true, 0.0);
            }
        }
        self.commands = [ValveCommand::VENT; 4];
        if let Some((c, command)) = active {
            self.commands[c.index()] = command;
        }
        self.rig
            .write_valves(&self.commands)
            .map_err(|source| IdentifyError::Rig {
                doing: "writing the valves",
                source,
            })?;
        if !(self.watch)(&readings, &self.commands) {
            return Err(IdentifyError::Stopped);
        }
        // At the loop's own period: the observer's lags and windows are the loop's.
        self.clock.sleep_until(now + self.cfg.period_s());
        Ok(active.map_or((0.0, now), |(c, _)| {
            let r = readings[c.index()];
            (r.pressure_pa, r.time_s)
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softarm_hardware::rig::VirtualClock;
    use std::sync::Arc;

    /// The end-to-end tests' Modbus peer (`tests/peers/pneumatic_plant.py`) on a virtual clock:
    /// each chamber fills from a 60 kPa supply as `dp/dt = 6 u_in (supply - p)` and vents as
    /// `6 u_out p`, solved exactly. Every `stall_every`-th reading, the console stalls
    /// `stall_s` between the reading and its write, the valves as they were.
    struct StallingPeer {
        clock: Arc<VirtualClock>,
        at_s: f64,
        pressures_pa: [f64; 4],
        commands: [ValveCommand; 4],
        reads: u64,
        stall_every: u64,
        stall_s: f64,
    }

    impl StallingPeer {
        fn advance(&mut self) {
            let dt = self.clock.now_s() - self.at_s;
            self.at_s = self.clock.now_s();
            for (p, c) in self.pressures_pa.iter_mut().zip(self.commands) {
                let (a, b) = (6.0 * c.inlet, 6.0 * c.exhaust);
                if a + b > 0.0 {
                    let eq = a * 60e3 / (a + b);
                    *p = eq + (*p - eq) * (-(a + b) * dt).exp();
                }
            }
        }
    }

    /// The peer's virtual clock, as one that can stall (the peer stalls it).
    struct StallingClock(Arc<VirtualClock>);

    impl Clock for StallingClock {
        fn now_s(&self) -> f64 {
            self.0.now_s()
        }

        fn sleep_until(&self, deadline_s: f64) {
            self.0.sleep_until(deadline_s);
        }
    }

    impl Pneumatics for StallingPeer {
        fn read_pressures(&mut self) -> Result<[PressureReading; 4], RigError> {
            self.advance();
            let time_s = self.at_s;
            let readings = self.pressures_pa.map(|pressure_pa| PressureReading {
                pressure_pa,
                time_s,
                valid: true,
            });
            self.reads += 1;
            if self.reads.is_multiple_of(self.stall_every) {
                self.clock.advance(self.stall_s);
            }
            Ok(readings)
        }

        fn write_valves(&mut self, commands: &[ValveCommand; 4]) -> Result<(), RigError> {
            self.advance();
            self.commands = *commands;
            Ok(())
        }
    }

    #[test]
    fn a_console_that_stalls_as_a_fast_chamber_fills_keeps_it_under_its_limit_plus_margin() {
        let cfg = crate::config::load(&[]).unwrap().control;
        let limits_pa = [30e3, 20e3, 20e3, 20e3];
        // At 20 kPa the peer's sPAM fills at 240 kPa/s wide open: a 40 ms stall is 9.6 kPa. One
        // comes every so many cycles, a different count each run, so that some fall where a
        // fill stops (without the guard, two of these five runs pass 23 kPa). Stalls of 120-150 ms
        // leave the curves unlearned (a stretch must hold steady), but not the chamber past
        // its limit plus margin.
        for (stall_s, stall_every) in
            [37, 43, 50, 61, 71]
                .map(|n| (0.04, n))
                .into_iter()
                .chain([(0.12, 37), (0.15, 61), (0.15, 97)])
        {
            let clock = VirtualClock::new();
            let mut peer = StallingPeer {
                clock: clock.clone(),
                at_s: 0.0,
                pressures_pa: [0.0; 4],
                commands: [ValveCommand::VENT; 4],
                reads: 0,
                stall_every,
                stall_s,
            };
            let id = run(
                &mut peer,
                &StallingClock(clock),
                &cfg,
                limits_pa,
                &mut |_| {},
                &mut |_, _| true,
            )
            .unwrap_or_else(|e| panic!("a {stall_s} s stall every {stall_every} cycles: {e}"));
            if stall_s < 0.1 {
                for r in id.runs {
                    assert!(r.top_pa > 0.9 * limits_pa[r.chamber.index()], "{r:?}");
                    assert!(r.fill_bins > 0 && r.vent_bins > 0, "{r:?}");
                }
            }
        }
    }
}
