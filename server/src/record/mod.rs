//! The rerun recorder: its own thread, fed by the control loop's bounded sample queue and the
//! console's events, and a second one for the camera's frames (encoding video takes time the
//! samples' cadence cannot give), writing one `.rrd` per run.
//!
//! Entity paths (the contract's, README "The control core"): `pressure/{measured,setpoint}/{backbone,spam1,spam2,spam3}`,
//! `valve/{chamber}/{inlet,exhaust}`, `robot/backbone`, `robot/tip`, `camera/video` (H.264,
//! see [`video`]), `camera/image` (JPEG stills), `camera/track`, `servo/error_px`, `tracker/tip`, `events`,
//! all on the `time` timeline (the control clock, s).

pub mod blueprint;
pub mod read;
pub mod video;

use crate::control::{fault_list, ControlState, LoopHandle};
use anyhow::Context;
use rerun::log::TimeColumn;
use softarm_hardware::model::kinematics::robot_from_tip;
use softarm_hardware::model::tip_from_arc;
use softarm_hardware::rig::Chamber;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;

/// A camera frame for the recording: the JPEG the viewers got, and the image it was made from
/// (for the H.264 stream; shared, not copied).
#[derive(Debug, Clone)]
pub struct EncodedFrame {
    pub time_s: f64,
    pub jpeg: Vec<u8>,
    pub image: Arc<softarm_hardware::rig::Frame>,
}

/// A line for the `events` log.
#[derive(Debug, Clone)]
pub struct Event {
    pub time_s: f64,
    pub level: &'static str,
    pub message: String,
}

/// One servo frame: the error from the image centre and the track box (left, top, w, h), px.
#[derive(Debug, Clone, Copy)]
pub struct ServoSample {
    pub time_s: f64,
    pub error_px: Option<[f64; 2]>,
    pub box_px: Option<[f64; 4]>,
}

/// A tip position from a tracker (robot frame, m), at a time on the control clock.
#[derive(Debug, Clone, Copy)]
pub struct TrackerSample {
    pub time_s: f64,
    pub position_m: [f64; 3],
}

/// The frames held while the encoder is behind: a second at 30 fps (one starved for a moment
/// catches up; one slower than the camera for longer drops frames, counted in `dropped`).
const FRAME_QUEUE: usize = 30;

/// The senders the rest of the console uses. Full channels drop and count, never block.
#[derive(Debug, Clone)]
pub struct RecorderInputs {
    frames: SyncSender<EncodedFrame>,
    events: SyncSender<Event>,
    servo: SyncSender<ServoSample>,
    tracker: SyncSender<TrackerSample>,
    pub dropped: Arc<std::sync::atomic::AtomicU64>,
    /// Loop samples written so far.
    pub samples: Arc<std::sync::atomic::AtomicU64>,
    /// The file being written.
    pub path: Arc<Path>,
    /// Why the recording stopped before the run did (a full disk), and when (the control
    /// clock, s), once it has.
    pub stopped: Arc<std::sync::Mutex<Option<(String, f64)>>>,
    /// The flushes to disk so far.
    flushes: Arc<std::sync::Mutex<FlushStats>>,
}

/// The recorder's flushes to disk (one every [`FLUSH_PERIOD`]): how long each took, and all.
#[derive(Debug, Clone, Copy, Default)]
pub struct FlushStats {
    pub durations_us: crate::control::stats::Histogram,
    pub total_us: f64,
}

/// What the recorder writes and how: the disk it may use, the video, and whether it flushes
/// to disk every [`FLUSH_PERIOD`] (so that a kill loses at most that much; `bench loop` runs
/// without, to measure what the flushes cost).
#[derive(Debug, Clone, Copy)]
pub struct RecordOptions {
    pub retention: Retention,
    pub video: video::VideoSettings,
    pub sync: bool,
}

