//! The tip camera in a recording. By default (`server.recording_video = "h264"`) every frame
//! goes into `camera/video` as H.264 (a rerun `VideoStream`, encoded here with OpenH264: the
//! baseline profile, so no B-frames, Annex B with SPS and PPS before each IDR frame), at
//! `server.recording_video_kbps`, with a keyframe every [`KEYFRAME_EVERY_S`] so that the
//! viewer can seek; and a JPEG goes to `camera/image` once every [`STILL_EVERY_S`], for
//! tools that want a still without decoding video. With `"jpeg"` every frame is a JPEG in
//! `camera/image`, as before: about twenty times the size (`softarm bench video`).

use anyhow::Context;
use openh264::encoder::{
    BitRate, Encoder, EncoderConfig, FrameRate, FrameType, IntraFramePeriod, RateControlMode, UsageType,
};
use openh264::formats::{RgbSliceU8, YUVBuffer};
use openh264::OpenH264API;
use serde::Deserialize;
use softarm_hardware::rig::Frame;

/// The frame rate the encoder plans its bits for (the camera's nominal rate).
pub const FRAME_RATE_HZ: f32 = 30.0;
/// A keyframe this often: the most the viewer decodes to show a frame it seeks to.
pub const KEYFRAME_EVERY_S: f64 = 2.0;
/// The decimated JPEG stills beside the H.264 stream, s.
pub const STILL_EVERY_S: f64 = 1.0;

/// `server.recording_video`: how the camera's frames are recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum VideoCodec {
    /// Every frame into an H.264 `VideoStream`, and a JPEG still a second.
    H264,
    /// Every frame a JPEG `EncodedImage` (large; for viewers that cannot decode H.264).
    Jpeg,
}

/// How the recorder writes video.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoSettings {
    pub codec: VideoCodec,
    /// The H.264 stream's target rate, kbit/s.
    pub kbps: u32,
}

/// One H.264 frame: Annex B bytes, and whether it is a keyframe (IDR).
#[derive(Debug, Clone)]
pub struct H264Sample {
    pub bytes: Vec<u8>,
    pub keyframe: bool,
}

/// An OpenH264 encoder for frames of one size.
pub struct H264Encoder {
    encoder: Encoder,
    size: (u32, u32),
}

impl std::fmt::Debug for H264Encoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("H264Encoder")
            .field("size", &self.size)
            .finish_non_exhaustive()
    }
}

impl H264Encoder {
    pub fn new(size: (u32, u32), kbps: u32) -> anyhow::Result<Self> {
        let config = EncoderConfig::new()
            .bitrate(BitRate::from_bps(kbps.saturating_mul(1000)))
            .max_frame_rate(FrameRate::from_hz(FRAME_RATE_HZ))
            .rate_control_mode(RateControlMode::Bitrate)
            .usage_type(UsageType::CameraVideoRealTime)
            // The rate holds only if the encoder may skip a frame when the budget is spent (the
            // viewer then shows the one before).
            .skip_frames(true)
            .intra_frame_period(IntraFramePeriod::from_num_frames(
                (KEYFRAME_EVERY_S * f64::from(FRAME_RATE_HZ)) as u32,
            ))
            .num_threads(1);
        let encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
            .context("cannot start the H.264 encoder (OpenH264)")?;
        Ok(Self { encoder, size })
    }

    /// Encodes one frame (RGB, the encoder's size; even width and height); None when the rate
    /// control skips it.
    pub fn encode(&mut self, frame: &Frame) -> anyhow::Result<Option<H264Sample>> {
        if frame.width % 2 == 1
            || frame.height % 2 == 1
            || frame.rgb.len() != 3 * frame.width as usize * frame.height as usize
        {
            anyhow::bail!(
                "H.264 needs RGB frames of even width and height (got {}x{}, {} bytes)",
                frame.width,
                frame.height,
                frame.rgb.len()
            );
        }
        if (frame.width, frame.height) != self.size {
            anyhow::bail!(
                "a {}x{} frame for a {}x{} H.264 stream",
                frame.width,
                frame.height,
                self.size.0,
                self.size.1
            );
        }
        let yuv = YUVBuffer::from_rgb8_source(RgbSliceU8::new(
            &frame.rgb,
            (frame.width as usize, frame.height as usize),
        ));
        let stream = self.encoder.encode(&yuv).context("H.264 encoding failed")?;
        let keyframe = matches!(stream.frame_type(), FrameType::IDR);
        let bytes = stream.to_vec();
        Ok((!matches!(stream.frame_type(), FrameType::Skip) && !bytes.is_empty())
            .then_some(H264Sample { bytes, keyframe }))
    }
}

