//! The pneumatic observer: from the valve commands, a flow model predicts how each chamber's
//! pressure should change, and the supervisor holds the sensors to it.
//!
//! **The model is identified, never configured.** Above `observer_from_pa`, where a film tube
//! has unfolded and its volume hardly changes, a chamber obeys
//!
//! ```text
//! dp/dt = u_in (a0 + a1 p) - u_out (b0 sqrt(p) + b1 p)        (p in units of 10 kPa)
//! ```
//!
//! ISO 6358 flow through a valve whose conductance scales with its opening `u`, into a fixed
//! volume: at these pressures the inflow from the supply falls about linearly with `p`, and the
//! outflow to atmosphere grows about as a square root blending into a line. The supply
//! pressure, the valve's conductance and the chamber's volume fold into `a` and `b`: from
//! pressures alone, a conductance and a volume are not separately identifiable (only their
//! ratio is), so the observer does not pretend to tell them apart.
//!
//! `a` and `b` are fitted by least squares to the chamber's own fill and vent curves, from the
//! first fills and vents after start: a chunk of about 20 ms with only the inlet open is a
//! point of the fill curve, one with only the exhaust open a point of the vent curve. Once each
//! valve has been open for `observer_learn_s` (in full-opening seconds) over
//! `observer_learn_span_pa` of pressure, the model is used. The fit goes on refining itself
//! from every chunk in which the chamber agrees with it. `/api/diagnostics` shows each
//! chamber's model and its residual.
//!
//! **Detection.** The observer keeps its own estimate of each chamber's pressure: the model
//! carries it forward from the valve commands, and it is pulled toward the reading with the time
//! constant `observer_window_s`. The residual is the reading less the estimate. Past
//! `observer_tolerance_pa` plus `observer_tolerance_rel` of the recent predicted change it is a
//! fault:
//! - below the prediction (`leak`): the chamber loses air its valves do not let out, a leak or a
//!   sensor drifting low (the loop would inflate the chamber past what it reads);
//! - above it (`exhaust_blocked`): it keeps air its valves should let out, an exhaust stuck
//!   closed or blocked, an inlet leaking by, or a sensor drifting high.
//!
//! Between `observer_floor_pa` and `observer_from_pa` a film tube is still unfolding, and the
//! same flow raises it more slowly: there the observer learns, per bin of pressure, the ratio of
//! the measured change to the model's, and judges a bin once it knows it. (A sensor that drifts
//! low while the loop holds a chamber there would otherwise go unseen while the true pressure
//! climbs.) Below the floor nothing is judged.
//!
//! While the inlet is open wide, a reading below the estimate is left to the supply check
//! (`supply`), which tells a failed supply from a leak.

use super::ControlConfig;
use softarm_hardware::rig::ValveCommand;

/// Pressures in the model are in units of this, Pa (it keeps the normal equations conditioned).
const P_UNIT: f64 = 10_000.0;
/// A chunk of the fill or vent curve spans about this long, s.
const CHUNK_S: f64 = 0.02;
/// Openings below this count as closed.
const CLOSED: f64 = 1e-3;
/// Above this inlet opening a cycle is the supply check's, not the observer's.
const WIDE_OPEN: f64 = 0.3;

/// A least-squares fit of `y = theta . x` for two parameters, from its normal equations.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Fit {
    xx: [f64; 3],
    xy: [f64; 2],
    /// Full-opening seconds of data, and the pressures it spans, Pa.
    excitation_s: f64,
    p_min: f64,
    p_max: f64,
    /// The fitted parameters, once the data suffices.
    theta: Option<[f64; 2]>,
}

impl Fit {
    fn add(&mut self, x: [f64; 2], y: f64, opening_s: f64, p: f64) {
        self.xx[0] += x[0] * x[0];
        self.xx[1] += x[0] * x[1];
        self.xx[2] += x[1] * x[1];
        self.xy[0] += x[0] * y;
        self.xy[1] += x[1] * y;
        if self.excitation_s == 0.0 {
            (self.p_min, self.p_max) = (p, p);
        }
        self.excitation_s += opening_s;
        self.p_min = self.p_min.min(p);
        self.p_max = self.p_max.max(p);
    }

