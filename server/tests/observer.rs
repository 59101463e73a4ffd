//! The pneumatic observer against the simulator, on the virtual clock: the control loop, the
//! supervisor and the simulated robot in lockstep, its faults on (as the console ships). Random
//! steps and ramps of every chamber must raise no false alarm, and a leak or a drifting sensor
//! must be seen within its budget once the observer has learned the chambers, and the session
//! must go on without a false alarm after them.
#![allow(clippy::unwrap_used)]

use softarm_hardware::rig::{Chamber, Clock as _};
use softarm_hardware::sim::faults::Fault;
use softarm_server::control::observer::curves::ObserverCurves;
use softarm_server::control::{fault_list, Setpoints};
use softarm_server::lab::lockstep::LockstepRobot;

fn robot() -> LockstepRobot {
    let config = softarm_server::config::load(&[]).unwrap();
    assert!(
        config.control.observer_faults,
        "the observer's faults are on as the console ships"
    );
    LockstepRobot::with_queue(&config, 1 << 20).unwrap()
}

/// One 2 ms cycle, with the async side's heartbeat.
fn step(r: &mut LockstepRobot) {
    r.clock.advance(0.002);
    r.shared.beat();
    r.control.process();
}

fn faults(r: &LockstepRobot) -> Vec<String> {
    fault_list(&r.shared.state.load().unwrap())
        .map(|f| format!("{:?}", f.code))
        .collect()
}

/// Resets until no fault remains (at most a few seconds).
fn recover(r: &mut LockstepRobot) {
    r.sim.lock().clear_faults();
    for _ in 0..20 {
        r.shared.request_reset();
        for _ in 0..100 {
            step(r);
        }
        if faults(r).is_empty() {
            return;
        }
    }
    panic!("the console does not recover: {:?}", faults(r));
}

/// Injects `fault` into the simulated robot.
fn inject(r: &mut LockstepRobot, fault: Fault) {
    r.sim.lock().inject(fault).unwrap();
}

/// Holds `setpoints` for `seconds`; the first fault raised meanwhile, and when.
fn hold(r: &mut LockstepRobot, setpoints: Setpoints, seconds: f64) -> Option<(f64, Vec<String>)> {
    r.shared.setpoints.set(setpoints);
    for k in 0..(seconds * 500.0) as usize {
        step(r);
        let f = faults(r);
        if !f.is_empty() {
            return Some((k as f64 * 0.002, f));
        }
    }
    None
}

#[test]
fn random_moves_of_every_chamber_raise_no_false_alarm() {
    // sPAMs from the floor of the unfolding range to 16 kPa, the backbone up to the lift's
    // 26 kPa; steps and ramps (as the servo moves), held 0.5-3.4 s.
    let spams = [1500.0, 1500.0, 2000.0, 3000.0, 5000.0, 8000.0, 12000.0, 16000.0];
    let backbones = [5000.0, 6000.0, 7000.0, 10000.0, 10000.0, 26000.0];
    // Learned in use from nothing (three seeds), and started from an identification run's
    // curves (two).
    let curves = identified();
    for (seed, start) in [
        (1u64, None),
        (2, None),
        (3, None),
        (1, Some(&curves)),
        (2, Some(&curves)),
    ] {
        let mut r = robot();
        if let Some(c) = start {
            r.control.start_observer_from(c).unwrap();
        }
        let mut state = seed;
        let mut pick = move |n: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % n as u64) as usize
        };
        let mut t = 0.0;
        let mut worst = [0.0f64; 4];
        while t < 240.0 {
            let to = Setpoints {
                backbone_pa: backbones[pick(backbones.len())],
                spam_pa: std::array::from_fn(|_| spams[pick(spams.len())]),
            };
            let hold_s = 0.5 + pick(30) as f64 / 10.0;
            let ramp = pick(3) == 0;
            let from = r.shared.setpoints.load().0;
            let steps = (hold_s * 500.0) as usize;
            for k in 0..steps {
                if k % 5 == 0 {
                    let f = if ramp { k as f64 / steps as f64 } else { 1.0 };
                    r.shared.setpoints.set(Setpoints {
                        backbone_pa: from.backbone_pa + f * (to.backbone_pa - from.backbone_pa),
                        spam_pa: std::array::from_fn(|i| from.spam_pa[i] + f * (to.spam_pa[i] - from.spam_pa[i])),
                    });
                }
                step(&mut r);
                for (w, m) in worst.iter_mut().zip(r.control.observer_models()) {
                    *w = w.max(m.ratio);
                }
                let f = faults(&r);
                assert!(f.is_empty(), "seed {seed} (identified: {}), {t:.1} s: a false alarm {f:?} moving to {to:?} (ramp {ramp}); the observer: {:?}", start.is_some(), r.control.observer_models());
            }
            t += hold_s;
        }
        // How near each chamber's reading came to its tolerance (1: a fault), for the README.
        eprintln!(
            "seed {seed}{}: the nearest to the tolerance, per chamber: {worst:.2?}",
            if start.is_some() { ", identified" } else { "" }
        );
    }
}

