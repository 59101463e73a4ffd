//! softarm-hardware: everything about the physical sPAM soft continuum robot.
//!
//! The paper's models live in [`model`], the robot's description in [`config`], the traits the
//! control loop drives in [`rig`], the pressure sensor in [`sensor`], and the simulated robot behind them in [`sim`].
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod config;
pub mod model;
pub mod rig;
pub mod sensor;
pub mod seqlock;
pub mod sim;
