//! The robot's description as it appears in the `[robot]` table of the TOML config.
//!
//! Typed with serde (`deny_unknown_fields`) and validated after loading, so that a bad file is
//! refused with the offending key named. SI units throughout.

use serde::Deserialize;

/// A config value that is out of its valid range, named by its full key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct ConfigError {
    pub key: String,
    pub reason: String,
    /// The other keys a check across keys involves (one must not exceed another): a layered
    /// config blames the layer that set any of them last, not only `key`'s.
    pub also: Vec<String>,
}

impl ConfigError {
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            reason: reason.into(),
            also: Vec::new(),
        }
    }

    /// Names another key the failed check involves.
    #[must_use]
    pub fn and(mut self, key: impl Into<String>) -> Self {
        self.also.push(key.into());
        self
    }
}

/// `[robot]`: the whole arm.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Deflated length of the backbone and of each sPAM (the paper's L = 42 cm).
    pub length_m: f64,
    pub backbone: BackboneConfig,
    pub spam: SpamConfig,
}

/// `[robot.backbone]`: the inflatable tube and how its stiffness depends on its pressure.
///
/// Each stiffness is affine in the backbone pressure P: `value = at_zero + per_pa * P`. An
/// inflated beam gets stiffer with pressure, so lower backbone pressure gives a larger workspace
/// (paper Fig. 10).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackboneConfig {
    pub diameter_m: f64,
    pub max_pressure_pa: f64,
    /// The pressure the console starts at and the models assume unless told otherwise.
    pub nominal_pressure_pa: f64,
    /// kappa, in N m / rad.
    pub bending_stiffness: AffineLaw,
    /// K, in N / m.
    pub axial_stiffness: AffineLaw,
    /// l_eq, in m: the tube straightens its wrinkles and lengthens a little with pressure.
    pub rest_length: AffineLaw,
}

/// `value(P) = at_zero + per_pa * P`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AffineLaw {
    pub at_zero: f64,
    pub per_pa: f64,
}

impl AffineLaw {
    pub fn at(&self, pressure_pa: f64) -> f64 {
        self.at_zero + self.per_pa * pressure_pa
    }
}

/// `[robot.spam]`: the three series pneumatic artificial muscles.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpamConfig {
    /// psi_i, the angle of each sPAM about z from x.
    pub angles_rad: [f64; 3],
    /// Flat width W of the polyethylene tube.
    pub flat_width_m: f64,
    pub wall_thickness_m: f64,
    pub oring_outer_diameter_m: f64,
    pub oring_spacing_m: f64,
    pub max_pressure_pa: f64,
    /// d, the distance of each sPAM's axis from the backbone's. Defaults to the backbone radius
    /// plus the inflated sPAM radius, W / pi: the two tubes touch.
    #[serde(default)]
    pub offset_m: Option<f64>,
    /// k_i, each sPAM's spring constant, N/(m Pa), when identified (`softarm model identify
    /// --write-config`). Defaults to the linear fit of Eq. (4) for the geometry above.
    #[serde(default)]
    pub stiffness_n_per_m_pa: Option<[f64; 3]>,
    /// l_i_eq, each sPAM's rest length, m, when identified. Defaults to the geometry's.
    #[serde(default)]
    pub rest_length_m: Option<[f64; 3]>,
}

impl SpamConfig {
    pub fn oring_radius_m(&self) -> f64 {
        0.5 * self.oring_outer_diameter_m
    }
}

/// `value` must be finite and > 0, else the error names `key`.
pub fn positive(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            key,
            format!("must be a positive finite number (got {value})"),
        ))
    }
}

/// `value` must be finite and >= 0, else the error names `key`.
pub fn non_negative(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            key,
            format!("must be a finite number >= 0 (got {value})"),
        ))
    }
}

impl RobotConfig {
    /// Checks every value's range, naming the key of the first one that is wrong.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("robot.length_m", self.length_m)?;
        let b = &self.backbone;
        positive("robot.backbone.diameter_m", b.diameter_m)?;
        positive("robot.backbone.max_pressure_pa", b.max_pressure_pa)?;
        non_negative("robot.backbone.nominal_pressure_pa", b.nominal_pressure_pa)?;
        if b.nominal_pressure_pa > b.max_pressure_pa {
            return Err(ConfigError::new(
                "robot.backbone.nominal_pressure_pa",
                "must not exceed robot.backbone.max_pressure_pa",
            )
            .and("robot.backbone.max_pressure_pa"));
        }
        for (name, law) in [
            ("bending_stiffness", b.bending_stiffness),
            ("axial_stiffness", b.axial_stiffness),
            ("rest_length", b.rest_length),
        ] {
            positive(&format!("robot.backbone.{name}.at_zero"), law.at_zero)?;
            let key = format!("robot.backbone.{name}.per_pa");
            if !law.per_pa.is_finite() || law.at(b.max_pressure_pa) <= 0.0 {
                return Err(
                    ConfigError::new(key, "must be finite and keep the value positive up to max_pressure_pa")
                        .and(format!("robot.backbone.{name}.at_zero"))
                        .and("robot.backbone.max_pressure_pa"),
                );
            }
        }
        let s = &self.spam;
        for (i, a) in s.angles_rad.iter().enumerate() {
            if !a.is_finite() {
                return Err(ConfigError::new(
                    format!("robot.spam.angles_rad[{i}]"),
                    "must be finite",
                ));
            }
        }
        positive("robot.spam.flat_width_m", s.flat_width_m)?;
        positive("robot.spam.wall_thickness_m", s.wall_thickness_m)?;
        positive("robot.spam.oring_outer_diameter_m", s.oring_outer_diameter_m)?;
        positive("robot.spam.oring_spacing_m", s.oring_spacing_m)?;
        positive("robot.spam.max_pressure_pa", s.max_pressure_pa)?;
        if let Some(d) = s.offset_m {
            positive("robot.spam.offset_m", d)?;
        }
        for (name, values) in [
            ("stiffness_n_per_m_pa", s.stiffness_n_per_m_pa),
            ("rest_length_m", s.rest_length_m),
        ] {
            for (i, v) in values.iter().flatten().enumerate() {
                positive(&format!("robot.spam.{name}[{i}]"), *v)?;
            }
        }
        let d_tube = 2.0 * s.flat_width_m / std::f64::consts::PI;
        if s.oring_outer_diameter_m >= d_tube {
            return Err(ConfigError::new(
                "robot.spam.oring_outer_diameter_m",
                format!("must be smaller than the inflated tube diameter 2 flat_width_m / pi = {d_tube:.4} m"),
            )
            .and("robot.spam.flat_width_m"));
        }
        if s.oring_spacing_m > self.length_m {
            return Err(
                ConfigError::new("robot.spam.oring_spacing_m", "must not exceed robot.length_m").and("robot.length_m"),
            );
        }
        Ok(())
    }
}
