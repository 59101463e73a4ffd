//! The real tip camera: OpenCV `VideoCapture` on a device index, a device path, a video file or a
//! stream URL (an IP camera's MJPEG over HTTP, RTSP), behind the rig's [`Camera`] trait.
//!
//! A capture thread of its own reads frames as the source delivers them (a read blocks), so
//! that `grab` never waits. A source that fails or goes quiet is reopened until it comes back;
//! meanwhile `grab` reports a camera timeout, which the console shows as a camera fault.

use opencv::core::{Mat, Size, Vector};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use serde::Deserialize;
use softarm_hardware::config::ConfigError;
use softarm_hardware::rig::{Camera, Clock, Frame, RigError};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// `[rig.camera.fisheye]`: the lens's intrinsics in OpenCV's `cv::fisheye` model (pixels, and
/// the distortion coefficients k1..k4), from `softarm calibrate camera`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct FisheyeIntrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub k: [f64; 4],
}

fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}
fn default_fps() -> f64 {
    30.0
}
fn default_timeout() -> f64 {
    1.0
}

/// `[rig.camera]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// A device index ("0"), a device path, a video file, or a stream URL.
    pub source: String,
    #[serde(default = "default_width")]
    pub width: u32,
    #[serde(default = "default_height")]
    pub height: u32,
    #[serde(default = "default_fps")]
    pub fps: f64,
    #[serde(default)]
    pub fisheye: Option<FisheyeIntrinsics>,
    /// No frame for this long is a camera fault, s.
    #[serde(default = "default_timeout")]
    pub timeout_s: f64,
}

impl CameraConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.source.trim().is_empty() {
            return Err(ConfigError::new(
                "rig.camera.source",
                "must name a device index, a device path, a file or a URL",
            ));
        }
        if !(16..=8192).contains(&self.width) || !(16..=8192).contains(&self.height) {
            return Err(
                ConfigError::new("rig.camera.width", "width and height must lie within 16..=8192")
                    .and("rig.camera.height"),
            );
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 240.0) {
            return Err(ConfigError::new("rig.camera.fps", "must lie within (0, 240]"));
        }
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0) {
            return Err(ConfigError::new("rig.camera.timeout_s", "must be > 0"));
        }
        if let Some(f) = &self.fisheye {
            if !(f.fx > 0.0 && f.fy > 0.0 && f.fx.is_finite() && f.fy.is_finite()) {
                return Err(
                    ConfigError::new("rig.camera.fisheye.fx", "focal lengths must be positive")
                        .and("rig.camera.fisheye.fy"),
                );
            }
            if !(f.cx.is_finite() && f.cy.is_finite() && f.k.iter().all(|k| k.is_finite())) {
                return Err(ConfigError::new("rig.camera.fisheye.cx", "must be finite"));
            }
        }
        Ok(())
    }

    /// Where the lens's axis meets the image: the principal point, or the centre without
    /// intrinsics. The servo points the tip there.
    pub fn principal_point_px(&self) -> [f64; 2] {
        self.fisheye
            .map_or([0.5 * f64::from(self.width), 0.5 * f64::from(self.height)], |f| {
                [f.cx, f.cy]
            })
    }
}

/// What the capture thread shares with the camera handle.
#[derive(Debug)]
struct CaptureShared {
    newest: Mutex<Option<Frame>>,
    stop: AtomicBool,
    /// Why the source is not delivering, if it is not.
    problem: Mutex<Option<String>>,
}

/// The OpenCV camera. Dropping it stops its capture thread.
#[derive(Debug)]
pub struct CaptureCamera {
    cfg: CameraConfig,
    shared: Arc<CaptureShared>,
    thread: Option<std::thread::JoinHandle<()>>,
    last_frame: Instant,
}

