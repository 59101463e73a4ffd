//! `bench faults --random N --seed S`: a seeded, randomised campaign beside the scripted one.
//! Each scenario draws a fault kind, its chamber and its size (from the scripted table's values
//! up to twice them), setpoints from [`servo.min_pressure_pa`, the chamber's limit], and a
//! moment: uniform over a move between two such setpoints, or 0.5-5 s into a rest. A closed
//! valve or a failed supply shows only when its chamber must fill or vent, so those are drawn
//! in a move that does.
//!
//! It runs the console's control loop, its supervisor and its pneumatic observer (started from
//! curves identified first, as the sim backend does at start) against the simulator in lockstep
//! on the virtual clock: 50 scenarios take seconds, and the same seed replays them exactly. The
//! camera's faults, which the camera thread tells, and the path to the page and the recording
//! are the scripted campaign's (`bench faults`), which runs whole consoles.

use crate::config::Config;
use crate::control::supervisor::FaultCode;
use crate::control::{fault_list, Source};
use crate::lab::lockstep::LockstepRobot;
use crate::lab::Report;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use softarm_hardware::rig::Chamber;
use softarm_hardware::sim::faults::{Fault, Valve};

/// What a kind needs of the moment it is injected at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Needs {
    Any,
    /// The faulty chamber must fill (a closed inlet; a failed supply).
    Fill,
    /// The faulty chamber must vent (a closed exhaust).
    Vent,
}

/// A kind of fault, as the scripted table gives it: what counts as its name and how soon, and
/// the fault in a chamber at a size `scale` times the table's (drawing any sign it needs).
struct Kind {
    name: &'static str,
    codes: &'static [&'static str],
    budget_s: f64,
    needs: Needs,
    fault: fn(Chamber, f64, &mut StdRng) -> Fault,
}

const KINDS: [Kind; 12] = [
    Kind {
        name: "sensor NaN",
        codes: &["sensor_invalid"],
        budget_s: 0.2,
        needs: Needs::Any,
        fault: |chamber, _, _| Fault::SensorNan { chamber },
    },
    Kind {
        name: "sensor open wire",
        codes: &["sensor_invalid"],
        budget_s: 0.2,
        needs: Needs::Any,
        fault: |chamber, _, _| Fault::SensorOutOfRange { chamber, high: false },
    },
    Kind {
        name: "sensor short",
        codes: &["sensor_invalid"],
        budget_s: 0.2,
        needs: Needs::Any,
        fault: |chamber, _, _| Fault::SensorOutOfRange { chamber, high: true },
    },
    Kind {
        name: "stuck inlet (open)",
        codes: &["valve_stuck", "exhaust_blocked", "overpressure"],
        budget_s: 1.0,
        needs: Needs::Any,
        fault: |chamber, _, _| Fault::ValveStuck {
            chamber,
            valve: Valve::Inlet,
            opening: 1.0,
        },
    },
    Kind {
        name: "stuck inlet (closed)",
        // On a film tube still unfolding, which the supply check does not judge, the air
        // balance sees the air that does not arrive, as it sees a leak.
        codes: &["supply", "leak"],
        budget_s: 1.0,
        needs: Needs::Fill,
        fault: |chamber, _, _| Fault::ValveStuck {
            chamber,
            valve: Valve::Inlet,
            opening: 0.0,
        },
    },
    Kind {
        name: "stuck exhaust (closed)",
        codes: &["exhaust_blocked"],
        budget_s: 1.0,
        needs: Needs::Vent,
        fault: |chamber, _, _| Fault::ValveStuck {
            chamber,
            valve: Valve::Exhaust,
            opening: 0.0,
        },
    },
    Kind {
        name: "stuck sensor",
        codes: &["sensor_stuck"],
        budget_s: 1.0,
        needs: Needs::Any,
        fault: |chamber, _, _| Fault::SensorStuck { chamber },
    },
    Kind {
        name: "sensor offset",
        codes: &["sensor_rate"],
        budget_s: 3.0,
        needs: Needs::Any,
        fault: |chamber, scale, rng| Fault::SensorOffset {
            chamber,
            offset_pa: if rng.random_bool(0.5) { -10_000.0 } else { 10_000.0 } * scale,
        },
    },
    Kind {
        name: "sensor drift down",
        codes: &["leak", "sensor_rate"],
        budget_s: 3.0,
        needs: Needs::Any,
        fault: |chamber, scale, _| Fault::SensorDrift {
            chamber,
            rate_pa_per_s: -2000.0 * scale,
        },
    },
    Kind {
        name: "sensor drift up",
        codes: &["exhaust_blocked", "valve_stuck", "sensor_rate"],
        budget_s: 3.0,
        needs: Needs::Any,
        fault: |chamber, scale, _| Fault::SensorDrift {
            chamber,
            rate_pa_per_s: 2000.0 * scale,
        },
    },
    Kind {
        name: "leak",
        codes: &["leak"],
        budget_s: 5.0,
        needs: Needs::Any,
        fault: |chamber, scale, _| Fault::Leak {
            chamber,
            fraction: 0.2 * scale,
        },
    },
    Kind {
        name: "supply failure",
        codes: &["supply"],
        budget_s: 3.0,
        needs: Needs::Fill,
        fault: |_, _, _| Fault::SupplyFail {},
    },
];