    /// Solves once the valve has been open long enough over a wide enough range.
    fn solve(&mut self, cfg: &ControlConfig) {
        if self.excitation_s < cfg.observer_learn_s || self.p_max - self.p_min < cfg.observer_learn_span_pa {
            return;
        }
        let [a, b, c] = self.xx;
        let det = a * c - b * b;
        if !(det > 1e-12 * (a * c).max(f64::MIN_POSITIVE)) {
            return;
        }
        let theta = [(c * self.xy[0] - b * self.xy[1]) / det, (a * self.xy[1] - b * self.xy[0]) / det];
        if theta.iter().all(|t| t.is_finite()) {
            self.theta = Some(theta);
        }
    }

    /// Whether `p` lies where the fit has seen data (with a margin of one learning span).
    fn covers(&self, p: f64, cfg: &ControlConfig) -> bool {
        self.theta.is_some() && p >= self.p_min - cfg.observer_learn_span_pa && p <= self.p_max + cfg.observer_learn_span_pa
    }
}

/// The fill curve's regressors at pressure `p` (Pa) per unit of opening: rate = theta . x.
fn fill_x(p: f64) -> [f64; 2] {
    [1.0, p / P_UNIT]
}

/// The vent curve's (the rate of fall).
fn vent_x(p: f64) -> [f64; 2] {
    let q = (p / P_UNIT).max(0.0);
    [q.sqrt(), q]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// The commands since the last reading: how long, and the inlet's and the exhaust's `u dt`, s.
#[derive(Debug, Clone, Copy)]
struct Flows {
    span_s: f64,
    inlet_s: f64,
    exhaust_s: f64,
}

/// A chunk of one chamber's curve being gathered.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Chunk {
    start_pa: f64,
    span_s: f64,
    /// Sums over the chunk of `u dt` times each regressor, for the inlet and for the exhaust.
    fill: [f64; 2],
    vent: [f64; 2],
    inlet_s: f64,
    exhaust_s: f64,
}

/// What the observer knows of one chamber, for the diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct ChamberModel {
    /// Fill rate at full opening, `a0 + a1 p` (p in 10 kPa), Pa/s; None while still learning.
    pub fill: Option<[f64; 2]>,
    /// Vent rate at full opening, `b0 sqrt(p) + b1 p`, Pa/s.
    pub vent: Option<[f64; 2]>,
    /// Full-opening seconds of fill and vent data gathered so far.
    pub fill_data_s: f64,
    pub vent_data_s: f64,
    /// In the unfolding range (`observer_floor_pa` to `observer_from_pa`, in equal bins): the
    /// measured change over the model's, filling and venting, where both are learned.
    pub unfolding: [Option<[f64; 2]>; LOW_BINS],
    /// The residual now (the reading less the estimate) and the tolerance it is held to, Pa.
    pub residual_pa: f64,
    pub tolerance_pa: f64,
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

/// Bins of the unfolding range, `observer_floor_pa` to `observer_from_pa`.
pub const LOW_BINS: usize = 12;
/// A bin's correction is used once this much predicted change has been compared in it, Pa.
const LOW_MIN_PA: f64 = 1500.0;

/// Below `observer_from_pa` a film tube is still unfolding: its volume grows with pressure, so
/// the same flow raises it more slowly. Per bin of pressure, the ratio of the measured change to
/// the model's is fitted (least squares, through the origin), for the fill and the vent apart
/// (the two halves of the model do not extrapolate alike).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct LowBin {
    fill: Ratio,
    vent: Ratio,
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Ratio {
    pp: f64,
    dp: f64,
    compared_pa: f64,
}

impl Ratio {
    fn add(&mut self, predicted: f64, change: f64) {
        self.pp += predicted * predicted;
        self.dp += change * predicted;
        self.compared_pa += predicted.abs();
    }

    fn ratio(&self) -> Option<f64> {
        (self.compared_pa >= LOW_MIN_PA && self.pp > 0.0).then(|| (self.dp / self.pp).clamp(0.02, 2.0))
    }
}

fn low_bin(cfg: &ControlConfig, p: f64) -> Option<usize> {
    let width = (cfg.observer_from_pa - cfg.observer_floor_pa) / LOW_BINS as f64;
    (p >= cfg.observer_floor_pa && p < cfg.observer_from_pa && width > 0.0).then(|| (((p - cfg.observer_floor_pa) / width) as usize).min(LOW_BINS - 1))
}

