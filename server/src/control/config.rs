//! `[control]` in the config: the loop's rate, the regulators' gains, the supervisor's and
//! the observer's limits, validated with the offending key named.

use serde::Deserialize;

/// `[control]` in the config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    pub rate_hz: f64,
    /// Busy-wait this long before each deadline, for less wake-up jitter (0 disables).
    pub spin_us: f64,
    /// SCHED_FIFO priority to ask for (1-99); the loop runs at normal priority if refused.
    pub realtime_priority: i32,
    /// Lock the process's memory (mlockall) so that page faults cannot stall the loop.
    pub lock_memory: bool,
    pub kp_per_pa: f64,
    pub ki_per_pa_s: f64,
    pub kd_per_pa_per_s: f64,
    pub integral_limit_pa_s: f64,
    pub deadband_pa: f64,
    /// How fast the internal setpoint may move, Pa/s.
    pub setpoint_rate_pa_per_s: f64,
    /// A chamber over its configured maximum by more than this is vented and latched.
    pub pressure_margin_pa: f64,
    /// A reading changing faster than this is implausible.
    pub max_rate_pa_per_s: f64,
    /// Cycles of bit-identical readings, while the valves move, that mean a stuck sensor.
    pub stuck_cycles: u32,
    /// The setpoint source must show signs of life this often, s.
    pub watchdog_s: f64,
    /// Overruns in a row that are a fault.
    pub overrun_fault_after: u32,
    /// A chamber whose inlet has been open this long, well below its setpoint, must have
    /// risen by `fill_min_rise_pa`; else the supply has failed (a `supply` fault), s.
    pub fill_check_s: f64,
    pub fill_min_rise_pa: f64,
    /// The check starts above this pressure: below it a film tube is still unfolding, and its
    /// pressure rises slowly whatever the supply, Pa.
    pub fill_check_from_pa: f64,
    /// A chamber that rises this much while it vents (inlet closed, exhaust open) has an
    /// inlet stuck open, Pa.
    pub vent_max_rise_pa: f64,
    /// The pneumatic observer (see [`observer`]): its curves start at this pressure (below it
    /// a film tube is still unfolding, and nothing is judged), Pa.
    pub observer_floor_pa: f64,
    /// Whether the observer's verdicts latch faults (`leak`, `exhaust_blocked`). Off by default:
    /// it still false-alarms at times near the bottom of an sPAM's range. It always learns, and
    /// `/api/diagnostics` always shows its residuals.
    pub observer_faults: bool,
    /// Its residual's forgetting time, s.
    pub observer_window_s: f64,
    /// A residual past this plus `observer_tolerance_rel` of the predicted change is a fault.
    pub observer_tolerance_pa: f64,
    pub observer_tolerance_rel: f64,
    /// A bin of a valve's curve is used once that valve has moved the chamber this much in
    /// it, Pa.
    pub observer_learn_pa: f64,
    /// The longest a command takes to show in the reading (the valve, the sensor, the link), s
    /// (at most 0.25: the observer keeps its last 128 estimates).
    pub observer_lag_s: f64,
    /// The observer starts from the curves in this file, written by `softarm doctor --backend
    /// modbus --identify-observer FILE` (none: it learns them in use, from nothing).
    #[serde(default)]
    pub observer_curves: Option<std::path::PathBuf>,
    /// Without `observer_curves`, on the sim backend: identify the curves at start, as `doctor
    /// --identify-observer` does on a rig (on a simulated robot of the config's, on a virtual
    /// clock, cached in `server.data_dir` by the config's hash). Off: learn them in use.
    pub observer_identify_at_start: bool,
    /// Each sensor's repeat rate at rest (backbone, sPAM 1-3): the chance that a run of
    /// identical fresh readings goes on, as `softarm doctor --backend modbus --write-offsets`
    /// measured it beside the offsets. The stuck rule starts from it, where it would otherwise
    /// learn it over the first seconds at rest; above 0.5 (a sensor quieter than its converter's
    /// step) the rule is off for that sensor. None: learned in use.
    #[serde(default)]
    pub sensor_repeat_rate: Option<[f64; 4]>,
    /// Capacity of the queue of samples to the recorder.
    pub sample_queue: usize,
}

impl ControlConfig {
    pub fn validate(&self) -> Result<(), softarm_hardware::config::ConfigError> {
        use softarm_hardware::config::ConfigError;
        let positive = |key: &str, v: f64| softarm_hardware::config::positive(&format!("control.{key}"), v);
        positive("rate_hz", self.rate_hz)?;
        if self.rate_hz > 5000.0 {
            return Err(ConfigError::new("control.rate_hz", "must be at most 5000"));
        }
        if !(self.spin_us.is_finite() && self.spin_us >= 0.0 && self.spin_us < 1e6 / self.rate_hz) {
            return Err(
                ConfigError::new("control.spin_us", "must be >= 0 and shorter than one period").and("control.rate_hz"),
            );
        }
        if !(1..=99).contains(&self.realtime_priority) {
            return Err(ConfigError::new("control.realtime_priority", "must lie within 1..=99"));
        }
        positive("kp_per_pa", self.kp_per_pa)?;
        for (k, v) in [
            ("ki_per_pa_s", self.ki_per_pa_s),
            ("kd_per_pa_per_s", self.kd_per_pa_per_s),
            ("deadband_pa", self.deadband_pa),
        ] {
            softarm_hardware::config::non_negative(&format!("control.{k}"), v)?;
        }
        positive("integral_limit_pa_s", self.integral_limit_pa_s)?;
        positive("setpoint_rate_pa_per_s", self.setpoint_rate_pa_per_s)?;
        positive("pressure_margin_pa", self.pressure_margin_pa)?;
        positive("max_rate_pa_per_s", self.max_rate_pa_per_s)?;
        positive("watchdog_s", self.watchdog_s)?;
        positive("fill_check_s", self.fill_check_s)?;
        positive("fill_min_rise_pa", self.fill_min_rise_pa)?;
        softarm_hardware::config::non_negative("control.fill_check_from_pa", self.fill_check_from_pa)?;
        positive("vent_max_rise_pa", self.vent_max_rise_pa)?;
        softarm_hardware::config::non_negative("control.observer_floor_pa", self.observer_floor_pa)?;
        positive("observer_window_s", self.observer_window_s)?;
        positive("observer_tolerance_pa", self.observer_tolerance_pa)?;
        if !(self.observer_tolerance_rel.is_finite() && (0.0..1.0).contains(&self.observer_tolerance_rel)) {
            return Err(ConfigError::new("control.observer_tolerance_rel", "must lie in [0, 1)"));
        }
        positive("observer_learn_pa", self.observer_learn_pa)?;
        softarm_hardware::config::non_negative("control.observer_lag_s", self.observer_lag_s)?;
        if self.observer_lag_s > 0.25 {
            return Err(ConfigError::new("control.observer_lag_s", "must be at most 0.25"));
        }
        if let Some(rates) = self.sensor_repeat_rate {
            if !rates.iter().all(|r| r.is_finite() && (0.0..=1.0).contains(r)) {
                return Err(ConfigError::new(
                    "control.sensor_repeat_rate",
                    "each of the four must lie in [0, 1]",
                ));
            }
        }
        if self.stuck_cycles == 0 || self.overrun_fault_after == 0 || self.sample_queue == 0 {
            return Err(ConfigError::new(
                "control",
                "stuck_cycles, overrun_fault_after and sample_queue must be > 0",
            ));
        }
        Ok(())
    }

    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}
