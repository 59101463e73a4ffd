//! Image work with OpenCV: JPEG encoding now; tracking and feature detection with the servo.

pub mod jpeg;
