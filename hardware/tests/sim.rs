//! The simulated robot at its trait boundary, on the virtual clock: nothing here waits on the wall clock.
#![allow(clippy::unwrap_used)]

mod common;

use nalgebra::Vector3;
use softarm_hardware::rig::{Camera, Chamber, Clock, Frame, Pneumatics, RigError, ValveCommand, VirtualClock};
use softarm_hardware::sim::camera::Fisheye;
use softarm_hardware::sim::faults::{Fault, Valve};
use softarm_hardware::sim::pneumatics::iso6358_mass_flow;
use softarm_hardware::sim::SimHandle;

use common::{new_sim, only, run};

const FILL: ValveCommand = ValveCommand {
    inlet: 1.0,
    exhaust: 0.0,
};

/// Time until the true gauge pressure of `chamber` crosses `target` under a fixed command.
fn time_to(
    sim: &mut SimHandle,
    clock: &VirtualClock,
    chamber: Chamber,
    cmd: ValveCommand,
    target: f64,
    rising: bool,
) -> f64 {
    let start = clock.now_s();
    for _ in 0..50_000 {
        run(sim, clock, 0.002, only(chamber, cmd));
        let p = sim.lock().true_pressures()[chamber.index()];
        if (rising && p >= target) || (!rising && p <= target) {
            return clock.now_s() - start;
        }
    }
    f64::INFINITY
}

#[test]
fn a_pressure_step_fills_at_the_flow_models_rate_and_vents_slower() {
    let (mut sim, clock) = new_sim();
    sim.write_valves(&only(Chamber::Spam1, FILL)).unwrap();
    // After one control cycle the chamber has barely started: the valve limits the flow.
    run(&mut sim, &clock, 0.002, only(Chamber::Spam1, FILL));
    assert!(sim.lock().true_pressures()[1] < 1000.0);
    let fill = time_to(&mut sim, &clock, Chamber::Spam1, FILL, 10_000.0, true);
    // Independently: at the moment the chamber passes 5 kPa, the pressure rise equals the
    // ISO 6358 mass flow through the fully open inlet divided by the gas's capacity.
    let (mut sim2, clock2) = new_sim();
    time_to(&mut sim2, &clock2, Chamber::Spam1, FILL, 5_000.0, true);
    let (p0, t0) = (sim2.lock().true_pressures()[1], clock2.now_s());
    run(&mut sim2, &clock2, 0.004, only(Chamber::Spam1, FILL));
    let rate = (sim2.lock().true_pressures()[1] - p0) / (clock2.now_s() - t0);
    let cfg = common::default_sim().pneumatics;
    let p_abs = cfg.atmosphere_pa + p0;
    let q = iso6358_mass_flow(
        cfg.valve_sonic_conductance,
        cfg.valve_critical_ratio,
        cfg.atmosphere_pa + cfg.supply_pressure_pa,
        p_abs,
        cfg.temperature_k,
    );
    let x = p0 / cfg.inflation_pressure_pa;
    let v = cfg.dead_volume_m3 + cfg.chamber_volume_m3[1] * (1.0 - (-x).exp());
    let dv = cfg.chamber_volume_m3[1] * (-x).exp() / cfg.inflation_pressure_pa;
    let expected = 287.05 * cfg.temperature_k * q / (v + p_abs * dv);
    assert!(
        (rate / expected - 1.0).abs() < 0.05,
        "rate {rate} Pa/s, flow model {expected} Pa/s"
    );
    // Vent from 10 kPa to 0.5 kPa takes longer than filling from 0 to 9.5 kPa.
    let vent = time_to(&mut sim, &clock, Chamber::Spam1, ValveCommand::VENT, 500.0, false);
    assert!(fill > 0.05 && fill < 3.0, "fill {fill} s");
    assert!(vent > fill, "vent {vent} s should exceed fill {fill} s");
}

