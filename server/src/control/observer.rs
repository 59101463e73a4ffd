//! The pneumatic observer: from the valve commands, a flow model predicts how each chamber's
//! pressure should change, and the supervisor holds the sensors to it.
//!
//! **The model is identified, never configured, and not extrapolated.** A chamber's
//! pressure changes, through a valve whose conductance scales with its opening `u`, as
//!
//! ```text
//! dp/dt = u_in F(p) - u_out V(p)
//! ```
//!
//! where `F` (the fill rate at full opening) and `V` (the vent rate) fold in the supply
//! pressure, the valves' conductances and the chamber's volume, and how that volume grows with
//! pressure (a film tube unfolds below a few kPa, and fills ever more slowly as it nears the
//! supply). From pressures alone a conductance and a volume cannot be told apart, so the
//! observer does not pretend to: it learns `F` and `V` themselves, as tables over bins of
//! pressure, from the chamber's own fills and vents. The bins run from `observer_floor_pa` up
//! to past the chamber's limit, narrow at the bottom (where a film tube unfolds and the rates
//! change fast) and wider above (square-root spacing).
//!
//! A stretch of readings with only the inlet open (or only the exhaust), for longer than
//! `observer_lag_s` (a valve that just opened has not yet shown in the reading), within one
//! bin, is a point of that bin's curve: its change over the opening's `u dt`, fitted through
//! the origin by least squares. A bin's rate is used once
//! its valve has moved the chamber by `observer_learn_pa` there; between learned bins it is
//! interpolated, and beyond them it is not guessed (but for one bin): where the observer has
//! not seen a valve move the chamber, it does not judge. The tables go on refining from every
//! stretch in which the chamber agrees with them. `/api/diagnostics` shows each chamber's
//! curves and residual.
//!
//! **Detection.** The observer keeps its own estimate of each chamber's pressure: the model
//! carries it forward from the valve commands, and it is pulled toward the reading with the
//! time constant `observer_window_s`; it starts only from a quiet chamber (both valves nearly
//! closed for `observer_lag_s`: mid-move, a reading lags the commands in flight). The
//! residual is the reading less the estimate, taken
//! against the estimate anywhere in the last `observer_lag_s` (a valve, a sensor and a link
//! take that long to show a command in the reading). Past `observer_tolerance_pa` plus
//! `observer_tolerance_rel` of the recent predicted change it is a fault:
//! - below the prediction (`leak`): the chamber loses air its valves do not let out, a leak or a
//!   sensor drifting low (the loop would inflate the chamber past what it reads);
//! - above it (`exhaust_blocked`): it keeps air its valves should let out, an exhaust stuck
//!   closed or blocked, an inlet leaking by, or a sensor drifting high.
//!
//! While the inlet is open wide, a reading below the estimate is left to the supply check
//! (`supply`), which tells a failed supply from a leak.

use super::ControlConfig;
use softarm_hardware::rig::ValveCommand;

/// Bins of pressure per chamber (serde serialises arrays up to 32 long).
pub const BINS: usize = 32;
/// The bins reach this far past the chamber's limit (the overpressure check trips before).
const TOP_OVER_LIMIT: f64 = 1.25;
/// A stretch of a curve spans at most this long, s.
const CHUNK_S: f64 = 0.02;
/// Openings below this count as closed.
const CLOSED: f64 = 1e-3;
/// Above this inlet opening a cycle is the supply check's, not the observer's.
const WIDE_OPEN: f64 = 0.3;
/// Openings below this count as quiet (a regulator's trickle while it holds, or while it makes
/// up for a leak): a reading then lags its commands by little.
const QUIET: f64 = 0.3;
/// A bin's rate needs at least this many stretches.
const MIN_CHUNKS: u32 = 4;
/// A bin with no rate of its own is interpolated between learned bins at most this far apart.
const MAX_GAP: usize = 4;
/// The estimates kept for the lag window (one per reading: 256 ms at 500 Hz).
const HISTORY: usize = 128;

/// A valve's rate in one bin: the chamber's change over the opening's `u dt`, fitted through
/// the origin by least squares.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Rate {
    uu: f64,
    du: f64,
    /// How far this valve has moved the chamber in this bin, Pa.
    moved_pa: f64,
    chunks: u32,
}

impl Rate {
    fn add(&mut self, u_s: f64, change: f64) {
        self.uu += u_s * u_s;
        self.du += u_s * change;
        self.moved_pa += change.abs();
        self.chunks += 1;
    }

