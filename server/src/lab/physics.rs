//! `softarm bench fk`, `bench sim` and `bench step`: the paper's model, the simulator and the
//! tuned pressure controllers, each against a baseline in the same run.
//!
//! `bench fk` is one half of a same-run comparison; `benches/compare_scipy.py` runs it and then
//! times scipy's fsolve on the same equations.

use super::{percentile, Report};
use crate::control::{ControlLoop, LoopHandle, Setpoints};
use clap::Args;
use serde::Serialize;
use softarm_hardware::model::{ArmParams, RobotModel};
use softarm_hardware::rig::{Camera, Chamber, Clock, Frame, Pneumatics, ValveCommand, VirtualClock};
use softarm_hardware::sim::SimHandle;
use std::path::PathBuf;
use std::sync::Arc;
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

#[derive(Debug, Serialize)]
pub struct FkReport {
    pub samples: u32,
    pub repeats: u32,
    pub backbone_pa: f64,
    pub max_pressure_pa: f64,
    pub median_us_per_solve: f64,
    pub min_us_per_solve: f64,
    pub mean_newton_iterations: f64,
    pub params: ArmParams,
    /// The triples solved, and softarm's tips for them: a peer solves the same ones.
    pub pressures_pa: Vec<[f64; 3]>,
    pub tips_m: Vec<[f64; 3]>,
}

impl Report for FkReport {
    fn text(&self) -> String {
        format!(
            "fk: median {:.3} us per solve over {} repeats of {} random triples",
            self.median_us_per_solve, self.repeats, self.samples
        )
    }
}

pub fn fk(config_files: &[PathBuf], args: &FkBenchArgs) -> anyhow::Result<()> {
    let model = RobotModel::new(&crate::config::load(config_files)?.robot)?;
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
    let report = FkReport {
        samples: args.samples,
        repeats: args.repeats,
        backbone_pa: backbone,
        max_pressure_pa: model.max_spam_pa(),
        median_us_per_solve: per_solve_us[per_solve_us.len() / 2],
        min_us_per_solve: per_solve_us[0],
        mean_newton_iterations: iterations as f64 / f64::from(args.samples * args.repeats),
        params,
        pressures_pa: ws.pressures_pa,
        tips_m: ws.tips_m,
    };
    super::emit(&report, args.json)
}