#[test]
fn at_rest_the_body_sits_in_the_friction_band_of_the_truth_models_equilibrium() {
    let (mut sim, clock) = new_sim();
    let pressures = [12_000.0, 9_000.0, 2_000.0, 0.0];
    {
        let mut w = sim.lock();
        let atm = w.config.pneumatics.atmosphere_pa;
        for (c, p) in w.chambers.iter_mut().zip(pressures) {
            c.pressure_abs = atm + p;
        }
    }
    run(&mut sim, &clock, 8.0, [ValveCommand::HOLD; 4]);
    let w = sim.lock();
    let held = w.true_pressures();
    let eq = w.body.truth.equilibrium([held[1], held[2], held[3]], held[0], 0.0);
    let s = w.body.state;
    // At rest, but held off the frictionless equilibrium by the friction the motion left in
    // the sPAMs (Dahl): within the friction band, not on the point.
    assert!(
        s.bend_rate[0].abs() < 1e-4 && s.bend_rate[1].abs() < 1e-4 && s.length_rate.abs() < 1e-4,
        "at rest: {s:?}"
    );
    let off = (s.bend[0] - eq.bend[0]).hypot(s.bend[1] - eq.bend[1]);
    let bend = eq.bend[0].hypot(eq.bend[1]);
    assert!(
        off < 0.1 * bend && (s.length_m - eq.length_m).abs() < 1e-3,
        "{s:?} vs {eq:?}"
    );
    assert!(
        s.friction.iter().any(|z| z.abs() > 1e-3),
        "the friction the motion left: {s:?}"
    );
    // The truth is not the paper's model echoed back: it differs by more than a few mm.
    let model = common::model()
        .params_at(held[0])
        .unwrap()
        .solve([held[1], held[2], held[3]])
        .unwrap();
    let tip = w.true_tip_m();
    let gap =
        ((tip[0] - model.tip_m[0]).powi(2) + (tip[1] - model.tip_m[1]).powi(2) + (tip[2] - model.tip_m[2]).powi(2))
            .sqrt();
    assert!(gap > 0.005 && gap < 0.15, "truth vs model tip gap {gap} m");
}

/// A cantilever under a small tip load: the truth's tip deflection is the Euler-Bernoulli
/// beam's, P L^3 / (3 EI), which one constant-curvature arc (the paper's shape) cannot reach
/// (it gives P L^3 / (4 EI)). Under its own weight the arm sags, and the sagging shape is no
/// single arc: the arc with the tip's own direction misses the tip.
#[test]
fn gravity_sags_the_arm_out_of_constant_curvature() {
    use softarm_hardware::model::kinematics::tip_from_arc;
    use softarm_hardware::sim::body::{TruthModel, G};
    let model = common::model();
    let mut cfg = common::default_sim().body;
    let backbone = model.nominal_backbone_pa();
    // A weightless arm with a light tip: small deflections, where beam theory holds.
    cfg.arm_mass_kg = 0.0;
    cfg.tip_mass_kg = 0.002;
    let truth = TruthModel::new(&model, &cfg);
    let params = truth.params(backbone);
    let rest = truth.equilibrium([0.0; 3], backbone, 0.0);
    let tip = truth.shape(&params, &rest, 0.0).tip_m;
    let l = rest.length_m;
    let ei = params.backbone_bending_stiffness_nm_per_rad * l;
    let beam = cfg.tip_mass_kg * G * l.powi(3) / (3.0 * ei);
    let arc_only = softarm_hardware::model::kinematics::tip_from_arc(rest.bend, l)[0];
    assert!(
        (tip[0] / beam - 1.0).abs() < 0.05,
        "tip drop {} m vs beam theory {beam} m",
        tip[0]
    );
    assert!(arc_only < 0.85 * beam, "one arc alone {arc_only} m vs {beam} m");
    // The default arm under its own weight, straight sPAMs: down, and off any single arc.
    let cfg = common::default_sim().body;
    let truth = TruthModel::new(&model, &cfg);
    let params = truth.params(backbone);
    let rest = truth.equilibrium([0.0; 3], backbone, 0.0);
    let shape = truth.shape(&params, &rest, 0.0);
    assert!(shape.tip_m[0] > 0.01, "sags down: {:?}", shape.tip_m);
    let axis = shape.robot_from_tip.column(2);
    let theta = axis[2].clamp(-1.0, 1.0).acos();
    let dir = axis[0].hypot(axis[1]).max(1e-12);
    let arc = tip_from_arc([theta * axis[0] / dir, theta * axis[1] / dir], l);
    let miss = (Vector3::from(arc) - shape.tip_m).norm();
    assert!(
        miss > 0.002,
        "the arc with the tip's direction misses the tip by {miss} m"
    );
}