    /// The rate at full opening, Pa/s, once known.
    fn rate(&self, cfg: &ControlConfig) -> Option<f64> {
        (self.moved_pa >= cfg.observer_learn_pa && self.chunks >= MIN_CHUNKS && self.uu > 0.0).then(|| (self.du / self.uu).max(0.0))
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Bin {
    fill: Rate,
    /// The rate of fall.
    vent: Rate,
}

/// Which valve a stretch of readings had open.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Valve {
    Inlet,
    Exhaust,
}

/// The commands since the last reading: how long, and the inlet's and the exhaust's `u dt`, s.
#[derive(Debug, Clone, Copy)]
struct Flows {
    span_s: f64,
    inlet_s: f64,
    exhaust_s: f64,
}

impl Flows {
    /// The one valve open, if only one is.
    fn only(&self) -> Option<Valve> {
        let (inlet, exhaust) = (self.inlet_s > CLOSED * self.span_s, self.exhaust_s > CLOSED * self.span_s);
        match (inlet, exhaust) {
            (true, false) if self.exhaust_s == 0.0 => Some(Valve::Inlet),
            (false, true) if self.inlet_s == 0.0 => Some(Valve::Exhaust),
            _ => None,
        }
    }
}

/// A stretch of one curve being gathered.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Chunk {
    valve: Valve,
    bin: usize,
    start_pa: f64,
    end_pa: f64,
    u_s: f64,
    span_s: f64,
}

/// The bins' edges: square-root spacing from the floor to the top.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bins {
    floor_pa: f64,
    top_pa: f64,
}

impl Bins {
    fn index(&self, p: f64) -> Option<usize> {
        let span = self.top_pa - self.floor_pa;
        (p >= self.floor_pa && p < self.top_pa && span > 0.0).then(|| ((BINS as f64 * ((p - self.floor_pa) / span).sqrt()) as usize).min(BINS - 1))
    }

    fn centre(&self, k: usize) -> f64 {
        self.floor_pa + (self.top_pa - self.floor_pa) * ((k as f64 + 0.5) / BINS as f64).powi(2)
    }
}

/// What the observer knows of one chamber, for the diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ChamberModel {
    /// Each bin's centre, Pa, and its fill and vent rates at full opening, Pa/s (None: not
    /// learned there).
    pub centre_pa: [f64; BINS],
    pub fill: [Option<f64>; BINS],
    pub vent: [Option<f64>; BINS],
    /// The residual now (the reading less the estimate) and the tolerance it is held to, Pa.
    pub residual_pa: f64,
    pub tolerance_pa: f64,
    /// Whether the chamber is judged now (its pressure is where the model knows it).
    pub judged: bool,
}

/// A verdict of the observer on one chamber.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Consistent,
    /// Less air than the valves explain.
    Low,
    /// More air than the valves explain.
    High,
}

/// One chamber's observer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChamberObserver {
    /// The chamber's pressure limit, Pa: the bins reach past it.
    limit_pa: f64,
    bins: [Bin; BINS],
    chunk: Option<Chunk>,
    /// Which valve alone has been open, and for how long (a stretch is learned only once the
    /// lag of its start has passed).
    steady: Option<(Valve, f64)>,
    /// The last pressure judged, and the commands' `u dt` since (a remote DAQ's readings come
    /// at their own rate: the prediction covers the span between two of them).
    last_pa: Option<f64>,
    pending_s: f64,
    pending_in_s: f64,
    pending_out_s: f64,
    /// The observer's estimate of the pressure, Pa, and its recent values with the span each
    /// covered (newest at `history_at`).
    estimate: Option<f64>,
    history: [(f64, f64); HISTORY],
    history_len: usize,
    history_at: usize,
    residual_pa: f64,
    magnitude_pa: f64,
    /// How long both valves have been (nearly) closed: an estimate starts only from a quiet
    /// chamber, whose reading has caught up with its commands.
    quiet_s: f64,
}

impl ChamberObserver {
    pub fn new(limit_pa: f64) -> Self {
        Self { limit_pa, bins: [Bin::default(); BINS], chunk: None, steady: None, last_pa: None, pending_s: 0.0, pending_in_s: 0.0, pending_out_s: 0.0, estimate: None, history: [(0.0, 0.0); HISTORY], history_len: 0, history_at: 0, residual_pa: 0.0, magnitude_pa: 0.0, quiet_s: 0.0 }
    }

    fn layout(&self, cfg: &ControlConfig) -> Bins {
        Bins { floor_pa: cfg.observer_floor_pa, top_pa: (self.limit_pa * TOP_OVER_LIMIT).max(cfg.observer_floor_pa) }
    }

    /// Forgets the last reading and the running residual (after a gap, a fault or a reset);
    /// the identified model stays.
    pub fn restart(&mut self) {
        self.chunk = None;
        self.steady = None;
        self.last_pa = None;
        self.pending_s = 0.0;
        self.pending_in_s = 0.0;
        self.pending_out_s = 0.0;
        self.quiet_s = 0.0;
        self.forget_estimate();
    }

