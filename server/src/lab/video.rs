//! `softarm bench video`: what the tip camera costs in a recording, JPEG frames against the
//! H.264 stream, on the same rendered frames of a moving arm (lockstep, so the same frames on
//! every machine). Each way writes a real `.rrd` through the recorder's own [`VideoLog`]; the
//! figures are the file's size per minute of video and the encoding time per frame. The H.264
//! stream is then read back out of its file and decoded by FFmpeg (OpenCV's `VideoCapture`,
//! the decoder rerun's native viewer uses too): every frame must come back, and its PSNR
//! against the rendered image is given beside the JPEG's.

use super::Report;
use crate::record::video::{VideoCodec, VideoLog, VideoSettings};
use crate::record::EncodedFrame;
use crate::record::Sinks;
use anyhow::Context;
use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use serde::Serialize;
use softarm_hardware::rig::Frame;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub struct VideoBenchArgs {
    /// Seconds of camera video (rendered on the virtual clock).
    #[arg(long, default_value_t = 10.0, value_parser = crate::args::parse_finite)]
    pub seconds: f64,
    /// Keep the two recordings and the raw H.264 stream in this directory.
    #[arg(long)]
    pub keep: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// One way of recording the camera.
#[derive(Debug, Serialize)]
pub struct VideoRow {
    pub codec: VideoCodec,
    pub bytes: u64,
    pub mb_per_min: f64,
    /// The recorder's time per frame (encoding and logging; for JPEG the JPEG encoding too).
    pub ms_per_frame: f64,
    /// The decoded frames' mean PSNR against the rendered images, dB.
    pub psnr_db: f64,
    /// Frames the H.264 rate control skipped (the viewer shows the one before).
    pub skipped: u64,
    pub file: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct VideoReport {
    pub frames: usize,
    pub video_s: f64,
    pub kbps: u32,
    pub jpeg: VideoRow,
    pub h264: VideoRow,
    /// H.264 samples read back out of the file, and the frames FFmpeg decoded from them.
    pub samples_in_file: usize,
    pub keyframes_in_file: usize,
    pub frames_decoded: usize,
    /// The JPEG recording's size over the H.264 one's.
    pub size_ratio: f64,
}

impl Report for VideoReport {
    fn text(&self) -> String {
        let row = |r: &VideoRow| {
            format!(
                "{:>5}: {:7.1} MB/min, {:5.2} ms/frame, PSNR {:.1} dB, {} frames skipped",
                format!("{:?}", r.codec).to_lowercase(),
                r.mb_per_min,
                r.ms_per_frame,
                r.psnr_db,
                r.skipped
            )
        };
        format!(
            "{} frames, {:.1} s of video\n{}\n{} ({} kbit/s)\nthe JPEG recording is {:.1}x the H.264 one; FFmpeg decoded {} of the {} samples in the file ({} keyframes)",
            self.frames,
            self.video_s,
            row(&self.jpeg),
            row(&self.h264),
            self.kbps,
            self.size_ratio,
            self.frames_decoded,
            self.samples_in_file,
            self.keyframes_in_file
        )
    }
}

/// The frames of a moving arm: a new sPAM setpoint every two seconds.
fn render(config: &crate::config::Config, seconds: f64) -> anyhow::Result<Vec<Frame>> {
    use crate::control::Source;
    use crate::lab::lockstep::LockstepRobot;
    use crate::servo::calibrate::CalibrationRig;
    let mut robot = LockstepRobot::new(config)?;
    let nominal = robot.model.nominal_backbone_pa();
    robot.set(nominal, [0.0; 3], Source::Manual);
    robot.wait_s(3.0);
    let poses = [
        [9_000.0, 0.0, 0.0],
        [0.0, 9_000.0, 3_000.0],
        [2_000.0, 0.0, 10_000.0],
        [0.0, 0.0, 0.0],
    ];
    let start = robot.clock_now();
    let mut frames = Vec::new();
    while robot.clock_now() - start < seconds {
        let pose = poses[((robot.clock_now() - start) / 2.0) as usize % poses.len()];
        robot.set(nominal, pose, Source::Manual);
        robot.next_frame();
        frames.push(robot.frame.clone());
    }
    Ok(frames)
}

/// An RGB frame as an OpenCV BGR image.
fn bgr(frame: &Frame) -> anyhow::Result<Mat> {
    let mut flat = Vec::new();
    crate::vision::jpeg::rgb_to_bgr(&frame.rgb, &mut flat);
    Ok(Mat::from_slice(&flat)?.reshape(3, frame.height as i32)?.try_clone()?)
}

/// Writes one recording of `frames` (with their JPEGs) the `codec` way; its size and the time
/// per frame.
fn record(
    path: &Path,
    frames: &[EncodedFrame],
    settings: VideoSettings,
    jpeg_ms: f64,
) -> anyhow::Result<(u64, f64, u64)> {
    let rec = rerun::RecordingStreamBuilder::new("softarm")
        .with_blueprint(crate::record::blueprint::layout(settings.codec))
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    let rec = Sinks(vec![rec]);
    let mut log = VideoLog::new(settings);
    let start = Instant::now();
    for f in frames {
        log.log(&rec, f)?;
    }
    let per_frame = start.elapsed().as_secs_f64() * 1e3 / frames.len().max(1) as f64;
    rec.flush().with_context(|| format!("flushing {}", path.display()))?;
    drop(rec);
    if log.failed > 0 {
        anyhow::bail!("{} frames could not be encoded", log.failed);
    }
    // The JPEG way pays for the JPEGs; the H.264 way makes one a second, paid for here.
    let jpeg_share = match settings.codec {
        VideoCodec::Jpeg => jpeg_ms,
        VideoCodec::H264 => {
            jpeg_ms / (crate::record::video::STILL_EVERY_S * f64::from(crate::record::video::FRAME_RATE_HZ))
        }
    };
    Ok((std::fs::metadata(path)?.len(), per_frame + jpeg_share, log.skipped))
}

/// `softarm bench video`.
pub fn run(config_files: &[PathBuf], args: &VideoBenchArgs) -> anyhow::Result<()> {
    if !(args.seconds >= 1.0 && args.seconds <= 600.0) {
        anyhow::bail!("--seconds must lie in [1, 600] (got {})", args.seconds);
    }
    let config = crate::config::load(config_files)?;
    let scratch = std::env::temp_dir().join(format!("softarm-bench-video-{}", std::process::id()));
    let dir = args.keep.clone().unwrap_or_else(|| scratch.clone());
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let result = measure(&config, args, &dir);
    if args.keep.is_none() {
        let _ = std::fs::remove_dir_all(&scratch);
    }
    super::emit(&result?, args.json)
}

fn measure(config: &crate::config::Config, args: &VideoBenchArgs, dir: &Path) -> anyhow::Result<VideoReport> {
    let rendered = render(config, args.seconds)?;
    let (Some(first), Some(last)) = (rendered.first(), rendered.last()) else {
        anyhow::bail!("the camera delivered no frames")
    };
    let video_s = last.time_s - first.time_s + 1.0 / f64::from(crate::record::video::FRAME_RATE_HZ);
    let mut encoder = crate::vision::jpeg::JpegEncoder::new(85);
    let start = Instant::now();
    let frames: Vec<EncodedFrame> = rendered
        .iter()
        .map(|f| {
            Ok(EncodedFrame {
                time_s: f.time_s,
                jpeg: encoder.encode(f)?,
                image: Arc::new(f.clone()),
            })
        })
        .collect::<anyhow::Result<_>>()?;
    let jpeg_ms = start.elapsed().as_secs_f64() * 1e3 / frames.len() as f64;
    let kbps = config.server.recording_video_kbps;
    let mut rows = Vec::new();
    for codec in [VideoCodec::Jpeg, VideoCodec::H264] {
        let path = dir.join(format!("softarm-bench-{}.rrd", format!("{codec:?}").to_lowercase()));
        let (bytes, ms, skipped) = record(&path, &frames, VideoSettings { codec, kbps }, jpeg_ms)?;
        rows.push(VideoRow {
            codec,
            bytes,
            mb_per_min: bytes as f64 / 1e6 / video_s * 60.0,
            ms_per_frame: ms,
            psnr_db: f64::NAN,
            skipped,
            file: args.keep.as_ref().map(|_| path),
        });
    }
    let [mut jpeg, mut h264]: [VideoRow; 2] = rows.try_into().map_err(|_| anyhow::anyhow!("two rows"))?;

    // The JPEGs' quality, decoded by OpenCV.
    let mut psnr = Vec::new();
    for (f, r) in frames.iter().zip(&rendered) {
        let decoded = opencv::imgcodecs::imdecode(&Vector::<u8>::from_slice(&f.jpeg), opencv::imgcodecs::IMREAD_COLOR)?;
        psnr.push(opencv::core::psnr(&bgr(r)?, &decoded, 255.0)?);
    }
    jpeg.psnr_db = psnr.iter().sum::<f64>() / psnr.len() as f64;

    // The H.264 stream, out of its file, decoded by FFmpeg.
    let h264_file = h264.file.clone().unwrap_or_else(|| dir.join("softarm-bench-h264.rrd"));
    let samples = crate::record::read::read_video(&h264_file)?;
    let keyframes = samples.iter().filter(|s| s.keyframe).count();
    let raw = dir.join("camera.h264");
    std::fs::write(
        &raw,
        samples
            .iter()
            .flat_map(|s| s.bytes.iter().copied())
            .collect::<Vec<u8>>(),
    )?;
    let mut capture = opencv::videoio::VideoCapture::from_file(&raw, opencv::videoio::CAP_FFMPEG)?;
    if !capture.is_opened()? {
        anyhow::bail!("FFmpeg cannot open the H.264 stream {}", raw.display());
    }
    // Each decoded frame against the rendered frame of its sample's time (both in time order:
    // one pass over the frames, skipping those the encoder skipped).
    let mut psnr = Vec::new();
    let mut decoded = Mat::default();
    let mut frames_left = rendered.iter();
    while capture.read(&mut decoded)? && !decoded.empty() {
        let Some(sample) = samples.get(psnr.len()) else { break };
        let Some(r) = frames_left.find(|f| (f.time_s - sample.time_s).abs() < 1e-6) else {
            anyhow::bail!("a sample at {} s, when no frame was rendered", sample.time_s)
        };
        psnr.push(opencv::core::psnr(&bgr(r)?, &decoded, 255.0)?);
    }
    h264.psnr_db = psnr.iter().sum::<f64>() / psnr.len().max(1) as f64;
    Ok(VideoReport {
        frames: frames.len(),
        video_s,
        kbps,
        size_ratio: jpeg.bytes as f64 / h264.bytes.max(1) as f64,
        jpeg,
        h264,
        samples_in_file: samples.len(),
        keyframes_in_file: keyframes,
        frames_decoded: psnr.len(),
    })
}