#[test]
fn a_step_overshoots_and_settles() {
    let (mut sim, clock) = new_sim();
    {
        let mut w = sim.lock();
        let atm = w.config.pneumatics.atmosphere_pa;
        w.chambers[0].pressure_abs = atm + 10_000.0;
        w.chambers[1].pressure_abs = atm + 10_000.0;
    }
    let mut peak: f64 = 0.0;
    for _ in 0..2000 {
        run(&mut sim, &clock, 0.002, [ValveCommand::HOLD; 4]);
        peak = peak.max(sim.lock().body.state.bend[0]);
    }
    let final_bend = sim.lock().body.state.bend[0];
    assert!(
        peak > final_bend * 1.02,
        "a second-order body overshoots: peak {peak}, final {final_bend}"
    );
}

/// Pixels of a colour, as (mean u, mean v, count).
fn centroid(frame: &Frame, matches: impl Fn(u8, u8, u8) -> bool) -> (f64, f64, usize) {
    let (mut su, mut sv, mut n) = (0.0, 0.0, 0usize);
    for (i, px) in frame.rgb.chunks(3).enumerate() {
        if matches(px[0], px[1], px[2]) {
            su += (i as u32 % frame.width) as f64 + 0.5;
            sv += (i as u32 / frame.width) as f64 + 0.5;
            n += 1;
        }
    }
    (su / n as f64, sv / n as f64, n)
}

#[test]
fn a_target_appears_at_the_pixel_the_fisheye_model_predicts() {
    let (sim, clock) = new_sim();
    let mut camera = sim.camera();
    let mut frame = Frame::default();
    // The exposure that ends at 0 arrives after its transfer.
    assert!(!camera.grab(&mut frame).unwrap());
    clock.advance(0.02);
    assert!(camera.grab(&mut frame).unwrap());
    assert_eq!((frame.width, frame.height, frame.rgb.len()), (640, 480, 640 * 480 * 3));
    let lens = Fisheye::new(640, 480, 170f64.to_radians());
    let objects = sim.objects(&lens);
    for (name, is_colour) in [
        (
            "red",
            Box::new(|r: u8, g: u8, b: u8| r > 120 && g < 40 && b < 40) as Box<dyn Fn(u8, u8, u8) -> bool>,
        ),
        ("blue", Box::new(|r: u8, g: u8, b: u8| b > 120 && r < 40 && g < 70)),
        ("yellow", Box::new(|r: u8, g: u8, b: u8| r > 130 && g > 110 && b < 30)),
    ] {
        let predicted = objects.iter().find(|o| o.name == name).and_then(|o| o.pixel).unwrap();
        let (u, v, n) = centroid(&frame, is_colour);
        assert!(n > 30, "{name}: {n} pixels");
        assert!(
            (u - predicted[0]).abs() < 1.0 && (v - predicted[1]).abs() < 1.0,
            "{name}: seen ({u:.2}, {v:.2}), predicted {predicted:?}"
        );
    }
    // Straight ahead along the tip's axis (the limp arm sags): the image centre.
    let pose = sim.lock().tip_pose();
    let centre = lens
        .project_world(&pose, pose.position_world + 2.0 * pose.axis_world())
        .unwrap();
    assert!((centre[0] - 320.0).abs() < 1e-9 && (centre[1] - 240.0).abs() < 1e-9);
}

