//! The paper's robot as config/default.toml describes it, for the model tests.
#![allow(dead_code, clippy::unwrap_used)]

use softarm_hardware::config::RobotConfig;
use softarm_hardware::model::{ArmParams, RobotModel};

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
