//! The `[rig]` register map: where each sensor, valve, the supply and the vacuum live on the
//! DAQ, how their raw values scale, and the link's own settings. Typed with serde
//! (`deny_unknown_fields`) and validated, so that a bad map is refused with its key named.

use serde::Deserialize;
use softarm_hardware::config::ConfigError;
use softarm_hardware::rig::Chamber;
use std::path::PathBuf;

mod validate;

/// The four Modbus data tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Table {
    /// Read-only 16-bit registers (function 4).
    Input,
    /// Read-write 16-bit registers (functions 3, 6, 16).
    Holding,
    /// Read-write bits (functions 1, 5, 15).
    Coil,
    /// Read-only bits (function 2).
    Discrete,
}

impl Table {
    pub fn name(self) -> &'static str {
        match self {
            Table::Input => "input",
            Table::Holding => "holding",
            Table::Coil => "coil",
            Table::Discrete => "discrete",
        }
    }

    pub fn is_bits(self) -> bool {
        matches!(self, Table::Coil | Table::Discrete)
    }

    pub fn writable(self) -> bool {
        matches!(self, Table::Holding | Table::Coil)
    }
}

/// How a value is laid out in 16-bit registers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RegisterType {
    U16,
    I16,
    U32,
    F32,
}

impl RegisterType {
    /// Registers the value occupies.
    pub fn words(self) -> u16 {
        match self {
            RegisterType::U16 | RegisterType::I16 => 1,
            RegisterType::U32 | RegisterType::F32 => 2,
        }
    }
}

/// Which 16-bit half of a 32-bit value comes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WordOrder {
    /// High word first (Modbus convention; LabJack, Advantech).
    #[default]
    Big,
    /// Low word first.
    Little,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    #[default]
    Tcp,
    Rtu,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Parity {
    #[default]
    None,
    Even,
    Odd,
}

fn one() -> f64 {
    1.0
}

/// One value on the device: `value = raw * scale + offset` when read, and
/// `raw = (value - offset) / scale` when written.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Channel {
    pub table: Table,
    pub address: u16,
    /// Registers only; a bit table holds one bit per address.
    #[serde(rename = "type", default)]
    pub kind: Option<RegisterType>,
    #[serde(default = "one")]
    pub scale: f64,
    #[serde(default)]
    pub offset: f64,
}

impl Channel {
    /// The register type (u16 when unset); `None` for a bit.
    pub fn register_type(&self) -> Option<RegisterType> {
        (!self.table.is_bits()).then(|| self.kind.unwrap_or(RegisterType::U16))
    }

    /// Addresses it occupies in its table.
    pub fn width(&self) -> u16 {
        self.register_type().map_or(1, RegisterType::words)
    }

    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        if self.table.is_bits() && self.kind.is_some() {
            return Err(ConfigError::new(
                format!("{key}.type"),
                format!("a {} holds one bit; type applies to registers only", self.table.name()),
            ));
        }
        if u32::from(self.address) + u32::from(self.width()) > 65536 {
            return Err(ConfigError::new(
                format!("{key}.address"),
                "runs past the last Modbus address, 65535",
            ));
        }
        if !(self.scale.is_finite() && self.scale != 0.0) {
            return Err(ConfigError::new(format!("{key}.scale"), "must be finite and non-zero"));
        }
        if !self.offset.is_finite() {
            return Err(ConfigError::new(format!("{key}.offset"), "must be finite"));
        }
        Ok(())
    }
}

/// A proportional valve's analog output: opening `u` in [0, 1] is written as the voltage
/// `min_v + u (max_v - min_v)`, through the channel's scale and offset.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValveChannel {
    pub table: Table,
    pub address: u16,
    #[serde(rename = "type", default)]
    pub kind: Option<RegisterType>,
    #[serde(default = "one")]
    pub scale: f64,
    #[serde(default)]
    pub offset: f64,
    pub min_v: f64,
    pub max_v: f64,
}

impl ValveChannel {
    pub fn channel(&self) -> Channel {
        Channel {
            table: self.table,
            address: self.address,
            kind: self.kind,
            scale: self.scale,
            offset: self.offset,
        }
    }

    /// Volts for an opening in [0, 1].
    pub fn volts(&self, opening: f64) -> f64 {
        let u = if opening.is_finite() {
            opening.clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.min_v + u * (self.max_v - self.min_v)
    }

    /// The opening that these volts command.
    pub fn opening(&self, volts: f64) -> f64 {
        ((volts - self.min_v) / (self.max_v - self.min_v)).clamp(0.0, 1.0)
    }
}

/// `[rig.sensors]`: the four MPX5100DP outputs, in volts after scaling.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorMap {
    /// The sensors' supply: V = supply_v (0.009 P_kPa + 0.04).
    pub supply_v: f64,
    pub backbone: Channel,
    pub spam1: Channel,
    pub spam2: Channel,
    pub spam3: Channel,
}

