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
//! (a failing supply would teach a bin a chamber that does not fill). They may start from an
//! identification run's ([`curves`]). `/api/diagnostics` shows each chamber's curves and residual.
//!
//! **Detection** (`balance.rs`) is an air balance: over sliding windows from a quarter
//! of a second to `observer_window_s`, the change in the reading against the change the valve
//! commands explain over the same span (taken `observer_lag_s` earlier, a valve's and a sensor's
//! lag, and the link's delay, measured: [`delay`]). The commands are counted twice, as the least air the
//! chamber can have gained and as the most, each from rates that err toward its own side:
//! the least takes half the learned fill and twice the learned vent, the most three times the
//! fill and a quarter of the vent (in the steep unfolding range, what is learned from a lagging
//! valve and a noisy sensor may be off by nearly that much). Past the unfolding range, where the
//! curves are learned closer, the most takes one and a half times the fill and half the vent
//! (a sensor drifting high while the loop vents at a trickle is seen in about a second). Where a rate is not known, only
//! what physics guarantees (an inlet adds air, an exhaust lets it out); where not even that
//! bounds a side, no window across it is judged on that side. A reading past
//! `observer_tolerance_pa`, plus `observer_tolerance_rel` of the air the valves moved in the
//! window, is a fault:
//! - below the least (`leak`): the chamber loses air its valves do not let out, a leak or a
//!   sensor drifting low (the loop would inflate the chamber past what it reads);
//! - above the most (`exhaust_blocked`): it keeps air its valves should let out, an exhaust
//!   stuck closed or blocked, an inlet leaking by, or a sensor drifting high.
//!
//! Because each side leans away from a fault, the model's errors (within those factors) can
//! only hide a fault, never make one: a healthy chamber's reading lies between the two. At a
//! hold, where the valves move little air, half of what a leak costs the loop is enough.
//!
//! Below `observer_floor_pa` a film tube is still flat and nothing is judged. While the inlet is
//! open wide, and for `fill_check_s` after, a reading below the least is left to the supply
//! check (`supply`), which tells a failed supply from a leak, where that check judges (from
//! `fill_check_from_pa` up); below, on a film still unfolding, the balance judges alone.

use super::ControlConfig;
use balance::{Balance, Judgement, Step};
use softarm_hardware::rig::ValveCommand;

mod balance;
pub mod curves;
pub mod delay;
mod rates;
#[cfg(test)]
use rates::lerp;

/// Bins of pressure per chamber (serde serialises arrays up to 32 long).
pub const BINS: usize = 32;
/// The bins reach this far past the chamber's limit (the overpressure check trips before).
const TOP_OVER_LIMIT: f64 = 1.25;
/// A stretch of a curve spans at most this long, s.
const CHUNK_S: f64 = 0.02;
/// Openings below this count as closed.
const CLOSED: f64 = 1e-3;
/// Above this inlet opening, smoothed over `WIDE_S`, a chamber that does not rise is the supply
/// check's before it is the observer's (a regulator's inlet at a hold flickers up to a third
/// open on the sensor's noise alone: the supply check's fill is the inlet held open).
const WIDE_OPEN: f64 = 0.5;
const WIDE_S: f64 = 0.05;
/// Openings below this count as quiet (a regulator's trickle while it holds, or while it makes
/// up for a leak): a reading then lags its commands by little, and the curves do not learn
/// from it.
const QUIET: f64 = 0.1;
/// An opening that stays within this fraction of where it was counts as steady.
const STEADY_REL: f64 = 0.25;
/// A bin's rate needs at least this many stretches.
const MIN_CHUNKS: u32 = 3;
/// A bin's rate is used once its valve has moved the chamber `observer_learn_pa` there, or
/// this many times the bin's width if less (the bins at the bottom are narrow: a fill crosses
/// one in a stretch or two).
const LEARN_WIDTHS: f64 = 2.0;
/// A bin with no rate of its own is interpolated between learned bins at most this far apart.
const MAX_GAP: usize = 4;
/// The smoothed reading's time constant, s: the balance takes its rates and changes from it.
const SMOOTH_S: f64 = 0.02;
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

    /// The rate at full opening, Pa/s, once the valve has moved the chamber `need_pa`.
    /// A valve that, all told, moved the chamber the wrong way (another chamber's move pressed on
    /// it meanwhile) has taught nothing.
    fn rate(&self, need_pa: f64) -> Option<f64> {
        let r = self.du / self.uu;
        (self.moved_pa >= need_pa && self.chunks >= MIN_CHUNKS && self.uu > 0.0 && r > 0.0).then_some(r)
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
        let (inlet, exhaust) = (
            self.inlet_s > CLOSED * self.span_s,
            self.exhaust_s > CLOSED * self.span_s,
        );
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
    u_s: f64,
    span_s: f64,
    /// The readings' line through time: how many, and the sums of `t`, `t^2`, `p` and `t p`.
    n: f64,
    t: f64,
    tt: f64,
    p: f64,
    tp: f64,
}

