//! The control core in lockstep with the simulator on the virtual clock: supervisor reactions
//! within cycles, e-stop and reset, watchdog, and a stalled recorder.
#![allow(clippy::unwrap_used)]

use softarm_hardware::rig::{Chamber, ValveCommand, VirtualClock};
use softarm_hardware::sim::faults::{Fault, Valve};
use softarm_hardware::sim::SimHandle;
use softarm_server::control::supervisor::FaultCode;
use softarm_server::control::{ControlLoop, LoopHandle, Mode, ResetOutcome, Setpoints};
use softarm_server::lab::lockstep::LockstepRobot;
use std::sync::Arc;

struct Rig {
    control: ControlLoop<SimHandle>,
    sim: SimHandle,
    clock: Arc<VirtualClock>,
    shared: Arc<LoopHandle>,
}

fn rig_with_queue(queue: usize) -> Rig {
    let config = softarm_server::config::load(&[]).unwrap();
    let LockstepRobot {
        control,
        sim,
        clock,
        shared,
        ..
    } = LockstepRobot::with_queue(&config, queue).unwrap();
    Rig {
        control,
        sim,
        clock,
        shared,
    }
}

fn rig() -> Rig {
    rig_with_queue(1 << 16)
}

impl Rig {
    /// One 2 ms cycle; the async side's heartbeat comes with it.
    fn cycle(&mut self) -> [ValveCommand; 4] {
        self.clock.advance(0.002);
        self.shared.beat();
        self.control.process()
    }

    fn run(&mut self, seconds: f64) {
        for _ in 0..(seconds * 500.0) as usize {
            self.cycle();
        }
    }

    fn set(&self, backbone: f64, spam: [f64; 3]) {
        self.shared.setpoints.set(Setpoints {
            backbone_pa: backbone,
            spam_pa: spam,
        });
    }

    fn state(&self) -> softarm_server::control::ControlState {
        self.shared.state.load().unwrap()
    }

    fn has(&self, code: FaultCode) -> bool {
        softarm_server::control::fault_list(&self.state()).any(|f| f.code == code)
    }

    fn reset(&mut self) -> ResetOutcome {
        let id = self.shared.request_reset();
        self.cycle();
        let (answered, outcome) = self.shared.reset_answer();
        assert_eq!(answered, id);
        outcome
    }
}

#[test]
fn regulates_pressures_to_their_setpoints() {
    let mut r = rig();
    r.set(10_000.0, [8_000.0, 3_000.0, 0.0]);
    r.run(8.0);
    let s = r.state();
    assert_eq!(
        s.mode,
        Mode::Manual,
        "{:?} {:?}",
        softarm_server::control::fault_list(&s).collect::<Vec<_>>(),
        s.pressure_pa
    );
    for (i, target) in [10_000.0, 8_000.0, 3_000.0].iter().enumerate() {
        assert!(
            (s.pressure_pa[i] - target).abs() < 400.0,
            "chamber {i}: {} vs {target}",
            s.pressure_pa[i]
        );
    }
    assert!(s.pressure_pa[3].abs() < 400.0);
}

#[test]
fn a_stuck_open_inlet_is_caught_before_the_limit_vented_and_latched() {
    let mut r = rig();
    r.set(0.0, [5_000.0, 0.0, 0.0]);
    r.run(1.0);
    r.sim
        .lock()
        .inject(Fault::ValveStuck {
            chamber: Chamber::Spam1,
            valve: Valve::Inlet,
            opening: 1.0,
        })
        .unwrap();
    let limit = 25_000.0 + 3_000.0;
    let mut peak = 0.0f64;
    let mut vented_after = None;
    for k in 0..1000 {
        let cmd = r.cycle();
        peak = peak.max(r.sim.lock().true_pressures()[1]);
        if cmd[1] == ValveCommand::VENT && vented_after.is_none() {
            vented_after = Some(k);
        }
    }
    let vented_after = vented_after.expect("never vented");
    assert!(
        f64::from(vented_after) * 0.002 < 1.0,
        "vented after {vented_after} cycles"
    );
    // Rising while the loop vents it gives the inlet away before the limit is reached.
    assert!(
        r.has(FaultCode::ValveStuck(Chamber::Spam1)),
        "{:?}",
        softarm_server::control::fault_list(&r.state()).collect::<Vec<_>>()
    );
    assert!(peak < limit, "the true pressure reached {peak:.0} Pa");
    assert_eq!(r.state().mode, Mode::Fault);
    assert!(
        !r.sim.lock().supply_open,
        "the supply is closed: the stuck inlet has nothing to let in"
    );
    // Latched: it stays vented, and the other chambers keep control.
    r.run(0.5);
    assert_eq!(r.state().valves[1], ValveCommand::VENT);
}

