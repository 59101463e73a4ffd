//! Image work with OpenCV: JPEG encoding, colour features, the feature trackers the servo uses,
//! and whole-image shifts (phase correlation) for the calibration.

pub mod features;
pub mod jpeg;
pub mod shift;
pub mod tracker;
