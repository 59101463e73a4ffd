//! A map's validation: register types on bit tables, outputs on read-only tables, overlaps,
//! voltages and the link's settings, each error naming the offending key.

use super::*;

impl RigMap {
    /// Checks the map: register types on bit tables, outputs on read-only tables, overlaps,
    /// voltages, and the link's settings. The error names the offending key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let l = &self.link;
        match l.transport {
            Transport::Tcp => {
                let Some(a) = l.address.as_deref() else {
                    return Err(ConfigError::new(
                        "rig.modbus.address",
                        "tcp needs address = \"HOST:PORT\"",
                    ));
                };
                if a.rsplit_once(':')
                    .and_then(|(h, p)| (!h.is_empty()).then_some(p))
                    .and_then(|p| p.parse::<u16>().ok())
                    .is_none()
                {
                    return Err(ConfigError::new(
                        "rig.modbus.address",
                        format!("must be HOST:PORT, like 192.168.1.50:502 (got {a:?})"),
                    ));
                }
            }
            Transport::Rtu => {
                if l.device.is_none() {
                    return Err(ConfigError::new(
                        "rig.modbus.device",
                        "rtu needs device = \"/dev/ttyUSB0\" (the serial port)",
                    ));
                }
                if l.baud == 0 {
                    return Err(ConfigError::new("rig.modbus.baud", "must be > 0"));
                }
                if !matches!(l.stop_bits, 1 | 2) {
                    return Err(ConfigError::new("rig.modbus.stop_bits", "must be 1 or 2"));
                }
            }
        }
        if l.unit_id == 0 || l.unit_id > 247 {
            return Err(ConfigError::new("rig.modbus.unit_id", "must lie within 1..=247"));
        }
        if l.timeout_ms == 0 || l.timeout_ms > 10_000 {
            return Err(ConfigError::new("rig.modbus.timeout_ms", "must lie within 1..=10000"));
        }
        if !(l.stale_after_s.is_finite() && l.stale_after_s > 0.0) {
            return Err(ConfigError::new("rig.modbus.stale_after_s", "must be > 0"));
        }
        if !(l.link_timeout_s.is_finite() && l.link_timeout_s > l.stale_after_s) {
            return Err(
                ConfigError::new("rig.modbus.link_timeout_s", "must be longer than stale_after_s")
                    .and("rig.modbus.stale_after_s"),
            );
        }
        if !(self.sensors.supply_v.is_finite() && self.sensors.supply_v > 0.0) {
            return Err(ConfigError::new("rig.sensors.supply_v", "must be > 0"));
        }
        if let Some(w) = &l.watchdog {
            for (i, write) in w.writes.iter().enumerate() {
                let key = format!("rig.modbus.watchdog.writes[{i}]");
                write.channel().validate(&key)?;
                if !write.table.writable() {
                    return Err(ConfigError::new(
                        format!("{key}.table"),
                        format!("the {} table is read-only", write.table.name()),
                    ));
                }
                if !write.value.is_finite() {
                    return Err(ConfigError::new(format!("{key}.value"), "must be finite"));
                }
            }
        }
        for c in Chamber::ALL {
            let (inlet, exhaust) = self.valves.pair(c);
            for (v, side) in [(inlet, "inlet"), (exhaust, "exhaust")] {
                let key = format!("rig.valves.{}_{side}", c.name());
                if !v.min_v.is_finite() {
                    return Err(ConfigError::new(format!("{key}.min_v"), "must be finite"));
                }
                if !(v.max_v.is_finite() && v.min_v != v.max_v) {
                    return Err(ConfigError::new(
                        format!("{key}.max_v"),
                        format!("must be finite and differ from {key}.min_v"),
                    )
                    .and(format!("{key}.min_v")));
                }
                if v.table.is_bits() {
                    return Err(ConfigError::new(
                        format!("{key}.table"),
                        "a proportional valve needs a holding register, not a bit",
                    ));
                }
            }
        }
        if let Some(g) = &self.gripper {
            if !g.holding_below_kpa.is_finite() {
                return Err(ConfigError::new("rig.gripper.holding_below_kpa", "must be finite"));
            }
        }
        let channels = self.channels();
        for nc in &channels {
            nc.channel.validate(&nc.key)?;
            if nc.output && !nc.channel.table.writable() {
                return Err(ConfigError::new(
                    format!("{}.table", nc.key),
                    format!("an output cannot be in the read-only {} table", nc.channel.table.name()),
                ));
            }
        }
        for sensor in channels
            .iter()
            .filter(|c| c.key.starts_with("rig.sensors") || c.key.ends_with("vacuum_sensor"))
        {
            if sensor.channel.table.is_bits() {
                return Err(ConfigError::new(
                    format!("{}.table", sensor.key),
                    "an analog input needs a register table (input or holding)",
                ));
            }
        }
        for (i, a) in channels.iter().enumerate() {
            for b in &channels[i + 1..] {
                if a.channel.table == b.channel.table {
                    let (a0, a1) = (
                        u32::from(a.channel.address),
                        u32::from(a.channel.address) + u32::from(a.channel.width()),
                    );
                    let (b0, b1) = (
                        u32::from(b.channel.address),
                        u32::from(b.channel.address) + u32::from(b.channel.width()),
                    );
                    if a0 < b1 && b0 < a1 {
                        return Err(ConfigError::new(
                            format!("{}.address", b.key),
                            format!("overlaps {} ({} {}..{})", a.key, a.channel.table.name(), a0, a1 - 1),
                        )
                        .and(format!("{}.address", a.key)));
                    }
                }
            }
        }
        Ok(())
    }
}
