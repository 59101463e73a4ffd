//! The whole arm's model: from the configured geometry to kinematic parameters at any backbone
//! pressure, plus the reachable workspace (paper Fig. 10).
//!
//! Each sPAM's k_i and l_i_eq come from the linear fit of its own tension curve (Fig. 6d), as in
//! the paper; the backbone's stiffnesses follow the configured pressure laws.

use super::kinematics::{ArmParams, KinematicsError};
use super::spam::{SpamError, SpamGeometry};
use crate::config::RobotConfig;
use rand::{Rng, SeedableRng};

/// The robot's model, built once from config.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    pub config: RobotConfig,
    pub spam: SpamGeometry,
    /// k_i and l_i_eq of one whole sPAM from the spring fit.
    pub spam_stiffness_n_per_m_pa: f64,
    pub spam_rest_length_m: f64,
}

/// Why the model cannot be built from a config.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error(transparent)]
    Spam(#[from] SpamError),
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    #[error("backbone pressure must be within 0..={max} Pa (got {value})")]
    BackbonePressure { value: f64, max: f64 },
}

/// The reachable tip set for a batch of random pressure triples.
#[derive(Debug, Clone, PartialEq)]
pub struct Workspace {
    pub pressures_pa: Vec<[f64; 3]>,
    pub tips_m: Vec<[f64; 3]>,
    pub tip_min_m: [f64; 3],
    pub tip_max_m: [f64; 3],
    pub max_bend_rad: f64,
}

/// Standard gravity, m/s^2.
pub const STANDARD_GRAVITY: f64 = 9.80665;

impl RobotModel {
    pub fn new(config: &RobotConfig) -> Result<Self, ModelError> {
        let s = &config.spam;
        let spam = SpamGeometry::new(s.flat_width_m, s.oring_radius_m(), s.oring_spacing_m)?;
        let (k, rest) = spam.spring_fit()?.for_spam(s.oring_spacing_m, config.length_m);
        Ok(Self {
            config: config.clone(),
            spam,
            spam_stiffness_n_per_m_pa: k,
            spam_rest_length_m: rest,
        })
    }

    /// d: the configured offset, or backbone radius plus inflated sPAM radius.
    pub fn spam_offset_m(&self) -> f64 {
        self.config
            .spam
            .offset_m
            .unwrap_or(0.5 * self.config.backbone.diameter_m + 0.5 * self.spam.d_tube())
    }

    pub fn nominal_backbone_pa(&self) -> f64 {
        self.config.backbone.nominal_pressure_pa
    }

    pub fn max_backbone_pa(&self) -> f64 {
        self.config.backbone.max_pressure_pa
    }

    pub fn max_spam_pa(&self) -> f64 {
        self.config.spam.max_pressure_pa
    }

    /// Each chamber's limit, in `Chamber` order (backbone, sPAM 1-3), Pa.
    pub fn max_pa(&self) -> [f64; 4] {
        [
            self.max_backbone_pa(),
            self.max_spam_pa(),
            self.max_spam_pa(),
            self.max_spam_pa(),
        ]
    }

    /// The heaviest load the tip may carry at backbone pressure `backbone_pa` (clamped at 0), kg:
    /// the inflated beam's transverse buckling load F = pi P R^3 / L (paper Section V), with R the
    /// backbone's radius and L the robot's length, over g.
    pub fn payload_limit_kg(&self, backbone_pa: f64) -> f64 {
        let r = 0.5 * self.config.backbone.diameter_m;
        std::f64::consts::PI * backbone_pa.max(0.0) * r.powi(3) / (self.config.length_m * STANDARD_GRAVITY)
    }

    /// The kinematic parameters effective at backbone pressure `backbone_pa`.
    pub fn params_at(&self, backbone_pa: f64) -> Result<ArmParams, ModelError> {
        let max = self.max_backbone_pa();
        if !(backbone_pa.is_finite() && (0.0..=max).contains(&backbone_pa)) {
            return Err(ModelError::BackbonePressure {
                value: backbone_pa,
                max,
            });
        }
        let b = &self.config.backbone;
        Ok(ArmParams {
            spam_offset_m: self.spam_offset_m(),
            spam_angles_rad: self.config.spam.angles_rad,
            spam_stiffness_n_per_m_pa: self
                .config
                .spam
                .stiffness_n_per_m_pa
                .unwrap_or([self.spam_stiffness_n_per_m_pa; 3]),
            spam_rest_length_m: self.config.spam.rest_length_m.unwrap_or([self.spam_rest_length_m; 3]),
            backbone_axial_stiffness_n_per_m: b.axial_stiffness.at(backbone_pa),
            backbone_rest_length_m: b.rest_length.at(backbone_pa),
            backbone_bending_stiffness_nm_per_rad: b.bending_stiffness.at(backbone_pa),
        })
    }
}

/// Solves fk for `samples` pressure triples drawn uniformly from [0, max_pa]^3 (seeded).
pub fn workspace(params: &ArmParams, samples: usize, max_pa: f64, seed: u64) -> Result<Workspace, KinematicsError> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut ws = Workspace {
        pressures_pa: Vec::with_capacity(samples),
        tips_m: Vec::with_capacity(samples),
        tip_min_m: [f64::INFINITY; 3],
        tip_max_m: [f64::NEG_INFINITY; 3],
        max_bend_rad: 0.0,
    };
    for _ in 0..samples {
        let p: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.0..=max_pa));
        let e = params.solve(p)?;
        for k in 0..3 {
            ws.tip_min_m[k] = ws.tip_min_m[k].min(e.tip_m[k]);
            ws.tip_max_m[k] = ws.tip_max_m[k].max(e.tip_m[k]);
        }
        ws.max_bend_rad = ws.max_bend_rad.max(e.arc().theta_rad);
        ws.pressures_pa.push(p);
        ws.tips_m.push(e.tip_m);
    }
    Ok(ws)
}
