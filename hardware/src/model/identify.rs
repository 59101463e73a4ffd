//! Parameter identification (paper Section IV-B, where MATLAB's fmincon was used): fit psi_i,
//! k_i, l_i_eq, K and l_eq to samples of (pressures, measured tip) by Levenberg-Marquardt.
//!
//! Multiplying every stiffness (k_i, K, kappa) by one factor leaves every equilibrium unchanged,
//! so the data cannot tell that scale: kappa stays fixed at its starting value and the other
//! stiffnesses are fitted relative to it. Stiffnesses are fitted as logarithms, so they stay positive.

use super::kinematics::ArmParams;
use super::lm::{minimize, LmOptions};

/// One measurement: sPAM pressures and where the tip was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub pressures_pa: [f64; 3],
    pub tip_m: [f64; 3],
}

/// The fit and how well it explains the data.
#[derive(Debug, Clone, PartialEq)]
pub struct Identified {
    pub params: ArmParams,
    pub mean_error_m: f64,
    pub max_error_m: f64,
    pub samples: usize,
    pub iterations: usize,
}

/// Why identification failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    #[error("identification needs at least {needed} samples (got {got})")]
    TooFewSamples { needed: usize, got: usize },
    #[error("sample {index}: {reason}")]
    BadSample { index: usize, reason: String },
    #[error("the starting parameters cannot be evaluated: {0}")]
    BadStart(String),
}

/// The fitted unknowns, in order.
const UNKNOWNS: usize = 11;

fn pack(p: &ArmParams) -> [f64; UNKNOWNS] {
    let [a1, a2, a3] = p.spam_angles_rad;
    let [k1, k2, k3] = p.spam_stiffness_n_per_m_pa.map(f64::ln);
    let [r1, r2, r3] = p.spam_rest_length_m;
    [
        a1,
        a2,
        a3,
        k1,
        k2,
        k3,
        r1,
        r2,
        r3,
        p.backbone_axial_stiffness_n_per_m.ln(),
        p.backbone_rest_length_m,
    ]
}

fn unpack(x: &[f64], fixed: &ArmParams) -> ArmParams {
    ArmParams {
        spam_offset_m: fixed.spam_offset_m,
        spam_angles_rad: [x[0], x[1], x[2]],
        spam_stiffness_n_per_m_pa: [x[3].exp(), x[4].exp(), x[5].exp()],
        spam_rest_length_m: [x[6], x[7], x[8]],
        backbone_axial_stiffness_n_per_m: x[9].exp(),
        backbone_rest_length_m: x[10],
        backbone_bending_stiffness_nm_per_rad: fixed.backbone_bending_stiffness_nm_per_rad,
    }
}

fn tip_error(params: &ArmParams, s: &Sample) -> Option<[f64; 3]> {
    let e = params.solve(s.pressures_pa).ok()?;
    Some(std::array::from_fn(|k| e.tip_m[k] - s.tip_m[k]))
}

/// Fits the parameters to `samples`, starting from `start` (whose offset d and bending stiffness
/// kappa are held fixed).
pub fn identify(samples: &[Sample], start: &ArmParams) -> Result<Identified, IdentifyError> {
    let needed = UNKNOWNS.div_ceil(3) + 1;
    if samples.len() < needed {
        return Err(IdentifyError::TooFewSamples {
            needed,
            got: samples.len(),
        });
    }
    for (index, s) in samples.iter().enumerate() {
        if s.pressures_pa.iter().any(|p| !(p.is_finite() && *p >= 0.0)) {
            return Err(IdentifyError::BadSample {
                index,
                reason: "pressures must be finite and >= 0".into(),
            });
        }
        if s.tip_m.iter().any(|v| !v.is_finite()) {
            return Err(IdentifyError::BadSample {
                index,
                reason: "tip coordinates must be finite".into(),
            });
        }
    }
    start.validate().map_err(|e| IdentifyError::BadStart(e.to_string()))?;
    let residual = |x: &[f64], r: &mut [f64]| {
        let params = unpack(x, start);
        for (j, s) in samples.iter().enumerate() {
            match tip_error(&params, s) {
                Some(err) => r[3 * j..3 * j + 3].copy_from_slice(&err),
                None => return false,
            }
        }
        true
    };
    let mut opts = LmOptions::unbounded(UNKNOWNS, 1e-6);
    opts.max_iterations = 200;
    opts.ftol = 1e-10;
    // Rest lengths stay positive; finite-difference steps suit each unknown's scale.
    for i in [6, 7, 8, 10] {
        opts.lower[i] = 1e-3;
        opts.step[i] = 1e-7;
    }
    let fit = minimize(residual, &pack(start), 3 * samples.len(), &opts)
        .ok_or_else(|| IdentifyError::BadStart("fk fails at the starting parameters".into()))?;
    let params = unpack(&fit.x, start);
    let errors: Vec<f64> = fit
        .residuals
        .chunks(3)
        .map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt())
        .collect();
    Ok(Identified {
        params,
        mean_error_m: errors.iter().sum::<f64>() / errors.len() as f64,
        max_error_m: errors.iter().copied().fold(0.0, f64::max),
        samples: samples.len(),
        iterations: fit.iterations,
    })
}