#[test]
fn an_overpressure_is_vented_within_two_cycles_and_latched() {
    let mut r = rig();
    r.set(0.0, [5_000.0, 0.0, 0.0]);
    r.run(1.0);
    // A sensor that reads 30 kPa too high looks like an overpressure: vented at once.
    r.sim
        .lock()
        .inject(Fault::SensorOffset {
            chamber: Chamber::Spam1,
            offset_pa: 30_000.0,
        })
        .unwrap();
    let mut k = 0;
    while r.cycle()[1] != ValveCommand::VENT {
        k += 1;
        assert!(k < 3, "not vented within 2 cycles");
    }
    assert!(r.has(FaultCode::Overpressure(Chamber::Spam1)) || r.has(FaultCode::SensorRate(Chamber::Spam1)));
    r.run(0.5);
    assert_eq!(r.state().valves[1], ValveCommand::VENT);
}

#[test]
fn a_failed_supply_is_a_fault_within_3_s_that_closes_the_supply_and_holds() {
    let mut r = rig();
    r.set(10_000.0, [6_000.0, 2_000.0, 2_000.0]);
    r.run(3.0);
    // Large steps everywhere, with a healthy supply: no false alarm.
    for spam in [
        [25_000.0, 0.0, 0.0],
        [0.0, 25_000.0, 25_000.0],
        [12_000.0, 3_000.0, 8_000.0],
    ] {
        r.set(20_000.0, spam);
        r.run(3.0);
        assert!(
            !softarm_server::control::fault_list(&r.state()).any(|f| matches!(f.code, FaultCode::Supply(_))),
            "a false supply fault at {spam:?}"
        );
    }
    r.set(10_000.0, [6_000.0, 2_000.0, 2_000.0]);
    r.run(3.0);
    // The compressor trips; the operator then asks sPAM 1 for more.
    r.sim.lock().inject(Fault::SupplyFail {}).unwrap();
    r.set(10_000.0, [14_000.0, 2_000.0, 2_000.0]);
    let injected = r.state().time_s;
    let mut seen = None;
    for _ in 0..(5.0 * 500.0) as usize {
        r.cycle();
        if seen.is_none()
            && softarm_server::control::fault_list(&r.state()).any(|f| matches!(f.code, FaultCode::Supply(_)))
        {
            seen = Some(r.state().time_s - injected);
        }
    }
    let seen = seen.unwrap_or_else(|| {
        panic!(
            "the failed supply was never detected; faults: {:?}",
            softarm_server::control::fault_list(&r.state())
                .map(|f| format!("{:?} at {:.2} s", f.code, f.since_s))
                .collect::<Vec<_>>()
        )
    });
    assert!(seen <= 3.0, "detected after {seen:.2} s");
    assert_eq!(r.state().mode, Mode::Fault);
    // The supply valve is closed and every chamber holds what it has (nothing is vented, so a
    // held load stays up).
    assert!(!r.sim.lock().supply_open, "the supply valve is still open");
    assert!(
        r.state().valves.iter().all(|v| *v == ValveCommand::HOLD),
        "{:?}",
        r.state().valves
    );
    let backbone = r.state().pressure_pa[0];
    assert!(
        backbone > 8_000.0,
        "the backbone was vented, or emptied before the fault (after {seen:.2} s): {backbone:.0} Pa"
    );
}