    fn forget_estimate(&mut self) {
        self.estimate = None;
        self.history_len = 0;
        self.residual_pa = 0.0;
        self.magnitude_pa = 0.0;
    }

    /// Notes the command that applies from now for `dt` s (the loop's own period).
    pub fn command(&mut self, command: ValveCommand, dt: f64) {
        let c = command.clamped();
        self.pending_s += dt;
        self.pending_in_s += c.inlet * dt;
        self.pending_out_s += c.exhaust * dt;
    }

    /// A new reading `p` (Pa). `clean` says whether the chamber runs normally: regulated or
    /// held, no fault, the supply open, the reading fresh. Returns the verdict.
    pub fn observe(&mut self, cfg: &ControlConfig, p: f64, clean: bool) -> Verdict {
        let flows = Flows { span_s: self.pending_s.max(f64::MIN_POSITIVE), inlet_s: self.pending_in_s, exhaust_s: self.pending_out_s };
        self.pending_s = 0.0;
        self.pending_in_s = 0.0;
        self.pending_out_s = 0.0;
        let Some(last) = self.last_pa.replace(p) else { return Verdict::Consistent };
        if !clean || p < cfg.observer_floor_pa || last < cfg.observer_floor_pa {
            self.restart();
            self.last_pa = Some(p);
            return Verdict::Consistent;
        }
        // Learning goes on (more of the curves, a wider range), but only from a chamber that
        // agrees with what is known of it.
        if self.residual_pa.abs() < 0.5 * self.tolerance(cfg) {
            self.learn(cfg, last, p, flows);
        } else {
            self.chunk = None;
            self.steady = None;
        }
        self.judge(cfg, last, p, flows)
    }

    fn learn(&mut self, cfg: &ControlConfig, last: f64, p: f64, flows: Flows) {
        let bins = self.layout(cfg);
        let valve = flows.only();
        self.steady = match (valve, self.steady) {
            (Some(v), Some((s, for_s))) if v == s => Some((v, for_s + flows.span_s)),
            (Some(v), _) => Some((v, flows.span_s)),
            (None, _) => None,
        };
        let bin = bins.index(last);
        let settled = self.steady.is_some_and(|(_, for_s)| for_s > cfg.observer_lag_s);
        if self.chunk.is_some_and(|c| Some(c.valve) != valve || Some(c.bin) != bin) || !settled {
            self.close_chunk(cfg);
        }
        let (Some(valve), Some(bin), true) = (valve, bin, settled) else { return };
        let chunk = self.chunk.get_or_insert(Chunk { valve, bin, start_pa: last, end_pa: last, u_s: 0.0, span_s: 0.0 });
        chunk.u_s += if valve == Valve::Inlet { flows.inlet_s } else { flows.exhaust_s };
        chunk.span_s += flows.span_s;
        chunk.end_pa = p;
        if chunk.span_s >= CHUNK_S || bins.index(p) != Some(bin) {
            self.close_chunk(cfg);
        }
    }

    /// Adds the stretch being gathered to its bin's curve.
    fn close_chunk(&mut self, cfg: &ControlConfig) {
        let Some(c) = self.chunk.take() else { return };
        let Some(k) = self.layout(cfg).index(0.5 * (c.start_pa + c.end_pa)) else { return };
        if c.u_s <= 0.0 {
            return;
        }
        let change = c.end_pa - c.start_pa;
        match c.valve {
            Valve::Inlet => self.bins[k].fill.add(c.u_s, change),
            Valve::Exhaust => self.bins[k].vent.add(c.u_s, -change),
        }
    }

    /// A valve's rate at full opening at pressure `p`, Pa/s: its bin's, or interpolated
    /// between the nearest learned bins on either side; None where nothing is known.
    fn rate_at(&self, cfg: &ControlConfig, p: f64, valve: Valve) -> Option<f64> {
        let bins = self.layout(cfg);
        let k = bins.index(p)?;
        let rate = |j: usize| {
            let b = &self.bins[j];
            if valve == Valve::Inlet { b.fill.rate(cfg) } else { b.vent.rate(cfg) }
        };
        let learned = |j: usize| rate(j).map(|r| (bins.centre(j), r));
        // Bins before `split` have their centres at or below `p`.
        let split = if p >= bins.centre(k) { k + 1 } else { k };
        let below = (split.saturating_sub(MAX_GAP)..split).rev().find_map(learned);
        let above = (split..(split + MAX_GAP).min(BINS)).find_map(learned);
        match (below, above) {
            (Some((x0, r0)), Some((x1, r1))) => Some(lerp(x0, r0, x1, r1, p)),
            // On the edge of what is known: within a bin of its own, or in the next one.
            (Some((x, r)), None) | (None, Some((x, r))) if bins.index(x).is_some_and(|j| j.abs_diff(k) <= 1) => Some(r),
            _ => None,
        }
    }