#[test]
fn a_leak_and_a_drifting_sensor_are_seen_within_their_budgets() {
    let mut r = robot();
    // The first moves of a session: the observer learns the chambers' curves from them.
    for _ in 0..3 {
        for (backbone_pa, spam1_pa) in [
            (10000.0, 14000.0),
            (6000.0, 1000.0),
            (10000.0, 12000.0),
            (8000.0, 3000.0),
            (10000.0, 8000.0),
            (10000.0, 3000.0),
            (26000.0, 3000.0),
            (6000.0, 3000.0),
            (26000.0, 3000.0),
            (10000.0, 3000.0),
        ] {
            assert_eq!(
                hold(
                    &mut r,
                    Setpoints {
                        backbone_pa,
                        spam_pa: [spam1_pa, 3000.0, 3000.0]
                    },
                    1.5
                ),
                None,
                "a false alarm while learning"
            );
        }
    }
    let s1 = Chamber::Spam1;
    let mut cases = fault_cases();
    // sPAM 1 held at 2 kPa, in its film's unfolding range (the servo keeps it at 1.5 kPa: a
    // known miss there, see the fault campaign, unless the observer starts identified).
    cases.push((
        "sPAM 1's sensor drifting -2 kPa/s at 2 kPa",
        s1,
        10000.0,
        2000.0,
        Fault::SensorDrift {
            chamber: s1,
            rate_pa_per_s: -2000.0,
        },
        "Leak(Spam1)",
        3.0,
    ));
    see_each(&mut r, &cases);
    // The session goes on after the faults, lifts and all: no false alarm.
    recover(&mut r);
    for (backbone_pa, spam1_pa) in [
        (6000.0, 3000.0),
        (26000.0, 3000.0),
        (26000.0, 6000.0),
        (6000.0, 2000.0),
        (26000.0, 2000.0),
        (10000.0, 3000.0),
    ] {
        assert_eq!(
            hold(
                &mut r,
                Setpoints {
                    backbone_pa,
                    spam_pa: [spam1_pa, 3000.0, 3000.0]
                },
                2.0
            ),
            None,
            "a false alarm after the faults"
        );
    }
}

/// A fault case: its name, the chamber, the backbone's and sPAM 1's setpoints, the fault, the
/// code it must raise and its budget, s.
type Case = (&'static str, Chamber, f64, f64, Fault, &'static str, f64);

fn fault_cases() -> Vec<Case> {
    let bb = Chamber::Backbone;
    vec![
        (
            "a leak of 20 % of a valve, at 10 kPa",
            bb,
            10000.0,
            3000.0,
            Fault::Leak {
                chamber: bb,
                fraction: 0.2,
            },
            "Leak(Backbone)",
            5.0,
        ),
        (
            "the same leak with the box lifted (26 kPa)",
            bb,
            26000.0,
            3000.0,
            Fault::Leak {
                chamber: bb,
                fraction: 0.2,
            },
            "Leak(Backbone)",
            5.0,
        ),
        (
            "a sensor drifting -2 kPa/s at 26 kPa",
            bb,
            26000.0,
            3000.0,
            Fault::SensorDrift {
                chamber: bb,
                rate_pa_per_s: -2000.0,
            },
            "Leak(Backbone)",
            3.0,
        ),
        (
            "a sensor drifting +2 kPa/s at 26 kPa",
            bb,
            26000.0,
            3000.0,
            Fault::SensorDrift {
                chamber: bb,
                rate_pa_per_s: 2000.0,
            },
            "ExhaustBlocked(Backbone)",
            3.0,
        ),
    ]
}