impl Chunk {
    fn new(valve: Valve, first_pa: f64) -> Self {
        let mut c = Chunk {
            valve,
            u_s: 0.0,
            span_s: 0.0,
            n: 0.0,
            t: 0.0,
            tt: 0.0,
            p: 0.0,
            tp: 0.0,
        };
        c.point(first_pa);
        c
    }

    fn point(&mut self, p: f64) {
        let t = self.span_s;
        self.n += 1.0;
        self.t += t;
        self.tt += t * t;
        self.p += p;
        self.tp += t * p;
    }

    /// The line's mean pressure and its slope, Pa/s (None: too few readings). Under a sensor's
    /// noise the two are independent: the bin a stretch counts in does not choose its rate.
    fn line(&self) -> Option<(f64, f64)> {
        let d = self.n * self.tt - self.t * self.t;
        (self.n >= 3.0 && d > 0.0).then(|| (self.p / self.n, (self.n * self.tp - self.t * self.p) / d))
    }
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
        (p >= self.floor_pa && p < self.top_pa && span > 0.0)
            .then(|| ((BINS as f64 * ((p - self.floor_pa) / span).sqrt()) as usize).min(BINS - 1))
    }

    fn centre(&self, k: usize) -> f64 {
        self.floor_pa + (self.top_pa - self.floor_pa) * ((k as f64 + 0.5) / BINS as f64).powi(2)
    }

    fn width(&self, k: usize) -> f64 {
        let edge = |k: usize| (self.top_pa - self.floor_pa) * (k as f64 / BINS as f64).powi(2);
        edge(k + 1) - edge(k)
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
    /// The residual now (how far the reading strays outside what the valves explain, over the
    /// window where it strays furthest: negative below, positive above, 0 within) and the
    /// tolerance it is held to there, Pa.
    pub residual_pa: f64,
    pub tolerance_pa: f64,
    /// How near the reading comes to its tolerance, on its worse side (1: at it; 0 or less:
    /// within what the valves explain).
    pub ratio: f64,
    /// Whether the chamber is judged now (its pressure is where the model knows it).
    pub judged: bool,
    /// Its sensor's stuck rule (the supervisor's, which keeps the sensor's runs).
    pub stuck_rule: crate::control::noise::StuckRule,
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
    /// The air balance over the recent windows, and how the chamber stood in it last.
    balance: Balance,
    judgement: Judgement,
    /// The reading smoothed over `SMOOTH_S`, Pa.
    smooth_pa: f64,
    /// The inlet's opening smoothed over `WIDE_S`, and how long since it was last open wide, s:
    /// a chamber that then does not rise is the supply check's first.
    inlet_smooth: f64,
    wide_ago_s: f64,
    /// How long the reading has been below the floor, s.
    below_s: f64,
    /// The link's delay past `observer_lag_s`, measured ([`delay`]), s.
    link_s: f64,
}

impl ChamberObserver {
    pub fn new(limit_pa: f64) -> Self {
        Self {
            limit_pa,
            bins: [Bin::default(); BINS],
            fresh: [Bin::default(); BINS],
            aging: [Bin::default(); BINS],
            fresh_s: 0.0,
            chunk: None,
            steady: None,
            last_pa: None,
            pending_s: 0.0,
            pending_in_s: 0.0,
            pending_out_s: 0.0,
            balance: Balance::EMPTY,
            judgement: Judgement::default(),
            smooth_pa: 0.0,
            inlet_smooth: 0.0,
            wide_ago_s: 0.0,
            below_s: 0.0,
            link_s: 0.0,
        }
    }