/// The camera's part of one recording: it knows the codec, keeps the encoder, and decides
/// which frames also go in as stills.
#[derive(Debug)]
pub struct VideoLog {
    settings: VideoSettings,
    encoder: Option<H264Encoder>,
    last_still_s: f64,
    /// Frames that could not be encoded (an odd size, an encoder error): said once, counted.
    pub failed: u64,
    /// Frames the rate control skipped (no sample; the viewer shows the frame before).
    pub skipped: u64,
}

impl VideoLog {
    pub fn new(settings: VideoSettings) -> Self {
        Self {
            settings,
            encoder: None,
            last_still_s: f64::NEG_INFINITY,
            failed: 0,
            skipped: 0,
        }
    }

    /// Logs one frame, at its time, into each stream.
    pub fn log(&mut self, rec: &super::Sinks, frame: &super::EncodedFrame) -> anyhow::Result<()> {
        let still = self.settings.codec == VideoCodec::Jpeg || frame.time_s - self.last_still_s >= STILL_EVERY_S;
        rec.set_time(frame.time_s);
        if still {
            self.last_still_s = frame.time_s;
            rec.log(
                "camera/image",
                &rerun::EncodedImage::from_file_contents(frame.jpeg.clone()).with_media_type(rerun::MediaType::jpeg()),
            )?;
        }
        if self.settings.codec == VideoCodec::H264 {
            match self.h264(&frame.image) {
                Ok((sample, started)) => {
                    if started {
                        // The codec is the stream's, logged once.
                        rec.log_static(
                            "camera/video",
                            &rerun::VideoStream::new(rerun::components::VideoCodec::H264),
                        )?;
                    }
                    match sample {
                        Some(s) => rec.log(
                            "camera/video",
                            &rerun::VideoStream::update_fields()
                                .with_sample(s.bytes)
                                .with_is_keyframe(s.keyframe),
                        )?,
                        None => self.skipped += 1,
                    }
                }
                Err(e) => {
                    if self.failed == 0 {
                        tracing::warn!("the recording's video: {e:#} (the stills go on)");
                    }
                    self.failed += 1;
                }
            }
        }
        Ok(())
    }

    /// The frame as H.264, and whether the encoder started with it (the first frame, or a new
    /// size: a new stream, which opens with a keyframe).
    fn h264(&mut self, image: &Frame) -> anyhow::Result<(Option<H264Sample>, bool)> {
        let size = (image.width, image.height);
        let mut started = false;
        let encoder = match &mut self.encoder {
            Some(e) if e.size == size => e,
            slot => {
                started = true;
                slot.insert(H264Encoder::new(size, self.settings.kbps)?)
            }
        };
        Ok((encoder.encode(image)?, started))
    }
}

/// The recorder's video thread: logs each frame from `frames` until `stop`, then what is
/// queued. Frames that come while the recording is stopped (a full disk) are dropped.
pub(super) fn run(
    rec: &super::Sinks,
    shared: &crate::control::LoopHandle,
    frames: &std::sync::mpsc::Receiver<super::EncodedFrame>,
    stop: &std::sync::atomic::AtomicBool,
    mut log: VideoLog,
) -> anyhow::Result<()> {
    use std::sync::atomic::Ordering;
    use std::sync::mpsc::RecvTimeoutError;
    let recording = || shared.recording();
    loop {
        match frames.recv_timeout(std::time::Duration::from_millis(100)) {
            Ok(frame) if recording() => log.log(rec, &frame)?,
            Ok(_) | Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        }
        if stop.load(Ordering::Acquire) {
            while let Ok(frame) = frames.try_recv() {
                if recording() {
                    log.log(rec, &frame)?;
                }
            }
            return Ok(());
        }
    }
}
