//! The eye-in-hand visual servo (paper Section V): the image Jacobian of Eq. (19), its
//! calibration (at the servo's rest pose; see `calibrate`), its schedule with the pressures by
//! the paper's model (`schedule`), and the control law delta p = -lambda(|e|) J+ e.
//!
//! J's null space is roughly equal pressure on all three sPAMs, so after each step the smallest
//! pressure is shifted back to zero: the least-pressure way to hold the same bend. A guarded
//! Broyden update corrects J as the arm moves away from straight.
//!
//! By concept: [`config`] (`[servo]`), [`jacobian`] (J and its pseudo-inverse), [`schedule`]
//! (J at other pressures), [`law`] (one frame's step), [`calibrate`] (measuring J), [`session`]
//! (a tracker and the law on one target), [`service`] (the servo's thread and its requests).

pub mod body;
pub mod calibrate;
pub mod config;
pub mod jacobian;
pub mod jog;
pub mod law;
pub mod plan;
pub mod schedule;
pub mod service;
pub mod session;

pub use config::{LawKind, ServoConfig};

/// What can stop a servo run or a calibration. Handled once: the servo thread turns it into an
/// event and its status; the API answers a failed calibration with it.
#[derive(Debug, thiserror::Error)]
pub enum ServoError {
    #[error("image processing failed: {0}")]
    Vision(#[from] opencv::Error),
    #[error("no camera frame: {0}")]
    Camera(String),
    #[error("calibration interrupted: {0}")]
    Interrupted(&'static str),
    #[error("calibration found a singular Jacobian {0:?}: did the camera see the arm move?")]
    Singular([[f64; 3]; 2]),
    #[error("cannot calibrate during an e-stop or a fault")]
    Halted,
    #[error("calibration dropped: {0}")]
    Dropped(&'static str),
}
pub use jacobian::ImageJacobian;
pub use law::{LawStep, ServoLaw, ServoState};
