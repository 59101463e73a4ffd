//! The camera thread: grabs each frame at camera rate from any [`Camera`] (the simulator's, or
//! OpenCV capture), encodes it to JPEG once, and hands it to the recorder and to the API's
//! latest-frame cell. A camera that stops delivering is a camera fault until it delivers again.
//! With the simulator it also publishes the scene's objects and applies fault requests, so that
//! async code never locks the simulated world.

use crate::record::{EncodedFrame, RecorderInputs};
use crate::vision::jpeg::JpegEncoder;
use crossbeam_queue::ArrayQueue;
use softarm_hardware::rig::{Camera, Frame};
use softarm_hardware::sim::faults::Fault;
use softarm_hardware::sim::scene::ObjectInfo;
use softarm_hardware::sim::{SimCamera, SimHandle};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};

/// A request for the simulated world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimRequest {
    Inject(Fault),
    Clear,
}

/// The newest encoded frame.
#[derive(Debug, Clone)]
pub struct LatestFrame {
    pub seq: u64,
    pub time_s: f64,
    pub jpeg: Arc<Vec<u8>>,
}

/// What the camera thread shares with the API. The mutexes are shared with async code, never
/// with the control thread.
#[derive(Debug)]
pub struct CameraShared {
    pub width: u32,
    pub height: u32,
    pub frames: AtomicU64,
    pub started: std::time::Instant,
    pub latest: Mutex<Option<LatestFrame>>,
    /// The newest raw frame and when it was published, for the servo and feature detection.
    latest_rgb: Mutex<Option<(Arc<Frame>, std::time::Instant)>>,
    new_frame: Condvar,
    pub objects: Mutex<Vec<ObjectInfo>>,
    pub sim_requests: ArrayQueue<SimRequest>,
    /// Why the camera delivers no frames, and since when (seconds since `started`).
    fault: Mutex<Option<(String, f64)>>,
    pub stop: AtomicBool,
    /// The newest frame as a finished websocket message, for every viewer.
    video: tokio::sync::watch::Sender<Option<VideoFrame>>,
}

/// A frame ready for the viewers: the finished websocket message, and when it was captured.
#[derive(Debug, Clone)]
pub struct VideoFrame {
    pub message: axum::body::Bytes,
    pub captured: std::time::Instant,
}

impl CameraShared {
    pub fn new(width: u32, height: u32) -> Arc<Self> {
        Arc::new(Self {
            width,
            height,
            frames: AtomicU64::new(0),
            started: std::time::Instant::now(),
            latest: Mutex::new(None),
            latest_rgb: Mutex::new(None),
            new_frame: Condvar::new(),
            objects: Mutex::new(Vec::new()),
            sim_requests: ArrayQueue::new(64),
            fault: Mutex::new(None),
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
        self.latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone()
    }

    pub fn latest_rgb(&self) -> Option<Arc<Frame>> {
        self.latest_rgb.lock().unwrap_or_else(std::sync::PoisonError::into_inner).as_ref().map(|(f, _)| f.clone())
    }

    /// Publishes a raw frame and wakes whoever waits for one.
    pub fn publish_rgb(&self, frame: Arc<Frame>) {
        *self.latest_rgb.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some((frame, std::time::Instant::now()));
        self.new_frame.notify_all();
    }

    /// Waits up to `timeout` for a frame newer than `after_seq`; returns it and when it was published.
    pub fn wait_frame(&self, after_seq: u64, timeout: std::time::Duration) -> Option<(Arc<Frame>, std::time::Instant)> {
        let guard = self.latest_rgb.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let (guard, _) = self
            .new_frame
            .wait_timeout_while(guard, timeout, |latest| latest.as_ref().is_none_or(|(f, _)| f.seq <= after_seq))
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        guard.as_ref().filter(|(f, _)| f.seq > after_seq).cloned()
    }

    /// A receiver of the newest video message (see `api::ws::frame_message`).
    pub fn subscribe(&self) -> tokio::sync::watch::Receiver<Option<VideoFrame>> {
        self.video.subscribe()
    }

    /// The camera fault, if the camera delivers nothing: (message, since_s).
    pub fn fault(&self) -> Option<(String, f64)> {
        self.fault.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone()
    }

    fn set_fault(&self, message: Option<String>) {
        let mut f = self.fault.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        match message {
            None => *f = None,
            Some(m) => {
                let since = f.as_ref().map_or_else(|| self.started.elapsed().as_secs_f64(), |(_, s)| *s);
                *f = Some((m, since));
            }
        }
    }

    pub fn objects(&self) -> Vec<ObjectInfo> {
        self.objects.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone()
    }
}

/// A camera that also knows where the scene's objects are in its view: only the simulator's.
pub trait SceneView {
    /// The objects with their pixels as of the last frame, where the camera knows them.
    fn objects(&self) -> Option<&[ObjectInfo]> {
        None
    }
}

impl SceneView for SimCamera {
    fn objects(&self) -> Option<&[ObjectInfo]> {
        Some(&self.objects)
    }
}

impl SceneView for crate::capture::CaptureCamera {}

/// The simulator's side of the camera thread: its world, for fault requests.
#[derive(Debug, Clone)]
pub struct SimSide {
    pub handle: SimHandle,
}

/// Runs until `shared.stop`.
pub fn run<C: Camera + SceneView>(mut camera: C, sim: Option<SimSide>, shared: &CameraShared, recorder: Option<RecorderInputs>) {
    let mut frame = Frame::default();
    let mut encoder = JpegEncoder::new(85);
    while !shared.stop.load(Ordering::Acquire) {
        while let Some(request) = sim.as_ref().and_then(|_| shared.sim_requests.pop()) {
            let Some(sim) = &sim else { break };
            let mut world = sim.handle.lock();
            match request {
                SimRequest::Inject(f) => {
                    if let Err(e) = world.inject(f) {
                        tracing::warn!("fault not injected: {e}");
                    }
                }
                SimRequest::Clear => world.clear_faults(),
            }
        }
        match camera.grab(&mut frame) {
            Ok(true) => {
                let captured = std::time::Instant::now();
                shared.frames.fetch_add(1, Ordering::Relaxed);
                shared.set_fault(None);
                if let Some(objects) = camera.objects() {
                    *shared.objects.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = objects.to_vec();
                }
                shared.publish_rgb(Arc::new(frame.clone()));
                match encoder.encode(&frame) {
                    Ok(jpeg) => {
                        let jpeg = Arc::new(jpeg);
                        if let Some(r) = &recorder {
                            r.frame(EncodedFrame { time_s: frame.time_s, jpeg: jpeg.to_vec() });
                        }
                        shared.video.send_replace(Some(VideoFrame { message: crate::api::ws::frame_message(frame.seq, frame.time_s, &jpeg), captured }));
                        *shared.latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(LatestFrame { seq: frame.seq, time_s: frame.time_s, jpeg });
                    }
                    Err(e) => tracing::warn!("JPEG encoding failed: {e}"),
                }
            }
            Ok(false) => {}
            Err(e) => {
                if shared.fault().is_none() {
                    tracing::warn!("camera: {e}");
                }
                shared.set_fault(Some(e.to_string()));
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(3));
    }
}
