//! The camera thread: grabs each frame at camera rate from any [`Camera`] (the simulator's, or
//! OpenCV capture), encodes it to JPEG once, and hands it to the recorder and to the API's
//! latest-frame cell. A camera that stops delivering is a camera fault until it delivers again;
//! so is one that sends the same image, byte for byte, `FROZEN_FRAMES` times in a row (a real
//! sensor's noise never repeats: a stuck driver or stream resends its last frame), and its
//! frames are not passed on meanwhile (the servo would steer by a picture that no longer moves).
//! The backend may do its own work beside each grab (the simulator publishes its scene's objects
//! and applies fault requests there, see `crate::simulator`).

use crate::record::{EncodedFrame, RecorderInputs};
use crate::vision::jpeg::JpegEncoder;
use softarm_hardware::rig::{Camera, Clock, Frame};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};

/// The newest encoded frame.
#[derive(Debug, Clone)]
pub struct LatestFrame {
    pub seq: u64,
    pub time_s: f64,
    pub jpeg: axum::body::Bytes,
}

/// What the camera thread shares with the API. The mutexes are shared with async code, never
/// with the control thread.
#[derive(Debug)]
pub struct CameraHandle {
    pub width: u32,
    pub height: u32,
    pub frames: AtomicU64,
    pub started: std::time::Instant,
    pub latest: Mutex<Option<LatestFrame>>,
    /// The newest raw frame and when it was published, for the servo and feature detection.
    latest_rgb: Mutex<Option<(Arc<Frame>, std::time::Instant)>>,
    new_frame: Condvar,
    /// Why the camera delivers no frames, and since when (on the control loop's clock).
    fault: Mutex<Option<(String, f64)>>,
    /// The control loop's clock at `started`, s.
    clock_at_start_s: f64,
    pub stop: AtomicBool,
    /// The newest frame as a finished websocket message, for every viewer.
    video: tokio::sync::watch::Sender<Option<VideoFrame>>,
}

/// A frame ready for the viewers: the finished websocket message, and when it was captured.
#[derive(Debug, Clone)]
pub struct VideoFrame {
    /// The frame's sequence number (the message's first 8 bytes).
    pub seq: u64,
    pub message: axum::body::Bytes,
    pub captured: std::time::Instant,
}

/// A video message's header: the frame's sequence number (u64) and time (f64), little-endian.
pub const FRAME_HEADER_BYTES: usize = 16;

/// A binary video message: bytes 0..8 the sequence number (u64 LE), 8..16 the capture time in
/// seconds (f64 LE), then the JPEG.
pub fn frame_message(seq: u64, time_s: f64, jpeg: &[u8]) -> axum::body::Bytes {
    let mut out = Vec::with_capacity(FRAME_HEADER_BYTES + jpeg.len());
    out.extend_from_slice(&seq.to_le_bytes());
    out.extend_from_slice(&time_s.to_le_bytes());
    out.extend_from_slice(jpeg);
    axum::body::Bytes::from(out)
}

/// Splits a video message into (seq, time_s, jpeg); None when it is too short.
pub fn parse_frame_message(bytes: &[u8]) -> Option<(u64, f64, &[u8])> {
    let seq = u64::from_le_bytes(bytes.get(0..8)?.try_into().ok()?);
    let time = f64::from_le_bytes(bytes.get(8..16)?.try_into().ok()?);
    Some((seq, time, &bytes[16..]))
}

impl CameraHandle {
    /// `clock` is the control loop's: a fault's time is on it.
    pub fn new(width: u32, height: u32, clock: &dyn Clock) -> Arc<Self> {
        Arc::new(Self {
            width,
            height,
            frames: AtomicU64::new(0),
            started: std::time::Instant::now(),
            latest: Mutex::new(None),
            latest_rgb: Mutex::new(None),
            new_frame: Condvar::new(),
            fault: Mutex::new(None),
            clock_at_start_s: clock.now_s(),
            stop: AtomicBool::new(false),
            video: tokio::sync::watch::Sender::new(None),
        })
    }

    /// Frames per second since the start.
    pub fn fps(&self) -> f64 {
        let s = self.started.elapsed().as_secs_f64();
        if s > 0.0 {
            self.frames.load(Ordering::Relaxed) as f64 / s
        } else {
            0.0
        }
    }