/// Each case in turn, from a recovered console held 4 s at its setpoints: seen within its
/// budget, as its code, the true pressure within the limit plus margin.
fn see_each(r: &mut LockstepRobot, cases: &[Case]) {
    let margin = r.config.control.pressure_margin_pa;
    for &(name, chamber, backbone_pa, spam1_pa, fault, code, budget_s) in cases {
        let limit = r.model.max_pa()[chamber.index()] + margin;
        recover(r);
        assert_eq!(
            hold(
                r,
                Setpoints {
                    backbone_pa,
                    spam_pa: [spam1_pa, 3000.0, 3000.0]
                },
                4.0
            ),
            None,
            "{name}: a false alarm before the fault"
        );
        r.sim.lock().inject(fault).unwrap();
        let mut peak: f64 = 0.0;
        let mut seen = None;
        for k in 0..(2.0 * budget_s * 500.0) as usize {
            step(r);
            peak = peak.max(r.sim.lock().true_pressures()[chamber.index()]);
            let f = faults(r);
            if !f.is_empty() {
                seen = Some((k as f64 * 0.002, f));
                break;
            }
        }
        let (after, raised) = seen.unwrap_or_else(|| {
            panic!(
                "{name}: not seen in {} s; the observer: {:?}",
                2.0 * budget_s,
                r.control.observer_models()[chamber.index()]
            )
        });
        eprintln!("{name}: {raised:?} after {after:.3} s, peak {peak:.0} Pa");
        assert_eq!(raised, [code], "{name}");
        assert!(
            after <= budget_s,
            "{name}: seen only after {after:.3} s (budget {budget_s} s)"
        );
        assert!(
            peak <= limit,
            "{name}: the true pressure reached {peak:.0} Pa, past the limit plus margin ({limit:.0} Pa)"
        );
    }
}

/// The curves an identification run learns of the simulated robot (as `softarm doctor
/// --identify-observer` does on a rig), on a virtual clock of its own.
fn identified() -> ObserverCurves {
    let id = softarm_server::simulator::identify_observer(&softarm_server::config::load(&[]).unwrap()).unwrap();
    for run in id.runs {
        assert!(run.fill_bins >= 20 && run.vent_bins >= 20, "{run:?}");
    }
    id.curves
}

#[test]
fn started_from_identified_curves_a_sensor_frozen_as_the_backbone_first_fills_is_seen_at_once() {
    // The identification ends with each sensor's noise at rest, and the curves keep how often
    // a reading repeats: the stuck rule is on from the console's first reading. Learned in use,
    // it needs 2 s with the valves shut first, and a backbone filling at start has none.
    let curves = identified();
    let rates = curves.sensor_repeat_rate.unwrap();
    // The simulator's MPX5100: 60 Pa of noise, about 2.2 steps of its 12-bit converter.
    assert!(rates.iter().all(|r| (0.05..0.4).contains(r)), "{rates:?}");
    let mut r = robot();
    assert!(
        r.control
            .observer_models()
            .iter()
            .all(|m| m.stuck_rule == softarm_server::control::noise::StuckRule::Learning),
        "no curves: every rule learning"
    );
    r.control.start_observer_from(&curves).unwrap();
    let rules = r.control.observer_models().map(|m| m.stuck_rule.repeats());
    assert!(
        rules.iter().all(|k| k.is_some_and(|k| (8..=40).contains(&k))),
        "{rules:?}"
    );
    let fill = Setpoints {
        backbone_pa: 20000.0,
        spam_pa: [1500.0; 3],
    };
    assert_eq!(hold(&mut r, fill, 0.5), None, "a false alarm as the backbone fills");
    inject(
        &mut r,
        Fault::SensorStuck {
            chamber: Chamber::Backbone,
        },
    );
    let (after, raised) = hold(&mut r, fill, 2.0).expect("the frozen sensor is not seen");
    assert_eq!(raised, ["SensorStuck(Backbone)"]);
    // The run must last 0.1 s (`control::noise::MIN_RUN_S`); the moving valves' own rule
    // (`control.stuck_cycles`, 0.5 s) would come later.
    assert!(after < 0.15, "seen after {after:.3} s");
}

