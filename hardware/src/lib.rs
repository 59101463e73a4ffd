//! softarm-hardware: everything about the physical sPAM soft continuum robot.
//!
//! The paper's models live in [`model`]; the robot's description in [`config`].
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod config;
pub mod model;