    pub fn latest(&self) -> Option<LatestFrame> {
        self.latest
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    pub fn latest_rgb(&self) -> Option<Arc<Frame>> {
        self.latest_rgb
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .as_ref()
            .map(|(f, _)| f.clone())
    }

    /// Publishes a raw frame and wakes whoever waits for one.
    pub fn publish_rgb(&self, frame: Arc<Frame>) {
        *self
            .latest_rgb
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some((frame, std::time::Instant::now()));
        self.new_frame.notify_all();
    }

    /// Waits up to `timeout` for a frame newer than `after_seq`; returns it and when it was published.
    pub fn wait_frame(&self, after_seq: u64, timeout: std::time::Duration) -> Option<(Arc<Frame>, std::time::Instant)> {
        let guard = self
            .latest_rgb
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let (guard, _) = self
            .new_frame
            .wait_timeout_while(guard, timeout, |latest| {
                latest.as_ref().is_none_or(|(f, _)| f.seq <= after_seq)
            })
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        guard.as_ref().filter(|(f, _)| f.seq > after_seq).cloned()
    }

    /// A receiver of the newest video message (see [`frame_message`]).
    pub fn subscribe(&self) -> tokio::sync::watch::Receiver<Option<VideoFrame>> {
        self.video.subscribe()
    }

    /// The camera fault, if the camera delivers nothing: (message, since_s).
    pub fn fault(&self) -> Option<(String, f64)> {
        self.fault
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// Now on the control loop's clock, s.
    fn now_s(&self) -> f64 {
        self.clock_at_start_s + self.started.elapsed().as_secs_f64()
    }

    /// Sets or clears the camera fault; a new one goes to the recording's events.
    fn set_fault(&self, message: Option<String>, recorder: Option<&RecorderInputs>) {
        let mut f = self.fault.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        match message {
            None => {
                if f.take().is_some() {
                    if let Some(r) = recorder {
                        r.event(self.now_s(), "INFO", "camera: frames again");
                    }
                }
            }
            Some(m) => {
                if f.is_none() {
                    tracing::warn!("camera: {m}");
                    if let Some(r) = recorder {
                        r.event(self.now_s(), "WARN", format!("fault camera: {m}"));
                    }
                }
                let since = f.as_ref().map_or_else(|| self.now_s(), |(_, s)| *s);
                *f = Some((m, since));
            }
        }
    }
}

/// Runs until `shared.stop`. `beside_grab` is the backend's own work after each grab (told
/// whether a new frame came).
pub fn run<C: Camera>(
    mut camera: C,
    mut beside_grab: impl FnMut(&C, bool),
    shared: &CameraHandle,
    recorder: Option<RecorderInputs>,
) {
    let mut frame = Frame::default();
    let mut encoder = JpegEncoder::new(85);
    let (mut last_digest, mut repeats) = (None, 0u32);
    while !shared.stop.load(Ordering::Acquire) {
        let grabbed = camera.grab(&mut frame);
        beside_grab(&camera, matches!(grabbed, Ok(true)));
        match grabbed {
            Ok(true) => {
                let d = digest(&frame.rgb);
                repeats = if last_digest == Some(d) { repeats + 1 } else { 0 };
                last_digest = Some(d);
                if repeats + 1 >= FROZEN_FRAMES {
                    shared.set_fault(
                        Some(format!(
                            "frozen: {FROZEN_FRAMES} frames in a row identical, byte for byte"
                        )),
                        recorder.as_ref(),
                    );
                    std::thread::sleep(std::time::Duration::from_millis(3));
                    continue;
                }
                let captured = std::time::Instant::now();
                shared.frames.fetch_add(1, Ordering::Relaxed);
                shared.set_fault(None, recorder.as_ref());
                let image = Arc::new(frame.clone());
                shared.publish_rgb(image.clone());
                match encoder.encode(&frame) {
                    Ok(jpeg) => {
                        // One copy: into the viewers' message (header + JPEG). The latest frame
                        // is a slice of that message, and the recorder takes the encoder's buffer.
                        let message = frame_message(frame.seq, frame.time_s, &jpeg);
                        let latest = LatestFrame {
                            seq: frame.seq,
                            time_s: frame.time_s,
                            jpeg: message.slice(FRAME_HEADER_BYTES..),
                        };
                        shared.video.send_replace(Some(VideoFrame {
                            seq: frame.seq,
                            message,
                            captured,
                        }));
                        *shared.latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(latest);
                        if let Some(r) = &recorder {
                            r.frame(EncodedFrame {
                                time_s: frame.time_s,
                                jpeg,
                                image,
                            });
                        }
                    }
                    Err(e) => tracing::warn!("JPEG encoding failed: {e}"),
                }
            }
            Ok(false) => {}
            Err(e) => shared.set_fault(Some(e.to_string()), recorder.as_ref()),
        }
        std::thread::sleep(std::time::Duration::from_millis(3));
    }
}

/// A camera that sends the same image this many times in a row is frozen (half a second at
/// 30 fps).
pub const FROZEN_FRAMES: u32 = 15;

/// A fast digest of an image (FNV-1a over 8-byte words): two frames of a live sensor differ.
fn digest(rgb: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let words = rgb.chunks_exact(8);
    let rest = words.remainder();
    for w in words {
        let mut b = [0u8; 8];
        b.copy_from_slice(w);
        h = (h ^ u64::from_le_bytes(b)).wrapping_mul(0x0100_0000_01b3);
    }
    for &b in rest {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    h
}
