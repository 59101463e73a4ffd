//! `softarm bench viewers`: the console (a child process) with N websocket viewers against the
//! same console with none, in one run: its CPU, the capture-to-sent latency per frame, and the
//! control loop's lateness. The per-run figures come from the console's own diagnostics.

use super::console::{get_json, start_console_recording};
use super::Report;
use serde::Serialize;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Serialize)]
pub struct IdleRun {
    pub cpu_cores: f64,
    /// The camera's rate (`state.camera.fps`), sampled once a second over the run.
    pub camera_fps: FpsRange,
    /// As `/api/diagnostics` reports them.
    pub loop_lateness_us: Value,
    pub overruns: Value,
}

#[derive(Debug, Serialize)]
pub struct LoadedRun {
    pub cpu_cores: f64,
    pub camera_fps: FpsRange,
    /// Whether the console recorded (`--record`).
    pub recording: bool,
    pub min_viewer_fps: f64,
    pub video_latency_ms: Value,
    pub frames_sent: Value,
    pub loop_lateness_us: Value,
    pub overruns: Value,
}

/// The least and the median of a run's once-a-second samples of the camera's rate, fps.
#[derive(Debug, Serialize, Clone, Copy)]
pub struct FpsRange {
    pub min: f64,
    pub median: f64,
}

