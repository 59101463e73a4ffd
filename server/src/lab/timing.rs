//! `softarm bench loop`: the real 500 Hz control loop with the simulator's camera rendering,
//! JPEG encoding and recording running beside it, against a bare loop (one that only sleeps to
//! its deadlines, set up exactly as the control thread is) measured in the same run; and what the
//! pneumatic observer costs a cycle, against the regulator it watches.

use super::Report;
use crate::control::stats::Summary;
use clap::Args;
use serde::Serialize;
use softarm_hardware::rig::Clock;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Serialize)]
pub struct BareLoop {
    pub lateness_us: Summary,
    /// The two halves: before and after the loaded run.
    pub before: Summary,
    pub after: Summary,
}

#[derive(Debug, Serialize)]
pub struct LoadedLoop {
    pub lateness_us: Summary,
    pub compute_us: Summary,
    pub overruns: u64,
    pub cycles: u64,
    pub camera_frames: u64,
    pub dropped_samples: u64,
}

/// What flushing the recording to disk on a cadence costs: the same loaded run without it.
#[derive(Debug, Serialize)]
pub struct FlushCost {
    /// The recorder's `flush_blocking` every `FLUSH_PERIOD`: its duration, us.
    pub flush_us: Summary,
    pub flushes: u64,
    /// The recorder thread's share of the run spent flushing.
    pub flush_share: f64,
    /// The loaded loop without the cadence (the batcher writes as it likes; nothing waits).
    pub unflushed: LoadedLoop,
    /// Loop lateness p99, flushing over not flushing.
    pub p99_lateness_ratio: f64,
    /// Recording bytes per minute, each way.
    pub mb_per_min: f64,
    pub unflushed_mb_per_min: f64,
}

/// What the pneumatic observer costs the loop: one chamber's cycle (its regulator, and the
/// observer's command and reading) against its regulator alone, on the same two minutes of
/// steps, each the fastest of three runs.
#[derive(Debug, Serialize)]
pub struct ObserverCost {
    pub regulator_ns: f64,
    pub with_observer_ns: f64,
    /// The observer's own time per chamber and reading, ns, and over the regulator's.
    pub observer_ns: f64,
    pub observer_over_regulator: f64,
    /// The four chambers' observers, as a share of the loop's period.
    pub share_of_period: f64,
}

#[derive(Debug, Serialize)]
pub struct LoopReport {
    pub seconds: f64,
    pub bare: BareLoop,
    pub softarm: LoadedLoop,
    pub p99_lateness_ratio: f64,
    pub flush: FlushCost,
    pub observer: ObserverCost,
}

impl Report for LoopReport {
    fn text(&self) -> String {
        let (b0, b1, l, c) = (
            self.bare.before,
            self.bare.after,
            self.softarm.lateness_us,
            self.softarm.compute_us,
        );
        let (f, o) = (&self.flush, &self.observer);
        format!(
            "bare loop lateness p50/p99/max: {:.1}/{:.1}/{:.1} us then {:.1}/{:.1}/{:.1} us\nsoftarm loop lateness p50/p99/max: {:.1}/{:.1}/{:.1} us; compute p99 {:.1} us; {} overruns in {} cycles; {} frames rendered\np99 lateness ratio softarm/bare: {:.2}\nthe recorder's flush every 0.5 s: p50/p99/max {:.2}/{:.2}/{:.2} ms over {} flushes, {:.2}% of its time; the loop's lateness p99 {:.1} us against {:.1} us without the flushes (ratio {:.2}); {:.1} MB/min against {:.1}\nthe pneumatic observer: {:.0} ns a chamber and reading, against its regulator's {:.0} ns (ratio {:.2}); the four chambers' {:.3}% of the loop's period",
            b0.p50, b0.p99, b0.max, b1.p50, b1.p99, b1.max, l.p50, l.p99, l.max, c.p99, self.softarm.overruns, self.softarm.cycles, self.softarm.camera_frames, self.p99_lateness_ratio,
            f.flush_us.p50 / 1e3, f.flush_us.p99 / 1e3, f.flush_us.max / 1e3, f.flushes, 100.0 * f.flush_share, l.p99, f.unflushed.lateness_us.p99, f.p99_lateness_ratio, f.mb_per_min, f.unflushed_mb_per_min, o.observer_ns, o.regulator_ns, o.observer_over_regulator, 100.0 * o.share_of_period
        )
    }
}