#[test]
fn an_inlet_stuck_closed_on_a_film_still_unfolding_is_seen_by_the_air_balance() {
    // The servo fills an sPAM from its 1.5 kPa floor, where the supply check does not judge (a
    // film tube below `control.fill_check_from_pa` may not rise yet): the air balance, which
    // leaves a wide-open inlet to that check above it, judges the chamber itself there.
    let mut r = robot();
    r.control.start_observer_from(&identified()).unwrap();
    let floor = Setpoints {
        backbone_pa: 10000.0,
        spam_pa: [1500.0; 3],
    };
    assert_eq!(hold(&mut r, floor, 4.0), None, "a false alarm at the floor");
    inject(
        &mut r,
        Fault::ValveStuck {
            chamber: Chamber::Spam1,
            valve: softarm_hardware::sim::faults::Valve::Inlet,
            opening: 0.0,
        },
    );
    let fill = Setpoints {
        spam_pa: [12000.0, 1500.0, 1500.0],
        ..floor
    };
    let (after, raised) = hold(&mut r, fill, 3.0).expect("the closed inlet is not seen");
    assert_eq!(raised, ["Leak(Spam1)"]);
    assert!(after <= 1.0, "seen after {after:.3} s (budget 1 s)");
}

#[test]
fn started_from_identified_curves_the_first_faults_are_seen_within_their_budgets() {
    // No learning moves: the session's first holds are the cases' own.
    let mut r = robot();
    r.control.start_observer_from(&identified()).unwrap();
    let s1 = Chamber::Spam1;
    let mut cases = fault_cases();
    // At the servo's rest, sPAM 1 at 1.5 kPa: the fault campaign's known miss when the observer
    // learns in use, where it has never seen the chamber move.
    for spam1_pa in [2000.0, 1500.0] {
        cases.push((
            "sPAM 1's sensor drifting -2 kPa/s",
            s1,
            10000.0,
            spam1_pa,
            Fault::SensorDrift {
                chamber: s1,
                rate_pa_per_s: -2000.0,
            },
            "Leak(Spam1)",
            3.0,
        ));
    }
    see_each(&mut r, &cases);
}

