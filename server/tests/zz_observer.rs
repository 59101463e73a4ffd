#![allow(clippy::unwrap_used)]
use softarm_server::lab::lockstep::LockstepRobot;
use softarm_server::control::{Setpoints, Source};

#[test]
fn zz_false_alarms() {
    let mut config = softarm_server::config::load(&[]).unwrap();
    config.control.observer_faults = true;
    let mut r = LockstepRobot::with_queue(&config, 1 << 20).unwrap();
    let mut seed: u64 = std::env::var("SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0x9e3779b97f4a7c15);
    let mut rnd = move |n: usize| { seed ^= seed << 13; seed ^= seed >> 7; seed ^= seed << 17; (seed % n as u64) as usize };
    let spams = [1500.0, 1500.0, 2000.0, 3000.0, 5000.0, 8000.0, 12000.0, 16000.0];
    let bbs = [5000.0, 6000.0, 7000.0, 10000.0, 10000.0, 26000.0];
    let minutes: f64 = std::env::var("MINUTES").ok().and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let mut alarms = 0;
    let mut t = 0.0;
    let mut history: Vec<(f64, f64, [f64; 3])> = Vec::new();
    let mut prev = r.control.observer_models();
    let trace_at: Option<f64> = std::env::var("TRACE_AT").ok().and_then(|s| s.parse().ok());
    let trace_ch: Option<usize> = std::env::var("TRACE_CH").ok().and_then(|s| s.parse().ok());
    while t < minutes * 60.0 {
        let (bb, s) = (bbs[rnd(bbs.len())], [spams[rnd(spams.len())], spams[rnd(spams.len())], spams[rnd(spams.len())]]);
        let hold = 0.5 + rnd(30) as f64 / 10.0;
        // Sometimes a slow ramp, as the servo moves.
        let ramp = rnd(3) == 0;
        let from = r.shared.setpoints.load().0;
        history.push((t, bb, s));
        let steps = (hold * 500.0) as usize;
        for k in 0..steps {
            let f = if ramp { (k as f64 / steps as f64).min(1.0) } else { 1.0 };
            let sp = Setpoints { backbone_pa: from.backbone_pa + f * (bb - from.backbone_pa), spam_pa: std::array::from_fn(|i| from.spam_pa[i] + f * (s[i] - from.spam_pa[i])) };
            if k % 5 == 0 { r.shared.setpoints.set(sp); }
            r.clock.advance(0.002);
            r.shared.beat();
            r.control.process();
            t += 0.002;
            if k % 10 == 0 { prev = r.control.observer_models(); }
            if let (Some(t0), Some(ch)) = (trace_at, trace_ch) {
                if t > t0 - 1.0 && t < t0 + 0.05 {
                    let st = r.shared.state.load().unwrap();
                    let m = r.control.observer_models()[ch];
                    eprintln!("  {t:.3} p={:.0} sp={:.0} v=({:.2},{:.2}) low={:?} high={:?} res={:.0} tol={:.0}", st.pressure_pa[ch], st.setpoint_pa[ch], st.valves[ch].inlet, st.valves[ch].exhaust, m.low_pa.map(|x| x as i64), m.high_pa.map(|x| x as i64), m.residual_pa, m.tolerance_pa);
                }
            }
            let st = r.shared.state.load().unwrap();
            let faults: Vec<_> = softarm_server::control::fault_list(&st).collect();
            if !faults.is_empty() {
                alarms += 1;
                eprintln!("t={t:.2} FAULT {faults:?} p={:?} sp={:?}", st.pressure_pa.map(|p| p as i64), st.setpoint_pa.map(|p| p as i64));
                for h in history.iter().rev().take(4) { eprintln!("   at {:.2}: bb {} spam {:?}", h.0, h.1, h.2); }
                let m = prev;
                for (i, c) in m.iter().enumerate() {
                    eprintln!("   chamber {i} res {:.0} tol {:.0} judged {}", c.residual_pa, c.tolerance_pa, c.judged);
                    eprintln!("     fill {:?}", c.centre_pa.iter().zip(c.fill).filter_map(|(p, f)| f.map(|f| (*p as i64, f as i64))).collect::<Vec<_>>());
                    eprintln!("     vent {:?}", c.centre_pa.iter().zip(c.vent).filter_map(|(p, f)| f.map(|f| (*p as i64, f as i64))).collect::<Vec<_>>());
                }
                // Reset and go on.
                for _ in 0..10 {
                    r.shared.reset_request.fetch_add(1, std::sync::atomic::Ordering::AcqRel);
                    r.clock.advance(0.002); r.shared.beat(); r.control.process();
                    for _ in 0..250 { r.clock.advance(0.002); r.shared.beat(); r.control.process(); }
                    if softarm_server::control::fault_list(&r.shared.state.load().unwrap()).next().is_none() { break; }
                }
                break;
            }
        }
    }
    let _ = Source::Manual;
    eprintln!("ALARMS {alarms} in {minutes} min");
}

fn step(r: &mut LockstepRobot) {
    r.clock.advance(0.002);
    r.shared.beat();
    r.control.process();
}

#[test]
fn zz_detect() {
    use softarm_hardware::rig::Chamber;
    use softarm_hardware::sim::faults::Fault;
    let mut config = softarm_server::config::load(&[]).unwrap();
    config.control.observer_faults = true;
    let mut r = LockstepRobot::with_queue(&config, 1 << 20).unwrap();
    let learn = [(10000.0, 14000.0), (6000.0, 1500.0), (10000.0, 12000.0), (8000.0, 3000.0), (10000.0, 8000.0), (10000.0, 3000.0), (26000.0, 3000.0), (6000.0, 3000.0), (26000.0, 3000.0), (10000.0, 3000.0)];
    for _ in 0..3 {
        for (bb, s1) in learn {
            r.shared.setpoints.set(Setpoints { backbone_pa: bb, spam_pa: [s1, 3000.0, 3000.0] });
            for _ in 0..750 { step(&mut r); }
        }
    }
    let trace_ch: usize = std::env::var("TRACE_CH").ok().and_then(|s| s.parse().ok()).unwrap_or(9);
    let cases: Vec<(&str, f64, f64, usize, Fault)> = vec![
        ("leak bb 10k", 10000.0, 3000.0, 0, Fault::Leak { chamber: Chamber::Backbone, fraction: 0.2 }),
        ("drift -2 spam1 3k", 10000.0, 3000.0, 1, Fault::SensorDrift { chamber: Chamber::Spam1, rate_pa_per_s: -2000.0 }),
        ("leak bb 26k", 26000.0, 3000.0, 0, Fault::Leak { chamber: Chamber::Backbone, fraction: 0.2 }),
        ("drift -2 bb 26k", 26000.0, 3000.0, 0, Fault::SensorDrift { chamber: Chamber::Backbone, rate_pa_per_s: -2000.0 }),
        ("drift +2 bb 26k", 26000.0, 3000.0, 0, Fault::SensorDrift { chamber: Chamber::Backbone, rate_pa_per_s: 2000.0 }),
    ];
    for (name, bb, s1, ch, fault) in cases {
        r.sim.lock().clear_faults();
        for _ in 0..20 {
            r.shared.reset_request.fetch_add(1, std::sync::atomic::Ordering::AcqRel);
            for _ in 0..100 { step(&mut r); }
            if softarm_server::control::fault_list(&r.shared.state.load().unwrap()).next().is_none() { break; }
        }
        r.shared.setpoints.set(Setpoints { backbone_pa: bb, spam_pa: [s1, 3000.0, 3000.0] });
        for _ in 0..2000 { step(&mut r); }
        r.sim.lock().inject(fault).unwrap();
        let mut seen = None;
        for k in 0..3500 {
            step(&mut r);
            let st = r.shared.state.load().unwrap();
            if ch == trace_ch && k % 50 == 0 {
                let m = r.control.observer_models()[ch];
                eprintln!("  {:.2} p={:.0} true={:.0} v=({:.2},{:.2}) low={:?} high={:?} res={:.0} tol={:.0}", k as f64 * 0.002, st.pressure_pa[ch], r.sim.lock().true_pressures()[ch], st.valves[ch].inlet, st.valves[ch].exhaust, m.low_pa.map(|x| x as i64), m.high_pa.map(|x| x as i64), m.residual_pa, m.tolerance_pa);
            }
            let f: Vec<_> = softarm_server::control::fault_list(&st).map(|f| format!("{:?}", f.code)).collect();
            if !f.is_empty() { seen = Some((k as f64 * 0.002, f)); break; }
        }
        eprintln!("CASE {name}: {seen:?}");
    }
}
