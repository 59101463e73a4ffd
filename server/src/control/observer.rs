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
//! A stretch of readings with only the inlet open (or only the exhaust), at an opening of at
//! least 0.3 that has held within a quarter of itself for longer than `observer_lag_s` (a valve
//! lags its command, and a reading lags the valve), within one bin, is a point of that bin's
//! curve: its change over the opening's `u dt`, fitted through the origin by least squares. A
//! regulator's trickle is not learned from: it opens a valve because a noisy reading came out
//! low, and the next reading's return to the mean would be taken for the valve's doing. A
//! bin's rate is used once its valve has moved the chamber by `observer_learn_pa` there;
//! between learned bins it is interpolated, and beyond them it is not guessed (but for one
//! bin). The tables go on refining from every stretch in which the chamber agrees with them,
//! each a couple of seconds late: a fault found meanwhile throws away what was learned lately
//! (a failing supply would teach a bin a chamber that does not fill). `/api/diagnostics` shows
//! each chamber's curves and residual.
//!
//! **Detection.** The observer keeps two bounds on each chamber's pressure, the least air it
//! can hold and the most: the model carries them forward from the valve commands, and each is
//! pulled toward the reading with the time constant `observer_window_s`. Where a valve's curve
//! is known the two are one estimate; where it is not, each bound assumes only what physics
//! guarantees (an inlet adds air, an exhaust lets it out). They start only from a quiet chamber
//! (both valves nearly closed for `observer_lag_s`: mid-move, a reading lags the commands in
//! flight). The residual is how far the reading strays outside them, taken against each bound
//! anywhere in the last `observer_lag_s` (a valve, a sensor and a link take that long to show a
//! command in the reading). Past `observer_tolerance_pa` plus `observer_tolerance_rel` of the
//! recent predicted change it is a fault:
//! - below the least (`leak`): the chamber loses air its valves do not let out, a leak or a
//!   sensor drifting low (the loop would inflate the chamber past what it reads);
//! - above the most (`exhaust_blocked`): it keeps air its valves should let out, an exhaust
//!   stuck closed or blocked, an inlet leaking by, or a sensor drifting high.
//!
//! Below `observer_floor_pa` a film tube is still flat and nothing is judged, but for a reading
//! that falls there while a bound says the chamber holds more. While the inlet is open wide, a
//! reading below the bounds is left to the supply check (`supply`), which tells a failed supply
//! from a leak.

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
/// up for a leak): a reading then lags its commands by little, and the curves do not learn
/// from it.
const QUIET: f64 = 0.3;
/// An opening that stays within this fraction of where it was counts as steady.
const STEADY_REL: f64 = 0.25;
/// A bin's rate needs at least this many stretches.
const MIN_CHUNKS: u32 = 4;
/// A bin with no rate of its own is interpolated between learned bins at most this far apart.
const MAX_GAP: usize = 4;
/// The time constant of the smoothed reading the bounds take their rates at, s.
const SMOOTH_S: f64 = 0.02;
/// Above what is known of a vent's curve, the bound on the least air takes this many times the
/// rate below (a vent grows with pressure, above a few kPa slowly: by less than half over a
/// chamber's range).
const BEYOND: f64 = 2.0;
/// The estimates kept for the lag window (one per reading: 256 ms at 500 Hz).
const HISTORY: usize = 128;
/// A stretch counts in the curves only after this long, at least, s: a fault found meanwhile
/// (every check but the observer's own finds its fault within a second) throws away what was
/// learned lately, so a failing supply's or a drifting sensor's readings never become a curve.
const PROVISIONAL_S: f64 = 2.0;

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
    fn merge(&mut self, other: &Rate) {
        self.uu += other.uu;
        self.du += other.du;
        self.moved_pa += other.moved_pa;
        self.chunks += other.chunks;
    }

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