impl SensorMap {
    pub fn channel(&self, chamber: Chamber) -> &Channel {
        [&self.backbone, &self.spam1, &self.spam2, &self.spam3][chamber.index()]
    }
}

/// `[rig.valves]`: an inlet and an exhaust per chamber.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValveMap {
    pub backbone_inlet: ValveChannel,
    pub backbone_exhaust: ValveChannel,
    pub spam1_inlet: ValveChannel,
    pub spam1_exhaust: ValveChannel,
    pub spam2_inlet: ValveChannel,
    pub spam2_exhaust: ValveChannel,
    pub spam3_inlet: ValveChannel,
    pub spam3_exhaust: ValveChannel,
}

impl ValveMap {
    /// (inlet, exhaust) of a chamber.
    pub fn pair(&self, chamber: Chamber) -> (&ValveChannel, &ValveChannel) {
        match chamber {
            Chamber::Backbone => (&self.backbone_inlet, &self.backbone_exhaust),
            Chamber::Spam1 => (&self.spam1_inlet, &self.spam1_exhaust),
            Chamber::Spam2 => (&self.spam2_inlet, &self.spam2_exhaust),
            Chamber::Spam3 => (&self.spam3_inlet, &self.spam3_exhaust),
        }
    }
}

/// `[rig.supply]`: the master supply valve, a binary output (a coil, or a holding register
/// written 1 or 0). Closed at start, on exit, e-stop, a lost link and any latched fault.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupplyMap {
    pub valve: Channel,
}

fn hold_threshold() -> f64 {
    -20.0
}

/// `[rig.gripper]`: the vacuum solenoid and an optional vacuum sensor.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperMap {
    pub vacuum: Channel,
    /// Seal feedback in kPa (gauge, negative under vacuum).
    #[serde(default)]
    pub vacuum_sensor: Option<Channel>,
    /// A reading at or below this, kPa, means the cup holds something.
    #[serde(default = "hold_threshold")]
    pub holding_below_kpa: f64,
}

/// One register write, used to configure the device (its output watchdog).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegisterWrite {
    pub table: Table,
    pub address: u16,
    #[serde(rename = "type", default)]
    pub kind: Option<RegisterType>,
    pub value: f64,
}

impl RegisterWrite {
    pub fn channel(&self) -> Channel {
        Channel {
            table: self.table,
            address: self.address,
            kind: self.kind,
            scale: 1.0,
            offset: 0.0,
        }
    }
}

/// `[rig.modbus.watchdog]`: writes, in order, that arm the device's own output watchdog, so
/// that the DAQ falls back to safe outputs when the console stops talking to it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WatchdogConfig {
    pub writes: Vec<RegisterWrite>,
}

fn default_unit() -> u8 {
    1
}
fn default_baud() -> u32 {
    115_200
}
fn default_stop_bits() -> u8 {
    1
}
fn default_timeout_ms() -> u64 {
    20
}
fn default_stale() -> f64 {
    0.05
}
fn default_link_timeout() -> f64 {
    0.3
}

/// `[rig.modbus]`: the link.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    #[serde(default)]
    pub transport: Transport,
    /// tcp: host:port.
    #[serde(default)]
    pub address: Option<String>,
    /// rtu: the serial device.
    #[serde(default)]
    pub device: Option<PathBuf>,
    #[serde(default = "default_baud")]
    pub baud: u32,
    #[serde(default)]
    pub parity: Parity,
    #[serde(default = "default_stop_bits")]
    pub stop_bits: u8,
    #[serde(default = "default_unit")]
    pub unit_id: u8,
    /// Per transaction; a late answer is a stale reading.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
    #[serde(default)]
    pub word_order: WordOrder,
    /// A reading older than this is stale: the loop holds its valves.
    #[serde(default = "default_stale")]
    pub stale_after_s: f64,
    /// Stale this long in a row is a `sensor_link` fault that vents.
    #[serde(default = "default_link_timeout")]
    pub link_timeout_s: f64,
    #[serde(default)]
    pub watchdog: Option<WatchdogConfig>,
}

/// The whole map of the rig's I/O.
#[derive(Debug, Clone, PartialEq)]
pub struct RigMap {
    pub link: LinkConfig,
    pub sensors: SensorMap,
    pub valves: ValveMap,
    pub supply: Option<SupplyMap>,
    pub gripper: Option<GripperMap>,
}

/// A named channel of the map, for validation and for messages.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedChannel {
    pub key: String,
    pub channel: Channel,
    pub output: bool,
}

