//! One chamber's pressure controller: a setpoint rate limiter, then a PI(D) with conditional
//! integration (anti-windup) whose signed output drives the inlet (positive) or the exhaust
//! (negative) proportional valve.

use super::ControlConfig;
use softarm_hardware::rig::ValveCommand;

#[derive(Debug, Clone, Copy, Default)]
pub struct PressurePid {
    /// The rate-limited setpoint the PID tracks, Pa.
    pub setpoint_pa: f64,
    integral: f64,
    last_measured: Option<f64>,
    filtered_rate: f64,
}

impl PressurePid {
    /// Forgets the integral and jumps the internal setpoint to `measured` (after a vent or a
    /// fault), so that control resumes without a kick.
    pub fn reset(&mut self, measured_pa: f64) {
        self.integral = 0.0;
        self.setpoint_pa = if measured_pa.is_finite() {
            measured_pa.max(0.0)
        } else {
            0.0
        };
        self.last_measured = None;
        self.filtered_rate = 0.0;
    }

    /// One control period: the valve command for `target_pa` given `measured_pa`.
    pub fn update(&mut self, cfg: &ControlConfig, target_pa: f64, measured_pa: f64, dt: f64) -> ValveCommand {
        let max_step = cfg.setpoint_rate_pa_per_s * dt;
        self.setpoint_pa += (target_pa - self.setpoint_pa).clamp(-max_step, max_step);
        let error = self.setpoint_pa - measured_pa;
        // Derivative on the measurement, low-pass filtered against sensor noise.
        let rate = self.last_measured.map_or(0.0, |last| (measured_pa - last) / dt);
        self.last_measured = Some(measured_pa);
        self.filtered_rate += 0.1 * (rate - self.filtered_rate);
        let unsaturated =
            cfg.kp_per_pa * error + cfg.ki_per_pa_s * self.integral - cfg.kd_per_pa_per_s * self.filtered_rate;
        let u = unsaturated.clamp(-1.0, 1.0);
        // Integrate only while the output is not pushing further into saturation.
        if (u - unsaturated).abs() < 1e-12 || (unsaturated > 1.0 && error < 0.0) || (unsaturated < -1.0 && error > 0.0)
        {
            self.integral = (self.integral + error * dt).clamp(-cfg.integral_limit_pa_s, cfg.integral_limit_pa_s);
        }
        if error.abs() < cfg.deadband_pa && u.abs() < 0.05 {
            return ValveCommand::HOLD;
        }
        // A setpoint of zero means "empty it": open the exhaust fully once close.
        if self.setpoint_pa <= 0.0 && target_pa <= 0.0 && measured_pa < 2.0 * cfg.deadband_pa {
            return ValveCommand::VENT;
        }
        if u >= 0.0 {
            ValveCommand { inlet: u, exhaust: 0.0 }
        } else {
            ValveCommand {
                inlet: 0.0,
                exhaust: -u,
            }
        }
    }
}
