//! `softarm bench track` and `bench servo`: the trackers on the same rendered frames, and the
//! live servo thread's frame-to-setpoint latency against the same work back to back.

use super::settles::{OptimumRatio, Settles};
use super::{percentile, Report};
use crate::control::stats::Histogram;
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Serialize)]
pub struct TrackRow {
    pub tracker: crate::vision::tracker::TrackerKind,
    pub ms_p50: f64,
    pub ms_p99: f64,
    pub worst_error_px: f64,
    pub lost_frames: usize,
    pub frames: usize,
    pub time_vs_template: f64,
}

/// One row per tracker, template matching (the baseline) first.
#[derive(Debug, Serialize)]
#[serde(transparent)]
pub struct TrackReport(pub Vec<TrackRow>);

impl Report for TrackReport {
    fn text(&self) -> String {
        self.0
            .iter()
            .map(|r| {
                format!(
                    "{:8} p50 {:.2} ms, p99 {:.2} ms ({:.1}x template), worst error {:.2} px, lost {} of {} frames",
                    serde_json::to_value(r.tracker)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_owned))
                        .unwrap_or_default(),
                    r.ms_p50,
                    r.ms_p99,
                    r.time_vs_template,
                    r.worst_error_px,
                    r.lost_frames,
                    r.frames
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

#[derive(Debug, Serialize)]
pub struct Quantiles {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

#[derive(Debug, Serialize)]
pub struct BaselineMs {
    pub p50: f64,
    pub p99: f64,
}

#[derive(Debug, Serialize)]
pub struct ServoReport {
    pub frames: u64,
    pub targets: usize,
    pub latency_ms: Quantiles,
    /// From each frame's capture stamp (mid-exposure on the simulator) to the setpoint written
    /// because of it (`servo.glass_to_valve_ms`); the goal is a p99 under 50 ms.
    pub glass_to_valve_ms: Quantiles,
    pub baseline_compute_ms: BaselineMs,
    pub p99_ratio_to_baseline: f64,
    pub budget_ms: f64,
    pub p99_fraction_of_budget: f64,
    pub loop_lateness_us_p99: f64,
    pub settle_s: SettleTimes,
    pub identified_delay: IdentifiedDelay,
    /// Each law on the same targets from a vented arm, in lockstep (the observer's curves
    /// identified first), side by side.
    pub laws: Vec<LawFigures>,
    /// Each lockstep move from a vented arm against its time-optimal input.
    pub optima: Vec<OptimumRatio>,
}

#[derive(Debug, Serialize)]
pub struct LawFigures {
    pub law: crate::servo::LawKind,
    pub from_vented: Settles,
}

/// The delay from a pressure reading to the frame that shows it, as calibration identifies it
/// (`servo/body.rs`) in lockstep and on the live threads, calibrated at the same rest pose of the
/// same robot. The goal: within one frame of each other.
#[derive(Debug, Serialize)]
pub struct IdentifiedDelay {
    pub lockstep_s: Option<f64>,
    pub live_s: Option<f64>,
    pub frame_period_s: f64,
    /// |live - lockstep| in frames.
    pub difference_frames: Option<f64>,
}

/// The moves' settling: from a vented arm (the sPAM setpoints at 0 for 3 s first), and between
/// targets (straight after the last one settled), live; from a vented arm in lockstep, on the
/// virtual clock, at the camera's rate and at the live run's.
#[derive(Debug, Serialize)]
pub struct SettleTimes {
    pub live_from_rest: Settles,
    pub live_between: Settles,
    pub lockstep_from_rest: Settles,
    /// Lockstep with the camera at the live run's frame rate: what the frame pacing costs.
    pub lockstep_at_live_fps_from_rest: Settles,
    pub live_camera_fps: f64,
    pub lockstep_camera_fps: f64,
    /// The sPAMs' measured pressures at each live click from a vented arm, Pa.
    pub live_from_rest_pressures_at_click_pa: Vec<[f64; 3]>,
}

fn ms_or_dash(s: Option<f64>) -> String {
    s.map_or("-".to_string(), |s| format!("{:.1} ms", s * 1e3))
}

/// How long a settled move is watched after the verdict, s: an error that leaves the band
/// meanwhile had not settled.
pub(super) const HOLD_AFTER_VERDICT_S: f64 = 0.5;

impl Report for ServoReport {
    fn text(&self) -> String {
        let settle = &self.settle_s;
        let laws: String = self
            .laws
            .iter()
            .map(|l| {
                format!(
                    "\nlaw {:?} in lockstep from a vented arm (observer identified): median {}",
                    l.law,
                    l.from_vented.text()
                )
            })
            .collect();
        let optima: String =
            self.optima
                .iter()
                .map(|o| {
                    let s = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2} s"));
                    format!(
                    "\n{} from a vented arm in lockstep: settled {}, its time-optimal input {} (on the projection): {}",
                    o.target,
                    s(o.settled_s),
                    s(o.optimum_s),
                    o.ratio.map_or("-".to_string(), |r| format!("{r:.2}x (goal: at most 1.3x)"))
                )
                })
                .collect();
        format!(
            "servo frame-to-setpoint latency over {} frames ({} targets): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (budget 10 ms)\n\
             glass to valve (capture stamp, mid-exposure, to setpoint): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (goal: p99 under 50 ms)\n\
             baseline, the same work back to back on one thread: p50 {:.2} ms, p99 {:.2} ms; live p99 / baseline p99 = {:.2}\n\
             settled (in the 5 % band and staying), median: live from a vented arm {}; live between targets {}; lockstep from a vented arm {}\n\
             identified delay (calibration at rest): lockstep {}, live {}: {} frames apart (goal: within one)\n\
             frame pacing: the live camera made {:.1} fps against lockstep's {:.0}; lockstep from a vented arm at {:.1} fps: {}",
            self.frames, self.targets, self.latency_ms.p50, self.latency_ms.p99, self.latency_ms.max, self.glass_to_valve_ms.p50, self.glass_to_valve_ms.p99, self.glass_to_valve_ms.max, self.baseline_compute_ms.p50, self.baseline_compute_ms.p99, self.p99_ratio_to_baseline,
            settle.live_from_rest.text(), settle.live_between.text(), settle.lockstep_from_rest.text(),
            ms_or_dash(self.identified_delay.lockstep_s), ms_or_dash(self.identified_delay.live_s), self.identified_delay.difference_frames.map_or("-".to_string(), |d| format!("{d:.2}")),
            settle.live_camera_fps, settle.lockstep_camera_fps, ((settle.live_camera_fps * 2.0).round() / 2.0).clamp(5.0, settle.lockstep_camera_fps),
            settle.lockstep_at_live_fps_from_rest.text(),
        ) + &laws + &optima
    }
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
    use crate::lab::lockstep::LockstepRobot;
    use crate::servo::calibrate::CalibrationRig;
    use crate::vision::tracker::{FeatureTracker, TrackerKind};
    let config = crate::config::load(config_files)?;
    let mut robot = LockstepRobot::new(&config)?;
    let nominal = robot.model.nominal_backbone_pa();
    robot.set(nominal, [0.0; 3], Source::Manual);
    robot.wait_s(6.0);
    // Record the frames once, with the truth, so that every tracker sees the same images.
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    let start = robot
        .pixel_of("blue")
        .ok_or_else(|| anyhow::anyhow!("the blue target is not in view"))?;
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
        rows.push(TrackRow {
            tracker: kind,
            ms_p50: percentile(&ms, 0.5),
            ms_p99: percentile(&ms, 0.99),
            worst_error_px: worst,
            lost_frames: lost,
            frames: ms.len(),
            time_vs_template: f64::NAN,
        });
    }
    let base = rows[0].ms_p50;
    for r in &mut rows {
        r.time_vs_template = r.ms_p50 / base;
    }
    super::emit(&TrackReport(rows), args.json)
}

#[derive(Debug, clap::Args)]
pub struct ServoBenchArgs {
    /// Seconds of live servoing to measure.
    #[arg(long, default_value_t = 20.0, value_parser = crate::args::parse_finite)]
    pub seconds: f64,
    #[arg(long)]
    pub json: bool,
    /// Only the ablation: the planning law's lockstep moves from a vented arm with each
    /// identified input (valve curves, body model, delay, J schedule) replaced by a nominal one,
    /// and each one's slow-down.
    #[arg(long)]
    pub ablate: bool,
}

/// `softarm bench servo`: frame-to-setpoint latency of the live servo thread (the real control,
/// camera and servo threads on the wall clock, servoing between targets), against the baseline
/// of the same per-frame work (track and law step) run back to back on one thread, in the same run.
pub fn servo(config_files: &[PathBuf], args: &ServoBenchArgs) -> anyhow::Result<()> {
    use crate::control::Source;
    use crate::lab::lockstep::LockstepRobot;
    use crate::servo::calibrate::{calibrate, CalibrationRig};
    if !(1.0..=3600.0).contains(&args.seconds) {
        anyhow::bail!("--seconds must lie within 1..=3600 (got {})", args.seconds);
    }
    let config = crate::config::load(config_files)?;
    if args.ablate {
        return super::ablate::run(&config, args.json);
    }

    // J and the baseline, in lockstep, on the console as it ships.
    let mut lock = LockstepRobot::new(&config)?;
    lock.identify_observer_as_at_start()?;
    lock.set(lock.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    lock.wait_s(7.0);
    let mut stages = crate::progress::Stages::new(
        &[
            "calibrating in lockstep",
            "servo from rest, lockstep",
            "each law from a vented arm, lockstep",
            "servo, live threads",
            "servo at the live frame rate, lockstep",
        ],
        "bench servo",
    );
    let j = calibrate(&mut lock, &config.servo)?;
    let lockstep_delay_s = j.body.map(|b| b.delay_s);
    let [u, v] = lock
        .pixel_of("red")
        .ok_or_else(|| anyhow::anyhow!("the red target is not in view"))?;
    let mut session = lock.session(j, u, v, config.servo.tracker)?;
    let mut baseline = Histogram::default();
    for _ in 0..120 {
        lock.next_frame();
        let t = Instant::now();
        let out = session.on_frame(&config.servo, &lock.frame, lock.spam_pa())?;
        baseline.record(t.elapsed().as_secs_f64() * 1e6);
        lock.set(lock.model.nominal_backbone_pa(), out.step.pressures_pa, Source::Servo);
    }

    // Each target from a vented arm, in lockstep.
    let names = super::settles::WALL_TARGETS;
    let vented = [0.0; 3];
    // With `optima`, each move's time-optimal input too, from a fork of the state at the click.
    let from_rest = |lock: &mut LockstepRobot, mut optima: Option<&mut Vec<OptimumRatio>>| -> anyhow::Result<Settles> {
        let mut out = Settles::default();
        for name in names {
            let Some([u, v]) = super::settles::vent_and_find(lock, name) else {
                continue;
            };
            let start = optima.is_some().then(|| lock.fork()).transpose()?;
            let mut session = lock.session(j, u, v, config.servo.tracker)?;
            let (settled, verdict) = super::settles::time_move(lock, &mut session)?;
            out.push(settled, verdict);
            if let (Some(optima), Some(start)) = (optima.as_deref_mut(), start) {
                let final_pa = lock.shared.setpoints.load().0.spam_pa;
                optima.push(OptimumRatio::search(
                    &start,
                    name,
                    [u, v],
                    final_pa,
                    j.jacobian,
                    settled,
                )?);
            }
        }
        Ok(out)
    };
    stages.next();
    let mut optima = Vec::new();
    let lockstep_from_rest = from_rest(&mut lock, Some(&mut optima))?;
    // Each law on the same targets, the observer's curves identified first (the planning law
    // plans with them).
    let mut laws = Vec::new();
    for law in [crate::servo::LawKind::Ibvs, crate::servo::LawKind::Plan] {
        let mut each = LockstepRobot::new(&config)?;
        each.config.servo.law = law;
        each.identify_observer()?;
        each.set(each.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
        each.wait_s(7.0);
        laws.push(LawFigures {
            law,
            from_vented: from_rest(&mut each, None)?,
        });
    }
    stages.next();

    // Live: the real threads; every other target starts from rest, the others straight after
    // the last one settled.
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
    let end = Instant::now() + softarm_hardware::rig::wait(args.seconds);
    let mut targets = 0;
    let (mut live_from_rest, mut live_between, mut at_click) = (Settles::default(), Settles::default(), Vec::new());
    while Instant::now() < end {
        let from_rest = targets % 2 == 0;
        if from_rest {
            robot.shared.setpoints.set(crate::control::Setpoints {
                backbone_pa: robot.model.nominal_backbone_pa(),
                spam_pa: vented,
            });
            std::thread::sleep(Duration::from_secs(3));
        }
        let objects = robot.simulated.as_ref().map(|s| s.object_list()).unwrap_or_default();
        let name = names[targets % names.len()];
        let Some(px) = objects.iter().find(|o| o.name == name).and_then(|o| o.pixel) else {
            targets += 1;
            continue;
        };
        let id = robot.servo.request_target(crate::vision::ImagePoint::inside(
            px[0],
            px[1],
            robot.camera.width,
            robot.camera.height,
        )?)?;
        targets += 1;
        let asked = Instant::now();
        if from_rest {
            at_click.push(robot.shared.state.load().map_or([f64::NAN; 3], |st| {
                let p = st.pressure_pa;
                softarm_hardware::rig::spams(&p)
            }));
        }
        let (verdict, settled) = live_settle(&robot.servo, id, asked);
        if from_rest {
            live_from_rest.push(settled, verdict)
        } else {
            live_between.push(settled, verdict)
        }
    }
    let live = robot.servo.latency();
    // The live console's own calibration at the same rest pose, for its identified delay.
    let (tx, rx) = tokio::sync::oneshot::channel();
    robot.servo.request(crate::servo::service::Request::Calibrate {
        around: crate::servo::service::Around::Rest,
        reply: tx,
        allowed: crate::servo::service::StillAllowed::always(),
    })?;
    let live_delay_s = match rx.blocking_recv() {
        Ok(Ok(c)) => c.body.map(|b| b.delay_s),
        Ok(Err(e)) => {
            eprintln!("bench servo: the live calibration failed: {e}");
            None
        }
        Err(_) => None,
    };
    let glass = robot.servo.glass_to_valve();
    let loop_stats = robot.shared.stats.load();
    let live_fps = robot.camera.fps();
    beating.store(false, std::sync::atomic::Ordering::Relaxed);
    let _ = heartbeat.join();
    robot.stop()?;

    // Where the live figure loses to lockstep: the same runs in lockstep with the camera at
    // the frame rate the live renderer reached (the simulated camera renders in software).
    let mut paced = config.clone();
    paced.sim.camera.fps = ((live_fps * 2.0).round() / 2.0).clamp(5.0, config.sim.camera.fps);
    let mut lock = LockstepRobot::new(&paced)?;
    lock.identify_observer_as_at_start()?;
    lock.set(lock.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    lock.wait_s(7.0);
    stages.next();
    let lockstep_at_live_fps_from_rest = from_rest(&mut lock, None)?;
    stages.finish();

    let ms = |h: &Histogram, q: f64| h.quantile(q) * 1e-3;
    let report = ServoReport {
        frames: live.count(),
        targets,
        latency_ms: Quantiles {
            p50: ms(&live, 0.5),
            p99: ms(&live, 0.99),
            max: live.max() * 1e-3,
        },
        glass_to_valve_ms: Quantiles {
            p50: ms(&glass, 0.5),
            p99: ms(&glass, 0.99),
            max: glass.max() * 1e-3,
        },
        baseline_compute_ms: BaselineMs {
            p50: ms(&baseline, 0.5),
            p99: ms(&baseline, 0.99),
        },
        p99_ratio_to_baseline: ms(&live, 0.99) / ms(&baseline, 0.99).max(1e-9),
        budget_ms: 10.0,
        p99_fraction_of_budget: ms(&live, 0.99) / 10.0,
        loop_lateness_us_p99: loop_stats.lateness_us.quantile(0.99),
        laws,
        optima,
        identified_delay: IdentifiedDelay {
            lockstep_s: lockstep_delay_s,
            live_s: live_delay_s,
            frame_period_s: 1.0 / config.sim.camera.fps,
            difference_frames: lockstep_delay_s
                .zip(live_delay_s)
                .map(|(a, b)| (b - a).abs() * config.sim.camera.fps),
        },
        settle_s: SettleTimes {
            live_camera_fps: live_fps,
            lockstep_camera_fps: config.sim.camera.fps,
            live_from_rest_pressures_at_click_pa: at_click,
            lockstep_at_live_fps_from_rest,
            live_from_rest,
            live_between,
            lockstep_from_rest,
        },
    };
    super::emit(&report, args.json)
}

/// One live move to target `id`, clicked at `asked`: the time to the servo's verdict, and to
/// the moment the error entered the band and stayed (watched [`HOLD_AFTER_VERDICT_S`] past the
/// verdict), from the click, s. The status's times are the loop's clock; the verdict's moment is
/// the wall clock's, and the band's comes from it by their difference.
fn live_settle(servo: &crate::servo::service::ServoHandle, id: u64, asked: Instant) -> (Option<f64>, Option<f64>) {
    let give_up = asked + Duration::from_secs(6);
    let settled =
        |s: &crate::servo::service::ServoStatus| s.target_id == id && s.state == crate::servo::ServoState::Settled;
    let verdict = loop {
        let s = servo.status();
        if settled(&s) {
            break Some((asked.elapsed().as_secs_f64(), s));
        }
        if Instant::now() >= give_up || (s.target_id == id && s.state == crate::servo::ServoState::Lost) {
            break None;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let Some((verdict_s, at_verdict)) = verdict else {
        return (None, None);
    };
    let Some(verdict_clock_s) = at_verdict.settled_s else {
        return (Some(verdict_s), None);
    };
    // The band's start as the loop's clock saw it, through the hold.
    let mut in_band = at_verdict.in_band_s;
    let hold_until = Instant::now() + softarm_hardware::rig::wait(HOLD_AFTER_VERDICT_S);
    while Instant::now() < hold_until {
        let s = servo.status();
        if s.target_id != id {
            break;
        }
        in_band = match (in_band, s.in_band_s) {
            (Some(a), Some(b)) if b <= a => Some(a),
            (_, b) => b,
        };
        std::thread::sleep(Duration::from_millis(5));
    }
    (Some(verdict_s), in_band.map(|t| verdict_s + (t - verdict_clock_s)))
}
