//! The paper's robot as config/default.toml describes it, for the model tests, and the simulator
//! on it, driven on the virtual clock.
#![allow(dead_code, clippy::unwrap_used)]

use softarm_hardware::config::RobotConfig;
use softarm_hardware::model::{ArmParams, RobotModel};
use softarm_hardware::rig::{Chamber, Pneumatics, ValveCommand, VirtualClock};
use softarm_hardware::sim::SimHandle;
use std::sync::Arc;

pub fn default_robot() -> RobotConfig {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/default.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    table["robot"].clone().try_into().unwrap()
}

pub fn model() -> RobotModel {
    RobotModel::new(&default_robot()).unwrap()
}

pub fn nominal_params() -> ArmParams {
    let m = model();
    m.params_at(m.nominal_backbone_pa()).unwrap()
}

pub fn default_sim() -> softarm_hardware::sim::config::SimConfig {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/default.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    table["sim"].clone().try_into().unwrap()
}

/// The simulator on the default robot and scene, on a virtual clock of its own.
pub fn new_sim() -> (SimHandle, Arc<VirtualClock>) {
    let clock = VirtualClock::new();
    (SimHandle::new(&model(), &default_sim(), clock.clone()), clock)
}

/// Runs `seconds` of a 500 Hz loop that sends the same valve commands every cycle.
pub fn run(sim: &mut SimHandle, clock: &VirtualClock, seconds: f64, cmd: [ValveCommand; 4]) {
    for _ in 0..(seconds * 500.0).round() as usize {
        clock.advance(0.002);
        sim.read_pressures().unwrap();
        sim.write_valves(&cmd).unwrap();
    }
}

pub fn only(chamber: Chamber, c: ValveCommand) -> [ValveCommand; 4] {
    let mut cmd = [ValveCommand::HOLD; 4];
    cmd[chamber.index()] = c;
    cmd
}