#[derive(Debug, Args)]
pub struct SimBenchArgs {
    /// Frames to render for the timing.
    #[arg(long, default_value_t = 120, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub frames: u32,
    /// Simulated seconds of the headless lockstep run.
    #[arg(long, default_value_t = 20.0, value_parser = crate::args::parse_finite)]
    pub seconds: f64,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
pub struct RenderMs {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl RenderMs {
    fn of(mut ms: Vec<f64>) -> Self {
        ms.sort_by(f64::total_cmp);
        Self {
            p50: percentile(&ms, 0.5),
            p99: percentile(&ms, 0.99),
            max: ms.last().copied().unwrap_or(f64::NAN),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct SimReport {
    /// The camera's frame (render, blur, noise) over a recorded move, with the renderer the
    /// simulator uses.
    pub render_ms: RenderMs,
    /// The same frames through the reference raycaster, the baseline.
    pub reference_render_ms: RenderMs,
    /// The reference's p99 over the renderer's.
    pub render_speedup_p99: f64,
    /// p99 over the 8 ms budget (#28).
    pub render_budget_ratio: f64,
    pub frames: u32,
    pub width: u32,
    pub height: u32,
    /// Headless lockstep (physics only), simulated seconds per wall second.
    pub lockstep_speed_x_realtime: f64,
    pub lockstep_sim_s: f64,
    /// Lockstep with the camera on (a frame every 1/fps), simulated seconds per wall second.
    pub lockstep_camera_x_realtime: f64,
    pub spam_fill_0_to_10kpa_s: f64,
    pub spam_vent_10kpa_to_0_5kpa_s: f64,
}

/// The render budget of a frame, ms (#28: a 30 fps camera on one core, with room to spare).
pub const RENDER_BUDGET_MS: f64 = 8.0;

impl Report for SimReport {
    fn text(&self) -> String {
        format!(
            "render {}x{} over a move: p50 {:.2} ms, p99 {:.2} ms per frame (budget {RENDER_BUDGET_MS} ms; reference raycaster p50 {:.2} ms, p99 {:.2} ms: {:.1}x); lockstep {:.0}x real time headless, {:.1}x with the camera; sPAM fill 0->10 kPa {:.3} s, vent 10->0.5 kPa {:.3} s",
            self.width,
            self.height,
            self.render_ms.p50,
            self.render_ms.p99,
            self.reference_render_ms.p50,
            self.reference_render_ms.p99,
            self.render_speedup_p99,
            self.lockstep_speed_x_realtime,
            self.lockstep_camera_x_realtime,
            self.spam_fill_0_to_10kpa_s,
            self.spam_vent_10kpa_to_0_5kpa_s
        )
    }
}

/// The open-loop valve commands of the recorded move at `t_s`: every 1.5 s one sPAM fills at
/// full opening for 0.3 s and the one before it vents, so the arm swings and rings down as
/// under the servo, and the image moves at the speeds it makes.
fn move_commands(t_s: f64) -> [ValveCommand; 4] {
    let (phase, within) = ((t_s / 1.5).floor() as usize, t_s % 1.5);
    let mut commands = [ValveCommand::HOLD; 4];
    if within < 0.3 {
        commands[1 + phase % 3] = ValveCommand {
            inlet: 1.0,
            exhaust: 0.0,
        };
        commands[1 + (phase + 2) % 3] = ValveCommand::VENT;
    }
    commands
}

/// Lockstep over the recorded move, with the camera grabbing every frame: each frame's time
/// in the camera (ms), and the whole run's simulated seconds per wall second.
fn camera_over_move(
    model: &RobotModel,
    sim_config: &softarm_hardware::sim::config::SimConfig,
    frames: u32,
    reference: bool,
) -> anyhow::Result<(Vec<f64>, f64, u32, u32)> {
    let clock = VirtualClock::new();
    let mut sim = SimHandle::new(model, sim_config, clock.clone());
    sim.lock().set_static([model.nominal_backbone_pa(), 0.0, 0.0, 0.0]);
    let mut camera = sim.camera();
    camera.reference = reference;
    let mut frame = Frame::default();
    let mut ms = Vec::with_capacity(frames as usize);
    let fps = camera.fps();
    let start = Instant::now();
    let mut tick = 0u64;
    while ms.len() < frames as usize {
        clock.advance(0.002);
        let now = clock.now_s();
        sim.write_valves(&move_commands(now))?;
        std::hint::black_box(sim.read_pressures()?);
        let t = Instant::now();
        camera.grab(&mut frame)?;
        let took = t.elapsed().as_secs_f64() * 1e3;
        // The grabs that exposed a new frame (the others only deliver one or wait).
        let now_tick = (now * fps + 1e-6).floor() as u64;
        if now_tick != tick {
            tick = now_tick;
            ms.push(took);
        }
    }
    let speed = clock.now_s() / start.elapsed().as_secs_f64();
    let (w, h) = camera.size();
    Ok((ms, speed, w, h))
}

/// Time on the virtual clock for one chamber to cross `target` Pa under a fixed command.
fn step_time(sim: &mut SimHandle, clock: &VirtualClock, chamber: usize, cmd: ValveCommand, target: f64) -> f64 {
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
    if !(args.seconds > 0.0 && args.seconds <= 3600.0) {
        anyhow::bail!("--seconds must lie in (0, 3600] (got {})", args.seconds);
    }
    let config = crate::config::load(config_files)?;
    let model = RobotModel::new(&config.robot)?;

    // The camera over a recorded move, one core: the renderer, then the reference raycaster
    // on the same frames (the same physics, so the same poses).
    let (render_ms, camera_speed, width, height) = camera_over_move(&model, &config.sim, args.frames, false)?;
    let (reference_ms, _, _, _) = camera_over_move(&model, &config.sim, args.frames, true)?;
    let (render_ms, reference_render_ms) = (RenderMs::of(render_ms), RenderMs::of(reference_ms));

    // Headless lockstep: a 500 Hz loop that reads and writes, alternating fill and vent.
    let clock = VirtualClock::new();
    let mut sim = SimHandle::new(&model, &config.sim, clock.clone());
    let cycles = (args.seconds * 500.0).round() as u64;
    let start = Instant::now();
    for i in 0..cycles {
        clock.advance(0.002);
        std::hint::black_box(sim.read_pressures()?);
        let u = if (i / 1000) % 2 == 0 { 1.0 } else { 0.0 };
        sim.write_valves(
            &[ValveCommand {
                inlet: u,
                exhaust: 1.0 - u,
            }; 4],
        )?;
    }
    let wall = start.elapsed().as_secs_f64();

    // Fill and vent, 0 to 10 kPa, on sPAM 1 (virtual time, so exact and repeatable).
    let clock2 = VirtualClock::new();
    let mut sim2 = SimHandle::new(&model, &config.sim, clock2.clone());
    let fill = step_time(
        &mut sim2,
        &clock2,
        1,
        ValveCommand {
            inlet: 1.0,
            exhaust: 0.0,
        },
        10_000.0,
    );
    let vent = step_time(&mut sim2, &clock2, 1, ValveCommand::VENT, 500.0);
    let report = SimReport {
        render_speedup_p99: reference_render_ms.p99 / render_ms.p99,
        render_budget_ratio: render_ms.p99 / RENDER_BUDGET_MS,
        render_ms,
        reference_render_ms,
        frames: args.frames,
        width,
        height,
        lockstep_camera_x_realtime: camera_speed,
        lockstep_speed_x_realtime: clock.now_s() / wall,
        lockstep_sim_s: args.seconds,
        spam_fill_0_to_10kpa_s: fill,
        spam_vent_10kpa_to_0_5kpa_s: vent,
    };
    super::emit(&report, args.json)
}

#[derive(Debug, Args)]
pub struct StepBenchArgs {
    #[arg(long)]
    pub json: bool,
}

/// One chamber's closed-loop step, and the flow-limited optimum.
#[derive(Debug, Serialize)]
pub struct StepResponse {
    pub chamber: &'static str,
    pub target_pa: f64,
    pub rise_time_10_90_s: Option<f64>,
    pub time_to_90_s: Option<f64>,
    /// The same chamber with its inlet held fully open: as fast as the valve can fill it.
    pub open_valve_time_to_90_s: f64,
    pub overshoot_percent: f64,
    pub settling_2_percent_s: Option<f64>,
}

#[derive(Debug, Serialize)]
pub struct StepReport {
    pub spam: StepResponse,
    pub backbone: StepResponse,
}

impl Report for StepReport {
    fn text(&self) -> String {
        let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
        [&self.spam, &self.backbone]
            .iter()
            .map(|v| {
                format!(
                    "{} 0 -> {} Pa: rise (10-90 %) {:.3} s, 90 % at {:.3} s (inlet wide open: {:.3} s), overshoot {:.1} %, settled (2 %) at {:.3} s",
                    v.chamber,
                    v.target_pa,
                    nan(v.rise_time_10_90_s),
                    nan(v.time_to_90_s),
                    v.open_valve_time_to_90_s,
                    v.overshoot_percent,
                    nan(v.settling_2_percent_s),
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// Rise time (10 % to 90 %) and overshoot of one chamber's closed-loop step, on the virtual clock,
/// and the flow-limited optimum: the same chamber with its inlet held fully open.
fn step_response(
    config: &crate::config::Config,
    model: &RobotModel,
    chamber: usize,
    target: f64,
) -> anyhow::Result<StepResponse> {
    let clock = VirtualClock::new();
    let sim = SimHandle::new(model, &config.sim, clock.clone());
    let shared = LoopHandle::new(16);
    let mut control = ControlLoop::for_model(
        sim.clone(),
        clock.clone() as Arc<dyn Clock>,
        config.control.clone(),
        shared.clone(),
        model,
    )?;
    let mut sp = [0.0; 4];
    sp[chamber] = target;
    shared.setpoints.set(Setpoints {
        backbone_pa: sp[0],
        spam_pa: softarm_hardware::rig::spams(&sp),
    });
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
    let clock2 = VirtualClock::new();
    let mut open = SimHandle::new(model, &config.sim, clock2.clone());
    let optimum = step_time(
        &mut open,
        &clock2,
        chamber,
        ValveCommand {
            inlet: 1.0,
            exhaust: 0.0,
        },
        0.9 * target,
    );
    Ok(StepResponse {
        chamber: Chamber::ALL[chamber].name(),
        target_pa: target,
        rise_time_10_90_s: match (t10, t90) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        },
        time_to_90_s: t90,
        open_valve_time_to_90_s: optimum,
        overshoot_percent: 100.0 * (peak - target).max(0.0) / target,
        settling_2_percent_s: settled,
    })
}

/// `softarm bench step`: the tuned pressure controllers' steps, 0 to 10 kPa on sPAM 1 and 0 to
/// 20 kPa on the backbone.
pub fn step(config_files: &[PathBuf], args: &StepBenchArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    let model = RobotModel::new(&config.robot)?;
    let report = StepReport {
        spam: step_response(&config, &model, 1, 10_000.0)?,
        backbone: step_response(&config, &model, 0, 20_000.0)?,
    };
    super::emit(&report, args.json)
}