/// The randomised fault campaign (`softarm bench faults --random 50 --seed S`), from a seed
/// derived from the commit under test: fixed for a commit, new for every commit, printed so that
/// a failure can be replayed. Kinds, chambers, sizes, setpoints and moments are drawn; the loop,
/// its supervisor and the observer (from curves identified first) run in lockstep.
#[test]
fn a_randomised_campaign_raises_no_false_alarm_and_sees_90_percent_in_budget() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let head = std::process::Command::new("git")
        .args(["-C", root, "rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let seed = u64::from_str_radix(head.get(..16).unwrap_or("5eed"), 16).unwrap_or(0x5eed);
    println!("commit {head:?}: replay with `softarm bench faults --random 50 --seed {seed}`");
    let config = softarm_server::config::load(&[]).unwrap();
    let report = softarm_server::lab::campaign::random::run_random(&config, 50, seed).unwrap();
    use softarm_server::lab::Report as _;
    println!("{}", report.text());
    assert_eq!(report.false_alarms, 0, "seed {seed}");
    // #29's goal is 95 %; seeds 1-30 meet it (all 1,500 in budget). The suite holds a commit's
    // seed to 90 %, at most five of fifty late, so that it fails only where detection got
    // worse; `bench faults --random` reports the goal.
    assert!(report.seen_in_budget >= 0.90, "seed {seed}: {}", report.seen_in_budget);
    // Every scenario ran its fault: a detection or a watch to its end.
    assert_eq!(report.outcomes.len(), 50);
}

/// How many bins of each chamber's fill and vent curves the loop's observer knows now.
fn learned(r: &LockstepRobot) -> Vec<(usize, usize)> {
    r.control
        .observer_models()
        .iter()
        .map(|m| (m.fill.iter().flatten().count(), m.vent.iter().flatten().count()))
        .collect()
}

/// "Identify now" (`POST /api/observer/identify`), the loop's side, on the virtual clock: the
/// loop hands its rig to the identification run between two cycles, publishes the state and
/// the records of every cycle meanwhile, and takes the rig back vented with the observer on the
/// curves it learned. Then the session goes on without a false alarm.
#[test]
fn an_identification_asked_for_runs_on_the_loops_rig_and_the_observer_takes_its_curves() {
    let mut r = robot();
    assert!(hold(
        &mut r,
        Setpoints {
            backbone_pa: 10000.0,
            spam_pa: [6000.0, 0.0, 0.0]
        },
        3.0
    )
    .is_none());
    assert!(
        learned(&r).iter().all(|&(f, v)| f + v < 10),
        "it starts from nothing: {:?}",
        learned(&r)
    );
    let cycles = r.shared.state.load().unwrap().cycles;
    while r.shared.samples.pop().is_some() {}
    let asked = r.shared.request_identify().unwrap();
    assert!(r.shared.identify_running());
    assert_eq!(r.shared.request_identify(), None, "one run at a time");
    assert!(r.control.serve_identify_request());
    assert!(!r.control.serve_identify_request(), "it answers each request once");
    let (curves, took_s) = r.shared.take_identify_answer(asked).unwrap().unwrap();
    assert!(!r.shared.identify_running());
    assert!((30.0..600.0).contains(&took_s), "{took_s} s");
    // The observer judges from the curves now, the ones the answer carries.
    assert!(
        learned(&r).iter().all(|&(f, v)| f >= 20 && v >= 20),
        "{:?}",
        learned(&r)
    );
    assert!(curves.observers(&r.config.control, r.model.max_pa()).is_ok());
    // Every cycle of the run was published and recorded, at the loop's period.
    let state = r.shared.state.load().unwrap();
    let ran = (state.cycles - cycles) as f64;
    assert!(
        (0.9..1.1).contains(&(ran / (took_s * 500.0))),
        "{ran} cycles in {took_s} s"
    );
    assert!(
        r.shared.samples.len() as f64 >= 0.9 * ran,
        "{} records of {ran} cycles",
        r.shared.samples.len()
    );
    // Back vented, every setpoint at zero: what was set before is not what is wanted after.
    assert_eq!(r.shared.setpoints.load().0, Setpoints::default());
    assert!(state.pressure_pa.iter().all(|&p| p < 3000.0), "{:?}", state.pressure_pa);
    // The checks start afresh: no false alarm from what they remembered of before the run.
    assert!(hold(&mut r, Setpoints::default(), 2.0).is_none());
    let after = hold(
        &mut r,
        Setpoints {
            backbone_pa: 10000.0,
            spam_pa: [12000.0, 4000.0, 0.0],
        },
        8.0,
    );
    assert!(after.is_none(), "{after:?}");
}

/// The e-stop stops an identification run at its next cycle: the chambers vent, the loop
/// latches the e-stop, and the observer keeps what it had.
#[test]
fn the_estop_stops_an_identification_and_latches() {
    let mut r = robot();
    assert!(hold(
        &mut r,
        Setpoints {
            backbone_pa: 10000.0,
            spam_pa: [0.0; 3]
        },
        1.0
    )
    .is_none());
    let before = learned(&r);
    let asked = r.shared.request_identify().unwrap();
    r.shared.estop();
    let t0 = r.clock.now_s();
    assert!(r.control.serve_identify_request());
    let why = r.shared.take_identify_answer(asked).unwrap().unwrap_err();
    assert!(why.contains("stopped"), "{why}");
    assert!(r.clock.now_s() - t0 < 0.01, "it stopped at its first cycle");
    assert_eq!(learned(&r), before);
    step(&mut r);
    let state = r.shared.state.load().unwrap();
    assert_eq!(state.mode, softarm_server::control::Mode::Estop);
    assert!(state.valves.iter().all(|v| v.inlet == 0.0), "{:?}", state.valves);
    assert!(!r.shared.identify_running());
}