/// One chamber's observer.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ChamberObserver {
    fill: Fit,
    vent: Fit,
    low: [LowBin; LOW_BINS],
    chunk: Option<Chunk>,
    /// The last pressure judged, and the commands' `u dt` since (a remote DAQ's readings come
    /// at their own rate: the prediction covers the span between two of them).
    last_pa: Option<f64>,
    pending_s: f64,
    pending_in_s: f64,
    pending_out_s: f64,
    /// The observer's estimate of the pressure, Pa.
    estimate: Option<f64>,
    residual_pa: f64,
    magnitude_pa: f64,
}

impl ChamberObserver {
    /// Forgets the last reading and the running residual (after a gap, a fault or a reset);
    /// the identified model stays.
    pub fn restart(&mut self) {
        self.chunk = None;
        self.last_pa = None;
        self.pending_s = 0.0;
        self.pending_in_s = 0.0;
        self.pending_out_s = 0.0;
        self.estimate = None;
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
        // Learning goes on past the first fit (more of the curves, a wider range), but only
        // from a chamber that agrees with what is known of it.
        if self.residual_pa.abs() < 0.5 * self.tolerance(cfg) {
            self.learn(cfg, last, p, flows);
        } else {
            self.chunk = None;
        }
        self.judge(cfg, last, p, flows)
    }

    fn learn(&mut self, cfg: &ControlConfig, last: f64, p: f64, flows: Flows) {
        let mid = 0.5 * (last + p);
        let chunk = self.chunk.get_or_insert(Chunk { start_pa: last, ..Chunk::default() });
        let (fx, vx) = (fill_x(mid), vent_x(mid));
        for k in 0..2 {
            chunk.fill[k] += flows.inlet_s * fx[k];
            chunk.vent[k] += flows.exhaust_s * vx[k];
        }
        chunk.inlet_s += flows.inlet_s;
        chunk.exhaust_s += flows.exhaust_s;
        chunk.span_s += flows.span_s;
        if chunk.span_s < CHUNK_S {
            return;
        }
        let done = *chunk;
        self.chunk = None;
        let change = p - done.start_pa;
        let width = done.span_s;
        if let Some(k) = low_bin(cfg, 0.5 * (done.start_pa + p)) {
            // In the unfolding range: how the measured change compares with the model's.
            let bin = &mut self.low[k];
            match (self.fill.theta, self.vent.theta) {
                (Some(f), Some(_)) if done.inlet_s > CLOSED * width && done.exhaust_s == 0.0 => bin.fill.add(dot(f, done.fill), change),
                (Some(_), Some(v)) if done.exhaust_s > CLOSED * width && done.inlet_s == 0.0 => bin.vent.add(-dot(v, done.vent), change),
                _ => {}
            }
            return;
        }
        if done.start_pa < cfg.observer_from_pa || p < cfg.observer_from_pa {
            return;
        }
        if done.inlet_s > CLOSED * width && done.exhaust_s == 0.0 {
            self.fill.add(done.fill, change, done.inlet_s, mid);
            self.fill.solve(cfg);
        } else if done.exhaust_s > CLOSED * width && done.inlet_s == 0.0 {
            self.vent.add(done.vent, -change, done.exhaust_s, mid);
            self.vent.solve(cfg);
        }
    }

