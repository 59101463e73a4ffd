//! `softarm bench loop`: the real 500 Hz control loop with the simulator's camera rendering,
//! JPEG encoding and recording running beside it, against a bare loop (one that only sleeps to
//! its deadlines, set up exactly as the control thread is) measured in the same run.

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

#[derive(Debug, Serialize)]
pub struct LoopReport {
    pub seconds: f64,
    pub bare: BareLoop,
    pub softarm: LoadedLoop,
    pub p99_lateness_ratio: f64,
}

impl Report for LoopReport {
    fn text(&self) -> String {
        let (b0, b1, l, c) = (self.bare.before, self.bare.after, self.softarm.lateness_us, self.softarm.compute_us);
        format!(
            "bare loop lateness p50/p99/max: {:.1}/{:.1}/{:.1} us then {:.1}/{:.1}/{:.1} us\nsoftarm loop lateness p50/p99/max: {:.1}/{:.1}/{:.1} us; compute p99 {:.1} us; {} overruns in {} cycles; {} frames rendered\np99 lateness ratio softarm/bare: {:.2}",
            b0.p50, b0.p99, b0.max, b1.p50, b1.p99, b1.max, l.p50, l.p99, l.max, c.p99, self.softarm.overruns, self.softarm.cycles, self.softarm.camera_frames, self.p99_lateness_ratio
        )
    }
}

#[derive(Debug, Args)]
pub struct LoopBenchArgs {
    /// Seconds of the loaded control loop; the bare reference loop runs as long, in two halves
    /// before and after it.
    #[arg(long, default_value_t = 10.0, value_parser = crate::cli::parse_finite)]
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
    use crate::control::{rt, ControlLoop, Setpoints, Shared};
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
    let (recorder, inputs) = crate::record::Recorder::start(&dir, None, shared.clone(), params.spam_offset_m, params.spam_angles_rad, crate::record::Retention { keep_bytes: u64::MAX, min_free_bytes: 0 }, crate::record::video::VideoSettings { codec: config.server.recording_video, kbps: config.server.recording_video_kbps })?;
    let control = ControlLoop::for_model(sim.clone(), clock.clone() as Arc<dyn Clock>, config.control.clone(), shared.clone(), &model)?;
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
                        inputs.frame(crate::record::EncodedFrame { time_s: frame.time_s, jpeg: bytes, image: Arc::new(frame.clone()) });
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
        shared.setpoints.set(Setpoints { backbone_pa: 10_000.0, spam_pa: p });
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
    let report = LoopReport {
        seconds: args.seconds,
        bare: BareLoop { lateness_us: bare.summary(), before: b.0, after: b.1 },
        softarm: LoadedLoop {
            lateness_us: loaded.lateness_us.summary(),
            compute_us: loaded.compute_us.summary(),
            overruns: loaded.overruns,
            cycles: loaded.cycles,
            camera_frames: frames,
            dropped_samples: shared.dropped_samples.load(Ordering::Relaxed),
        },
        p99_lateness_ratio: ratio,
    };
    super::emit(&report, args.json)
}

