//! Image work with OpenCV: JPEG encoding, colour features, and the feature trackers the servo uses.

pub mod features;
pub mod jpeg;
pub mod tracker;
