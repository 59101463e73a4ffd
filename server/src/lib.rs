//! softarm-server: the operator console for the sPAM soft continuum robot.
//!
//! [`config`] loads the TOML config, [`cli`] is the `softarm` command line, [`api`] the HTTP side.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod api;
pub mod args;
pub mod camera;
pub mod capture;
pub mod cli;
pub mod config;
pub mod control;
pub mod durable;
pub mod events;
pub mod lab;
pub mod progress;
pub mod record;
pub mod rig_config;
pub mod robot;
pub mod servo;
pub mod simulator;
pub mod vision;
