//! `[rig]`: the real robot's I/O in the config, the Modbus map and the camera, and what the
//! console takes from it (the link's map, its staleness limits).

use crate::capture::CameraConfig;
use crate::control::LinkLimits;
use serde::Deserialize;
use softarm_modbus::map::{GripperMap, LinkConfig, SensorMap, SupplyMap, ValveMap};
use softarm_modbus::RigMap;

/// `[rig]`: the real robot's I/O. See `config/hardware.toml` and docs/interface.md "Real hardware".
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    pub modbus: LinkConfig,
    pub sensors: SensorMap,
    pub valves: ValveMap,
    #[serde(default)]
    pub supply: Option<SupplyMap>,
    #[serde(default)]
    pub gripper: Option<GripperMap>,
    pub camera: CameraConfig,
}

impl RigConfig {
    pub fn map(&self) -> RigMap {
        RigMap {
            link: self.modbus.clone(),
            sensors: self.sensors.clone(),
            valves: self.valves.clone(),
            supply: self.supply,
            gripper: self.gripper,
        }
    }

    pub fn validate(&self) -> Result<(), softarm_hardware::config::ConfigError> {
        self.map().validate()?;
        self.camera.validate()
    }

    pub fn link_limits(&self) -> LinkLimits {
        LinkLimits {
            stale_after_s: self.modbus.stale_after_s,
            link_timeout_s: self.modbus.link_timeout_s,
        }
    }
}