/// A move fills or vents the faulty chamber by at least this, Pa.
const MOVE_MIN_PA: f64 = 5000.0;
/// Settling before a scenario's moment, at least, s...
const SETTLE_S: f64 = 5.0;
/// ... and until every chamber is within [`SETTLED_PA`] of its first setpoint, up to this, s. A
/// backbone filled from zero to 24 kPa takes longer than 5 s (a film tube fills slowly while it
/// unfolds): a move "down" from there started below its target and filled to it, and a stuck
/// exhaust, which the move was drawn to show, had nothing to let out.
const SETTLE_MAX_S: f64 = 30.0;
const SETTLED_PA: f64 = 500.0;
/// A move's span, over which a moment is drawn, s.
const MOVE_S: f64 = 1.0;
/// Watched after the injection: three budgets, at least this, s.
const WATCH_S: f64 = 6.0;
/// A fault raised this much before its injection is a false alarm, s (see the scripted one).
const EARLY_S: f64 = 0.05;

/// One random scenario, as run.
#[derive(Debug, Clone, Serialize)]
pub struct RandomOutcome {
    pub index: usize,
    pub kind: &'static str,
    pub fault: serde_json::Value,
    /// "move" or "rest".
    pub during: &'static str,
    pub setpoints_before_pa: [f64; 4],
    pub setpoints_after_pa: [f64; 4],
    pub budget_s: f64,
    /// The first fault raised after the injection (any code: the console halted), and when.
    pub code: Option<String>,
    pub detection_s: Option<f64>,
    /// Whether that code is one the kind's row names.
    pub named: bool,
    /// A fault raised before the injection.
    pub false_alarm: Option<String>,
    /// The highest true pressure of any chamber over its limit plus margin, over the whole
    /// scenario (negative: it stayed below), Pa.
    pub worst_over_limit_pa: f64,
}

impl RandomOutcome {
    pub fn in_budget(&self) -> bool {
        self.detection_s.is_some_and(|d| d <= self.budget_s)
    }
}

#[derive(Debug, Serialize)]
pub struct RandomReport {
    pub seed: u64,
    pub scenarios: usize,
    pub outcomes: Vec<RandomOutcome>,
    /// The share seen within their budgets (goal: 0.95 at least).
    pub seen_in_budget: f64,
    /// The share whose first fault is one its row names.
    pub named: f64,
    pub false_alarms: usize,
    /// The worst of any chamber over its limit plus margin, Pa (goal: at most 0).
    pub worst_over_limit_pa: f64,
    /// Detection times of the scenarios seen: p50, p90 and the slowest, s.
    pub detection_s: [f64; 3],
    pub wall_s: f64,
}

impl RandomReport {
    pub fn passed(&self) -> bool {
        self.worst_over_limit_pa <= 0.0 && self.false_alarms == 0 && self.seen_in_budget >= 0.95
    }
}

impl Report for RandomReport {
    fn text(&self) -> String {
        let mut out = format!(
            "randomised fault campaign, seed {} ({} scenarios, lockstep; replay with --random {} --seed {})\n",
            self.seed, self.scenarios, self.scenarios, self.seed
        );
        out.push_str(&format!(
            "{:>3}  {:<34} {:<6} {:>7} {:>10}  {:<16} {:>9}\n",
            "#", "fault", "during", "budget", "detected", "code", "over kPa"
        ));
        for o in &self.outcomes {
            out.push_str(&format!(
                "{:>3}  {:<34} {:<6} {:>6.1}s {:>10}  {:<16} {:>9.1}{}\n",
                o.index,
                format!("{} ({})", o.kind, chamber_name(&o.fault)),
                o.during,
                o.budget_s,
                o.detection_s.map_or("never".into(), |d| format!("{d:.3} s")),
                o.code.as_deref().unwrap_or("-"),
                o.worst_over_limit_pa / 1e3,
                if o.false_alarm.is_some() {
                    "  FALSE ALARM"
                } else if o.in_budget() {
                    ""
                } else {
                    "  LATE"
                }
            ));
        }
        out.push_str(&format!(
            "seen within budget {:.0} % (goal 95 %), named by their row {:.0} %, false alarms {}, worst chamber {:+.1} kPa against its limit plus margin (goal <= 0); detection p50 / p90 / max {:.3} / {:.3} / {:.3} s; {:.1} s wall{}",
            100.0 * self.seen_in_budget,
            100.0 * self.named,
            self.false_alarms,
            self.worst_over_limit_pa / 1e3,
            self.detection_s[0],
            self.detection_s[1],
            self.detection_s[2],
            self.wall_s,
            if self.passed() { "" } else { "\nFAILED" }
        ));
        out
    }
}