#[test]
fn faults_show_at_the_trait_boundary() {
    // A stuck-open inlet fills a chamber that is told to hold.
    let (mut sim, clock) = new_sim();
    sim.lock()
        .inject(Fault::ValveStuck {
            chamber: Chamber::Spam2,
            valve: Valve::Inlet,
            opening: 1.0,
        })
        .unwrap();
    run(&mut sim, &clock, 2.5, [ValveCommand::HOLD; 4]);
    let r = sim.read_pressures().unwrap()[2].pressure_pa;
    assert!(r > 5_000.0, "{r} {:?}", sim.lock().chambers[2]);
    // A stuck-closed exhaust cannot vent.
    let (mut sim, clock) = new_sim();
    run(&mut sim, &clock, 2.0, only(Chamber::Spam1, FILL));
    sim.lock()
        .inject(Fault::ValveStuck {
            chamber: Chamber::Spam1,
            valve: Valve::Exhaust,
            opening: 0.0,
        })
        .unwrap();
    // (The inlet's spool takes a few ms to shut.)
    run(&mut sim, &clock, 0.1, [ValveCommand::VENT; 4]);
    let before = sim.lock().true_pressures()[1];
    run(&mut sim, &clock, 1.0, [ValveCommand::VENT; 4]);
    assert!(before > 5_000.0 && (sim.lock().true_pressures()[1] - before).abs() < 1.0);

    // Sensor faults: stuck, offset, out of range, NaN.
    let (mut sim, clock) = new_sim();
    run(&mut sim, &clock, 4.0, only(Chamber::Backbone, FILL));
    let held = sim.read_pressures().unwrap()[0].pressure_pa;
    sim.lock()
        .inject(Fault::SensorStuck {
            chamber: Chamber::Backbone,
        })
        .unwrap();
    run(&mut sim, &clock, 0.5, only(Chamber::Backbone, FILL));
    let r = sim.read_pressures().unwrap();
    assert_eq!(r[0].pressure_pa, held);
    assert!(sim.lock().true_pressures()[0] > held + 1_000.0);
    sim.lock()
        .inject(Fault::SensorOffset {
            chamber: Chamber::Spam3,
            offset_pa: 5_000.0,
        })
        .unwrap();
    assert!((sim.read_pressures().unwrap()[3].pressure_pa - 5_000.0).abs() < 300.0);
    sim.lock()
        .inject(Fault::SensorOutOfRange {
            chamber: Chamber::Spam1,
            high: true,
        })
        .unwrap();
    assert!(!sim.read_pressures().unwrap()[1].valid);
    sim.lock()
        .inject(Fault::SensorNan {
            chamber: Chamber::Spam2,
        })
        .unwrap();
    assert!(sim.read_pressures().unwrap()[2].pressure_pa.is_nan());
    sim.lock().clear_faults();
    let r = sim.read_pressures().unwrap();
    assert!(r.iter().all(|x| x.valid && x.pressure_pa.is_finite()));
    // An open-wire sensor reads 0 V: invalid too.
    sim.lock()
        .inject(Fault::SensorOutOfRange {
            chamber: Chamber::Spam1,
            high: false,
        })
        .unwrap();
    assert!(!sim.read_pressures().unwrap()[1].valid);

    // A leak empties a chamber whose valves are shut.
    let (mut sim, clock) = new_sim();
    run(&mut sim, &clock, 2.0, only(Chamber::Spam3, FILL));
    sim.lock()
        .inject(Fault::Leak {
            chamber: Chamber::Spam3,
            fraction: 0.2,
        })
        .unwrap();
    let before = sim.lock().true_pressures()[3];
    run(&mut sim, &clock, 1.0, [ValveCommand::HOLD; 4]);
    assert!(sim.lock().true_pressures()[3] < 0.8 * before);
}