/// A side: of a pressure (the bins below it, or above), or of the chamber's pressure (the
/// bound on the least air it holds, or the most).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Below,
    Above,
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
    /// The stretches learned lately, not yet in `bins`: the newest (gathered for `fresh_s`),
    /// and the ones before, which go in once `fresh` has gathered for `PROVISIONAL_S`.
    fresh: [Bin; BINS],
    aging: [Bin; BINS],
    fresh_s: f64,
    chunk: Option<Chunk>,
    /// Which valve alone has been open, at about what opening, and for how long (a stretch is
    /// learned only once the lag of the opening's last change has passed: a valve lags its
    /// command, so as the regulator closes it at the end of a move the air still flowing would
    /// be taken for a stronger valve).
    steady: Option<(Valve, f64, f64)>,
    /// The last pressure judged, and the commands' `u dt` since (a remote DAQ's readings come
    /// at their own rate: the prediction covers the span between two of them).
    last_pa: Option<f64>,
    pending_s: f64,
    pending_in_s: f64,
    pending_out_s: f64,
    /// The observer's two bounds on the pressure: the least the chamber can hold, and the
    /// most (where both valves' curves are known here, they are one estimate).
    low: Track,
    high: Track,
    residual_pa: f64,
    magnitude_pa: f64,
    /// The reading smoothed over `SMOOTH_S`, Pa.
    smooth_pa: f64,
    /// How long both valves have been (nearly) closed: an estimate starts only from a quiet
    /// chamber, whose reading has caught up with its commands.
    quiet_s: f64,
}