#[derive(Debug, Args)]
pub struct LoopBenchArgs {
    /// Seconds of the loaded control loop; the bare reference loop runs as long, in two halves
    /// before and after it.
    #[arg(long, default_value_t = 10.0, value_parser = crate::args::parse_finite)]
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

/// One loaded run: the real control loop against the simulator, the camera rendering, JPEG
/// encoding and the recorder (flushing to disk every `FLUSH_PERIOD` when `sync`).
struct Loaded {
    run: LoadedLoop,
    lateness: crate::control::stats::Histogram,
    flush: crate::record::FlushStats,
    bytes: u64,
}

fn loaded_run(
    config: &crate::config::Config,
    model: &softarm_hardware::model::RobotModel,
    seconds: f64,
    sync: bool,
) -> anyhow::Result<Loaded> {
    use crate::control::{rt, ControlLoop, LoopHandle, Setpoints};
    use softarm_hardware::rig::Camera;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let clock = Arc::new(rt::MonotonicClock::new());
    let sim = softarm_hardware::sim::SimHandle::new(model, &config.sim, clock.clone());
    let shared = LoopHandle::new(config.control.sample_queue);
    let dir = std::env::temp_dir().join(format!("softarm-bench-{}-{sync}", std::process::id()));
    let params = model.params_at(model.nominal_backbone_pa())?;
    let options = crate::record::RecordOptions {
        retention: crate::record::Retention {
            keep_bytes: u64::MAX,
            min_free_bytes: 0,
        },
        video: crate::record::video::VideoSettings {
            codec: config.server.recording_video,
            kbps: config.server.recording_video_kbps,
        },
        sync,
    };
    let (recorder, inputs) = crate::record::Recorder::start(
        &dir,
        None,
        shared.clone(),
        params.spam_offset_m,
        params.spam_angles_rad,
        options,
    )?;
    let control = ControlLoop::for_model(
        sim.clone(),
        clock.clone() as Arc<dyn Clock>,
        config.control.clone(),
        shared.clone(),
        model,
    )?;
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
                        inputs.frame(crate::record::EncodedFrame {
                            time_s: frame.time_s,
                            jpeg: bytes,
                            image: Arc::new(frame.clone()),
                        });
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
    while start.elapsed().as_secs_f64() < seconds {
        let p = [[8_000.0, 0.0, 0.0], [0.0, 8_000.0, 2_000.0], [3_000.0, 0.0, 9_000.0]][(k % 3) as usize];
        shared.setpoints.set(Setpoints {
            backbone_pa: 10_000.0,
            spam_pa: p,
        });
        for _ in 0..10 {
            shared.beat();
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        k += 1;
    }
    shared.request_stop();
    let _ = loop_thread.join();
    stop.store(true, Ordering::Release);
    let frames = camera.join().unwrap_or(0);
    let flush = inputs.flush_times();
    let path = recorder.path.clone();
    recorder.finish()?;
    let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    let _ = std::fs::remove_dir_all(&dir);
    let loaded = shared.stats.load();
    let run = LoadedLoop {
        lateness_us: loaded.lateness_us.summary(),
        compute_us: loaded.compute_us.summary(),
        overruns: loaded.overruns,
        cycles: loaded.cycles,
        camera_frames: frames,
        dropped_samples: shared.dropped_samples(),
    };
    Ok(Loaded {
        run,
        lateness: loaded.lateness_us,
        flush,
        bytes,
    })
}

/// The observer's cost: a regulator steps a chamber between 3 and 20 kPa (its fill slowing
/// toward a 50 kPa supply, its vent growing with pressure), with and without the observer
/// following it, so that the observer learns its curves and judges its windows as in use.
fn observer_cost(cfg: &crate::control::ControlConfig) -> ObserverCost {
    use crate::control::{observer::ChamberObserver, pid::PressurePid};
    use std::hint::black_box;
    const CYCLES: usize = 500 * 120;
    let dt = cfg.period_s();
    let run = |observe: bool| {
        let (mut pid, mut observer, mut p) = (PressurePid::default(), ChamberObserver::new(28000.0), 0.0f64);
        let start = Instant::now();
        for k in 0..CYCLES {
            let target = [3000.0, 12000.0, 6000.0, 20000.0][(k / 1000) % 4];
            let c = pid.update(cfg, target, p, k as f64 * dt, dt);
            p += dt * (c.inlet * 60000.0 * (1.0 - p / 50000.0).max(0.0).sqrt() - c.exhaust * 190.0 * p.max(0.0).sqrt());
            if observe {
                observer.command(c, dt);
                black_box(observer.observe(cfg, black_box(p), true, 0.0));
            }
        }
        black_box(p);
        start.elapsed().as_secs_f64() * 1e9 / CYCLES as f64
    };
    let fastest = |observe: bool| (0..3).map(|_| run(observe)).fold(f64::INFINITY, f64::min);
    let (regulator_ns, with_observer_ns) = (fastest(false), fastest(true));
    let observer_ns = (with_observer_ns - regulator_ns).max(0.0);
    ObserverCost {
        regulator_ns,
        with_observer_ns,
        observer_ns,
        observer_over_regulator: observer_ns / regulator_ns,
        share_of_period: 4.0 * observer_ns * 1e-9 / dt,
    }
}

/// `softarm bench loop`: the real control loop against the simulator with camera rendering,
/// JPEG and H.264 encoding and recording running, against a bare loop measured in the same run;
/// and the same loaded run without the recorder's flush to disk, for what that costs.
pub fn loop_bench(config_files: &[PathBuf], args: &LoopBenchArgs) -> anyhow::Result<()> {
    if !(args.seconds >= 1.0 && args.seconds <= 3600.0) {
        anyhow::bail!("--seconds must lie in [1, 3600] (got {})", args.seconds);
    }
    let config = crate::config::load(config_files)?;
    let model = softarm_hardware::model::RobotModel::new(&config.robot)?;
    let first = bare_loop(&config.control, args.seconds / 2.0);
    let flushed = loaded_run(&config, &model, args.seconds, true)?;
    let unflushed = loaded_run(&config, &model, args.seconds, false)?;
    let second = bare_loop(&config.control, args.seconds / 2.0);
    let b = (first.summary(), second.summary());
    let mut bare = first;
    bare.merge(&second);
    let p99 = |h: &crate::control::stats::Histogram| h.quantile(0.99).max(1.0);
    let per_min = |bytes: u64| bytes as f64 / 1e6 / args.seconds * 60.0;
    let report = LoopReport {
        seconds: args.seconds,
        bare: BareLoop {
            lateness_us: bare.summary(),
            before: b.0,
            after: b.1,
        },
        p99_lateness_ratio: p99(&flushed.lateness) / p99(&bare),
        flush: FlushCost {
            flush_us: flushed.flush.durations_us.summary(),
            flushes: flushed.flush.durations_us.count(),
            flush_share: flushed.flush.total_us / 1e6 / args.seconds,
            p99_lateness_ratio: p99(&flushed.lateness) / p99(&unflushed.lateness),
            mb_per_min: per_min(flushed.bytes),
            unflushed_mb_per_min: per_min(unflushed.bytes),
            unflushed: unflushed.run,
        },
        softarm: flushed.run,
        observer: observer_cost(&config.control),
    };
    super::emit(&report, args.json)
}
