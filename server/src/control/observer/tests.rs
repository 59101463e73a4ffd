//! The pneumatic observer's tests, against a made-up chamber (not the simulator's).

use super::*;

impl ChamberObserver {
    /// A valve's rate at full opening at pressure `p`, Pa/s: its bin's, or interpolated
    /// between the nearest learned bins on either side; None where nothing is known.
    fn rate_at(&self, cfg: &ControlConfig, p: f64, valve: Valve) -> Option<f64> {
        let bins = self.layout(cfg);
        let k = bins.index(p)?;
        let rate = |j: usize| self.bin_rate(cfg, j, valve);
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
}

/// The made-up limit of the test chamber, Pa.
const LIMIT_PA: f64 = 28_000.0;

/// A chamber of a made-up robot (not the simulator's): ISO-6358-like flow from a 60 kPa
/// supply, and to atmosphere, into a film tube that unfolds below about 2 kPa. Returns
/// dp/dt, Pa/s, for the valves' actual openings. `leak` is a hole's rate at 10 kPa, Pa/s.
fn plant(p: f64, inlet: f64, exhaust: f64, leak: f64) -> f64 {
    let (atm, supply) = (101_325.0, 161_325.0);
    let psi = |r: f64| {
        if r <= 0.4 {
            1.0
        } else {
            (1.0 - ((r - 0.4) / 0.6).powi(2)).max(0.0).sqrt()
        }
    };
    let abs = p + atm;
    let inflow = 0.6 * supply * psi(abs / supply) * inlet;
    let outflow = 0.6 * abs * psi(atm / abs) * exhaust;
    let x = p.max(0.0) / 500.0;
    let capacity = 0.05 + (1.0 - (-x).exp()) + abs * (-x).exp() / 500.0;
    (inflow - outflow) / capacity - leak * (p / 10_000.0).max(0.0).sqrt()
}

/// The loop around the plant: a valve that lags its command by 6 ms, a sensor whose
/// reading arrives 6 ms late, noise, and a PI regulating the reading.
struct Run {
    cfg: ControlConfig,
    obs: ChamberObserver,
    p: f64,
    opening: (f64, f64),
    /// The readings on their way: the oldest is read next.
    delayed: std::collections::VecDeque<f64>,
    /// What the supervisor would have measured of the link's delay, s.
    link_s: f64,
    /// A sensor error on top of the drift, Pa.
    offset: f64,
    /// Whether the supply gives air (false: an inlet lets nothing in).
    supply: bool,
    integral: f64,
    t: f64,
    last: ValveCommand,
    noise: u64,
}

impl Run {
    fn new() -> Self {
        let cfg = crate::config::load(&[]).unwrap().control;
        Self {
            cfg,
            obs: ChamberObserver::new(LIMIT_PA),
            p: 0.0,
            opening: (0.0, 0.0),
            delayed: [0.0; 3].into(),
            link_s: 0.0,
            offset: 0.0,
            supply: true,
            integral: 0.0,
            t: 0.0,
            last: ValveCommand::HOLD,
            noise: 0x2545_f491_4f6c_dd1d,
        }
    }

    fn noise(&mut self) -> f64 {
        self.noise ^= self.noise << 13;
        self.noise ^= self.noise >> 7;
        self.noise ^= self.noise << 17;
        (self.noise % 1000) as f64 / 1000.0 * 120.0 - 60.0
    }

    /// `seconds` of the PI regulating to `target`, with a hole, a sensor error that grows
    /// at `drift` Pa/s, and an exhaust that stays shut if `blocked`. Returns the first
    /// verdict other than consistent, and when.
    fn regulate(&mut self, target: f64, seconds: f64, leak: f64, drift: f64, blocked: bool) -> Option<(Verdict, f64)> {
        let dt = self.cfg.period_s();
        let start = self.t;
        for _ in 0..(seconds / dt) as usize {
            // As the loop does: read (the outcome of the last commands), judge, command.
            let measured = self.delayed[0] + self.noise() + self.offset + drift * (self.t - start);
            self.obs.command(self.last, dt);
            let verdict = self.obs.observe(&self.cfg, measured, true, self.link_s);
            if verdict != Verdict::Consistent {
                return Some((verdict, self.t - start));
            }
            let error = target - measured;
            self.integral = (self.integral + error * dt).clamp(-1000.0, 1000.0);
            let u = 1.2e-3 * error + 1e-3 * self.integral;
            let c = if error.abs() < 60.0 {
                ValveCommand::HOLD
            } else if u > 0.0 {
                ValveCommand {
                    inlet: u.min(1.0),
                    exhaust: 0.0,
                }
            } else {
                ValveCommand {
                    inlet: 0.0,
                    exhaust: (-u).min(1.0),
                }
            };
            let lag = dt / 0.006;
            self.opening.0 += lag * (if self.supply { c.inlet } else { 0.0 } - self.opening.0);
            self.opening.1 += lag * (if blocked { 0.0 } else { c.exhaust } - self.opening.1);
            self.p = (self.p + plant(self.p, self.opening.0, self.opening.1, leak) * dt).max(0.0);
            self.delayed.pop_front();
            self.delayed.push_back(self.p);
            self.t += dt;
            self.last = c;
        }
        None
    }

