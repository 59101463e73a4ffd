//! The lab: benchmarks and experiments behind the CLI, never part of `serve`. Each bench prints
//! its figures against a baseline measured in the same run, from one typed report.

pub mod modbus;