#[test]
fn a_nan_or_stuck_sensor_puts_its_chamber_in_the_safe_state() {
    let mut r = rig();
    r.set(0.0, [0.0, 6_000.0, 0.0]);
    r.run(1.0);
    r.sim
        .lock()
        .inject(Fault::SensorNan {
            chamber: Chamber::Spam2,
        })
        .unwrap();
    let cmd = r.cycle();
    assert_eq!(cmd[2], ValveCommand::VENT);
    assert!(r.has(FaultCode::SensorInvalid(Chamber::Spam2)));
    assert!(r.state().halted(), "a vented chamber halts a servo run");
    assert_ne!(cmd[1], ValveCommand::VENT, "other chambers are not touched");

    let mut r = rig();
    r.set(0.0, [0.0, 0.0, 0.0]);
    r.run(0.2);
    r.sim
        .lock()
        .inject(Fault::SensorStuck {
            chamber: Chamber::Spam3,
        })
        .unwrap();
    // The controller opens the inlet to reach 8 kPa; the reading never moves.
    r.set(0.0, [0.0, 0.0, 8_000.0]);
    let mut vented_at = None;
    for k in 0..1000 {
        if r.cycle()[3] == ValveCommand::VENT && k > 5 {
            vented_at = Some(k);
            break;
        }
    }
    let k = vented_at.unwrap();
    assert!(
        (240..=260).contains(&k),
        "stuck detected after {k} cycles (configured 250)"
    );
    assert!(r.has(FaultCode::SensorStuck(Chamber::Spam3)));
}

/// A sensor that sticks while its chamber fills (the backbone lifting a box) reads like a
/// supply without air, save that its readings are bit-identical: it is named a stuck sensor,
/// and caught as soon as the supply check would have been.
#[test]
fn a_sensor_stuck_while_its_chamber_fills_is_a_stuck_sensor_not_a_supply_failure() {
    let mut r = rig();
    r.set(6_000.0, [3_000.0, 3_000.0, 3_000.0]);
    r.run(8.0);
    assert!(
        (r.state().pressure_pa[0] - 6_000.0).abs() < 500.0,
        "the backbone did not come up: {:?}",
        r.state().pressure_pa
    );
    r.sim
        .lock()
        .inject(Fault::SensorStuck {
            chamber: Chamber::Backbone,
        })
        .unwrap();
    r.set(26_000.0, [3_000.0, 3_000.0, 3_000.0]);
    let mut seen = None;
    for k in 0..500 {
        r.cycle();
        if r.has(FaultCode::SensorStuck(Chamber::Backbone)) {
            seen = Some(k);
            break;
        }
    }
    let k = seen.expect("the stuck sensor was never named");
    assert!(
        k < 200,
        "named after {k} cycles: no later than the supply check (fill_check_s, 150 cycles) and its smoothing"
    );
    assert!(
        !softarm_server::control::fault_list(&r.state()).any(|f| matches!(f.code, FaultCode::Supply(_))),
        "taken for a supply failure: {:?}",
        softarm_server::control::fault_list(&r.state()).collect::<Vec<_>>()
    );
    assert!(
        r.sim.lock().true_pressures()[0] < 20_000.0,
        "the backbone kept filling blind"
    );
}

#[test]
fn a_supply_the_console_closed_for_another_fault_is_not_a_supply_failure() {
    let mut r = rig();
    r.set(6_000.0, [3_000.0, 3_000.0, 3_000.0]);
    r.run(8.0);
    // A dead sensor on sPAM 1: its chamber vents and the supply closes. The backbone, asked to
    // fill meanwhile, cannot: that is the console's doing, not the supply's.
    r.sim
        .lock()
        .inject(Fault::SensorNan {
            chamber: Chamber::Spam1,
        })
        .unwrap();
    r.run(0.2);
    assert!(r.has(FaultCode::SensorInvalid(Chamber::Spam1)));
    r.set(26_000.0, [3_000.0, 3_000.0, 3_000.0]);
    r.run(3.0);
    assert!(
        !softarm_server::control::fault_list(&r.state()).any(|f| matches!(f.code, FaultCode::Supply(_))),
        "taken for a supply failure: {:?}",
        softarm_server::control::fault_list(&r.state()).collect::<Vec<_>>()
    );
}

