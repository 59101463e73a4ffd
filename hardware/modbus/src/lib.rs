//! softarm's real DAQ backend: the rig's four pressure sensors, eight proportional valves, the
//! master supply valve and the vacuum, over Modbus TCP or RTU (tokio-modbus).
//!
//! - [`map`]: the `[rig]` register map from the config, validated with its keys named.
//! - [`codec`]: values to and from registers, and which channels share a transaction.
//! - [`link`]: the I/O thread that owns the connection, and [`ModbusRig`], the control loop's
//!   view of it: the newest readings with their time, the newest commands.

pub mod codec;
pub mod link;
pub mod map;

pub use link::{LinkError, LinkMonitor, LinkStatus, ModbusRig};
pub use map::RigMap;
