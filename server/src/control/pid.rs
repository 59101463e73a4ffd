//! One chamber's pressure controller: a setpoint rate limiter, then a PI(D) with conditional
//! integration (anti-windup) whose signed output drives the inlet (positive) or the exhaust
//! (negative) proportional valve.
//!
//! The derivative is taken on the measurement over the sensor's own sample times, not the loop's
//! period: a remote DAQ delivers a new sample every few cycles, and a loop that catches up after
//! a stall runs cycles microseconds apart. Divided by the loop's `dt`, one new sample between two
//! such cycles reads as a rate of gigapascals per second, and its kick held an inlet wide open
//! for a fifth of a second (seen on a busy machine after a restart, against the Modbus plant).

use super::ControlConfig;
use softarm_hardware::rig::ValveCommand;

#[derive(Debug, Clone, Copy, Default)]
pub struct PressurePid {
    /// The rate-limited setpoint the PID tracks, Pa.
    pub setpoint_pa: f64,
    integral: f64,
    /// The last sample the derivative saw: pressure, Pa, and when it was sampled, s.
    last_sample: Option<(f64, f64)>,
    filtered_rate: f64,
}

/// The derivative's low-pass time constant, s (what 0.1 per 2 ms period was).
const RATE_FILTER_S: f64 = 0.019;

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
        self.last_sample = None;
        self.filtered_rate = 0.0;
    }

    /// One control period of `dt` s: the valve command for `target_pa` given `measured_pa`,
    /// sampled at `sampled_s` on the rig's clock.
    pub fn update(
        &mut self,
        cfg: &ControlConfig,
        target_pa: f64,
        measured_pa: f64,
        sampled_s: f64,
        dt: f64,
    ) -> ValveCommand {
        // Control resumes from the pressure it resumes with: a reset's value may be a stale
        // reading (a hold while the link was slow), and a ramp from there would drive the
        // chamber away from its target first.
        if self.last_sample.is_none() && measured_pa.is_finite() {
            self.setpoint_pa = measured_pa.max(0.0);
        }
        let max_step = cfg.setpoint_rate_pa_per_s * dt;
        self.setpoint_pa += (target_pa - self.setpoint_pa).clamp(-max_step, max_step);
        let error = self.setpoint_pa - measured_pa;
        // Derivative on the measurement, low-pass filtered against sensor noise: only a new
        // sample moves it, by its change over the time between the samples.
        match self.last_sample {
            Some((last_pa, last_s)) if sampled_s > last_s && measured_pa.is_finite() => {
                let span = sampled_s - last_s;
                let rate = (measured_pa - last_pa) / span;
                self.filtered_rate += (1.0 - (-span / RATE_FILTER_S).exp()) * (rate - self.filtered_rate);
                self.last_sample = Some((measured_pa, sampled_s));
            }
            Some(_) => {}
            None if measured_pa.is_finite() => self.last_sample = Some((measured_pa, sampled_s)),
            None => {}
        }
        let unsaturated =
            cfg.kp_per_pa * error + cfg.ki_per_pa_s * self.integral - cfg.kd_per_pa_per_s * self.filtered_rate;
        let u = unsaturated.clamp(-1.0, 1.0);
        // While the setpoint ramps toward the target, the chamber is never pushed away from it:
        // one that runs ahead of its ramp (a fast valve, a late or coarse reading) is held, not
        // pulled back.
        let ramping = self.setpoint_pa != target_pa;
        let u = if ramping && u * (target_pa - measured_pa) < 0.0 {
            0.0
        } else {
            u
        };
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

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> ControlConfig {
        crate::config::load(&[]).unwrap().control
    }

    /// A chamber held at its setpoint while the pressure falls toward it: a new sample that
    /// arrives between two cycles microseconds apart moves the derivative by its change over the
    /// samples' own 10 ms, so the valve does what a steady loop would.
    #[test]
    fn a_sample_between_cycles_microseconds_apart_kicks_nothing() {
        let cfg = cfg();
        let steady = |gap_s: f64| {
            let mut pid = PressurePid::default();
            pid.reset(8_000.0);
            // A pressure falling at 5 kPa/s, sampled every 10 ms and read by a loop at 500 Hz.
            let sample = |j: usize| (8_000.0 - 50.0 * j as f64, 0.01 * j as f64);
            for k in 0..30 {
                let (p, t) = sample(k / 5);
                pid.update(&cfg, 8_000.0, p, t, 0.002);
            }
            // The next sample arrives: a period later, or at once after a stall.
            let (p, t) = sample(6);
            pid.update(&cfg, 8_000.0, p, t, gap_s)
        };
        let (even, caught_up) = (steady(0.002), steady(1e-6));
        assert!(
            (caught_up.inlet - even.inlet).abs() < 0.05,
            "{caught_up:?} against {even:?}"
        );
        assert!(even.inlet > 0.0 && even.inlet < 1.0, "{even:?}");
    }

    /// Held at a stale 12.8 kPa while the safe outputs vented the chamber to 6.9 kPa, then
    /// told to empty it: the controller opens the exhaust, never the inlet (it once followed
    /// a ramp down from the stale value, the inlet wide open for 40 ms).
    #[test]
    fn control_resumes_from_the_measurement_not_a_stale_hold() {
        let cfg = cfg();
        let mut pid = PressurePid::default();
        pid.reset(12_800.0);
        let mut t = 0.1;
        for _ in 0..50 {
            let c = pid.update(&cfg, 0.0, 6_860.0 - 20_000.0 * (t - 0.1), t, 0.002);
            assert!(c.inlet == 0.0 && c.exhaust > 0.0, "{c:?} at {t}");
            t += 0.002;
        }
    }

    /// A chamber that falls ahead of its ramp down to empty is held, never refilled toward the
    /// ramp; one that rises ahead of its ramp up is held, never vented toward it.
    #[test]
    fn a_chamber_ahead_of_its_ramp_is_held_not_pulled_back() {
        let cfg = cfg();
        for (from, target, ahead) in [(8_000.0, 0.0, 7_000.0), (2_000.0, 20_000.0, 3_000.0)] {
            let mut pid = PressurePid::default();
            pid.reset(from);
            pid.update(&cfg, target, from, 0.0, 0.002);
            let c = pid.update(&cfg, target, ahead, 0.004, 0.002);
            assert_eq!((c.inlet, c.exhaust), (0.0, 0.0), "{from} -> {target} at {ahead}: {c:?}");
        }
    }

    /// The same sample read again adds nothing to the derivative, and a first sample has none.
    #[test]
    fn only_a_new_sample_moves_the_derivative() {
        let cfg = cfg();
        let mut pid = PressurePid::default();
        pid.reset(5_000.0);
        pid.update(&cfg, 5_000.0, 5_000.0, 1.0, 0.002);
        assert_eq!(pid.filtered_rate, 0.0);
        pid.update(&cfg, 5_000.0, 5_100.0, 1.01, 0.002);
        let once = pid.filtered_rate;
        assert!(once > 0.0);
        pid.update(&cfg, 5_000.0, 5_100.0, 1.01, 1e-6);
        assert_eq!(pid.filtered_rate, once);
    }
}