impl RigMap {
    /// Every channel with its config key (`rig.sensors.spam1`), reads then writes.
    pub fn channels(&self) -> Vec<NamedChannel> {
        let mut out = Vec::new();
        for c in Chamber::ALL {
            out.push(NamedChannel {
                key: format!("rig.sensors.{}", c.name()),
                channel: *self.sensors.channel(c),
                output: false,
            });
        }
        for c in Chamber::ALL {
            let (inlet, exhaust) = self.valves.pair(c);
            out.push(NamedChannel {
                key: format!("rig.valves.{}_inlet", c.name()),
                channel: inlet.channel(),
                output: true,
            });
            out.push(NamedChannel {
                key: format!("rig.valves.{}_exhaust", c.name()),
                channel: exhaust.channel(),
                output: true,
            });
        }
        if let Some(s) = &self.supply {
            out.push(NamedChannel {
                key: "rig.supply.valve".into(),
                channel: s.valve,
                output: true,
            });
        }
        if let Some(g) = &self.gripper {
            out.push(NamedChannel {
                key: "rig.gripper.vacuum".into(),
                channel: g.vacuum,
                output: true,
            });
            if let Some(v) = g.vacuum_sensor {
                out.push(NamedChannel {
                    key: "rig.gripper.vacuum_sensor".into(),
                    channel: v,
                    output: false,
                });
            }
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn map(extra: &str) -> Result<RigMap, ConfigError> {
        let text = format!(
            r#"
[modbus]
address = "127.0.0.1:5020"
[sensors]
supply_v = 5.0
backbone = {{ table = "input", address = 0, type = "f32" }}
spam1 = {{ table = "input", address = 2, type = "f32" }}
spam2 = {{ table = "input", address = 4, type = "f32" }}
spam3 = {{ table = "input", address = 6, type = "f32" }}
[valves]
backbone_inlet = {{ table = "holding", address = 1000, type = "f32", min_v = 0.0, max_v = 5.0 }}
backbone_exhaust = {{ table = "holding", address = 1002, type = "f32", min_v = 0.0, max_v = 5.0 }}
spam1_inlet = {{ table = "holding", address = 1004, type = "f32", min_v = 0.0, max_v = 5.0 }}
spam1_exhaust = {{ table = "holding", address = 1006, type = "f32", min_v = 0.0, max_v = 5.0 }}
spam2_inlet = {{ table = "holding", address = 1008, type = "f32", min_v = 0.0, max_v = 5.0 }}
spam2_exhaust = {{ table = "holding", address = 1010, type = "f32", min_v = 0.0, max_v = 5.0 }}
spam3_inlet = {{ table = "holding", address = 1012, type = "f32", min_v = 0.0, max_v = 5.0 }}
spam3_exhaust = {{ table = "holding", address = 1014, type = "f32", min_v = 0.0, max_v = 5.0 }}
{extra}
"#
        );
        #[derive(Deserialize)]
        struct T {
            modbus: LinkConfig,
            sensors: SensorMap,
            valves: ValveMap,
            supply: Option<SupplyMap>,
            gripper: Option<GripperMap>,
        }
        let t: T = toml::from_str(&text).map_err(|e| ConfigError::new("toml", e.to_string()))?;
        let m = RigMap {
            link: t.modbus,
            sensors: t.sensors,
            valves: t.valves,
            supply: t.supply,
            gripper: t.gripper,
        };
        m.validate()?;
        Ok(m)
    }

    #[test]
    fn a_good_map_passes_and_bad_ones_name_their_key() {
        map("[supply]\nvalve = { table = \"coil\", address = 1 }\n[gripper]\nvacuum = { table = \"coil\", address = 0 }").unwrap();
        let e = map("[supply]\nvalve = { table = \"coil\", address = 1, type = \"f32\" }").unwrap_err();
        assert_eq!(e.key, "rig.supply.valve.type", "{e}");
        let e = map("[supply]\nvalve = { table = \"holding\", address = 1003 }").unwrap_err();
        assert_eq!(e.key, "rig.supply.valve.address", "{e}");
        assert!(e.reason.contains("rig.valves.backbone_exhaust"), "{e}");
        let e = map("[supply]\nvalve = { table = \"discrete\", address = 3 }").unwrap_err();
        assert_eq!(e.key, "rig.supply.valve.table", "{e}");
        let e = map("[supply]\nvalve = { table = \"register\", address = 3 }").unwrap_err();
        assert!(e.reason.contains("unknown variant"), "{e}");
        let e = map(
            "[gripper]\nvacuum = { table = \"coil\", address = 0 }\nvacuum_sensor = { table = \"coil\", address = 9 }",
        )
        .unwrap_err();
        assert_eq!(e.key, "rig.gripper.vacuum_sensor.table", "{e}");
    }
}