impl CaptureCamera {
    /// Starts capturing; the source need not be there yet (it is opened until it is).
    pub fn start(cfg: CameraConfig, clock: Arc<dyn Clock>) -> anyhow::Result<Self> {
        cfg.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
        let shared = Arc::new(CaptureShared {
            newest: Mutex::new(None),
            stop: AtomicBool::new(false),
            problem: Mutex::new(None),
        });
        let thread = {
            let (cfg, shared, clock) = (cfg.clone(), shared.clone(), clock.clone());
            std::thread::Builder::new()
                .name("capture".into())
                .spawn(move || capture_thread(&cfg, &shared, clock.as_ref()))?
        };
        Ok(Self {
            cfg,
            shared,
            thread: Some(thread),
            last_frame: Instant::now(),
        })
    }

    pub fn config(&self) -> &CameraConfig {
        &self.cfg
    }
}

impl Drop for CaptureCamera {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Camera for CaptureCamera {
    fn size(&self) -> (u32, u32) {
        (self.cfg.width, self.cfg.height)
    }

    fn fps(&self) -> f64 {
        self.cfg.fps
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<bool, RigError> {
        let newest = self
            .shared
            .newest
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(f) = newest.as_ref().filter(|f| f.seq > frame.seq) {
            frame.seq = f.seq;
            frame.time_s = f.time_s;
            frame.width = f.width;
            frame.height = f.height;
            frame.rgb.clear();
            frame.rgb.extend_from_slice(&f.rgb);
            self.last_frame = Instant::now();
            return Ok(true);
        }
        drop(newest);
        if self.last_frame.elapsed().as_secs_f64() > self.cfg.timeout_s {
            let why = self
                .shared
                .problem
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .clone();
            return Err(match why {
                Some(w) => RigError::Other(format!("camera {}: {w}", self.cfg.source)),
                None => RigError::CameraTimeout {
                    timeout_s: self.cfg.timeout_s,
                },
            });
        }
        Ok(false)
    }
}

/// How the source is opened and paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SourceKind {
    Device(i32),
    /// A file plays at the configured rate and starts over at its end.
    File,
    /// A device path or a stream URL.
    Stream,
}

fn kind_of(source: &str) -> SourceKind {
    if let Ok(i) = source.trim().parse::<i32>() {
        SourceKind::Device(i)
    } else if std::path::Path::new(source).is_file() && !source.starts_with("/dev/") {
        SourceKind::File
    } else {
        SourceKind::Stream
    }
}

fn open(cfg: &CameraConfig, kind: SourceKind) -> opencv::Result<videoio::VideoCapture> {
    // Bounded opens and reads, so that a camera that goes quiet is noticed and reopened.
    let timeouts = Vector::<i32>::from_iter([
        videoio::CAP_PROP_OPEN_TIMEOUT_MSEC,
        3000,
        videoio::CAP_PROP_READ_TIMEOUT_MSEC,
        2000,
    ]);
    let mut cap = match kind {
        SourceKind::Device(i) => videoio::VideoCapture::new(i, videoio::CAP_ANY)?,
        SourceKind::File => videoio::VideoCapture::from_file(&cfg.source, videoio::CAP_ANY)?,
        SourceKind::Stream if cfg.source.contains("://") => {
            videoio::VideoCapture::from_file_with_params(&cfg.source, videoio::CAP_FFMPEG, &timeouts)?
        }
        SourceKind::Stream => videoio::VideoCapture::from_file(&cfg.source, videoio::CAP_ANY)?,
    };
    if matches!(kind, SourceKind::Device(_)) || cfg.source.starts_with("/dev/") {
        let _ = cap.set(videoio::CAP_PROP_FRAME_WIDTH, f64::from(cfg.width));
        let _ = cap.set(videoio::CAP_PROP_FRAME_HEIGHT, f64::from(cfg.height));
        let _ = cap.set(videoio::CAP_PROP_FPS, cfg.fps);
    }
    Ok(cap)
}

/// BGR of any size to tightly packed RGB at the configured size.
fn to_rgb(bgr: &Mat, cfg: &CameraConfig, out: &mut Vec<u8>) -> opencv::Result<()> {
    let mut sized = Mat::default();
    let src = if bgr.cols() != cfg.width as i32 || bgr.rows() != cfg.height as i32 {
        imgproc::resize(
            bgr,
            &mut sized,
            Size::new(cfg.width as i32, cfg.height as i32),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        &sized
    } else {
        bgr
    };
    let mut rgb = Mat::default();
    let code = if src.channels() == 1 {
        imgproc::COLOR_GRAY2RGB
    } else {
        imgproc::COLOR_BGR2RGB
    };
    imgproc::cvt_color(src, &mut rgb, code, 0)?;
    out.clear();
    out.extend_from_slice(rgb.data_bytes()?);
    Ok(())
}

/// How long ago the driver stamped the frame just read, s: V4L2 stamps each buffer on
/// `CLOCK_MONOTONIC` as the frame is captured, and OpenCV's V4L2 backend answers that stamp as
/// `CAP_PROP_POS_MSEC`. None when the backend gives no such stamp (zero, or an age outside
/// 0-0.5 s: a media position or another clock), and the frame is stamped when it was read.
fn driver_stamp_age_s(cap: &videoio::VideoCapture) -> Option<f64> {
    let stamp_s = cap.get(videoio::CAP_PROP_POS_MSEC).ok()? * 1e-3;
    let age = crate::control::rt::monotonic_s() - stamp_s;
    (stamp_s > 0.0 && (0.0..0.5).contains(&age)).then_some(age)
}

fn capture_thread(cfg: &CameraConfig, shared: &CaptureShared, clock: &dyn Clock) {
    let kind = kind_of(&cfg.source);
    let problem = |p: Option<String>| *shared.problem.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = p;
    let mut seq = 0u64;
    let mut bgr = Mat::default();
    let mut rgb = Vec::new();
    let period = softarm_hardware::rig::wait(1.0 / cfg.fps);
    while !shared.stop.load(Ordering::Acquire) {
        let mut cap = match open(cfg, kind) {
            Ok(c) if c.is_opened().unwrap_or(false) => c,
            Ok(_) => {
                problem(Some("cannot be opened".into()));
                sleep_unless_stopped(shared, Duration::from_millis(300));
                continue;
            }
            Err(e) => {
                problem(Some(format!("cannot be opened: {e}")));
                sleep_unless_stopped(shared, Duration::from_millis(300));
                continue;
            }
        };
        let mut next = Instant::now();
        while !shared.stop.load(Ordering::Acquire) {
            match cap.read(&mut bgr) {
                Ok(true) if !bgr.empty() => {}
                Ok(_) if kind == SourceKind::File => {
                    // The end of the file: play it again.
                    if cap.set(videoio::CAP_PROP_POS_FRAMES, 0.0).is_err() {
                        break;
                    }
                    continue;
                }
                Ok(_) => {
                    problem(Some("the stream ended".into()));
                    break;
                }
                Err(e) => {
                    problem(Some(format!("read failed: {e}")));
                    break;
                }
            }
            if let Err(e) = to_rgb(&bgr, cfg, &mut rgb) {
                problem(Some(format!("cannot convert a frame: {e}")));
                continue;
            }
            seq += 1;
            let read_s = clock.now_s();
            let time_s = match kind {
                SourceKind::Device(_) => read_s - driver_stamp_age_s(&cap).unwrap_or(0.0),
                SourceKind::File | SourceKind::Stream => read_s,
            };
            let frame = Frame {
                seq,
                time_s,
                width: cfg.width,
                height: cfg.height,
                rgb: std::mem::take(&mut rgb),
            };
            let old = shared
                .newest
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .replace(frame);
            rgb = old.map(|f| f.rgb).unwrap_or_default();
            problem(None);
            if kind == SourceKind::File {
                next += period;
                let now = Instant::now();
                if next > now {
                    std::thread::sleep(next - now);
                } else {
                    next = now;
                }
            }
        }
        drop(cap);
        sleep_unless_stopped(shared, Duration::from_millis(200));
    }
}

fn sleep_unless_stopped(shared: &CaptureShared, total: Duration) {
    let until = Instant::now() + total;
    while Instant::now() < until && !shared.stop.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(20));
    }
}