    /// The observer proper: its own estimate of the pressure follows the model from the valve
    /// commands, pulled toward the reading with the time constant `observer_window_s`. The
    /// residual is the reading less the estimate, within the lag window: a sensor that drifts
    /// while the loop holds it shows as the estimate climbing away from it.
    fn judge(&mut self, cfg: &ControlConfig, last: f64, p: f64, flows: Flows) -> Verdict {
        let Flows { span_s: span, inlet_s: u_in_s, exhaust_s: u_out_s } = flows;
        let estimate = self.estimate.unwrap_or(last);
        let inlet = u_in_s > CLOSED * span;
        let exhaust = u_out_s > CLOSED * span;
        self.quiet_s = if u_in_s.max(u_out_s) <= QUIET * span { self.quiet_s + span } else { 0.0 };
        if self.estimate.is_none() && self.quiet_s < cfg.observer_lag_s {
            // Mid-move the reading lags the commands in flight: an estimate started from it
            // would run behind the chamber.
            return Verdict::Consistent;
        }
        let fill = if inlet { self.rate_at(cfg, estimate, Valve::Inlet) } else { Some(0.0) };
        let vent = if exhaust { self.rate_at(cfg, estimate, Valve::Exhaust) } else { Some(0.0) };
        // With both valves closed the chamber should hold, but only where the model knows the
        // chamber (elsewhere a film tube may still be settling).
        let known_here = inlet || exhaust || self.rate_at(cfg, estimate, Valve::Inlet).is_some() || self.rate_at(cfg, estimate, Valve::Exhaust).is_some();
        let (Some(fill), Some(vent), true) = (fill, vent, known_here) else {
            // Where the model knows nothing, the estimate starts again from the reading.
            self.forget_estimate();
            return Verdict::Consistent;
        };
        let predicted = fill * u_in_s - vent * u_out_s;
        let gain = (span / cfg.observer_window_s).min(1.0);
        let mut moved = estimate + predicted;
        if u_in_s > WIDE_OPEN * span && p > moved {
            // Filling wide open, a chamber that rises faster than its curve says takes the
            // supply's air well: no sign of a leak or a blocked exhaust. The estimate follows.
            moved = p;
        }
        self.push_history(moved, span);
        // Against the estimate anywhere within the lag: the one nearest the reading.
        let (lo, hi) = self.history_range(cfg.observer_lag_s);
        self.residual_pa = if p < lo { p - lo } else if p > hi { p - hi } else { 0.0 };
        self.estimate = Some(moved + gain * (p - moved));
        self.magnitude_pa = self.magnitude_pa * (1.0 - gain) + predicted.abs();
        let tolerance = self.tolerance(cfg);
        if self.residual_pa < -tolerance && u_in_s <= WIDE_OPEN * span {
            // (With the inlet open wide, a chamber that does not rise is the supply check's.)
            Verdict::Low
        } else if self.residual_pa > tolerance {
            Verdict::High
        } else {
            Verdict::Consistent
        }
    }

    fn push_history(&mut self, estimate: f64, span: f64) {
        self.history_at = (self.history_at + 1) % HISTORY;
        self.history[self.history_at] = (estimate, span);
        self.history_len = (self.history_len + 1).min(HISTORY);
    }

    /// The lowest and the highest estimate over the last `lag_s` (and at least the newest).
    fn history_range(&self, lag_s: f64) -> (f64, f64) {
        let (mut lo, mut hi, mut covered) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for n in 0..self.history_len {
            let (e, span) = self.history[(self.history_at + HISTORY - n) % HISTORY];
            lo = lo.min(e);
            hi = hi.max(e);
            covered += span;
            if covered >= lag_s {
                break;
            }
        }
        (lo, hi)
    }

    fn tolerance(&self, cfg: &ControlConfig) -> f64 {
        cfg.observer_tolerance_pa + cfg.observer_tolerance_rel * self.magnitude_pa
    }

    pub fn model(&self, cfg: &ControlConfig) -> ChamberModel {
        let bins = self.layout(cfg);
        ChamberModel {
            centre_pa: std::array::from_fn(|k| bins.centre(k)),
            fill: self.bins.map(|b| b.fill.rate(cfg)),
            vent: self.bins.map(|b| b.vent.rate(cfg)),
            residual_pa: self.residual_pa,
            tolerance_pa: self.tolerance(cfg),
            // An estimate exists exactly while the chamber is judged.
            judged: self.estimate.is_some(),
        }
    }
}

fn lerp(x0: f64, y0: f64, x1: f64, y1: f64, x: f64) -> f64 {
    if x1 == x0 {
        return y0;
    }
    y0 + (y1 - y0) * ((x - x0) / (x1 - x0)).clamp(0.0, 1.0)
}

#[cfg(test)]
#[path = "observer_tests.rs"]
mod tests;
