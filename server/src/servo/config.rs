//! `[servo]`: the gains, limits and settling rules of the visual servo, and ViSP's adaptive gain.

/// Which control law steers the image error (`servo.law`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LawKind {
    /// The paper's: delta p = -lambda J+ e with the calibrated J held constant and a fixed gain
    /// (`gain_at_infinity`), the smallest pressure at zero (fig11's `paper_law`).
    Paper,
    /// Image-based visual servoing with what the console identified: the J schedule, ViSP's
    /// adaptive gain, the body's predictor, Broyden, the motion gate and the overshoot back-off.
    Ibvs,
    /// The move planned with what the console identified (`servo/plan.rs`): the level along J's
    /// null space, each valve driven fully open for its planned transit, the hold to rest, then
    /// "ibvs". Without a body model or valve curves: "ibvs".
    Plan,
}

/// `[servo]` in the config.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoConfig {
    /// The control law: "paper", "ibvs" or "plan".
    pub law: LawKind,
    /// ViSP's adaptive gain: lambda(0), lambda(infinity), and the slope at 0 (per px).
    pub gain_at_zero: f64,
    pub gain_at_infinity: f64,
    pub gain_slope: f64,
    /// Largest change of one sPAM's setpoint per frame, Pa.
    pub max_step_pa: f64,
    /// How far a command may lead the pressure the chamber has reached, Pa (anti-windup).
    pub lead_pa: f64,
    /// The null-space shift keeps the smallest sPAM pressure here rather than at zero: a flat
    /// film tube must first fill its volume before it pulls, which makes a servo from zero slow.
    pub min_pressure_pa: f64,
    /// Settled: the error stays below this fraction of the initial error...
    pub settle_fraction: f64,
    /// ... for this many frames; and at most this many pixels when the step was tiny.
    pub settle_frames: u32,
    pub settle_floor_px: f64,
    /// Broyden's update rate (0 disables), and the smallest pressure change it learns from, Pa.
    pub broyden_rate: f64,
    pub broyden_min_step_pa: f64,
    /// How much of each new pressure reading enters the filtered pressure the predictor uses (0-1].
    pub pressure_filter: f64,
    /// Calibration: the pressure each sPAM is perturbed by, and the wait for the arm to settle.
    pub calibration_step_pa: f64,
    pub calibration_settle_s: f64,
    /// Calibrate J once the backbone is up at start; else the first target waits for
    /// `POST /api/calibrate`.
    pub calibrate_at_start: bool,
    /// The tracker: "template" (matching in a window, the default), "kcf" or "csrt".
    pub tracker: crate::vision::tracker::TrackerKind,
    /// The tracker's box when no blob is found under the click, pixels.
    pub default_box_px: i32,
    /// Schedule J with the pressures by the paper's model (see [`schedule`]); false: the
    /// calibrated J everywhere, corrected by Broyden only.
    pub model_jacobian: bool,
    /// The image speed (px/s) at which the motion gate halves the gain (see
    /// `ServoLaw::motion_gate`); 0 disables it.
    pub motion_gate_px_s: f64,
}

/// The longest wait for the arm to settle in a calibration step, s.
pub const MAX_CALIBRATION_SETTLE_S: f64 = 30.0;

/// `value` must be at most `max`, else the error names `key`.
fn at_most(key: &str, value: f64, max: f64) -> Result<(), softarm_hardware::config::ConfigError> {
    if value <= max {
        Ok(())
    } else {
        Err(softarm_hardware::config::ConfigError::new(
            key,
            format!("must be at most {max} (got {value})"),
        ))
    }
}

impl ServoConfig {
    pub fn validate(&self) -> Result<(), softarm_hardware::config::ConfigError> {
        use softarm_hardware::config::ConfigError;
        // Each bound is one a robot can live with: a live setting past it is refused (422, by
        // name) as a config file's is, rather than reaching a wait, a step or a gain that no arm
        // survives. Pressures to the sensors' full scale, 100 kPa.
        const FULL_SCALE_PA: f64 = 100_000.0;
        for (k, v, max) in [
            ("gain_at_zero", self.gain_at_zero, 10.0),
            ("gain_at_infinity", self.gain_at_infinity, 10.0),
            ("max_step_pa", self.max_step_pa, FULL_SCALE_PA),
            ("lead_pa", self.lead_pa, FULL_SCALE_PA),
            ("settle_fraction", self.settle_fraction, 1.0),
            ("settle_floor_px", self.settle_floor_px, 1000.0),
            ("calibration_step_pa", self.calibration_step_pa, FULL_SCALE_PA),
            (
                "calibration_settle_s",
                self.calibration_settle_s,
                MAX_CALIBRATION_SETTLE_S,
            ),
            ("pressure_filter", self.pressure_filter, 1.0),
        ] {
            let key = format!("servo.{k}");
            softarm_hardware::config::positive(&key, v)?;
            at_most(&key, v, max)?;
        }
        for (k, v, max) in [
            ("min_pressure_pa", self.min_pressure_pa, FULL_SCALE_PA),
            ("broyden_min_step_pa", self.broyden_min_step_pa, FULL_SCALE_PA),
            ("motion_gate_px_s", self.motion_gate_px_s, 100_000.0),
        ] {
            let key = format!("servo.{k}");
            softarm_hardware::config::non_negative(&key, v)?;
            at_most(&key, v, max)?;
        }
        at_most("servo.gain_slope", self.gain_slope.abs(), 10.0)?;
        if self.settle_frames > 1000 {
            return Err(ConfigError::new("servo.settle_frames", "must be at most 1000"));
        }
        // (A NaN slope fails this, as it must.)
        let slope_ok =
            self.gain_slope.is_finite() && self.gain_slope * (self.gain_at_zero - self.gain_at_infinity) >= 0.0;
        if !slope_ok {
            return Err(ConfigError::new(
                "servo.gain_slope",
                format!(
                    "must be finite and of the sign of servo.gain_at_zero - servo.gain_at_infinity ({} - {})",
                    self.gain_at_zero, self.gain_at_infinity
                ),
            )
            .and("servo.gain_at_zero")
            .and("servo.gain_at_infinity"));
        }
        if !(0.0..=1.0).contains(&self.broyden_rate) {
            return Err(ConfigError::new(
                "servo.broyden_rate",
                format!("must lie in [0, 1] (got {})", self.broyden_rate),
            ));
        }
        if self.settle_frames == 0 {
            return Err(ConfigError::new("servo.settle_frames", "must be at least 1"));
        }
        if !(16..=256).contains(&self.default_box_px) {
            return Err(ConfigError::new(
                "servo.default_box_px",
                format!("must lie in 16..=256 (got {})", self.default_box_px),
            ));
        }
        Ok(())
    }

    /// ViSP's adaptive gain lambda(x) = (l0 - linf) exp(-l0' x / (l0 - linf)) + linf. The slope
    /// l0' has the sign of l0 - linf, so that lambda moves monotonically from l0 to linf.
    pub fn gain(&self, error_px: f64) -> f64 {
        let span = self.gain_at_zero - self.gain_at_infinity;
        if span.abs() < 1e-12 {
            return self.gain_at_zero;
        }
        span * (-self.gain_slope * error_px / span).exp() + self.gain_at_infinity
    }
}