#[test]
fn estop_vents_everything_and_reset_refuses_while_a_fault_persists() {
    let mut r = rig();
    r.set(10_000.0, [6_000.0, 6_000.0, 0.0]);
    r.run(2.0);
    r.shared.estop();
    let cmd = r.cycle();
    assert_eq!(cmd, [ValveCommand::VENT; 4]);
    assert_eq!(r.state().mode, Mode::Estop);
    assert!(r.state().halted());
    r.run(1.0);
    assert_eq!(r.state().valves, [ValveCommand::VENT; 4], "latched");
    // A fault that persists blocks the reset; nothing is released.
    r.sim
        .lock()
        .inject(Fault::SensorOutOfRange {
            chamber: Chamber::Backbone,
            high: true,
        })
        .unwrap();
    r.cycle();
    assert!(matches!(
        r.reset(),
        ResetOutcome::Refused(FaultCode::SensorInvalid(Chamber::Backbone))
    ));
    assert_eq!(r.state().mode, Mode::Estop);
    r.sim.lock().clear_faults();
    r.cycle();
    assert_eq!(r.reset(), ResetOutcome::Done);
    r.run(0.1);
    assert_eq!(r.state().mode, Mode::Manual);
    assert_ne!(r.state().valves[1], ValveCommand::VENT, "control resumes");
}

#[test]
fn a_silent_setpoint_source_holds_the_pressures() {
    let mut r = rig();
    r.set(0.0, [6_000.0, 0.0, 0.0]);
    r.run(2.0);
    // No heartbeats: after the watchdog's 0.5 s, every chamber holds.
    let mut held_after = None;
    for k in 0..1000 {
        r.clock.advance(0.002);
        let cmd = r.control.process();
        if r.has(FaultCode::SetpointStale) {
            assert_eq!(cmd, [ValveCommand::HOLD; 4]);
            // A hold, not a halt: a servo run rides through it.
            assert_eq!(r.state().mode, Mode::Fault);
            assert!(!r.state().halted(), "a stale source halts: {:?}", r.state().faults);
            held_after = Some(k);
            break;
        }
    }
    let k = held_after.unwrap();
    assert!((245..=255).contains(&k), "held after {k} cycles");
    // Even a new setpoint is not acted on while the source is silent.
    r.set(0.0, [12_000.0, 0.0, 0.0]);
    r.clock.advance(0.002);
    assert_eq!(r.control.process(), [ValveCommand::HOLD; 4]);
    // The source comes back: the fault clears and control resumes.
    r.run(0.1);
    assert!(!r.has(FaultCode::SetpointStale));
}

#[test]
fn a_stalled_recorder_costs_the_loop_no_cycles_and_drops_are_counted() {
    let mut r = rig_with_queue(100);
    // The rig ran until its camera's first frame, draining as it went.
    let before = r.state().cycles;
    assert_eq!(r.shared.samples.len(), 0);
    r.set(5_000.0, [5_000.0, 0.0, 0.0]);
    // Nobody drains the queue.
    for _ in 0..1000 {
        r.cycle();
    }
    assert_eq!(r.state().cycles, before + 1000);
    assert_eq!(r.shared.samples.len(), 100);
    assert_eq!(r.shared.dropped_samples(), 900);
    assert!(r.state().pressure_pa[1] > 1_000.0, "the loop kept controlling");
}

#[test]
fn dropping_the_loop_vents() {
    let mut r = rig();
    r.set(0.0, [8_000.0, 0.0, 0.0]);
    r.run(2.0);
    let sim = r.sim.clone();
    drop(r.control);
    let w = sim.lock();
    assert!(w.chambers.iter().all(|c| c.commanded == ValveCommand::VENT));
}
