//! `softarm bench soak --minutes M`: a recording console on the simulator under a long,
//! mixed load: websocket viewers the whole time, a pick and place (the example script), then
//! servo moves between the wall targets, and a fault injected, detected, cleared and reset
//! every few moves. It reports what long use does to the console: its memory (RSS growth per
//! minute, from a line fitted to samples after the first minute), the loop's overruns and
//! lateness, the recorder's drops, the viewers' frame rates, and `rerun rrd verify` on the file.

use super::console::{get_json, send_json, start_console_recording};
use super::Report;
use anyhow::{bail, Context as _};
use serde::Serialize;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct SoakBenchArgs {
    /// How long the load runs, minutes.
    #[arg(long, default_value_t = 30.0, value_parser = crate::args::parse_finite)]
    pub minutes: f64,
    /// Websocket viewers for the whole run.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=16))]
    pub viewers: u32,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
pub struct SoakReport {
    pub minutes: f64,
    pub viewers: u32,
    pub rss_start_mb: f64,
    pub rss_end_mb: f64,
    /// The slope of RSS over time after the first minute (over the whole run if shorter).
    pub rss_growth_mb_per_min: f64,
    pub loop_overruns: Value,
    pub loop_lateness_us: Value,
    pub loop_cycles: Value,
    pub recorder: Value,
    pub min_viewer_fps: f64,
    pub mean_viewer_fps: f64,
    pub pick_and_place_ok: bool,
    pub servo_moves: u32,
    pub servo_settled: u32,
    pub faults_injected: u32,
    pub faults_detected: u32,
    /// Each recording and whether `rerun rrd verify` passed.
    pub recordings: Vec<(String, bool)>,
}

impl Report for SoakReport {
    fn text(&self) -> String {
        format!(
            "soak: {:.1} min, {} viewers, a pick and place, {} servo moves ({} settled), {} faults ({} detected)\n  RSS {:.0} -> {:.0} MB: {:+.2} MB/min\n  loop: {} cycles, {} overruns, lateness {}\n  recorder: {}\n  viewers: slowest {:.1} fps, mean {:.1} fps\n  pick and place: {}\n  rrd verify: {}",
            self.minutes,
            self.viewers,
            self.servo_moves,
            self.servo_settled,
            self.faults_injected,
            self.faults_detected,
            self.rss_start_mb,
            self.rss_end_mb,
            self.rss_growth_mb_per_min,
            self.loop_cycles,
            self.loop_overruns,
            self.loop_lateness_us,
            self.recorder,
            self.min_viewer_fps,
            self.mean_viewer_fps,
            if self.pick_and_place_ok { "ok" } else { "FAILED" },
            self.recordings.iter().map(|(f, ok)| format!("{f}: {}", if *ok { "ok" } else { "FAILED" })).collect::<Vec<_>>().join(", "),
        )
    }
}

const TOKEN: &str = "bench-soak-01234";

fn rss_mb(pid: u32) -> anyhow::Result<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .context("no VmRSS")?;
    Ok(kb / 1024.0)
}

/// The least-squares slope of (minutes, MB).
fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    if points.len() < 2 {
        return 0.0;
    }
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// Faults the soak cycles through, each detected within a second.
const FAULTS: [&str; 3] = [
    r#"{"kind": "sensor_nan", "chamber": "spam2"}"#,
    r#"{"kind": "supply_fail"}"#,
    r#"{"kind": "valve_stuck", "chamber": "spam3", "valve": "inlet", "opening": 1.0}"#,
];