    /// The observer proper: its own estimate of the pressure follows the model from the valve
    /// commands (through the unfolding range too, where the same air raises the chamber less),
    /// pulled toward the reading with the time constant `observer_window_s`. The residual is the
    /// reading less the estimate: a sensor that drifts while the loop holds it shows as the
    /// estimate climbing away from it.
    fn judge(&mut self, cfg: &ControlConfig, last: f64, p: f64, flows: Flows) -> Verdict {
        let Flows { span_s: span, inlet_s: u_in_s, exhaust_s: u_out_s } = flows;
        let estimate = self.estimate.unwrap_or(last);
        let inlet = u_in_s > CLOSED * span;
        let exhaust = u_out_s > CLOSED * span;
        let learned = self.fill.theta.is_some() && self.vent.theta.is_some();
        // The unfolding range's corrections, for the valves that are open.
        let scale = match low_bin(cfg, estimate) {
            None if estimate >= cfg.observer_from_pa => Some((1.0, 1.0)),
            None => None,
            Some(k) => {
                let (f, v) = (self.low[k].fill.ratio(), self.low[k].vent.ratio());
                (!inlet || f.is_some()).then_some(()).and((!exhaust || v.is_some()).then_some((f.unwrap_or(1.0), v.unwrap_or(1.0))))
            }
        };
        // Above the unfolding range, the fit covers what its data spans; within it, each bin's
        // correction is what covers it.
        let above = estimate >= cfg.observer_from_pa;
        let known = learned && (!above || ((!inlet || self.fill.covers(estimate, cfg)) && (!exhaust || self.vent.covers(estimate, cfg))));
        let Some(scale) = scale.filter(|_| known) else {
            // Where the model knows nothing, the estimate starts again from the reading.
            self.estimate = Some(p);
            self.residual_pa = 0.0;
            self.magnitude_pa = 0.0;
            return Verdict::Consistent;
        };
        let fill = self.fill.theta.map_or(0.0, |t| dot(t, fill_x(estimate)).max(0.0)) * u_in_s * scale.0;
        let vent = self.vent.theta.map_or(0.0, |t| dot(t, vent_x(estimate)).max(0.0)) * u_out_s * scale.1;
        let predicted = fill - vent;
        let gain = (span / cfg.observer_window_s).min(1.0);
        let moved = estimate + predicted;
        self.residual_pa = p - moved;
        self.estimate = Some(moved + gain * self.residual_pa);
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

    fn tolerance(&self, cfg: &ControlConfig) -> f64 {
        cfg.observer_tolerance_pa + cfg.observer_tolerance_rel * self.magnitude_pa
    }

    pub fn model(&self, cfg: &ControlConfig) -> ChamberModel {
        ChamberModel {
            fill: self.fill.theta,
            vent: self.vent.theta,
            fill_data_s: self.fill.excitation_s,
            vent_data_s: self.vent.excitation_s,
            unfolding: self.low.map(|b| b.fill.ratio().zip(b.vent.ratio()).map(|(f, v)| [f, v])),
            residual_pa: self.residual_pa,
            tolerance_pa: self.tolerance(cfg),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chamber of a made-up robot (not the simulator's): ISO-6358-like flow from a 50 kPa
    /// supply, and to atmosphere, into a fixed volume. `leak` is a hole's rate at 10 kPa, Pa/s.
    fn plant(p: f64, c: ValveCommand, leak: f64) -> f64 {
        let (atm, supply) = (101_325.0, 151_325.0);
        let psi = |r: f64| if r <= 0.4 { 1.0 } else { (1.0 - ((r - 0.4) / 0.6).powi(2)).max(0.0).sqrt() };
        let abs = p + atm;
        let inflow = 0.5 * supply * psi(abs / supply) * c.inlet;
        let outflow = 0.5 * abs * psi(atm / abs) * c.exhaust;
        inflow - outflow - leak * (p / 10_000.0).max(0.0).sqrt()
    }

    struct Run {
        cfg: ControlConfig,
        obs: ChamberObserver,
        p: f64,
        integral: f64,
        t: f64,
        last: ValveCommand,
    }

    impl Run {
        fn new() -> Self {
            Self { cfg: crate::config::load(&[]).unwrap().control, obs: ChamberObserver::default(), p: 0.0, integral: 0.0, t: 0.0, last: ValveCommand::HOLD }
        }

        /// `seconds` of a PI regulating to `target`, with a hole and a sensor error that grows
        /// at `drift` Pa/s. Returns the first verdict other than consistent, and when.
        fn regulate(&mut self, target: f64, seconds: f64, leak: f64, drift: f64) -> Option<(Verdict, f64)> {
            let dt = self.cfg.period_s();
            let start = self.t;
            let mut noise = 0x2545_f491_4f6c_dd1d_u64;
            for _ in 0..(seconds / dt) as usize {
                noise ^= noise << 13;
                noise ^= noise >> 7;
                noise ^= noise << 17;
                let n = (noise % 1000) as f64 / 1000.0 * 120.0 - 60.0;
                // As the loop does: read (the outcome of the last command), judge, command.
                let measured = self.p + n + drift * (self.t - start);
                self.obs.command(self.last, dt);
                let verdict = self.obs.observe(&self.cfg, measured, true);
                if verdict != Verdict::Consistent {
                    return Some((verdict, self.t - start));
                }
                let error = target - measured;
                self.integral = (self.integral + error * dt).clamp(-1000.0, 1000.0);
                let u = 1.2e-3 * error + 1e-3 * self.integral;
                let c = if error.abs() < 60.0 { ValveCommand::HOLD } else if u > 0.0 { ValveCommand { inlet: u.min(1.0), exhaust: 0.0 } } else { ValveCommand { inlet: 0.0, exhaust: (-u).min(1.0) } };
                self.p = (self.p + plant(self.p, c, leak) * dt).max(0.0);
                self.t += dt;
                self.last = c;
            }
            None
        }

        /// Steps between pressures the way an operator's session does, healthy.
        fn exercise(&mut self) {
            for target in [12_000.0, 5_000.0, 20_000.0, 8_000.0, 25_000.0, 6_000.0, 15_000.0] {
                assert_eq!(self.regulate(target, 1.5, 0.0, 0.0), None, "a false alarm stepping to {target} Pa: {:?}", self.obs.model(&self.cfg));
            }
        }
    }

    #[test]
    fn the_flow_model_is_learned_from_fills_and_vents_and_raises_no_false_alarm() {
        let mut run = Run::new();
        assert_eq!(run.obs.model(&run.cfg).fill, None);
        run.exercise();
        let m = run.obs.model(&run.cfg);
        let (fill, vent) = (m.fill.unwrap(), m.vent.unwrap());
        // The made-up chamber at 15 kPa: the true fill and vent rates at full opening.
        let truth_fill = plant(15_000.0, ValveCommand { inlet: 1.0, exhaust: 0.0 }, 0.0);
        let truth_vent = -plant(15_000.0, ValveCommand { inlet: 0.0, exhaust: 1.0 }, 0.0);
        let (f, v) = (dot(fill, fill_x(15_000.0)), dot(vent, vent_x(15_000.0)));
        assert!((f / truth_fill - 1.0).abs() < 0.1, "fill {f} against {truth_fill}");
        assert!((v / truth_vent - 1.0).abs() < 0.1, "vent {v} against {truth_vent}");
        // And on, healthy, for longer than the window.
        run.exercise();
    }

    #[test]
    fn a_leak_a_drifting_sensor_and_a_blocked_exhaust_are_seen() {
        // A hole letting out 1.5 kPa/s at 10 kPa, while the loop holds 12 kPa.
        let mut run = Run::new();
        run.exercise();
        let (verdict, after) = run.regulate(12_000.0, 5.0, 1500.0, 0.0).expect("the leak is not seen");
        assert_eq!(verdict, Verdict::Low);
        assert!(after < 5.0, "seen only after {after} s (a leak's budget is 5 s)");

        // A sensor reading ever lower, 2 kPa/s: the loop inflates the chamber.
        let mut run = Run::new();
        run.exercise();
        let before = run.p;
        let (verdict, after) = run.regulate(15_000.0, 5.0, 0.0, -2000.0).expect("the drift is not seen");
        assert_eq!(verdict, Verdict::Low);
        assert!(after < 3.0 && run.p - before < 8000.0, "the true pressure rose {} Pa before it was seen after {after} s", run.p - before);

        // And one reading higher: the loop vents.
        let mut run = Run::new();
        run.exercise();
        let (verdict, _) = run.regulate(15_000.0, 5.0, 0.0, 2000.0).expect("the drift up is not seen");
        assert_eq!(verdict, Verdict::High);

        // An exhaust that stays shut while the loop asks it to let 10 kPa out.
        let mut run = Run::new();
        run.exercise();
        let cfg = run.cfg.clone();
        let p = run.p;
        let mut verdict = Verdict::Consistent;
        for k in 0..250 {
            run.obs.command(ValveCommand::VENT, cfg.period_s());
            verdict = run.obs.observe(&cfg, p + f64::from(k % 3) * 20.0, true);
            if verdict != Verdict::Consistent {
                assert!(k < 500, "seen only after {k} cycles (its budget is 1 s)");
                break;
            }
        }
        assert_eq!(verdict, Verdict::High);
    }

    #[test]
    fn nothing_is_judged_where_the_unfolding_is_not_yet_learned() {
        let mut run = Run::new();
        run.exercise();
        // Below observer_from_pa a film tube is still unfolding: no verdict there until the
        // observer has compared its model with the chamber there.
        assert_eq!(run.regulate(2_000.0, 5.0, 3000.0, 0.0), None);
    }
}
