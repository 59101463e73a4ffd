//! The chambers' pressure sensor, the NXP MPX5100DP, as both sides of the wire see it: the
//! simulator makes its output voltage, and the DAQ side (`softarm-modbus`, `doctor`'s offsets)
//! turns a voltage back into pascals. One home for its transfer function and its valid range.

/// Output volts per kPa of gauge pressure, per volt of supply.
pub const VOLTS_PER_KPA_PER_SUPPLY_V: f64 = 0.009;
/// Output at zero pressure, per volt of supply.
pub const OFFSET_PER_SUPPLY_V: f64 = 0.04;

/// An output outside these fractions of the supply is an open wire, a short or a rail (0.1 V ..
/// 4.9 V at 5 V): not a pressure.
pub const VALID_FRACTION: (f64, f64) = (0.02, 0.98);

/// The transfer function: Vout = Vs (0.009 P[kPa] + 0.04).
pub fn volts(gauge_pa: f64, supply_v: f64) -> f64 {
    supply_v * (VOLTS_PER_KPA_PER_SUPPLY_V * gauge_pa * 1e-3 + OFFSET_PER_SUPPLY_V)
}

/// Its inverse, as the DAQ side applies it.
pub fn pascals(volts: f64, supply_v: f64) -> f64 {
    (volts / supply_v - OFFSET_PER_SUPPLY_V) / VOLTS_PER_KPA_PER_SUPPLY_V * 1e3
}

/// Volts per pascal at this supply: how a pressure error or noise shows in the output.
pub fn volts_per_pa(supply_v: f64) -> f64 {
    VOLTS_PER_KPA_PER_SUPPLY_V * 1e-3 * supply_v
}

/// Whether an output of `volts` at this supply is a reading at all.
pub fn valid(volts: f64, supply_v: f64) -> bool {
    let fraction = volts / supply_v;
    volts.is_finite() && (VALID_FRACTION.0..=VALID_FRACTION.1).contains(&fraction)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_transfer_function_round_trips_and_knows_its_rails() {
        assert!((volts(0.0, 5.0) - 0.2).abs() < 1e-12);
        assert!((volts(100e3, 5.0) - 4.7).abs() < 1e-12);
        assert!((pascals(volts(12_345.0, 5.0), 5.0) - 12_345.0).abs() < 1e-9);
        assert!((volts(1000.0, 5.0) - volts(0.0, 5.0) - 1000.0 * volts_per_pa(5.0)).abs() < 1e-12);
        assert!(valid(0.2, 5.0) && valid(4.89, 5.0));
        assert!(!valid(0.05, 5.0) && !valid(4.95, 5.0) && !valid(f64::NAN, 5.0));
    }
}