impl RecorderInputs {
    /// Why the recording stopped early, if it did.
    pub fn stopped(&self) -> Option<(String, f64)> {
        self.stopped
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// The flushes to disk so far.
    pub fn flush_times(&self) -> FlushStats {
        *self.flushes.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub fn frame(&self, frame: EncodedFrame) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self.frames.try_send(frame) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn servo(&self, sample: ServoSample) {
        if self.servo.try_send(sample).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn tracker(&self, sample: TrackerSample) {
        if self.tracker.try_send(sample).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn event(&self, time_s: f64, level: &'static str, message: impl Into<String>) {
        if self
            .events
            .try_send(Event {
                time_s,
                level,
                message: message.into(),
            })
            .is_err()
        {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The recording threads' handle (the camera's, then the rest's): stop it to flush and close
/// the file.
#[derive(Debug)]
pub struct Recorder {
    threads: [Option<std::thread::JoinHandle<anyhow::Result<()>>>; 2],
    stops: [Arc<std::sync::atomic::AtomicBool>; 2],
    pub path: PathBuf,
}

const CHAMBERS: [Chamber; 4] = Chamber::ALL;

/// Points along the backbone arc and the three sPAM lines, robot frame.
pub fn shape(state: &ControlState, offset_m: f64, angles: [f64; 3]) -> Vec<Vec<[f32; 3]>> {
    const N: usize = 24;
    let mut strips: Vec<Vec<[f32; 3]>> = (0..4).map(|_| Vec::with_capacity(N + 1)).collect();
    for k in 0..=N {
        let s = k as f64 / N as f64;
        let bend = [state.bend[0] * s, state.bend[1] * s];
        let p = tip_from_arc(bend, state.length_m * s);
        strips[0].push([p[0] as f32, p[1] as f32, p[2] as f32]);
        let r = robot_from_tip(bend);
        for (i, a) in angles.iter().enumerate() {
            let local = nalgebra::Vector3::new(offset_m * a.cos(), offset_m * a.sin(), 0.0);
            let q = nalgebra::Vector3::from(p) + r * local;
            strips[i + 1].push([q[0] as f32, q[1] as f32, q[2] as f32]);
        }
    }
    strips
}

impl Recorder {
    /// Starts recording into a new file under `dir`, and also to a viewer when asked:
    /// `viewer` is "spawn" (start one from PATH) or a gRPC URL such as
    /// `rerun+http://127.0.0.1:9876/proxy` ("connect" means that default).
    pub fn start(
        dir: &Path,
        viewer: Option<&str>,
        shared: Arc<LoopHandle>,
        spam_offset_m: f64,
        spam_angles: [f64; 3],
        options: RecordOptions,
    ) -> anyhow::Result<(Self, RecorderInputs)> {
        let RecordOptions { retention, video, sync } = options;
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the recording directory {}", dir.display()))?;
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_millis())
            .unwrap_or(0);
        let path = dir.join(format!("softarm-{stamp}.rrd"));
        for (old, bytes) in prune(dir, retention.keep_bytes, &path) {
            tracing::info!(
                "removed the old recording {} ({:.1} MB): server.recordings_keep_gb",
                old.display(),
                bytes as f64 / 1e6
            );
        }
        // The file's footer (which `rerun rrd verify` wants) is a manifest of every chunk, kept in
        // memory for the whole run: about 1 kB a chunk. So chunks are few and large: the loop's
        // samples go out every FLUSH_PERIOD, and the batcher merges the rest as often.
        let batching = rerun::log::ChunkBatcherConfig {
            flush_tick: FLUSH_PERIOD,
            ..rerun::log::ChunkBatcherConfig::DEFAULT
        };
        // Each stream carries the layout, so that the file opens laid out.
        let builder = || rerun::RecordingStreamBuilder::new("softarm").with_blueprint(blueprint::layout(video.codec));
        let file = builder()
            .batcher_config(batching)
            .save(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let mut rec = Sinks(vec![file]);
        match viewer {
            None => {}
            Some("spawn") => rec.0.push(
                builder()
                    .spawn()
                    .context("cannot spawn a rerun viewer (is `rerun` on PATH? it is in .venv/bin)")?,
            ),
            Some(url) => {
                let url = if url == "connect" {
                    rerun::DEFAULT_CONNECT_URL.to_string()
                } else {
                    url.to_string()
                };
                rec.0.push(
                    builder()
                        .connect_grpc_opts(url.clone())
                        .with_context(|| format!("cannot connect to a rerun viewer at {url}"))?,
                );
            }
        }
        let (frames_tx, frames_rx) = std::sync::mpsc::sync_channel(FRAME_QUEUE);
        let (events_tx, events_rx) = std::sync::mpsc::sync_channel(1024);
        let (servo_tx, servo_rx) = std::sync::mpsc::sync_channel(256);
        let (tracker_tx, tracker_rx) = std::sync::mpsc::sync_channel(256);
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stop_thread = stop.clone();
        let samples: Arc<std::sync::atomic::AtomicU64> = Arc::default();
        let stopped: Arc<std::sync::Mutex<Option<(String, f64)>>> = Arc::default();
        let flushes: Arc<std::sync::Mutex<FlushStats>> = Arc::default();
        let inputs_thread = Inputs {
            events: events_rx,
            servo: servo_rx,
            tracker: tracker_rx,
            samples: samples.clone(),
            stopped: stopped.clone(),
            dir: dir.to_path_buf(),
            path: path.clone(),
            retention,
            sync,
            flushes: flushes.clone(),
        };
        // The camera has a thread of its own: however long encoding takes, the loop's samples
        // and the flushes keep their cadence (a slow encoder drops frames, counted).
        let stop_video = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let video_thread = {
            let (rec, shared, stop) = (rec.clone(), shared.clone(), stop_video.clone());
            std::thread::Builder::new()
                .name("recorder-video".into())
                .spawn(move || video::run(&rec, &shared, &frames_rx, &stop, video::VideoLog::new(video)))
                .context("cannot start the recorder's video thread")?
        };
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || record_loop(rec, &shared, inputs_thread, &stop_thread, spam_offset_m, spam_angles))
            .context("cannot start the recorder thread")?;
        let inputs = RecorderInputs {
            frames: frames_tx,
            events: events_tx,
            servo: servo_tx,
            tracker: tracker_tx,
            dropped: Arc::default(),
            samples,
            path: path.clone().into(),
            stopped,
            flushes,
        };
        Ok((
            Self {
                threads: [Some(video_thread), Some(thread)],
                stops: [stop_video, stop],
                path,
            },
            inputs,
        ))
    }

    /// Stops the video thread and then the recorder (which drains what is queued, flushes and
    /// closes the file, with the last frames in it).
    fn stop_threads(&mut self) -> anyhow::Result<()> {
        let mut result = Ok(());
        for (thread, stop) in self.threads.iter_mut().zip(&self.stops) {
            stop.store(true, Ordering::Release);
            let ended = match thread.take().map(std::thread::JoinHandle::join) {
                Some(Ok(r)) => r,
                Some(Err(_)) => Err(anyhow::anyhow!("a recorder thread panicked")),
                None => Ok(()),
            };
            result = result.and(ended);
        }
        result
    }

    /// Drains what is queued, flushes and closes the file.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.stop_threads()
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.stop_threads();
    }
}

/// The file and, optionally, a live viewer: every call goes to each.
#[derive(Debug, Clone)]
pub struct Sinks(pub Vec<rerun::RecordingStream>);

impl Sinks {
    pub fn set_time(&self, t: f64) {
        for r in &self.0 {
            r.set_duration_secs("time", t);
        }
    }

    pub fn log(&self, path: &str, archetype: &impl rerun::AsComponents) -> rerun::RecordingStreamResult<()> {
        for r in &self.0 {
            r.log(path, archetype)?;
        }
        Ok(())
    }

    /// Logs what holds for the whole recording (a stream's codec).
    pub fn log_static(&self, path: &str, archetype: &impl rerun::AsComponents) -> rerun::RecordingStreamResult<()> {
        for r in &self.0 {
            r.log_static(path, archetype)?;
        }
        Ok(())
    }

    fn send_columns(&self, path: &str, times: &[f64], values: &[f64]) -> anyhow::Result<()> {
        for r in &self.0 {
            r.send_columns(
                path,
                [TimeColumn::new_duration_secs("time", times.iter().copied())],
                rerun::Scalars::new(values.iter().copied()).columns_of_unit_batches()?,
            )?;
        }
        Ok(())
    }

    pub fn flush(&self) -> anyhow::Result<()> {
        for r in &self.0 {
            r.flush_blocking()
                .map_err(|e| anyhow::anyhow!("flushing the recording: {e}"))?;
        }
        Ok(())
    }
}

/// The recorder thread's receiving ends.
struct Inputs {
    events: Receiver<Event>,
    servo: Receiver<ServoSample>,
    tracker: Receiver<TrackerSample>,
    samples: Arc<std::sync::atomic::AtomicU64>,
    stopped: Arc<std::sync::Mutex<Option<(String, f64)>>>,
    dir: PathBuf,
    path: PathBuf,
    retention: Retention,
    sync: bool,
    flushes: Arc<std::sync::Mutex<FlushStats>>,
}

/// How much recording the disk keeps: `server.recordings_keep_gb` and
/// `server.recordings_min_free_mb`.
#[derive(Debug, Clone, Copy)]
pub struct Retention {
    /// The recordings directory's `.rrd` files, at most; the oldest go first (never the one
    /// being written).
    pub keep_bytes: u64,
    /// Below this much free space the recording stops (the loop runs on).
    pub min_free_bytes: u64,
}

/// How often the recorder checks the free space and prunes old recordings.
const DISK_CHECK: Duration = Duration::from_secs(1);
const PRUNE_EVERY: Duration = Duration::from_secs(60);

/// Removes the oldest `.rrd` files of `dir` (by modification time) until they total at most
/// `keep_bytes`, never `current`. Returns what it removed, with the sizes.
pub fn prune(dir: &Path, keep_bytes: u64, current: &Path) -> Vec<(PathBuf, u64)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut files: Vec<(std::time::SystemTime, PathBuf, u64)> = entries
        .filter_map(Result::ok)
        .filter(|e| e.path().extension().is_some_and(|x| x == "rrd"))
        .filter_map(|e| {
            let m = e.metadata().ok()?;
            Some((m.modified().ok()?, e.path(), m.len()))
        })
        .collect();
    files.sort();
    let mut total: u64 = files.iter().map(|f| f.2).sum::<u64>()
        + std::fs::metadata(current).map_or(0, |m| m.len()) * u64::from(!files.iter().any(|f| f.1 == current));
    let mut removed = Vec::new();
    for (_, path, bytes) in files {
        if total <= keep_bytes {
            break;
        }
        if path == current {
            continue;
        }
        if std::fs::remove_file(&path).is_ok() {
            total = total.saturating_sub(bytes);
            removed.push((path, bytes));
        }
    }
    removed
}

/// How often the file is flushed to disk: a kill -9 loses at most this much (plus the loop's
/// 50 ms drain).
pub const FLUSH_PERIOD: Duration = Duration::from_millis(500);

fn record_loop(
    rec: Sinks,
    shared: &LoopHandle,
    inputs: Inputs,
    stop: &std::sync::atomic::AtomicBool,
    offset: f64,
    angles: [f64; 3],
) -> anyhow::Result<()> {
    let mut last_shape = f64::NEG_INFINITY;
    let mut known_faults: Vec<&'static str> = Vec::new();
    let mut times = Vec::new();
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); 16];
    let mut last_flush = std::time::Instant::now();
    let (mut last_disk_check, mut last_prune) = (std::time::Instant::now(), std::time::Instant::now());
    loop {
        let stopping = stop.load(Ordering::Acquire);
        // Samples at full rate, as columns, every FLUSH_PERIOD (and at the end).
        let columns_due = stopping || last_flush.elapsed() >= FLUSH_PERIOD;
        times.clear();
        columns.iter_mut().for_each(Vec::clear);
        while let Some(s) = if columns_due { shared.samples.pop() } else { None } {
            times.push(s.time_s);
            for i in 0..4 {
                columns[i].push(s.measured_pa[i]);
                columns[4 + i].push(s.setpoint_pa[i]);
                columns[8 + i].push(s.valves[i].inlet);
                columns[12 + i].push(s.valves[i].exhaust);
            }
        }
        if !times.is_empty() {
            for (k, values) in columns.iter().enumerate() {
                let chamber = CHAMBERS[k % 4].name();
                let path = match k / 4 {
                    0 => format!("pressure/measured/{chamber}"),
                    1 => format!("pressure/setpoint/{chamber}"),
                    2 => format!("valve/{chamber}/inlet"),
                    _ => format!("valve/{chamber}/exhaust"),
                };
                rec.send_columns(&path, &times, values)?;
            }
            inputs.samples.fetch_add(times.len() as u64, Ordering::Relaxed);
        }
        // Shape and tip at 20 Hz, faults as events.
        if let Some(state) = shared.state.load() {
            if state.time_s - last_shape >= 0.05 && state.length_m.is_finite() {
                last_shape = state.time_s;
                rec.set_time(state.time_s);
                rec.log(
                    "robot/backbone",
                    &rerun::LineStrips3D::new(shape(&state, offset, angles)),
                )?;
                let r = robot_from_tip(state.bend).cast::<f32>();
                let mat: [[f32; 3]; 3] = [
                    [r[(0, 0)], r[(1, 0)], r[(2, 0)]],
                    [r[(0, 1)], r[(1, 1)], r[(2, 1)]],
                    [r[(0, 2)], r[(1, 2)], r[(2, 2)]],
                ];
                let tip = state.tip_m.map(|v| v as f32);
                rec.log(
                    "robot/tip",
                    &rerun::Transform3D::from_translation_mat3x3(tip, rerun::datatypes::Mat3x3::from(mat)),
                )?;
            }
            let codes: Vec<&'static str> = fault_list(&state).map(|f| f.code.code()).collect();
            for f in fault_list(&state) {
                if !known_faults.contains(&f.code.code()) {
                    rec.set_time(f.since_s);
                    rec.log(
                        "events",
                        &rerun::TextLog::new(format!("fault {}: {}", f.code.code(), f.code.message()))
                            .with_level(rerun::TextLogLevel::WARN),
                    )?;
                }
            }
            known_faults = codes;
        }
        while let Ok(s) = inputs.servo.try_recv() {
            rec.set_time(s.time_s);
            match (s.error_px, s.box_px) {
                (Some(e), Some(b)) => {
                    rec.log("servo/error_px", &rerun::Scalars::new(e))?;
                    rec.log(
                        "camera/track",
                        &rerun::Boxes2D::from_mins_and_sizes(
                            [(b[0] as f32, b[1] as f32)],
                            [(b[2] as f32, b[3] as f32)],
                        ),
                    )?;
                }
                _ => rec.log("camera/track", &rerun::Clear::flat())?,
            }
        }
        while let Ok(t) = inputs.tracker.try_recv() {
            rec.set_time(t.time_s);
            rec.log("tracker/tip", &rerun::Points3D::new([t.position_m.map(|v| v as f32)]))?;
        }
        while let Ok(e) = inputs.events.try_recv() {
            rec.set_time(e.time_s);
            rec.log("events", &rerun::TextLog::new(e.message).with_level(e.level))?;
        }
        if stopping {
            break;
        }
        if last_flush.elapsed() >= FLUSH_PERIOD {
            if inputs.sync {
                let began = std::time::Instant::now();
                rec.flush()?;
                let us = began.elapsed().as_secs_f64() * 1e6;
                let mut f = inputs.flushes.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                f.durations_us.record(us);
                f.total_us += us;
            }
            last_flush = std::time::Instant::now();
        }
        if last_disk_check.elapsed() >= DISK_CHECK {
            last_disk_check = std::time::Instant::now();
            if last_prune.elapsed() >= PRUNE_EVERY {
                last_prune = last_disk_check;
                for (old, bytes) in prune(&inputs.dir, inputs.retention.keep_bytes, &inputs.path) {
                    tracing::info!(
                        "removed the old recording {} ({:.1} MB): server.recordings_keep_gb",
                        old.display(),
                        bytes as f64 / 1e6
                    );
                }
            }
            let free = crate::control::rt::free_bytes(&inputs.dir);
            if let Some(free) = free.filter(|f| *f < inputs.retention.min_free_bytes) {
                // Stop before the disk is full: the file ends with the reason, complete.
                let why = format!("recording stopped: the disk holds only {:.0} MB free (server.recordings_min_free_mb is {:.0}); the robot runs on", free as f64 / 1e6, inputs.retention.min_free_bytes as f64 / 1e6);
                let now = shared.state.load().map_or(0.0, |s| s.time_s);
                rec.set_time(now);
                rec.log(
                    "events",
                    &rerun::TextLog::new(why.clone()).with_level(rerun::TextLogLevel::ERROR),
                )?;
                shared.stop_recording();
                *inputs.stopped.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some((why, now));
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let dropped = shared.dropped_samples();
    if dropped > 0 {
        rec.log(
            "events",
            &rerun::TextLog::new(format!("{dropped} loop samples were dropped (recorder too slow)"))
                .with_level(rerun::TextLogLevel::WARN),
        )?;
    }
    rec.flush()
}
