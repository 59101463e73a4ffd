//! `softarm bench ...`: timing figures printed by the binary itself, so anyone can rerun them.
//!
//! `bench fk` is one half of a same-run comparison; `benches/compare_scipy.py` runs it and then
//! times scipy's fsolve on the same equations.

use clap::Args;
use serde_json::{json, Value};
use std::path::PathBuf;
use softarm_hardware::rig::{Clock, Pneumatics, ValveCommand};
use crate::control::stats::Histogram;
use super::console::{get_json, start_console};
use std::time::{Duration, Instant};

#[derive(Debug, Args)]
pub struct FkBenchArgs {
    /// Random pressure triples to solve (in [0, sPAM limit]^3, at the nominal backbone pressure).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u32).range(1..=10_000_000))]
    pub samples: u32,
    /// How many times the whole set is solved; the median over repeats is reported.
    #[arg(long, default_value_t = 15, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub repeats: u32,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

pub fn fk(config_files: &[PathBuf], args: &FkBenchArgs) -> anyhow::Result<()> {
    let model = super::model::load_model(config_files)?;
    let backbone = model.nominal_backbone_pa();
    let params = model.params_at(backbone)?;
    let ws = softarm_hardware::model::workspace(&params, args.samples as usize, model.max_spam_pa(), args.seed)?;
    let mut per_solve_us = Vec::with_capacity(args.repeats as usize);
    let mut iterations = 0usize;
    for _ in 0..args.repeats {
        let start = Instant::now();
        for p in &ws.pressures_pa {
            iterations += std::hint::black_box(params.solve(std::hint::black_box(*p))?).iterations;
        }
        per_solve_us.push(start.elapsed().as_secs_f64() * 1e6 / f64::from(args.samples));
    }
    per_solve_us.sort_by(f64::total_cmp);
    let median = per_solve_us[per_solve_us.len() / 2];
    let value = json!({
        "samples": args.samples,
        "repeats": args.repeats,
        "backbone_pa": backbone,
        "max_pressure_pa": model.max_spam_pa(),
        "median_us_per_solve": median,
        "min_us_per_solve": per_solve_us[0],
        "mean_newton_iterations": iterations as f64 / f64::from(args.samples * args.repeats),
        "params": serde_json::to_value(params)?,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        println!("fk: median {median:.3} us per solve over {} repeats of {} random triples", args.repeats, args.samples);
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct SimBenchArgs {
    /// Frames to render for the timing.
    #[arg(long, default_value_t = 120, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub frames: u32,
    /// Simulated seconds of the headless lockstep run.
    #[arg(long, default_value_t = 20.0, value_parser = super::parse_finite)]
    pub seconds: f64,
    #[arg(long)]
    pub json: bool,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Time on the virtual clock for one chamber to cross `target` Pa under a fixed command.
fn step_time(sim: &mut softarm_hardware::sim::SimHandle, clock: &softarm_hardware::rig::VirtualClock, chamber: usize, cmd: ValveCommand, target: f64) -> f64 {
    let start = clock.now_s();
    let rising = cmd.inlet > 0.0;
    for _ in 0..100_000 {
        clock.advance(0.002);
        let mut commands = [ValveCommand::HOLD; 4];
        commands[chamber] = cmd;
        let _ = sim.write_valves(&commands);
        let p = sim.lock().true_pressures()[chamber];
        if (rising && p >= target) || (!rising && p <= target) {
            return clock.now_s() - start;
        }
    }
    f64::INFINITY
}

/// `softarm bench sim`: render time per frame, headless lockstep speed, and fill/vent times.
pub fn sim(config_files: &[PathBuf], args: &SimBenchArgs) -> anyhow::Result<()> {
    use softarm_hardware::rig::{Camera, Frame, VirtualClock};
    if !(args.seconds > 0.0 && args.seconds <= 3600.0) {
        anyhow::bail!("--seconds must lie in (0, 3600] (got {})", args.seconds);
    }
    let config = crate::config::load(config_files)?;
    let model = softarm_hardware::model::RobotModel::new(&config.robot)?;

    // Rendering, one core, from a bent pose that sees the table, the box and the walls.
    let clock = VirtualClock::new();
    let sim = softarm_hardware::sim::SimHandle::new(&model, &config.sim, clock.clone());
    sim.lock().set_static([model.nominal_backbone_pa(), 9_000.0, 3_000.0, 0.0]);
    let mut camera = sim.camera();
    let mut frame = Frame::default();
    let mut render_ms = Vec::with_capacity(args.frames as usize);
    for _ in 0..args.frames {
        clock.advance(1.0 / camera.fps());
        let start = Instant::now();
        camera.grab(&mut frame)?;
        render_ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    render_ms.sort_by(f64::total_cmp);

    // Headless lockstep: a 500 Hz loop that reads and writes, alternating fill and vent.
    let clock = VirtualClock::new();
    let mut sim = softarm_hardware::sim::SimHandle::new(&model, &config.sim, clock.clone());
    let cycles = (args.seconds * 500.0).round() as u64;
    let start = Instant::now();
    for i in 0..cycles {
        clock.advance(0.002);
        std::hint::black_box(sim.read_pressures()?);
        let u = if (i / 1000) % 2 == 0 { 1.0 } else { 0.0 };
        sim.write_valves(&[ValveCommand { inlet: u, exhaust: 1.0 - u }; 4])?;
    }
    let wall = start.elapsed().as_secs_f64();
    let speed = clock.now_s() / wall;

    // Fill and vent, 0 to 10 kPa, on sPAM 1 (virtual time, so exact and repeatable).
    let clock = VirtualClock::new();
    let mut sim = softarm_hardware::sim::SimHandle::new(&model, &config.sim, clock.clone());
    let fill = step_time(&mut sim, &clock, 1, ValveCommand { inlet: 1.0, exhaust: 0.0 }, 10_000.0);
    let vent = step_time(&mut sim, &clock, 1, ValveCommand::VENT, 500.0);
    let value = json!({
        "render_ms": {"p50": percentile(&render_ms, 0.5), "p99": percentile(&render_ms, 0.99), "max": render_ms[render_ms.len() - 1]},
        "render_budget_ratio": percentile(&render_ms, 0.5) / 10.0,
        "frames": args.frames,
        "width": frame.width,
        "height": frame.height,
        "lockstep_speed_x_realtime": speed,
        "lockstep_sim_s": args.seconds,
        "spam_fill_0_to_10kpa_s": fill,
        "spam_vent_10kpa_to_0_5kpa_s": vent,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        println!(
            "render {}x{}: p50 {:.2} ms, p99 {:.2} ms per frame (budget 10 ms); lockstep {:.0}x real time; sPAM fill 0->10 kPa {:.3} s, vent 10->0.5 kPa {:.3} s",
            frame.width,
            frame.height,
            percentile(&render_ms, 0.5),
            percentile(&render_ms, 0.99),
            speed,
            fill,
            vent
        );
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct LoopBenchArgs {
    /// Seconds of the loaded control loop; the bare reference loop runs as long, in two halves
    /// before and after it.
    #[arg(long, default_value_t = 10.0, value_parser = super::parse_finite)]
    pub seconds: f64,
    #[arg(long)]
    pub json: bool,
}

/// A loop that only sleeps to its deadlines, set up exactly as the control thread is.
pub(crate) fn bare_loop(cfg: &crate::control::ControlConfig, seconds: f64) -> crate::control::stats::Histogram {
    let cfg = cfg.clone();
    let handle = std::thread::spawn(move || {
        crate::control::rt::setup_current_thread(cfg.realtime_priority, false);
        let clock = crate::control::rt::MonotonicClock::new();
        let mut hist = crate::control::stats::Histogram::default();
        let period = cfg.period_s();
        let spin = cfg.spin_us * 1e-6;
        let mut deadline = clock.now_s() + period;
        while deadline < seconds {
            clock.sleep_until(deadline - spin);
            while clock.now_s() < deadline {
                std::hint::spin_loop();
            }
            hist.record((clock.now_s() - deadline) * 1e6);
            deadline += period;
        }
        hist
    });
    handle.join().unwrap_or_default()
}

/// `softarm bench loop`: the real control loop against the simulator with camera rendering,
/// JPEG encoding and recording running, against a bare loop measured in the same run.
pub fn loop_bench(config_files: &[PathBuf], args: &LoopBenchArgs) -> anyhow::Result<()> {
    use crate::control::{rt, ControlLoop, Setpoints, Shared, Source};
    use softarm_hardware::rig::Camera;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    if !(args.seconds >= 1.0 && args.seconds <= 3600.0) {
        anyhow::bail!("--seconds must lie in [1, 3600] (got {})", args.seconds);
    }
    let config = crate::config::load(config_files)?;
    let model = softarm_hardware::model::RobotModel::new(&config.robot)?;
    let first = bare_loop(&config.control, args.seconds / 2.0);

    let clock = Arc::new(rt::MonotonicClock::new());
    let sim = softarm_hardware::sim::SimHandle::new(&model, &config.sim, clock.clone());
    let shared = Shared::new(config.control.sample_queue);
    let dir = std::env::temp_dir().join(format!("softarm-bench-{}", std::process::id()));
    let params = model.params_at(model.nominal_backbone_pa())?;
    let (recorder, inputs) = crate::record::Recorder::start(&dir, None, shared.clone(), params.spam_offset_m, params.spam_angles_rad)?;
    let max = [model.max_backbone_pa(), model.max_spam_pa(), model.max_spam_pa(), model.max_spam_pa()];
    let control = ControlLoop::new(sim.clone(), clock.clone() as Arc<dyn Clock>, config.control.clone(), shared.clone(), params, max);
    let cfg = config.control.clone();
    let loop_thread = std::thread::spawn(move || {
        rt::setup_current_thread(cfg.realtime_priority, false);
        control.run();
    });
    let stop = Arc::new(AtomicBool::new(false));
    let camera = {
        let (stop, inputs, mut camera) = (stop.clone(), inputs.clone(), sim.camera());
        std::thread::spawn(move || {
            let mut frame = softarm_hardware::rig::Frame::default();
            let mut jpeg = crate::vision::jpeg::JpegEncoder::new(85);
            let mut frames = 0u64;
            while !stop.load(Ordering::Acquire) {
                if let Ok(true) = camera.grab(&mut frame) {
                    frames += 1;
                    if let Ok(bytes) = jpeg.encode(&frame) {
                        inputs.frame(crate::record::EncodedFrame { time_s: frame.time_s, jpeg: bytes });
                    }
                }
                std::thread::sleep(std::time::Duration::from_millis(3));
            }
            frames
        })
    };
    // Keep the arm moving: a new sPAM setpoint every second.
    let start = Instant::now();
    let mut k = 0u32;
    while start.elapsed().as_secs_f64() < args.seconds {
        let p = [[8_000.0, 0.0, 0.0], [0.0, 8_000.0, 2_000.0], [3_000.0, 0.0, 9_000.0]][(k % 3) as usize];
        shared.setpoints.store((Setpoints { backbone_pa: 10_000.0, spam_pa: p }, Source::Manual));
        for _ in 0..10 {
            shared.beat();
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        k += 1;
    }
    shared.stop.store(true, Ordering::Release);
    let _ = loop_thread.join();
    stop.store(true, Ordering::Release);
    let frames = camera.join().unwrap_or(0);
    recorder.finish()?;
    let _ = std::fs::remove_dir_all(&dir);
    let loaded = shared.stats.load();
    let second = bare_loop(&config.control, args.seconds / 2.0);
    let b = (first.summary(), second.summary());
    let mut bare = first;
    bare.merge(&second);
    let ratio = loaded.lateness_us.quantile(0.99) / bare.quantile(0.99).max(1.0);
    let value = json!({
        "seconds": args.seconds,
        "bare": {"lateness_us": bare.summary(), "before": b.0, "after": b.1},
        "softarm": {
            "lateness_us": loaded.lateness_us.summary(),
            "compute_us": loaded.compute_us.summary(),
            "overruns": loaded.overruns,
            "cycles": loaded.cycles,
            "camera_frames": frames,
            "dropped_samples": shared.dropped_samples.load(Ordering::Relaxed),
        },
        "p99_lateness_ratio": ratio,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        let l = loaded.lateness_us.summary();
        println!(
            "bare loop lateness p50/p99/max: {:.1}/{:.1}/{:.1} us then {:.1}/{:.1}/{:.1} us\nsoftarm loop lateness p50/p99/max: {:.1}/{:.1}/{:.1} us; compute p99 {:.1} us; {} overruns in {} cycles; {} frames rendered\np99 lateness ratio softarm/bare: {:.2}",
            b.0.p50, b.0.p99, b.0.max, b.1.p50, b.1.p99, b.1.max, l.p50, l.p99, l.max, loaded.compute_us.quantile(0.99), loaded.overruns, loaded.cycles, frames, ratio
        );
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct StepBenchArgs {
    #[arg(long)]
    pub json: bool,
}

/// Rise time (10 % to 90 %) and overshoot of one chamber's closed-loop step, on the virtual clock,
/// and the flow-limited optimum: the same chamber with its inlet held fully open.
fn step_response(config: &crate::config::Config, model: &softarm_hardware::model::RobotModel, chamber: usize, target: f64) -> anyhow::Result<Value> {
    use crate::control::{ControlLoop, Setpoints, Shared, Source};
    use softarm_hardware::rig::VirtualClock;
    use std::sync::Arc;
    let clock = VirtualClock::new();
    let sim = softarm_hardware::sim::SimHandle::new(model, &config.sim, clock.clone());
    let shared = Shared::new(16);
    let max = [model.max_backbone_pa(), model.max_spam_pa(), model.max_spam_pa(), model.max_spam_pa()];
    let params = model.params_at(model.nominal_backbone_pa())?;
    let mut control = ControlLoop::new(sim.clone(), clock.clone() as Arc<dyn Clock>, config.control.clone(), shared.clone(), params, max);
    let mut sp = [0.0; 4];
    sp[chamber] = target;
    shared.setpoints.store((Setpoints { backbone_pa: sp[0], spam_pa: [sp[1], sp[2], sp[3]] }, Source::Manual));
    let (mut t10, mut t90, mut peak, mut settled) = (None, None, 0.0f64, None);
    let steps = 5000;
    let mut trace = Vec::with_capacity(steps);
    for k in 0..steps {
        clock.advance(0.002);
        shared.beat();
        control.process();
        let _ = shared.samples.pop();
        let p = sim.lock().true_pressures()[chamber];
        let t = f64::from(k as u32 + 1) * 0.002;
        trace.push((t, p));
        peak = peak.max(p);
        if t10.is_none() && p >= 0.1 * target {
            t10 = Some(t);
        }
        if t90.is_none() && p >= 0.9 * target {
            t90 = Some(t);
        }
    }
    // Settled: within 2 % of the target from then on.
    for &(t, p) in trace.iter().rev() {
        if (p - target).abs() > 0.02 * target {
            settled = Some(t);
            break;
        }
    }
    // The flow-limited optimum: inlet fully open from the same start.
    let clock2 = VirtualClock::new();
    let mut open = softarm_hardware::sim::SimHandle::new(model, &config.sim, clock2.clone());
    let optimum = step_time(&mut open, &clock2, chamber, ValveCommand { inlet: 1.0, exhaust: 0.0 }, 0.9 * target);
    Ok(json!({
        "chamber": softarm_hardware::rig::Chamber::ALL[chamber].name(),
        "target_pa": target,
        "rise_time_10_90_s": match (t10, t90) { (Some(a), Some(b)) => Some(b - a), _ => None },
        "time_to_90_s": t90,
        "open_valve_time_to_90_s": optimum,
        "overshoot_percent": 100.0 * (peak - target).max(0.0) / target,
        "settling_2_percent_s": settled,
    }))
}

/// `softarm bench step`: the tuned pressure controllers' steps, 0 to 10 kPa on sPAM 1 and 0 to
/// 20 kPa on the backbone.
pub fn step(config_files: &[PathBuf], args: &StepBenchArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    let model = softarm_hardware::model::RobotModel::new(&config.robot)?;
    let spam = step_response(&config, &model, 1, 10_000.0)?;
    let backbone = step_response(&config, &model, 0, 20_000.0)?;
    let value = json!({"spam": spam, "backbone": backbone});
    if args.json {
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        for v in [&spam, &backbone] {
            println!(
                "{} 0 -> {} Pa: rise (10-90 %) {:.3} s, 90 % at {:.3} s (inlet wide open: {:.3} s), overshoot {:.1} %, settled (2 %) at {:.3} s",
                v["chamber"].as_str().unwrap_or(""),
                v["target_pa"],
                v["rise_time_10_90_s"].as_f64().unwrap_or(f64::NAN),
                v["time_to_90_s"].as_f64().unwrap_or(f64::NAN),
                v["open_valve_time_to_90_s"].as_f64().unwrap_or(f64::NAN),
                v["overshoot_percent"].as_f64().unwrap_or(f64::NAN),
                v["settling_2_percent_s"].as_f64().unwrap_or(f64::NAN),
            );
        }
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct TrackBenchArgs {
    /// Frames to track while the arm sweeps.
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u32).range(5..=10_000))]
    pub frames: u32,
    #[arg(long)]
    pub json: bool,
}

/// `softarm bench track`: template matching, KCF and CSRT on the same rendered frames of a
/// sweeping arm (lockstep), timed per frame and scored against the scene's true pixel.
pub fn track(config_files: &[PathBuf], args: &TrackBenchArgs) -> anyhow::Result<()> {
    use crate::control::Source;
    use crate::servo::calibrate::CalibrationRig;
    use crate::servo::lockstep::LockstepRobot;
    use crate::vision::tracker::{FeatureTracker, TrackerKind};
    let config = crate::config::load(config_files)?;
    let mut robot = LockstepRobot::new(&config)?;
    let nominal = robot.model.nominal_backbone_pa();
    robot.set(nominal, [0.0; 3], Source::Manual);
    robot.wait_s(6.0);
    // Record the frames once, with the truth, so that every tracker sees the same images.
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    let start = robot.pixel_of("blue").ok_or_else(|| anyhow::anyhow!("the blue target is not in view"))?;
    let first = robot.frame.clone();
    for k in 0..args.frames {
        let p = 120.0 * f64::from(k);
        robot.set(nominal, [0.0, p, 0.5 * p], Source::Manual);
        robot.next_frame();
        let Some(t) = robot.pixel_of("blue") else { break };
        frames.push(robot.frame.clone());
        truth.push(t);
    }
    let mut rows = Vec::new();
    for kind in [TrackerKind::Template, TrackerKind::Kcf, TrackerKind::Csrt] {
        let mut tracker = FeatureTracker::start(kind, &first, start[0], start[1], 40)?;
        let mut ms = Vec::new();
        let mut worst: f64 = 0.0;
        let mut lost = 0;
        for (f, t) in frames.iter().zip(&truth) {
            let s = Instant::now();
            let track = tracker.update(f)?;
            ms.push(s.elapsed().as_secs_f64() * 1e3);
            match track {
                Some(tr) => worst = worst.max((tr.center[0] - t[0]).hypot(tr.center[1] - t[1])),
                None => lost += 1,
            }
        }
        ms.sort_by(f64::total_cmp);
        rows.push(json!({"tracker": kind, "ms_p50": percentile(&ms, 0.5), "ms_p99": percentile(&ms, 0.99), "worst_error_px": worst, "lost_frames": lost, "frames": ms.len()}));
    }
    let base = rows[0]["ms_p50"].as_f64().unwrap_or(f64::NAN);
    for r in &mut rows {
        let v = r["ms_p50"].as_f64().unwrap_or(f64::NAN) / base;
        r["time_vs_template"] = json!(v);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        for r in &rows {
            println!(
                "{:8} p50 {:.2} ms, p99 {:.2} ms ({:.1}x template), worst error {:.2} px, lost {} of {} frames",
                r["tracker"].as_str().unwrap_or(""),
                r["ms_p50"].as_f64().unwrap_or(f64::NAN),
                r["ms_p99"].as_f64().unwrap_or(f64::NAN),
                r["time_vs_template"].as_f64().unwrap_or(f64::NAN),
                r["worst_error_px"].as_f64().unwrap_or(f64::NAN),
                r["lost_frames"],
                r["frames"]
            );
        }
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
pub struct ServoBenchArgs {
    /// Seconds of live servoing to measure.
    #[arg(long, default_value_t = 20.0, value_parser = super::parse_finite)]
    pub seconds: f64,
    #[arg(long)]
    pub json: bool,
}

/// `softarm bench servo`: frame-to-setpoint latency of the live servo thread (the real control,
/// camera and servo threads on the wall clock, servoing between targets), against the baseline
/// of the same per-frame work (track and law step) run back to back on one thread, in the same run.
pub fn servo(config_files: &[PathBuf], args: &ServoBenchArgs) -> anyhow::Result<()> {
    use crate::control::Source;
    use crate::servo::calibrate::{calibrate, CalibrationRig};
    use crate::servo::lockstep::LockstepRobot;
    if !(1.0..=3600.0).contains(&args.seconds) {
        anyhow::bail!("--seconds must lie within 1..=3600 (got {})", args.seconds);
    }
    let config = crate::config::load(config_files)?;

    // J and the baseline, in lockstep.
    let mut lock = LockstepRobot::new(&config)?;
    lock.set(lock.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    lock.wait_s(7.0);
    let j = calibrate(&mut lock, &config.servo)?;
    let [u, v] = lock.pixel_of("red").ok_or_else(|| anyhow::anyhow!("the red target is not in view"))?;
    let mut session = lock.session(j, u, v, config.servo.tracker)?;
    let mut baseline = Histogram::default();
    for _ in 0..120 {
        lock.next_frame();
        let t = Instant::now();
        let out = session.on_frame(&config.servo, &lock.frame, lock.spam_pa())?;
        baseline.record(t.elapsed().as_secs_f64() * 1e6);
        lock.set(lock.model.nominal_backbone_pa(), out.step.pressures_pa, Source::Servo);
    }

    // Live: the real threads, switching targets whenever one settles or is lost.
    let robot = crate::robot::Robot::start(&config, crate::robot::Backend::Sim, None, Some(j))?;
    // The API's heartbeat, which feeds the loop's setpoint watchdog, is not running here.
    let beating = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let heartbeat = {
        let (shared, beating) = (robot.shared.clone(), beating.clone());
        std::thread::spawn(move || {
            while beating.load(std::sync::atomic::Ordering::Relaxed) {
                shared.beat();
                std::thread::sleep(Duration::from_millis(100));
            }
        })
    };
    std::thread::sleep(Duration::from_secs(6));
    let end = Instant::now() + Duration::from_secs_f64(args.seconds);
    let mut targets = 0;
    let names = ["red", "blue", "yellow", "orange"];
    while Instant::now() < end {
        let objects = robot.camera.objects();
        let name = names[targets % names.len()];
        let Some(px) = objects.iter().find(|o| o.name == name).and_then(|o| o.pixel) else {
            targets += 1;
            continue;
        };
        let id = robot.servo.request_target(px[0], px[1]).map_err(|e| anyhow::anyhow!(e))?;
        targets += 1;
        let give_up = Instant::now() + Duration::from_secs(6);
        while Instant::now() < give_up.min(end) {
            let s = robot.servo.status();
            if s.target_id == id && matches!(s.state, crate::servo::ServoState::Settled | crate::servo::ServoState::Lost) {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // Stay settled for a moment: those frames count too.
        std::thread::sleep(Duration::from_millis(500));
    }
    let live = robot.servo.latency();
    let loop_stats = robot.shared.stats.load();
    beating.store(false, std::sync::atomic::Ordering::Relaxed);
    let _ = heartbeat.join();
    robot.stop()?;

    let ms = |h: &Histogram, q: f64| h.quantile(q) * 1e-3;
    let value = json!({
        "frames": live.count(),
        "targets": targets,
        "latency_ms": {"p50": ms(&live, 0.5), "p99": ms(&live, 0.99), "max": live.max() * 1e-3},
        "baseline_compute_ms": {"p50": ms(&baseline, 0.5), "p99": ms(&baseline, 0.99)},
        "p99_ratio_to_baseline": ms(&live, 0.99) / ms(&baseline, 0.99).max(1e-9),
        "budget_ms": 10.0,
        "p99_fraction_of_budget": ms(&live, 0.99) / 10.0,
        "loop_lateness_us_p99": loop_stats.lateness_us.quantile(0.99),
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        println!(
            "servo frame-to-setpoint latency over {} frames ({} targets): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (budget 10 ms)\n\
             baseline, the same work back to back on one thread: p50 {:.2} ms, p99 {:.2} ms; live p99 / baseline p99 = {:.2}",
            live.count(), targets, ms(&live, 0.5), ms(&live, 0.99), live.max() * 1e-3, ms(&baseline, 0.5), ms(&baseline, 0.99), value["p99_ratio_to_baseline"].as_f64().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
pub struct ViewersBenchArgs {
    /// Websocket viewers in the loaded run.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub viewers: u32,
    /// Seconds each run is measured for (after a few seconds of warm-up).
    #[arg(long, default_value_t = 15.0, value_parser = super::parse_finite)]
    pub seconds: f64,
    #[arg(long)]
    pub json: bool,
}

/// CPU seconds (user + system) the process has used, from /proc.
fn cpu_seconds(pid: u32) -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    // Fields after the command name (which may hold spaces) start at field 3.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).ok_or_else(|| anyhow::anyhow!("odd /proc stat"))?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11).and_then(|u| u.parse().ok()).unwrap_or(0.0) + fields.get(12).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let hz = crate::control::rt::clock_ticks_per_second();
    Ok(ticks / hz)
}

fn diagnostics(addr: &str, token: &str) -> anyhow::Result<Value> {
    get_json(addr, "/api/diagnostics", token)
}

/// One measured run with `viewers` websocket viewers: the console's CPU, its diagnostics, and
/// the slowest viewer's frame rate.
fn viewer_run(config_files: &[PathBuf], viewers: u32, seconds: f64) -> anyhow::Result<Value> {
    use futures_util::StreamExt as _;
    let token = "bench-viewers";
    let console = start_console(config_files, token)?;
    let warmup = Duration::from_secs(3);
    let measure = Duration::from_secs_f64(seconds);
    if viewers == 0 {
        // The idle console, over the same span.
        std::thread::sleep(warmup);
        let cpu0 = cpu_seconds(console.child.id())?;
        let t0 = Instant::now();
        std::thread::sleep(measure);
        let cpu = (cpu_seconds(console.child.id())? - cpu0) / t0.elapsed().as_secs_f64();
        let diag = diagnostics(&console.addr, token)?;
        return Ok(json!({"viewers": 0, "cpu_cores": cpu, "diagnostics": diag}));
    }
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let url = format!("ws://{}/ws?token={token}", console.addr);
    let counts = runtime.block_on(async {
        let mut tasks = Vec::new();
        for _ in 0..viewers {
            let url = url.clone();
            tasks.push(tokio::spawn(async move {
                let (mut ws, _) = tokio_tungstenite::connect_async(&url).await?;
                let start = tokio::time::Instant::now();
                let mut frames = 0u64;
                while start.elapsed() < warmup + measure {
                    let Ok(Some(message)) = tokio::time::timeout(Duration::from_secs(2), ws.next()).await else { break };
                    if matches!(message?, tokio_tungstenite::tungstenite::Message::Binary(_)) && start.elapsed() >= warmup {
                        frames += 1;
                    }
                }
                anyhow::Ok(frames)
            }));
        }
        tokio::time::sleep(warmup).await;
        let cpu0 = cpu_seconds(console.child.id())?;
        let t0 = Instant::now();
        let mut frames = Vec::new();
        for t in tasks {
            frames.push(t.await??);
        }
        let cpu = (cpu_seconds(console.child.id())? - cpu0) / t0.elapsed().as_secs_f64();
        anyhow::Ok((frames, cpu))
    });
    let (frames, cpu) = match counts {
        Ok(c) => c,
        Err(e) => anyhow::bail!("viewer run failed: {e}"),
    };
    let diag = diagnostics(&console.addr, token)?;
    let min_fps = frames.iter().copied().min().unwrap_or(0) as f64 / seconds;
    Ok(json!({"viewers": viewers, "cpu_cores": cpu, "min_viewer_fps": min_fps, "diagnostics": diag}))
}

/// `softarm bench viewers`: the console with N websocket viewers against the same console with
/// none, in one run: server CPU, per-frame capture-to-sent latency, and the control loop's lateness.
pub fn viewers(config_files: &[PathBuf], args: &ViewersBenchArgs) -> anyhow::Result<()> {
    if !(2.0..=600.0).contains(&args.seconds) {
        anyhow::bail!("--seconds must lie within 2..=600 (got {})", args.seconds);
    }
    crate::config::load(config_files)?;
    let idle = viewer_run(config_files, 0, args.seconds)?;
    let loaded = viewer_run(config_files, args.viewers, args.seconds)?;
    let late = |v: &Value, q: &str| v["diagnostics"]["loop"]["lateness_us"][q].as_f64().unwrap_or(f64::NAN);
    let value = json!({
        "viewers": args.viewers,
        "seconds": args.seconds,
        "idle": {"cpu_cores": idle["cpu_cores"], "loop_lateness_us": idle["diagnostics"]["loop"]["lateness_us"], "overruns": idle["diagnostics"]["loop"]["overruns"]},
        "loaded": {
            "cpu_cores": loaded["cpu_cores"],
            "min_viewer_fps": loaded["min_viewer_fps"],
            "video_latency_ms": loaded["diagnostics"]["video"]["latency_ms"],
            "frames_sent": loaded["diagnostics"]["video"]["frames_sent"],
            "loop_lateness_us": loaded["diagnostics"]["loop"]["lateness_us"],
            "overruns": loaded["diagnostics"]["loop"]["overruns"],
        },
        "cpu_ratio": loaded["cpu_cores"].as_f64().unwrap_or(f64::NAN) / idle["cpu_cores"].as_f64().unwrap_or(f64::NAN),
        "lateness_p99_ratio": late(&loaded, "p99") / late(&idle, "p99"),
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        println!(
            "{} viewers for {} s against none:\n  server CPU {:.2} cores (idle {:.2}; {:.2}x)\n  capture-to-sent latency per frame p50 {:.2} ms, p99 {:.2} ms; slowest viewer {:.1} fps\n  loop lateness p99 {:.1} us (idle {:.1} us; {:.2}x)",
            args.viewers,
            args.seconds,
            value["loaded"]["cpu_cores"].as_f64().unwrap_or(f64::NAN),
            value["idle"]["cpu_cores"].as_f64().unwrap_or(f64::NAN),
            value["cpu_ratio"].as_f64().unwrap_or(f64::NAN),
            value["loaded"]["video_latency_ms"]["p50"].as_f64().unwrap_or(f64::NAN),
            value["loaded"]["video_latency_ms"]["p99"].as_f64().unwrap_or(f64::NAN),
            value["loaded"]["min_viewer_fps"].as_f64().unwrap_or(f64::NAN),
            late(&loaded, "p99"),
            late(&idle, "p99"),
            value["lateness_p99_ratio"].as_f64().unwrap_or(f64::NAN),
        );
    }
    Ok(())
}