pub fn run(config_files: &[PathBuf], args: &SoakBenchArgs) -> anyhow::Result<()> {
    if !(0.25..=600.0).contains(&args.minutes) {
        bail!("--minutes must lie within 0.25..=600 (got {})", args.minutes);
    }
    crate::config::load(config_files)?;
    let dir = std::env::temp_dir().join(format!("softarm-soak-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let console = start_console_recording(config_files, TOKEN, Some(&dir))?;
    let addr = console.addr.clone();
    let pid = console.child.id();
    let started = Instant::now();
    let deadline = started + softarm_hardware::rig::wait(args.minutes * 60.0);
    super::campaign::wait_calibrated(&addr, TOKEN)?;

    // Viewers, on their own runtime thread, until the deadline.
    let url = format!("ws://{addr}/ws?token={TOKEN}");
    let viewers = args.viewers;
    let viewer_thread = std::thread::spawn(move || -> anyhow::Result<Vec<f64>> {
        use futures_util::StreamExt as _;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()?;
        runtime.block_on(async move {
            let mut tasks = Vec::new();
            for _ in 0..viewers {
                let url = url.clone();
                tasks.push(tokio::spawn(async move {
                    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await?;
                    let start = Instant::now();
                    let mut frames = 0u64;
                    while Instant::now() < deadline {
                        let Ok(Some(message)) = tokio::time::timeout(Duration::from_secs(5), ws.next()).await else {
                            break;
                        };
                        if matches!(message?, tokio_tungstenite::tungstenite::Message::Binary(_)) {
                            frames += 1;
                        }
                    }
                    anyhow::Ok(frames as f64 / start.elapsed().as_secs_f64())
                }));
            }
            let mut fps = Vec::new();
            for t in tasks {
                fps.push(t.await??);
            }
            anyhow::Ok(fps)
        })
    });

    let mut rss = vec![(0.0, rss_mb(pid)?)];
    let rss_start_mb = rss[0].1;
    let sample_rss = |rss: &mut Vec<(f64, f64)>| {
        if let Ok(mb) = rss_mb(pid) {
            rss.push((started.elapsed().as_secs_f64() / 60.0, mb));
        }
    };
    // A pick and place, as a user's script would run it.
    let pick_and_place_ok = super::console::pick_and_place_script(&addr, TOKEN)
        .stdout(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    sample_rss(&mut rss);
    // Then servo moves between features, with a fault after the first and every third move
    // after it; at least one move and one fault, however long the pick and place took.
    let (mut moves, mut settled, mut injected, mut detected) = (0u32, 0u32, 0u32, 0u32);
    let mut last_rss = Instant::now();
    let bar = crate::progress::timed(args.minutes * 60.0, "bench soak");
    let mut rounds = 0u32;
    while rounds == 0 || Instant::now() < deadline {
        rounds += 1;
        bar.set_position(started.elapsed().as_secs());
        bar.set_message(format!("{moves} moves, {settled} settled, {injected} faults"));
        super::campaign::recover(&addr, TOKEN)?;
        let features = get_json(&addr, "/api/features", TOKEN)?;
        let list = features.as_array().cloned().unwrap_or_default();
        if let Some(f) = list.get(moves as usize % list.len().max(1)) {
            let (status, answer) = send_json(
                &addr,
                "POST",
                "/api/target?wait_s=10",
                TOKEN,
                Some(&json!({"u": f["u"], "v": f["v"]})),
            )?;
            moves += 1;
            if status == 200 && answer["outcome"] == "settled" {
                settled += 1;
            }
        }
        if moves % 3 == 1 {
            let fault: Value = serde_json::from_str(FAULTS[(injected as usize) % FAULTS.len()])?;
            send_json(&addr, "POST", "/api/sim/faults", TOKEN, Some(&fault))?;
            injected += 1;
            let until = Instant::now() + Duration::from_secs(3);
            while Instant::now() < until {
                if get_json(&addr, "/api/state", TOKEN)?["mode"] == "fault" {
                    detected += 1;
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        if last_rss.elapsed() > Duration::from_secs(10) {
            sample_rss(&mut rss);
            last_rss = Instant::now();
        }
    }
    bar.finish_and_clear();
    super::campaign::recover(&addr, TOKEN)?;
    sample_rss(&mut rss);
    let diagnostics = get_json(&addr, "/api/diagnostics", TOKEN)?;
    let fps = viewer_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the viewer thread panicked"))??;
    drop(console);
    let after_first_minute: Vec<(f64, f64)> = rss.iter().copied().filter(|p| p.0 >= 1.0).collect();
    let growth = slope(if after_first_minute.len() >= 3 {
        &after_first_minute
    } else {
        &rss
    });
    let mut recordings = Vec::new();
    for entry in std::fs::read_dir(&dir)? {
        let path = entry?.path();
        if path.extension().is_some_and(|x| x == "rrd") {
            recordings.push((path.display().to_string(), super::evidence::rrd_verifies(&path)?));
        }
    }
    let report = SoakReport {
        minutes: started.elapsed().as_secs_f64() / 60.0,
        viewers: args.viewers,
        rss_start_mb,
        rss_end_mb: rss.last().map_or(rss_start_mb, |p| p.1),
        rss_growth_mb_per_min: growth,
        loop_overruns: diagnostics["loop"]["overruns"].clone(),
        loop_lateness_us: diagnostics["loop"]["lateness_us"].clone(),
        loop_cycles: diagnostics["loop"]["cycles"].clone(),
        recorder: diagnostics["recorder"].clone(),
        min_viewer_fps: fps.iter().copied().fold(f64::INFINITY, f64::min),
        mean_viewer_fps: fps.iter().sum::<f64>() / fps.len().max(1) as f64,
        pick_and_place_ok,
        servo_moves: moves,
        servo_settled: settled,
        faults_injected: injected,
        faults_detected: detected,
        recordings,
    };
    super::emit(&report, args.json)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