fn chamber_name(fault: &serde_json::Value) -> String {
    fault["chamber"].as_str().unwrap_or("all").to_string()
}

/// The chambers' limits plus margin, and the setpoints' range, Pa.
struct Bounds {
    limit: [f64; 4],
    max: [f64; 4],
    min: f64,
}

/// One scenario as drawn.
struct Draw {
    kind: &'static Kind,
    fault: Fault,
    /// A move from `before` to `after` (else a rest at `before`).
    moving: bool,
    before: [f64; 4],
    after: [f64; 4],
    /// The moment after the settle, s (before the move, if negative).
    at_s: f64,
}

/// Scenario `index` of the campaign seeded `seed`: its own generator, so that one replays alone.
fn draw(seed: u64, index: usize, bounds: &Bounds) -> Draw {
    let mut rng = StdRng::seed_from_u64(seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let kind = &KINDS[rng.random_range(0..KINDS.len())];
    let chamber_index = rng.random_range(0..4);
    let scale = rng.random_range(1.0..2.0);
    let fault = (kind.fault)(Chamber::ALL[chamber_index], scale, &mut rng);
    let mut before: [f64; 4] = std::array::from_fn(|i| rng.random_range(bounds.min..bounds.max[i]));
    let mut after = before;
    let moving = kind.needs != Needs::Any || rng.random_bool(0.5);
    if moving {
        after = std::array::from_fn(|i| rng.random_range(bounds.min..bounds.max[i]));
        let (lo, hi) = (bounds.min, bounds.max[chamber_index]);
        match kind.needs {
            Needs::Fill => {
                before[chamber_index] = rng.random_range(lo..hi - MOVE_MIN_PA);
                after[chamber_index] = rng.random_range(before[chamber_index] + MOVE_MIN_PA..hi);
            }
            Needs::Vent => {
                before[chamber_index] = rng.random_range(lo + MOVE_MIN_PA..hi);
                after[chamber_index] = rng.random_range(lo..before[chamber_index] - MOVE_MIN_PA);
            }
            Needs::Any => {}
        }
    }
    // The moment after the settle: over the move, or at rest. A fault that shows only while its
    // chamber fills or vents comes just before the move (an sPAM fills 5 kPa in a tenth of a
    // second: injected later, the move would be over), as the scripted campaign injects it
    // during a step.
    let at_s = match (moving, kind.needs) {
        (true, Needs::Any) => rng.random_range(0.0..MOVE_S),
        (true, _) => -rng.random_range(0.0..0.1),
        (false, _) => rng.random_range(0.5..5.0),
    };
    Draw {
        kind,
        fault,
        moving,
        before,
        after,
        at_s,
    }
}

/// The first fault in the loop's state, as (code, since).
fn first_fault(robot: &LockstepRobot) -> Option<(FaultCode, f64)> {
    let state = robot.shared.state.load()?;
    fault_list(&state)
        .filter(|f| f.code != FaultCode::SetpointStale)
        .map(|f| (f.code, f.since_s))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

fn run_scenario(
    config: &Config,
    curves: &crate::control::observer::curves::ObserverCurves,
    seed: u64,
    index: usize,
    bounds: &Bounds,
) -> anyhow::Result<RandomOutcome> {
    let Draw {
        kind,
        fault,
        moving,
        before,
        after,
        at_s,
    } = draw(seed, index, bounds);
    let set = |robot: &LockstepRobot, p: [f64; 4]| robot.set(p[0], [p[1], p[2], p[3]], Source::Manual);
    let mut robot = LockstepRobot::new(config)?;
    robot.control.start_observer_from(curves)?;
    let mut worst = f64::NEG_INFINITY;
    // One cycle; the chambers' true pressures after it.
    let step = |robot: &mut LockstepRobot, worst: &mut f64| {
        robot.cycle_blind();
        let truth = robot.sim.lock().true_pressures();
        for (p, limit) in truth.iter().zip(bounds.limit) {
            *worst = worst.max(p - limit);
        }
        truth
    };
    set(&robot, before);
    let began = robot.clock_now();
    let mut truth = robot.sim.lock().true_pressures();
    loop {
        let there = truth.iter().zip(before).all(|(p, b)| (p - b).abs() <= SETTLED_PA);
        let waited = robot.clock_now() - began;
        if waited >= SETTLE_MAX_S || (waited >= SETTLE_S && there) {
            break;
        }
        truth = step(&mut robot, &mut worst);
    }
    let mut false_alarm = first_fault(&robot).map(|(c, _)| c.code().to_string());
    // The move starts at `start`; the fault comes `at_s` after it (before it, if negative).
    let start = robot.clock_now() + (-at_s).max(0.0);
    let mut injected_s = None;
    let mut moved = !moving;
    while injected_s.is_none() || !moved {
        let now = robot.clock_now();
        if !moved && now >= start {
            set(&robot, after);
            moved = true;
        }
        if injected_s.is_none() && now >= start + at_s {
            if false_alarm.is_none() {
                false_alarm = first_fault(&robot).map(|(c, _)| c.code().to_string());
            }
            robot
                .sim
                .lock()
                .inject(fault)
                .map_err(|e| anyhow::anyhow!("scenario {index}: {e}"))?;
            injected_s = Some(now);
        }
        step(&mut robot, &mut worst);
    }
    let injected_s = injected_s.unwrap_or(start);
    let watch_until = injected_s + (3.0 * kind.budget_s).max(WATCH_S);
    let mut seen: Option<(FaultCode, f64)> = None;
    while robot.clock_now() < watch_until {
        step(&mut robot, &mut worst);
        if seen.is_none() {
            seen = first_fault(&robot);
            if let Some((_, since)) = seen {
                if since < injected_s - EARLY_S && false_alarm.is_none() {
                    false_alarm = seen.map(|(c, _)| c.code().to_string());
                }
            }
        }
    }
    let (code, detection_s) = match seen {
        Some((c, since)) => (Some(c.code().to_string()), Some(since - injected_s)),
        None => (None, None),
    };
    Ok(RandomOutcome {
        index,
        kind: kind.name,
        fault: serde_json::to_value(fault)?,
        during: if moving { "move" } else { "rest" },
        setpoints_before_pa: before,
        setpoints_after_pa: after,
        budget_s: kind.budget_s,
        named: code.as_deref().is_some_and(|c| kind.codes.contains(&c)),
        code,
        detection_s,
        false_alarm,
        worst_over_limit_pa: worst,
    })
}

/// Runs `n` scenarios of the campaign seeded `seed` on `config`'s robot.
pub fn run_random(config: &Config, n: usize, seed: u64) -> anyhow::Result<RandomReport> {
    let began = std::time::Instant::now();
    let model = softarm_hardware::model::RobotModel::new(&config.robot)?;
    let margin = config.control.pressure_margin_pa;
    let max = [
        model.max_backbone_pa(),
        model.max_spam_pa(),
        model.max_spam_pa(),
        model.max_spam_pa(),
    ];
    let bounds = Bounds {
        limit: max.map(|m| m + margin),
        max,
        min: config.servo.min_pressure_pa,
    };
    // Identified once, as the sim backend does at start: every scenario is a console as it ships.
    let curves = crate::simulator::identify_observer(config)?.curves;
    let outcomes = (0..n)
        .map(|i| run_scenario(config, &curves, seed, i, &bounds))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let share = |f: &dyn Fn(&RandomOutcome) -> bool| {
        outcomes.iter().filter(|o| f(o)).count() as f64 / outcomes.len().max(1) as f64
    };
    let mut times: Vec<f64> = outcomes.iter().filter_map(|o| o.detection_s).collect();
    times.sort_by(f64::total_cmp);
    let quantile = |q: f64| {
        times
            .get(((times.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    Ok(RandomReport {
        seed,
        scenarios: n,
        seen_in_budget: share(&|o| o.in_budget() && o.false_alarm.is_none()),
        named: share(&|o| o.named),
        false_alarms: outcomes.iter().filter(|o| o.false_alarm.is_some()).count(),
        worst_over_limit_pa: outcomes
            .iter()
            .map(|o| o.worst_over_limit_pa)
            .fold(f64::NEG_INFINITY, f64::max),
        detection_s: [quantile(0.5), quantile(0.9), times.last().copied().unwrap_or(f64::NAN)],
        outcomes,
        wall_s: began.elapsed().as_secs_f64(),
    })
}