#[test]
fn camera_freeze_and_dropout() {
    let (sim, clock) = new_sim();
    let mut camera = sim.camera();
    let mut frame = Frame::default();
    assert!(
        !camera.grab(&mut frame).unwrap(),
        "the first frame is still in transfer"
    );
    clock.advance(0.02);
    assert!(camera.grab(&mut frame).unwrap());
    assert!(
        !camera.grab(&mut frame).unwrap(),
        "no new frame within the same 1/30 s tick"
    );
    sim.lock().inject(Fault::CameraFreeze {}).unwrap();
    let image = frame.rgb.clone();
    {
        let mut w = sim.lock();
        w.set_static([10_000.0, 20_000.0, 0.0, 0.0]);
    }
    clock.advance(1.0 / 30.0);
    assert!(camera.grab(&mut frame).unwrap());
    assert_eq!(
        (frame.seq, frame.rgb == image),
        (2, true),
        "frozen: new frame, same image"
    );
    sim.lock().clear_faults();
    clock.advance(1.0 / 30.0);
    assert!(!camera.grab(&mut frame).unwrap(), "exposed, and in transfer");
    clock.advance(0.016);
    assert!(camera.grab(&mut frame).unwrap());
    assert!(frame.rgb != image, "the arm moved");
    sim.lock().inject(Fault::CameraDropout {}).unwrap();
    clock.advance(1.0 / 30.0);
    assert!(!camera.grab(&mut frame).unwrap());
    clock.advance(1.0);
    assert!(matches!(camera.grab(&mut frame), Err(RigError::CameraTimeout { .. })));
}

#[test]
fn lockstep_runs_are_deterministic_for_a_seed() {
    let trace = |seed: u64| {
        let clock = VirtualClock::new();
        let mut cfg = common::default_sim();
        cfg.seed = seed;
        let mut sim = SimHandle::new(&common::model(), &cfg, clock.clone());
        let mut out = Vec::new();
        for i in 0..1000 {
            clock.advance(0.002);
            let r = sim.read_pressures().unwrap();
            out.push(r.map(|x| x.pressure_pa));
            let u = if i < 500 { 1.0 } else { 0.0 };
            sim.write_valves(
                &[ValveCommand {
                    inlet: u,
                    exhaust: 1.0 - u,
                }; 4],
            )
            .unwrap();
        }
        let state = sim.lock().body.state;
        (out, state)
    };
    assert_eq!(trace(7), trace(7));
    assert_ne!(trace(7).0, trace(8).0);
}

/// Dahl friction (paper Fig. 8c): a quasi-static pressure loop on one sPAM traces a hysteresis
/// loop in the bend, and the rest pose at one pressure depends on the way there.
#[test]
fn friction_remembers_the_path() {
    use softarm_hardware::sim::body::{Body, TruthModel};
    let model = common::model();
    let backbone = model.nominal_backbone_pa();
    let mut body = Body::new(TruthModel::new(&model, &common::default_sim().body));
    let bend = |b: &Body| b.state.bend[0].hypot(b.state.bend[1]);
    let hold = |body: &mut Body, from: f64, to: f64, seconds: f64| {
        let steps = (seconds / 1e-3) as usize;
        for k in 0..steps {
            let p = from + (to - from) * (k + 1) as f64 / steps as f64;
            body.step(1e-3, [backbone, p, 0.0, 0.0], 0.0, Vector3::zeros());
        }
    };
    hold(&mut body, 0.0, 0.0, 3.0);
    // Slowly up to 8 kPa and on to 16, then slowly back: the bend at 8 kPa on each branch.
    hold(&mut body, 0.0, 8_000.0, 10.0);
    let up = bend(&body);
    hold(&mut body, 8_000.0, 16_000.0, 10.0);
    hold(&mut body, 16_000.0, 8_000.0, 10.0);
    let down = bend(&body);
    assert!(
        down > up * 1.02,
        "the loop opens: {up:.4} rad going up, {down:.4} rad coming down at 8 kPa"
    );
    // At rest there, after 3 s of holding: still apart.
    hold(&mut body, 8_000.0, 8_000.0, 3.0);
    let rest_from_above = bend(&body);
    hold(&mut body, 8_000.0, 0.0, 10.0);
    hold(&mut body, 0.0, 8_000.0, 10.0);
    hold(&mut body, 8_000.0, 8_000.0, 3.0);
    let rest_from_below = bend(&body);
    assert!(
        rest_from_above > rest_from_below * 1.02,
        "rest at 8 kPa: {rest_from_above:.4} rad from above, {rest_from_below:.4} rad from below"
    );
}
