//! Image work with OpenCV: JPEG encoding, colour features, the feature trackers the servo uses,
//! and whole-image shifts (phase correlation) for the calibration; [`ImagePoint`], a pixel
//! checked once against the image.

pub mod features;
pub mod jpeg;
pub mod shift;
pub mod tracker;

/// A pixel known to lie inside the camera's image: checked once where it enters (a click, a
/// REST call, a script) and trusted from then on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImagePoint {
    u: f64,
    v: f64,
}

/// A pixel outside the image (or not a number).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("(u, v) must lie inside the {width}x{height} image (got ({u}, {v}))")]
pub struct OutsideImage {
    pub u: f64,
    pub v: f64,
    pub width: u32,
    pub height: u32,
}

impl ImagePoint {
    pub fn inside(u: f64, v: f64, width: u32, height: u32) -> Result<Self, OutsideImage> {
        let inside = u.is_finite()
            && v.is_finite()
            && (0.0..f64::from(width)).contains(&u)
            && (0.0..f64::from(height)).contains(&v);
        if inside {
            Ok(Self { u, v })
        } else {
            Err(OutsideImage { u, v, width, height })
        }
    }

    pub fn u(&self) -> f64 {
        self.u
    }

    pub fn v(&self) -> f64 {
        self.v
    }
}