    fn layout(&self, cfg: &ControlConfig) -> Bins {
        Bins {
            floor_pa: cfg.observer_floor_pa,
            top_pa: (self.limit_pa * TOP_OVER_LIMIT).max(cfg.observer_floor_pa),
        }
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
        self.wide_ago_s = 0.0;
        self.balance.clear();
        self.judgement = Judgement::default();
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

    /// Notes the command that applies from now for `dt` s (the loop's own period).
    pub fn command(&mut self, command: ValveCommand, dt: f64) {
        let c = command.clamped();
        self.pending_s += dt;
        self.pending_in_s += c.inlet * dt;
        self.pending_out_s += c.exhaust * dt;
    }

    /// A new reading `p` (Pa). `clean` says whether the chamber runs normally: regulated or
    /// held, no fault, the supply open, the reading fresh; `link_s` is how much later than
    /// `observer_lag_s` the readings show the commands now. Returns the verdict.
    pub fn observe(&mut self, cfg: &ControlConfig, p: f64, clean: bool, link_s: f64) -> Verdict {
        self.link_s = link_s;
        let flows = Flows {
            span_s: self.pending_s.max(f64::MIN_POSITIVE),
            inlet_s: self.pending_in_s,
            exhaust_s: self.pending_out_s,
        };
        self.pending_s = 0.0;
        self.pending_in_s = 0.0;
        self.pending_out_s = 0.0;
        self.age(flows.span_s);
        let Some(last) = self.last_pa.replace(p) else {
            self.smooth_pa = p;
            return Verdict::Consistent;
        };
        self.smooth_pa += (p - self.smooth_pa) * (flows.span_s / SMOOTH_S).min(1.0);
        // Below the floor a film tube is still flat: the balance does not start there. But one
        // started above goes on for a window's length below it (each side's rates still bound
        // what the valves do: an inlet adds at least nothing, an exhaust lets out no more than
        // it does higher up), so that a sensor drifting low past the floor is still seen.
        let floor = cfg.observer_floor_pa;
        let below = p < floor || last < floor;
        self.below_s = if below { self.below_s + flows.span_s } else { 0.0 };
        if !clean || (below && (self.balance.is_empty() || self.below_s > cfg.observer_window_s)) {
            self.restart();
            self.last_pa = Some(p);
            return Verdict::Consistent;
        }
        // Learning goes on (more of the curves, a wider range), but only from a chamber that
        // agrees with what is known of it.
        if self.judgement.ratio < 0.5 {
            self.learn(cfg, last, p, flows);
        } else {
            self.chunk = None;
            self.steady = None;
        }
        self.judge(cfg, flows)
    }

    fn learn(&mut self, cfg: &ControlConfig, last: f64, p: f64, flows: Flows) {
        let bins = self.layout(cfg);
        let valve = flows.only();
        let opening = |v: Valve| if v == Valve::Inlet { flows.inlet_s } else { flows.exhaust_s } / flows.span_s;
        self.steady = match (valve, self.steady) {
            // Steady: within a quarter of where the opening was about a lag ago (a valve closing
            // slowly, as a regulator nears its setpoint, lags its command by little; one
            // snapping shut, by all its air in flight).
            (Some(v), Some((s, u, for_s))) if v == s && (opening(v) - u).abs() <= STEADY_REL * u => Some((
                v,
                u + (opening(v) - u) * (flows.span_s / self.lag_s(cfg)).min(1.0),
                for_s + flows.span_s,
            )),
            (Some(v), _) => Some((v, opening(v), flows.span_s)),
            (None, _) => None,
        };
        let settled = self.steady.is_some_and(|(_, _, for_s)| for_s > self.lag_s(cfg));
        if self.chunk.is_some_and(|c| Some(c.valve) != valve) || !settled {
            self.close_chunk(cfg);
        }
        let (Some(valve), Some(_), true) = (valve, bins.index(last), settled) else {
            return;
        };
        // A stretch ends on time, never on where a reading falls, and its rate is the slope of a
        // line through its readings, and its bin that of their mean: a stretch counted by where
        // its noisy end readings fell would be chosen by the noise (a slow vent near the floor,
        // where the bins are narrow, was learned up to forty times too fast that way).
        let chunk = self.chunk.get_or_insert(Chunk::new(valve, last));
        chunk.u_s += if valve == Valve::Inlet {
            flows.inlet_s
        } else {
            flows.exhaust_s
        };
        chunk.span_s += flows.span_s;
        chunk.point(p);
        if chunk.span_s >= CHUNK_S {
            self.close_chunk(cfg);
        }
    }

    /// Adds the stretch being gathered to its bin's curve.
    fn close_chunk(&mut self, cfg: &ControlConfig) {
        let Some(c) = self.chunk.take() else { return };
        let Some((mean, slope)) = c.line() else { return };
        let Some(k) = self.layout(cfg).index(mean) else { return };
        // A regulator's trickle is not learned from: it opens the valve because a reading came
        // out low (or high), and the next reading's return to the mean would be taken for the
        // valve's doing (at a 5 % opening, a bias as large as the rate itself).
        if c.u_s < QUIET * c.span_s {
            return;
        }
        let change = slope * c.span_s;
        match c.valve {
            Valve::Inlet => self.fresh[k].fill.add(c.u_s, change),
            Valve::Exhaust => self.fresh[k].vent.add(c.u_s, -change),
        }
    }

    /// The observer proper: the air balance of the valve commands since the last reading,
    /// judged over its windows at the end of each block.
    fn judge(&mut self, cfg: &ControlConfig, flows: Flows) -> Verdict {
        let Flows {
            span_s: span,
            inlet_s: u_in_s,
            exhaust_s: u_out_s,
        } = flows;
        let (inlet, exhaust) = (u_in_s > CLOSED * span, u_out_s > CLOSED * span);
        self.inlet_smooth += (u_in_s / span - self.inlet_smooth) * (span / WIDE_S).min(1.0);
        self.wide_ago_s = if self.inlet_smooth > WIDE_OPEN {
            0.0
        } else {
            self.wide_ago_s + span
        };
        let r = self.rates(cfg, self.smooth_pa);
        // The least air the chamber holds may stand above its reading (a sensor drifting low,
        // while the loop fills the chamber): it fills at least as fast as there. (Up to a few
        // kPa a film tube fills ever faster with pressure; above, it slows by less than the
        // least's margin.) So a drift low near the bottom, where a reading's own fill is slow,
        // is seen by what the chamber must hold by now.
        let fill_least = if self.judgement.unread_pa > 0.0 {
            self.rates(cfg, self.smooth_pa + self.judgement.unread_pa)
                .fill_least
                .max(r.fill_least)
        } else {
            r.fill_least
        };
        let step = Step {
            least_pa: if exhaust {
                r.vent_least.map(|v| (fill_least * u_in_s, v * u_out_s))
            } else {
                Some((fill_least * u_in_s, 0.0))
            },
            most_pa: if inlet {
                r.fill_most.map(|f| (f * u_in_s, r.vent_most * u_out_s))
            } else {
                Some((0.0, r.vent_most * u_out_s))
            },
            gross_pa: r.fill * u_in_s + r.vent * u_out_s,
        };
        let Some(j) = self.balance.add(cfg, step, span, self.smooth_pa, self.lag_blocks(cfg)) else {
            return Verdict::Consistent;
        };
        self.judgement = j;
        // A chamber that does not rise while its inlet is open wide, or was just now, is the
        // supply check's first: it tells a failed supply from a leak. But that check does not
        // judge a film tube still unfolding (below `fill_check_from_pa`), so there the balance
        // does: an inlet stuck closed on a chamber the servo fills from its floor was seen by
        // nothing.
        let supply_judges = self.smooth_pa >= cfg.fill_check_from_pa;
        if j.low && (self.wide_ago_s >= cfg.fill_check_s || !supply_judges) {
            Verdict::Low
        } else if j.high {
            Verdict::High
        } else {
            Verdict::Consistent
        }
    }

    /// The longest a command takes to show in the reading: the valve's and sensor's, and the link's.
    fn lag_s(&self, cfg: &ControlConfig) -> f64 {
        cfg.observer_lag_s + self.link_s
    }

    /// The balance's blocks a command takes, at most, to show in the smoothed reading (the
    /// smoothing lags a ramp by its time constant, and takes as long again to settle a step).
    fn lag_blocks(&self, cfg: &ControlConfig) -> usize {
        Balance::lag_blocks(self.lag_s(cfg) + 2.0 * SMOOTH_S)
    }

    pub fn model(&self, cfg: &ControlConfig) -> ChamberModel {
        let bins = self.layout(cfg);
        ChamberModel {
            centre_pa: std::array::from_fn(|k| bins.centre(k)),
            fill: std::array::from_fn(|k| self.bin_rate(cfg, k, Valve::Inlet)),
            vent: std::array::from_fn(|k| self.bin_rate(cfg, k, Valve::Exhaust)),
            residual_pa: if self.judgement.ratio > 0.0 {
                self.judgement.residual_pa
            } else {
                0.0
            },
            ratio: self.judgement.ratio,
            tolerance_pa: self.judgement.tolerance_pa,
            judged: self.balance.judging(self.lag_blocks(cfg)),
            stuck_rule: crate::control::noise::StuckRule::Learning,
        }
    }
}

#[cfg(test)]
mod tests;
