//! JPEG encoding of camera frames with OpenCV (libjpeg-turbo), once per frame for every consumer.

use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use softarm_hardware::rig::Frame;

/// OpenCV wants BGR: `out` becomes `rgb` with each pixel's red and blue swapped.
pub fn rgb_to_bgr(rgb: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend(rgb.chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]));
}

/// Reuses its buffers from frame to frame.
#[derive(Debug, Default)]
pub struct JpegEncoder {
    bgr: Vec<u8>,
    out: Vector<u8>,
    params: Vector<i32>,
}

impl JpegEncoder {
    pub fn new(quality: i32) -> Self {
        let params = Vector::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, quality.clamp(1, 100)]);
        Self {
            bgr: Vec::new(),
            out: Vector::new(),
            params,
        }
    }

    /// Encodes an RGB frame; returns the JPEG bytes.
    pub fn encode(&mut self, frame: &Frame) -> opencv::Result<Vec<u8>> {
        let expected = frame.width as usize * frame.height as usize * 3;
        if frame.rgb.len() != expected || expected == 0 {
            return Err(opencv::Error::new(
                opencv::core::StsBadSize,
                format!("frame has {} bytes, expected {expected}", frame.rgb.len()),
            ));
        }
        rgb_to_bgr(&frame.rgb, &mut self.bgr);
        let flat = Mat::from_slice(&self.bgr)?;
        let image = flat.reshape(3, frame.height as i32)?;
        opencv::imgcodecs::imencode(".jpg", &image, &mut self.out, &self.params)?;
        Ok(self.out.to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encodes_and_decodes_a_frame() {
        let (w, h) = (64u32, 48u32);
        let rgb: Vec<u8> = (0..w * h).flat_map(|i| [(i % 256) as u8, 100, 200]).collect();
        let frame = Frame {
            seq: 1,
            time_s: 0.0,
            width: w,
            height: h,
            rgb,
        };
        let jpeg = JpegEncoder::new(90).encode(&frame).unwrap();
        assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
        let decoded =
            opencv::imgcodecs::imdecode(&Vector::<u8>::from_slice(&jpeg), opencv::imgcodecs::IMREAD_COLOR).unwrap();
        assert_eq!((decoded.cols(), decoded.rows()), (64, 48));
        let bad = Frame {
            width: 10,
            height: 10,
            rgb: vec![0; 5],
            ..Frame::default()
        };
        assert!(JpegEncoder::new(90).encode(&bad).is_err());
    }
}
