//! Simulated pneumatics: ISO 6358 valve flow, ideal-gas chambers whose volume follows the film
//! tube's inflation, and the MPX5100DP sensor chain (transfer function, noise, ADC).
//!
//! Exhaust flow is driven by the chamber's small excess over atmosphere, so at low pressure a
//! chamber deflates more slowly than it inflates, as real ones do.

use super::config::PneumaticsConfig;
use crate::rig::ValveCommand;

/// Specific gas constant of air, J/(kg K).
const R_AIR: f64 = 287.05;
/// ISO 6358 reference density (ANR: 20 C, 100 kPa), kg/m^3.
const RHO0: f64 = 1.185;
/// ISO 6358 reference temperature, K.
const T0: f64 = 293.15;
/// Above this pressure ratio the flow is treated as laminar, linear in the pressure drop; this
/// replaces the infinite slope of the subsonic formula at r -> 1, as ISO 6358-1:2013 does.
const LAMINAR_RATIO: f64 = 0.995;

/// ISO 6358 mass flow (kg/s) through conductance `c` (m^3/(s Pa)) from `p_up` to `p_down`, absolute Pa.
pub fn iso6358_mass_flow(c: f64, b: f64, p_up: f64, p_down: f64, temperature_k: f64) -> f64 {
    if p_up <= p_down || c <= 0.0 {
        return 0.0;
    }
    let subsonic = |r: f64| {
        if r <= b {
            1.0
        } else {
            (1.0 - ((r - b) / (1.0 - b)).powi(2)).max(0.0).sqrt()
        }
    };
    let r = p_down / p_up;
    let psi = if r > LAMINAR_RATIO {
        subsonic(LAMINAR_RATIO) * (1.0 - r) / (1.0 - LAMINAR_RATIO)
    } else {
        subsonic(r)
    };
    c * RHO0 * p_up * (T0 / temperature_k).sqrt() * psi
}

/// One chamber: air mass, volume and the two valves feeding it.
#[derive(Debug, Clone)]
pub struct ChamberSim {
    /// Absolute pressure, Pa.
    pub pressure_abs: f64,
    /// Valve openings after the spool lag, [0, 1].
    pub inlet: f64,
    pub exhaust: f64,
    pub commanded: ValveCommand,
    pub volume_full_m3: f64,
    /// Extra conductance to atmosphere from a leak, m^3/(s Pa).
    pub leak_conductance: f64,
    /// A stuck valve ignores its command and stays at this opening.
    pub inlet_stuck: Option<f64>,
    pub exhaust_stuck: Option<f64>,
}

impl ChamberSim {
    pub fn new(volume_full_m3: f64, atmosphere_pa: f64) -> Self {
        Self {
            pressure_abs: atmosphere_pa,
            inlet: 0.0,
            exhaust: 0.0,
            commanded: ValveCommand::HOLD,
            volume_full_m3,
            leak_conductance: 0.0,
            inlet_stuck: None,
            exhaust_stuck: None,
        }
    }

    pub fn gauge_pa(&self, cfg: &PneumaticsConfig) -> f64 {
        self.pressure_abs - cfg.atmosphere_pa
    }

    /// The volume at a gauge pressure: dead volume plus a film tube that fills as it inflates.
    fn volume(&self, gauge: f64, cfg: &PneumaticsConfig) -> (f64, f64) {
        let x = gauge.max(0.0) / cfg.inflation_pressure_pa;
        let fill = 1.0 - (-x).exp();
        let d_fill = if gauge > 0.0 {
            (-x).exp() / cfg.inflation_pressure_pa
        } else {
            0.0
        };
        (
            cfg.dead_volume_m3 + self.volume_full_m3 * fill,
            self.volume_full_m3 * d_fill,
        )
    }

    /// Advances the chamber by `dt` s. `supply_gauge_pa` is the line behind the inlets: None
    /// with the master supply valve closed (the inlet opens onto a sealed line: nothing flows
    /// through it either way), else its pressure (the regulated supply, or atmosphere when the
    /// supply has failed: then an open inlet lets the chamber out backwards).
    pub fn step(&mut self, dt: f64, cfg: &PneumaticsConfig, supply_gauge_pa: Option<f64>) {
        let lag = (dt / cfg.valve_time_constant_s).min(1.0);
        let cmd = self.commanded.clamped();
        self.inlet += lag * (self.inlet_stuck.unwrap_or(cmd.inlet) - self.inlet);
        self.exhaust += lag * (self.exhaust_stuck.unwrap_or(cmd.exhaust) - self.exhaust);
        let supply = cfg.atmosphere_pa + supply_gauge_pa.unwrap_or(cfg.supply_pressure_pa);
        let (c, b, t) = (cfg.valve_sonic_conductance, cfg.valve_critical_ratio, cfg.temperature_k);
        let p = self.pressure_abs;
        let q_in = if supply_gauge_pa.is_some() {
            iso6358_mass_flow(c * self.inlet, b, supply, p, t) - iso6358_mass_flow(c * self.inlet, b, p, supply, t)
        } else {
            0.0
        };
        let q_out = iso6358_mass_flow(c * self.exhaust + self.leak_conductance, b, p, cfg.atmosphere_pa, t)
            - iso6358_mass_flow(c * self.exhaust + self.leak_conductance, b, cfg.atmosphere_pa, p, t);
        // Isothermal ideal gas in a pressure-dependent volume:
        // d(pV)/dt = R T (q_in - q_out), with dV/dt = V'(p) dp/dt.
        let (v, dv_dp) = self.volume(p - cfg.atmosphere_pa, cfg);
        let dp = R_AIR * t * (q_in - q_out) / (v + p * dv_dp) * dt;
        // Flow can never carry a chamber past the pressures driving it.
        let floor = cfg.atmosphere_pa.min(p);
        let ceiling = supply.max(p);
        self.pressure_abs = (p + dp).clamp(floor.min(cfg.atmosphere_pa), ceiling);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso6358_is_choked_below_b_and_continuous() {
        let (c, b, t) = (1e-9, 0.3, T0);
        let choked = iso6358_mass_flow(c, b, 500e3, 100e3, t);
        assert!((choked - c * RHO0 * 500e3).abs() < 1e-15);
        assert_eq!(iso6358_mass_flow(c, b, 100e3, 100e3, t), 0.0);
        assert_eq!(iso6358_mass_flow(c, b, 100e3, 120e3, t), 0.0);
        // Monotone in the downstream pressure across the laminar switch.
        let mut last = f64::INFINITY;
        for i in 0..=2000 {
            let q = iso6358_mass_flow(c, b, 200e3, 200e3 * (0.2 + 0.8 * f64::from(i) / 2000.0), t);
            assert!(q <= last + 1e-18);
            last = q;
        }
    }
}
