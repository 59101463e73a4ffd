//! `softarm bench ...`: timing figures printed by the binary itself, so anyone can rerun them.
//!
//! `bench fk` is one half of a same-run comparison; `benches/compare_scipy.py` runs it and then
//! times scipy's fsolve on the same equations.

use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use softarm_hardware::rig::{Clock, Pneumatics, ValveCommand};
use std::time::Instant;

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