    /// Steps between pressures the way an operator's session does, healthy: through the
    /// unfolding range, and up to 20 kPa.
    fn exercise(&mut self) {
        for _ in 0..3 {
            for target in [
                12_000.0, 3_000.0, 20_000.0, 1_500.0, 8_000.0, 2_000.0, 15_000.0, 5_000.0,
            ] {
                assert_eq!(
                    self.regulate(target, 1.5, 0.0, 0.0, false),
                    None,
                    "a false alarm stepping to {target} Pa: {:?}",
                    self.obs.model(&self.cfg)
                );
            }
        }
    }
}

#[test]
fn the_curves_are_learned_from_fills_and_vents_and_raise_no_false_alarm() {
    let mut run = Run::new();
    assert!(run.obs.model(&run.cfg).fill.iter().all(Option::is_none));
    run.exercise();
    let (cfg, obs) = (run.cfg.clone(), run.obs);
    // The made-up chamber at 15 kPa, and at 2.5 kPa in its unfolding range: the true fill
    // and vent rates at full opening.
    for p in [15_000.0, 2_500.0] {
        let (f, v) = (
            obs.rate_at(&cfg, p, Valve::Inlet).unwrap(),
            obs.rate_at(&cfg, p, Valve::Exhaust).unwrap(),
        );
        let (truth_f, truth_v) = (plant(p, 1.0, 0.0, 0.0), -plant(p, 0.0, 1.0, 0.0));
        assert!(
            (f / truth_f - 1.0).abs() < 0.15,
            "fill at {p} Pa: {f} against {truth_f}"
        );
        assert!(
            (v / truth_v - 1.0).abs() < 0.15,
            "vent at {p} Pa: {v} against {truth_v}"
        );
    }
    // And on, healthy, for longer than the window.
    run.exercise();
}

#[test]
fn the_curves_are_not_extrapolated() {
    let mut run = Run::new();
    run.exercise();
    // Never above 20 kPa so far: at 26 kPa the supply fills the chamber far more slowly
    // than a line through the lower bins would say. Not judged there until learned there,
    // then judged without a false alarm.
    assert_eq!(run.obs.rate_at(&run.cfg, 26_000.0, Valve::Inlet), None);
    for _ in 0..4 {
        assert_eq!(run.regulate(26_000.0, 2.0, 0.0, 0.0, false), None);
        assert_eq!(run.regulate(6_000.0, 2.0, 0.0, 0.0, false), None);
    }
    assert!(
        run.obs.rate_at(&run.cfg, 25_000.0, Valve::Inlet).is_some(),
        "{:?}",
        run.obs.model(&run.cfg)
    );
}

#[test]
fn a_leak_a_drifting_sensor_and_a_blocked_exhaust_are_seen() {
    // A hole letting out 1.5 kPa/s at 10 kPa, while the loop holds 12 kPa.
    let mut run = Run::new();
    run.exercise();
    let (verdict, after) = run
        .regulate(12_000.0, 5.0, 1500.0, 0.0, false)
        .expect("the leak is not seen");
    assert_eq!(verdict, Verdict::Low);
    assert!(after < 5.0, "seen only after {after} s (a leak's budget is 5 s)");

    // A sensor reading ever lower, 2 kPa/s: the loop inflates the chamber.
    let mut run = Run::new();
    run.exercise();
    assert_eq!(run.regulate(15_000.0, 1.5, 0.0, 0.0, false), None);
    let before = run.p;
    let (verdict, after) = run
        .regulate(15_000.0, 5.0, 0.0, -2000.0, false)
        .expect("the drift is not seen");
    assert_eq!(verdict, Verdict::Low);
    assert!(
        after < 3.0 && run.p - before < 5000.0,
        "the true pressure rose {} Pa before it was seen after {after} s",
        run.p - before
    );

    // And one reading higher: the loop vents.
    let mut run = Run::new();
    run.exercise();
    let (verdict, _) = run
        .regulate(15_000.0, 5.0, 0.0, 2000.0, false)
        .expect("the drift up is not seen");
    assert_eq!(verdict, Verdict::High);

    // An exhaust that stays shut while the loop asks for 8 kPa less.
    let mut run = Run::new();
    run.exercise();
    assert_eq!(run.regulate(15_000.0, 1.5, 0.0, 0.0, false), None);
    let (verdict, after) = run
        .regulate(7_000.0, 2.0, 0.0, 0.0, true)
        .expect("the blocked exhaust is not seen");
    assert_eq!(verdict, Verdict::High);
    assert!(after < 1.0, "seen only after {after} s (its budget is 1 s)");
}

#[test]
fn nothing_is_judged_below_the_floor() {
    let mut run = Run::new();
    run.exercise();
    // Below observer_floor_pa a film tube is still flat: nothing to compare.
    assert_eq!(run.regulate(800.0, 5.0, 3000.0, 0.0, false), None);
    assert!(!run.obs.model(&run.cfg).judged);
}

#[test]
fn what_the_observer_learned_as_a_fault_began_is_thrown_away_when_it_is_found() {
    // A stretch counts in the curves only a couple of seconds after it was learned: a fault
    // found meanwhile may have been its doing (a failing supply, where the observer knows nothing
    // yet, would teach a bin a chamber that does not fill), and throws it away.
    let counted = |discard: bool| {
        let mut run = Run::new();
        // (From flat, the made-up tube takes most of a second to unfold.)
        assert_eq!(run.regulate(12_000.0, 1.5, 0.0, 0.0, false), None);
        let gathered: u32 = run.obs.fresh.iter().chain(&run.obs.aging).map(|b| b.fill.chunks).sum();
        assert!(gathered > 0, "the first fill taught nothing: the test shows nothing");
        assert!(
            run.obs.bins.iter().all(|b| b.fill.chunks == 0),
            "a stretch counted at once"
        );
        if discard {
            // As the supervisor does when it raises a fault.
            run.obs.discard_recent();
        }
        // Held (a regulator's trickle teaches nothing) for longer than a stretch waits.
        assert_eq!(run.regulate(12_000.0, 3.0 * PROVISIONAL_S, 0.0, 0.0, false), None);
        (gathered, run.obs.bins.iter().map(|b| b.fill.chunks).sum::<u32>())
    };
    let ((gathered, kept), (_, thrown)) = (counted(false), counted(true));
    assert_eq!(kept, gathered, "what the first fill taught did not count in the end");
    assert_eq!(thrown, 0, "what was thrown away counted");
}

#[test]
fn a_sensor_drifting_low_while_its_chamber_holds_is_seen_past_the_floor() {
    // As under the servo: the tip holds still, so the chamber's true pressure holds, and the
    // setpoint follows the drifting reading down. From 1.8 kPa, 2 kPa/s takes the reading below
    // the floor (1 kPa) in 0.4 s, before it has strayed far enough to be a fault.
    let mut run = Run::new();
    run.exercise();
    assert_eq!(run.regulate(1_800.0, 2.0, 0.0, 0.0, false), None);
    let (start, held) = (run.t, run.p);
    let seen = (0..150).find_map(|_| {
        run.offset = -2000.0 * (run.t - start);
        run.regulate(held + run.offset, 0.02, 0.0, 0.0, false)
    });
    let (verdict, _) = seen.expect("the drift is not seen");
    assert_eq!(verdict, Verdict::Low);
    let after = run.t - start;
    assert!(after < 3.0, "seen only after {after} s (its budget is 3 s)");
    assert!(
        held + run.offset < run.cfg.observer_floor_pa,
        "seen before the reading left the floor ({} Pa): the test shows nothing",
        held + run.offset
    );
    assert!(
        (run.p - held).abs() < 500.0,
        "the chamber did not hold: {} Pa against {held}",
        run.p
    );
}

#[test]
fn a_link_that_delays_the_readings_raises_no_false_alarm_once_its_delay_is_measured() {
    // A starved DAQ's readings arrive 250 ms late: the loop steps the chamber down, and the
    // vent it commands shows that much later than a valve and a sensor alone would make it.
    let step = |link_s: f64| {
        let mut run = Run::new();
        run.exercise();
        assert_eq!(run.regulate(15_000.0, 1.5, 0.0, 0.0, false), None);
        let late = (0.25 / run.cfg.period_s()) as usize;
        let oldest = run.delayed[0];
        for _ in 0..late {
            run.delayed.push_front(oldest);
        }
        run.link_s = link_s;
        [7_000.0, 14_000.0, 4_000.0].map(|target| run.regulate(target, 3.0, 0.0, 0.0, false))
    };
    assert!(
        step(0.0).iter().any(|v| matches!(v, Some((Verdict::High, _)))),
        "an unmeasured delay raised nothing: the test shows nothing"
    );
    assert_eq!(step(0.25 + 0.01), [None; 3], "a false alarm on a measured delay");
}