impl ChamberObserver {
    pub fn new(limit_pa: f64) -> Self {
        Self { limit_pa, bins: [Bin::default(); BINS], fresh: [Bin::default(); BINS], aging: [Bin::default(); BINS], fresh_s: 0.0, chunk: None, steady: None, last_pa: None, pending_s: 0.0, pending_in_s: 0.0, pending_out_s: 0.0, low: Track::EMPTY, high: Track::EMPTY, residual_pa: 0.0, magnitude_pa: 0.0, smooth_pa: 0.0, quiet_s: 0.0 }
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

    /// Throws away what was learned lately (a fault was found: it may have been its doing).
    pub fn discard_recent(&mut self) {
        self.chunk = None;
        self.fresh = [Bin::default(); BINS];
        self.aging = [Bin::default(); BINS];
        self.fresh_s = 0.0;
    }

    /// Lets `span_s` pass for what was learned lately: the older part goes into the curves.
    fn age(&mut self, span_s: f64) {
        self.fresh_s += span_s;
        if self.fresh_s < PROVISIONAL_S {
            return;
        }
        for (bin, old) in self.bins.iter_mut().zip(&self.aging) {
            bin.fill.merge(&old.fill);
            bin.vent.merge(&old.vent);
        }
        self.aging = std::mem::replace(&mut self.fresh, [Bin::default(); BINS]);
        self.fresh_s = 0.0;
    }

    fn forget_estimate(&mut self) {
        self.low.forget();
        self.high.forget();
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
        self.age(flows.span_s);
        let Some(last) = self.last_pa.replace(p) else {
            self.smooth_pa = p;
            return Verdict::Consistent;
        };
        self.smooth_pa += (p - self.smooth_pa) * (flows.span_s / SMOOTH_S).min(1.0);
        // Below the floor a film tube is still flat, and its reading is not judged; but a reading
        // that falls there while a bound says the chamber holds more (a sensor drifting low, a
        // leak) is.
        let floor = cfg.observer_floor_pa;
        let above = |t: &Track| t.estimate.is_some_and(|e| e >= floor);
        let tracked = above(&self.low) || above(&self.high);
        if !clean || ((p < floor || last < floor) && !tracked) {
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
        let opening = |v: Valve| if v == Valve::Inlet { flows.inlet_s } else { flows.exhaust_s } / flows.span_s;
        self.steady = match (valve, self.steady) {
            (Some(v), Some((s, u, for_s))) if v == s && (opening(v) - u).abs() <= STEADY_REL * u => Some((v, u, for_s + flows.span_s)),
            (Some(v), _) => Some((v, opening(v), flows.span_s)),
            (None, _) => None,
        };
        let settled = self.steady.is_some_and(|(_, _, for_s)| for_s > cfg.observer_lag_s);
        if self.chunk.is_some_and(|c| Some(c.valve) != valve) || !settled {
            self.close_chunk(cfg);
        }
        let (Some(valve), Some(_), true) = (valve, bins.index(last), settled) else { return };
        // A stretch ends on time, never on where a reading falls: one that ended as a noisy
        // reading left its bin would be chosen by the noise (a slow vent near the floor, where
        // the bins are narrow, was learned up to twenty times too fast that way). It counts in
        // the bin of its middle.
        let chunk = self.chunk.get_or_insert(Chunk { valve, start_pa: last, end_pa: last, u_s: 0.0, span_s: 0.0 });
        chunk.u_s += if valve == Valve::Inlet { flows.inlet_s } else { flows.exhaust_s };
        chunk.span_s += flows.span_s;
        chunk.end_pa = p;
        if chunk.span_s >= CHUNK_S {
            self.close_chunk(cfg);
        }
    }

    /// Adds the stretch being gathered to its bin's curve.
    fn close_chunk(&mut self, cfg: &ControlConfig) {
        let Some(c) = self.chunk.take() else { return };
        let Some(k) = self.layout(cfg).index(0.5 * (c.start_pa + c.end_pa)) else { return };
        // A regulator's trickle is not learned from: it opens the valve because a reading came
        // out low (or high), and the next reading's return to the mean would be taken for the
        // valve's doing (at a 5 % opening, a bias as large as the rate itself).
        if c.u_s < QUIET * c.span_s {
            return;
        }
        let change = c.end_pa - c.start_pa;
        match c.valve {
            Valve::Inlet => self.fresh[k].fill.add(c.u_s, change),
            Valve::Exhaust => self.fresh[k].vent.add(c.u_s, -change),
        }
    }

    /// A valve's rate at full opening at pressure `p`, Pa/s, for the bound on the side `bound`
    /// (the least air the chamber holds, or the most): interpolated between the learned bins
    /// around `p`; beyond what is known, only a rate that errs toward the bound's own side.
    /// A vent is ever faster with pressure, so a learned bin above `p` (however far) bounds its
    /// rate from above, and one below from below; so does a fill up to a few kPa, while a film
    /// tube unfolds (above that it slows by a few per cent over the chamber's range, within the
    /// tolerance). Where nothing bounds it, a fill adds air and a vent lets it out: 0 for the
    /// least air's fill and the most air's vent; None (the bound cannot go on) for the others.
    fn bound_rate(&self, cfg: &ControlConfig, p: f64, valve: Valve, bound: Side) -> Option<f64> {
        let bins = self.layout(cfg);
        let Some(k) = bins.index(p) else {
            // Outside the bins: only the rates that need nothing known.
            return ((valve == Valve::Inlet) == (bound == Side::Below)).then_some(0.0);
        };
        let rate = |j: usize| {
            let b = &self.bins[j];
            if valve == Valve::Inlet { b.fill.rate(cfg) } else { b.vent.rate(cfg) }
        };
        let learned = |j: usize| rate(j).map(|r| (bins.centre(j), r));
        let split = if p >= bins.centre(k) { k + 1 } else { k };
        let below = (0..split).rev().find_map(|j| learned(j).map(|l| (j, l)));
        let above = (split..BINS).find_map(|j| learned(j).map(|l| (j, l)));
        let near = |j: usize| j.abs_diff(k) <= MAX_GAP;
        match (below, above, valve, bound) {
            (Some((j0, (x0, r0))), Some((j1, (x1, r1))), _, _) if near(j0) && near(j1) => Some(lerp(x0, r0, x1, r1, p)),
            // The fill for the least air: a learned bin below; else nothing.
            (Some((_, (_, r))), _, Valve::Inlet, Side::Below) => Some(r),
            (None, _, Valve::Inlet, Side::Below) => Some(0.0),
            // The fill for the most air: the learned bin next to it (above a few kPa a fill
            // slows with pressure, so no farther bin bounds it from above).
            (_, Some((j, (_, r))), Valve::Inlet, Side::Above) if j <= k + 1 => Some(r),
            (Some((j, (_, r))), _, Valve::Inlet, Side::Above) if j + 1 >= k => Some(r),
            (_, _, Valve::Inlet, Side::Above) => None,
            // The vent for the least air: a learned bin above; above what is known, twice the
            // rate below.
            (_, Some((_, (_, r))), Valve::Exhaust, Side::Below) => Some(r),
            (Some((_, (_, r))), None, Valve::Exhaust, Side::Below) => Some(BEYOND * r),
            (None, None, Valve::Exhaust, Side::Below) => None,
            // The vent for the most air: a learned bin below; else nothing.
            (Some((_, (_, r))), _, Valve::Exhaust, Side::Above) => Some(r),
            (None, _, Valve::Exhaust, Side::Above) => Some(0.0),
        }
    }

    /// The observer proper: its two bounds on the pressure follow the model from the valve
    /// commands, each pulled toward the reading with the time constant `observer_window_s`.
    /// The residual is how far the reading strays outside them, within the lag window: a
    /// sensor that drifts while the loop holds it shows as a bound climbing away from it.
    ///
    /// Where a valve's curve is not known, a bound assumes only what physics guarantees: an
    /// inlet adds air (the least the chamber holds does not rise with it) and an exhaust lets
    /// it out (the most does not fall). So a chamber that loses air with its inlet open, or
    /// with both valves closed, is judged even where its curves are still unlearned.
    fn judge(&mut self, cfg: &ControlConfig, last: f64, p: f64, flows: Flows) -> Verdict {
        let Flows { span_s: span, inlet_s: u_in_s, exhaust_s: u_out_s } = flows;
        let (inlet, exhaust) = (u_in_s > CLOSED * span, u_out_s > CLOSED * span);
        self.quiet_s = if u_in_s.max(u_out_s) <= QUIET * span { self.quiet_s + span } else { 0.0 };
        // Mid-move the reading lags the commands in flight: a bound started from it would run
        // behind the chamber, so a bound starts only from a quiet chamber.
        let quiet = self.quiet_s >= cfg.observer_lag_s && last >= cfg.observer_floor_pa;
        // Each bound takes its rates where they err toward its own side. Up to a few kPa a film
        // tube fills and vents ever faster with pressure, steeply (fivefold within 2 kPa), so
        // the least air takes the fill at the lower of its estimate and the reading, and the
        // vent at the higher; the most, the other way. (A bound running ahead of the reading,
        // as it does by the lag, would otherwise take ever faster rates, and run further ahead.)
        let fill = |p: f64, bound: Side| if inlet { self.bound_rate(cfg, p, Valve::Inlet, bound) } else { Some(0.0) };
        let vent = |p: f64, bound: Side| if exhaust { self.bound_rate(cfg, p, Valve::Exhaust, bound) } else { Some(0.0) };
        // The reading, smoothed: with the noise in it, a bound at a hold would take the slower
        // rates half the time, and sink.
        // And the least air takes them no further than half the tolerance from it: sunk below
        // the reading, it would take ever slower fills in turn, and sink further.
        let (smooth, near) = (self.smooth_pa, cfg.observer_tolerance_pa / 2.0);
        let low = self.low.estimate.or(quiet.then_some(last)).and_then(|e| Some((e, fill(e.min(smooth).max(smooth - near), Side::Below)? * u_in_s - vent(e.max(smooth).min(smooth + near), Side::Below)? * u_out_s)));
        let high = self.high.estimate.or(quiet.then_some(last)).and_then(|e| Some((e, fill(e.max(smooth), Side::Above)? * u_in_s - vent(e.min(smooth), Side::Above)? * u_out_s)));
        let gain = (span / cfg.observer_window_s).min(1.0);
        // Filling wide open, a chamber that rises faster than its curve says takes the supply's
        // air well: no sign of a leak or a blocked exhaust. The bounds follow it up.
        let wide = u_in_s > WIDE_OPEN * span;
        // The change the model predicts, the larger bound's.
        let mut predicted: f64 = 0.0;
        // (The bound below follows it to within half the tolerance: snapped to each reading, it
        // would take up the sensor's noise, a little more at every reading.)
        // The bound above follows it to where the air in flight will take the reading: the
        // reading lags the commands by up to `observer_lag_s`.
        let follow = cfg.observer_tolerance_pa / 2.0;
        for (track, step, is_low) in [(&mut self.low, low, true), (&mut self.high, high, false)] {
            match step {
                Some((e, change)) => {
                    let up_to = if is_low { p - follow } else { p + change.max(0.0) * cfg.observer_lag_s / span };
                    track.step(e + change, wide.then_some(up_to), p, gain, span);
                    if change.abs() > predicted.abs() {
                        predicted = change;
                    }
                }
                // Where the model knows nothing, the bound starts again from a quiet chamber.
                None => track.forget(),
            }
        }
        if self.low.estimate.is_none() && self.high.estimate.is_none() {
            self.residual_pa = 0.0;
            self.magnitude_pa = 0.0;
            return Verdict::Consistent;
        }
        // Against each bound anywhere within the lag: the one nearest the reading.
        let (lo, hi) = (self.low.range(cfg.observer_lag_s).0, self.high.range(cfg.observer_lag_s).1);
        self.residual_pa = if p < lo { p - lo } else if p > hi { p - hi } else { 0.0 };
        self.magnitude_pa = self.magnitude_pa * (1.0 - gain) + predicted;
        let tolerance = self.tolerance(cfg);
        if self.residual_pa < -tolerance && !wide {
            // (With the inlet open wide, a chamber that does not rise is the supply check's.)
            Verdict::Low
        } else if self.residual_pa > tolerance {
            Verdict::High
        } else {
            Verdict::Consistent
        }
    }

    fn tolerance(&self, cfg: &ControlConfig) -> f64 {
        cfg.observer_tolerance_pa + cfg.observer_tolerance_rel * self.magnitude_pa.abs()
    }

    pub fn model(&self, cfg: &ControlConfig) -> ChamberModel {
        let bins = self.layout(cfg);
        ChamberModel {
            centre_pa: std::array::from_fn(|k| bins.centre(k)),
            fill: self.bins.map(|b| b.fill.rate(cfg)),
            vent: self.bins.map(|b| b.vent.rate(cfg)),
            residual_pa: self.residual_pa,
            tolerance_pa: self.tolerance(cfg),
            // A bound exists exactly while the chamber is judged.
            judged: self.low.estimate.is_some() || self.high.estimate.is_some(),
        }
    }
}

/// One bound on a chamber's pressure: an estimate the model carries forward, and its recent
/// values with the span each covered (newest at `at`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    estimate: Option<f64>,
    history: [(f64, f64); HISTORY],
    len: usize,
    at: usize,
}

impl Track {
    const EMPTY: Track = Track { estimate: None, history: [(0.0, 0.0); HISTORY], len: 0, at: 0 };

    fn forget(&mut self) {
        self.estimate = None;
        self.len = 0;
    }

    /// The model moved the estimate to `moved` over `span` s, and it goes at least `up_to`
    /// (a chamber filling faster than its curve); the reading is `p`.
    fn step(&mut self, moved: f64, up_to: Option<f64>, p: f64, gain: f64, span: f64) {
        let moved = up_to.map_or(moved, |up_to| moved.max(up_to));
        self.at = (self.at + 1) % HISTORY;
        self.history[self.at] = (moved, span);
        self.len = (self.len + 1).min(HISTORY);
        self.estimate = Some(moved + gain * (p - moved));
    }

    /// The lowest and the highest estimate over the last `lag_s` (and at least the newest);
    /// with none, the whole line.
    fn range(&self, lag_s: f64) -> (f64, f64) {
        let (mut lo, mut hi, mut covered) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for n in 0..self.len {
            let (e, span) = self.history[(self.at + HISTORY - n) % HISTORY];
            lo = lo.min(e);
            hi = hi.max(e);
            covered += span;
            if covered >= lag_s {
                break;
            }
        }
        if self.len == 0 { (f64::NEG_INFINITY, f64::INFINITY) } else { (lo, hi) }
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
