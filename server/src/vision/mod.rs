//! Image work with OpenCV: JPEG encoding now; tracking and feature detection with the servo.

pub mod features;
pub mod jpeg;
pub mod tracker;