impl FpsRange {
    fn of(mut samples: Vec<f64>) -> Self {
        samples.retain(|f| f.is_finite());
        samples.sort_by(f64::total_cmp);
        Self {
            min: samples.first().copied().unwrap_or(f64::NAN),
            median: samples.get(samples.len() / 2).copied().unwrap_or(f64::NAN),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct ViewersReport {
    pub viewers: u32,
    pub seconds: f64,
    pub idle: IdleRun,
    pub loaded: LoadedRun,
    pub cpu_ratio: f64,
    pub lateness_p99_ratio: f64,
}

impl Report for ViewersReport {
    fn text(&self) -> String {
        let num = |v: &Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
        format!(
            "{} viewers for {} s against none{}:\n  camera {:.1} fps at least, median {:.1} (idle: {:.1}, {:.1})\n  server CPU {:.2} cores (idle {:.2}; {:.2}x)\n  capture-to-sent latency per frame p50 {:.2} ms, p99 {:.2} ms; slowest viewer {:.1} fps\n  loop lateness p99 {:.1} us (idle {:.1} us; {:.2}x)",
            self.viewers,
            self.seconds,
            if self.loaded.recording { ", recording" } else { "" },
            self.loaded.camera_fps.min,
            self.loaded.camera_fps.median,
            self.idle.camera_fps.min,
            self.idle.camera_fps.median,
            self.loaded.cpu_cores,
            self.idle.cpu_cores,
            self.cpu_ratio,
            num(&self.loaded.video_latency_ms, "p50"),
            num(&self.loaded.video_latency_ms, "p99"),
            self.loaded.min_viewer_fps,
            num(&self.loaded.loop_lateness_us, "p99"),
            num(&self.idle.loop_lateness_us, "p99"),
            self.lateness_p99_ratio,
        )
    }
}

#[derive(Debug, clap::Args)]
pub struct ViewersBenchArgs {
    /// Websocket viewers in the loaded run.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub viewers: u32,
    /// Seconds each run is measured for (after a few seconds of warm-up).
    #[arg(long, default_value_t = 15.0, value_parser = crate::args::parse_finite)]
    pub seconds: f64,
    /// The loaded run records to rerun (into a scratch directory, removed after), as a
    /// console does by default.
    #[arg(long)]
    pub record: bool,
    #[arg(long)]
    pub json: bool,
}

/// CPU seconds (user + system) the process has used, from /proc.
fn cpu_seconds(pid: u32) -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    // Fields after the command name (which may hold spaces) start at field 3.
    let rest = stat
        .rsplit_once(')')
        .map(|(_, r)| r)
        .ok_or_else(|| anyhow::anyhow!("odd /proc stat"))?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11).and_then(|u| u.parse().ok()).unwrap_or(0.0)
        + fields.get(12).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let hz = crate::control::rt::clock_ticks_per_second();
    Ok(ticks / hz)
}

fn diagnostics(addr: &str, token: &str) -> anyhow::Result<Value> {
    get_json(addr, "/api/diagnostics", token)
}

/// One measured run with `viewers` websocket viewers: the console's CPU, its diagnostics, and
/// the slowest viewer's frame rate.
fn viewer_run(
    config_files: &[PathBuf],
    viewers: u32,
    seconds: f64,
    record: Option<&std::path::Path>,
) -> anyhow::Result<Value> {
    use futures_util::StreamExt as _;
    let token = "bench-viewers-01";
    let console = start_console_recording(config_files, token, record)?;
    let warmup = Duration::from_secs(3);
    let measure = softarm_hardware::rig::wait(seconds);
    // The camera's rate as the state says it, once a second over the measured span.
    let sampler = {
        let addr = console.addr.clone();
        std::thread::spawn(move || {
            std::thread::sleep(warmup);
            let t0 = Instant::now();
            let mut fps = Vec::new();
            while t0.elapsed() < measure {
                std::thread::sleep(Duration::from_secs(1));
                if let Ok(state) = get_json(&addr, "/api/state", token) {
                    fps.extend(state["camera"]["fps"].as_f64());
                }
            }
            FpsRange::of(fps)
        })
    };
    let camera_fps = |sampler: std::thread::JoinHandle<FpsRange>| {
        sampler
            .join()
            .map_err(|_| anyhow::anyhow!("the camera's sampler panicked"))
    };
    if viewers == 0 {
        // The idle console, over the same span.
        std::thread::sleep(warmup);
        let cpu0 = cpu_seconds(console.child.id())?;
        let t0 = Instant::now();
        std::thread::sleep(measure);
        let cpu = (cpu_seconds(console.child.id())? - cpu0) / t0.elapsed().as_secs_f64();
        let diag = diagnostics(&console.addr, token)?;
        let fps = camera_fps(sampler)?;
        return Ok(json!({"viewers": 0, "cpu_cores": cpu, "camera_fps": fps, "diagnostics": diag}));
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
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
                    let Ok(Some(message)) = tokio::time::timeout(Duration::from_secs(2), ws.next()).await else {
                        break;
                    };
                    if matches!(message?, tokio_tungstenite::tungstenite::Message::Binary(_))
                        && start.elapsed() >= warmup
                    {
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
    let fps = camera_fps(sampler)?;
    Ok(json!({"viewers": viewers, "cpu_cores": cpu, "min_viewer_fps": min_fps, "camera_fps": fps, "diagnostics": diag}))
}

/// `softarm bench viewers`: the console with N websocket viewers against the same console with
/// none, in one run: server CPU, per-frame capture-to-sent latency, and the control loop's lateness.
pub fn viewers(config_files: &[PathBuf], args: &ViewersBenchArgs) -> anyhow::Result<()> {
    if !(2.0..=600.0).contains(&args.seconds) {
        anyhow::bail!("--seconds must lie within 2..=600 (got {})", args.seconds);
    }
    crate::config::load(config_files)?;
    let idle = viewer_run(config_files, 0, args.seconds, None)?;
    let scratch = std::env::temp_dir().join(format!("softarm-bench-viewers-{}", std::process::id()));
    let loaded = viewer_run(
        config_files,
        args.viewers,
        args.seconds,
        args.record.then_some(scratch.as_path()),
    );
    let _ = std::fs::remove_dir_all(&scratch);
    let loaded = loaded?;
    let fps = |v: &Value| FpsRange {
        min: v["camera_fps"]["min"].as_f64().unwrap_or(f64::NAN),
        median: v["camera_fps"]["median"].as_f64().unwrap_or(f64::NAN),
    };
    let late = |v: &Value, q: &str| v["diagnostics"]["loop"]["lateness_us"][q].as_f64().unwrap_or(f64::NAN);
    let cores = |v: &Value| v["cpu_cores"].as_f64().unwrap_or(f64::NAN);
    let report = ViewersReport {
        viewers: args.viewers,
        seconds: args.seconds,
        idle: IdleRun {
            cpu_cores: cores(&idle),
            camera_fps: fps(&idle),
            loop_lateness_us: idle["diagnostics"]["loop"]["lateness_us"].clone(),
            overruns: idle["diagnostics"]["loop"]["overruns"].clone(),
        },
        loaded: LoadedRun {
            cpu_cores: cores(&loaded),
            camera_fps: fps(&loaded),
            recording: args.record,
            min_viewer_fps: loaded["min_viewer_fps"].as_f64().unwrap_or(f64::NAN),
            video_latency_ms: loaded["diagnostics"]["video"]["latency_ms"].clone(),
            frames_sent: loaded["diagnostics"]["video"]["frames_sent"].clone(),
            loop_lateness_us: loaded["diagnostics"]["loop"]["lateness_us"].clone(),
            overruns: loaded["diagnostics"]["loop"]["overruns"].clone(),
        },
        cpu_ratio: cores(&loaded) / cores(&idle),
        lateness_p99_ratio: late(&loaded, "p99") / late(&idle, "p99"),
    };
    super::emit(&report, args.json)
}
