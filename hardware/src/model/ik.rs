//! Inverse kinematics: the least-pressure, non-negative sPAM pressures that reach a bend or a tip.
//!
//! The moment a bend needs, kappa w / d, is a non-negative combination of exactly two adjacent
//! sPAM directions. Adding pressure to the third only raises all tensions and shortens the
//! backbone, so the least-pressure solution leaves one sPAM at zero. A tip fixes the backbone
//! length too, which only the backbone pressure can change.

use super::kinematics::{arc_from_tip, ArmParams, Equilibrium, KinematicsError};
use super::lm::{minimize, LmOptions};
use super::robot::{ModelError, RobotModel};

/// Why a target cannot be solved for.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error("the target must be finite, and a tip must lie off the base (got {0:?})")]
    BadTarget(Vec<f64>),
    #[error("the bend needs sPAM {spam} to pull while it is slack: out of the model's reach")]
    Unreachable { spam: usize },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
}

/// A solved target: the pressures, and the equilibrium they produce.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    pub pressures_pa: [f64; 3],
    pub backbone_pa: f64,
    pub params: ArmParams,
    pub equilibrium: Equilibrium,
    /// Distance from the equilibrium's tip to the target tip.
    pub residual_m: f64,
    /// Whether the pressures are within the configured limits and the residual below 0.1 mm.
    pub reachable: bool,
}

const PAIRS: [(usize, usize); 3] = [(0, 1), (1, 2), (2, 0)];

/// The two-sPAM, least-pressure solution for a bending vector at fixed parameters.
pub fn pressures_for_bend(params: &ArmParams, bend: [f64; 2]) -> Result<[f64; 3], IkError> {
    if !(bend[0].is_finite() && bend[1].is_finite()) {
        return Err(IkError::BadTarget(bend.to_vec()));
    }
    params.validate()?;
    if bend == [0.0, 0.0] {
        return Ok([0.0; 3]);
    }
    let d = params.spam_offset_m;
    let moment = [
        params.backbone_bending_stiffness_nm_per_rad * bend[0] / d,
        params.backbone_bending_stiffness_nm_per_rad * bend[1] / d,
    ];
    let unit = |i: usize| {
        let (s, c) = params.spam_angles_rad[i].sin_cos();
        [c, s]
    };
    // Moment = T_j u_j + T_k u_k, solved by Cramer's rule for each adjacent pair.
    let mut tension = None;
    for (j, k) in PAIRS {
        let (a, b) = (unit(j), unit(k));
        let det = a[0] * b[1] - a[1] * b[0];
        if det.abs() < 1e-12 {
            continue;
        }
        let tj = (moment[0] * b[1] - moment[1] * b[0]) / det;
        let tk = (a[0] * moment[1] - a[1] * moment[0]) / det;
        let tol = -1e-12 * (tj.abs() + tk.abs());
        if tj >= tol && tk >= tol {
            let mut t = [0.0; 3];
            t[j] = tj.max(0.0);
            t[k] = tk.max(0.0);
            tension = Some(t);
            break;
        }
    }
    let tension = tension.ok_or_else(|| IkError::BadTarget(bend.to_vec()))?;
    // Eq. (15) gives the backbone length; each tensioned sPAM must then be stretched.
    let length = params.backbone_rest_length_m - tension.iter().sum::<f64>() / params.backbone_axial_stiffness_n_per_m;
    let lengths = params.spam_lengths(bend, length);
    let mut p = [0.0; 3];
    for i in 0..3 {
        if tension[i] > 0.0 {
            let stretch = lengths[i] - params.spam_rest_length_m[i];
            if stretch <= 0.0 {
                return Err(IkError::Unreachable { spam: i + 1 });
            }
            p[i] = tension[i] / (params.spam_stiffness_n_per_m_pa[i] * stretch);
        }
    }
    Ok(p)
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl RobotModel {
    fn solution(&self, p: [f64; 3], backbone_pa: f64, target: [f64; 3]) -> Result<IkSolution, IkError> {
        let params = self.params_at(backbone_pa)?;
        let equilibrium = params.solve(p)?;
        let residual_m = distance(equilibrium.tip_m, target);
        let within = p.iter().all(|&v| v <= self.max_spam_pa() * (1.0 + 1e-9));
        Ok(IkSolution {
            pressures_pa: p,
            backbone_pa,
            params,
            equilibrium,
            residual_m,
            reachable: within && residual_m < 1e-4,
        })
    }

    /// Pressures for the bend (theta, phi) at backbone pressure `backbone_pa`.
    pub fn ik_bend(&self, theta: f64, phi: f64, backbone_pa: f64) -> Result<IkSolution, IkError> {
        if !(theta.is_finite() && phi.is_finite() && theta >= 0.0) {
            return Err(IkError::BadTarget(vec![theta, phi]));
        }
        let params = self.params_at(backbone_pa)?;
        let bend = [theta * phi.cos(), theta * phi.sin()];
        let p = pressures_for_bend(&params, bend)?;
        let length = params.solve(p)?.length_m;
        self.solution(p, backbone_pa, super::kinematics::tip_from_arc(bend, length))
    }

    /// Pressures for a tip position. With `backbone_pa` None the backbone pressure is free within
    /// its limits and chosen to match the arc length the tip needs.
    pub fn ik_tip(&self, tip: [f64; 3], backbone_pa: Option<f64>) -> Result<IkSolution, IkError> {
        let (bend, length) = arc_from_tip(tip).ok_or_else(|| IkError::BadTarget(tip.to_vec()))?;
        let length_at = |pb: f64| -> Result<([f64; 3], f64), IkError> {
            let params = self.params_at(pb)?;
            let p = pressures_for_bend(&params, bend)?;
            Ok((p, params.solve(p)?.length_m))
        };
        let backbone = match backbone_pa {
            Some(pb) => pb,
            None => {
                // Scan the backbone range for the length the arc needs, then polish by Brent.
                let max = self.max_backbone_pa();
                // The length depends only weakly on the backbone pressure and may have close roots: a fine grid.
                const STEPS: u32 = 300;
                let grid: Vec<f64> = (0..=STEPS).map(|i| max * f64::from(i) / f64::from(STEPS)).collect();
                let errors: Vec<Option<f64>> = grid
                    .iter()
                    .map(|&pb| length_at(pb).ok().map(|(_, l)| l - length))
                    .collect();
                // The length need not be monotone in the backbone pressure: solve every bracket
                // and keep the least-pressure root within the sPAM limit.
                let roots: Vec<f64> = (0..STEPS as usize)
                    .filter(|&i| matches!((errors[i], errors[i + 1]), (Some(a), Some(b)) if a * b <= 0.0))
                    .filter_map(|i| {
                        super::roots::brent(
                            |pb| length_at(pb).map_or(f64::NAN, |(_, l)| l - length),
                            grid[i],
                            grid[i + 1],
                            1e-6,
                        )
                    })
                    .collect();
                let cost =
                    |pb: &f64| length_at(*pb).map_or(f64::INFINITY, |(p, _)| p.iter().copied().fold(0.0, f64::max));
                let within = roots
                    .iter()
                    .copied()
                    .filter(|pb| cost(pb) <= self.max_spam_pa())
                    .min_by(|a, b| cost(a).total_cmp(&cost(b)));
                match within.or_else(|| roots.first().copied()) {
                    Some(pb) => pb,
                    None => {
                        let best = (0..=STEPS as usize)
                            .filter_map(|i| errors[i].map(|e| (i, e.abs())))
                            .min_by(|a, b| a.1.total_cmp(&b.1));
                        best.map_or(self.nominal_backbone_pa(), |(i, _)| grid[i])
                    }
                }
            }
        };
        let start = length_at(backbone).map(|(p, _)| p).unwrap_or([0.0; 3]);
        let first = self.solution(start, backbone, tip)?;
        if first.reachable {
            return Ok(first);
        }
        // Not exactly reachable: least squares on the tip over the active sPAMs (and the
        // backbone when it is free), within the pressure limits.
        let active: Vec<usize> = if start.iter().any(|&p| p > 0.0) {
            (0..3).filter(|&i| start[i] > 0.0).collect()
        } else {
            vec![0, 1, 2]
        };
        let free_backbone = backbone_pa.is_none();
        let mut x0: Vec<f64> = active.iter().map(|&i| start[i]).collect();
        let (mut lower, mut upper) = (vec![0.0; active.len()], vec![self.max_spam_pa(); active.len()]);
        if free_backbone {
            x0.push(backbone);
            lower.push(0.0);
            upper.push(self.max_backbone_pa());
        }
        let unpack = |x: &[f64]| {
            let mut p = [0.0; 3];
            for (slot, &i) in active.iter().enumerate() {
                p[i] = x[slot];
            }
            (p, if free_backbone { x[active.len()] } else { backbone })
        };
        let n = x0.len();
        let opts = LmOptions {
            max_iterations: 100,
            lower,
            upper,
            step: vec![1.0; n],
            ftol: 1e-14,
        };
        let residual = |x: &[f64], r: &mut [f64]| {
            let (p, pb) = unpack(x);
            match self.params_at(pb).ok().and_then(|params| params.solve(p).ok()) {
                Some(e) => {
                    for k in 0..3 {
                        r[k] = e.tip_m[k] - tip[k];
                    }
                    true
                }
                None => false,
            }
        };
        let x0_clamped: Vec<f64> = x0
            .iter()
            .zip(opts.lower.iter().zip(&opts.upper))
            .map(|(v, (lo, hi))| v.clamp(*lo, *hi))
            .collect();
        let fitted = minimize(residual, &x0_clamped, 3, &opts)
            .map(|r| r.x)
            .unwrap_or(x0_clamped);
        let (p, pb) = unpack(&fitted);
        let refined = self.solution(p, pb, tip)?;
        Ok(if refined.residual_m < first.residual_m || !first.reachable {
            refined
        } else {
            first
        })
    }
}
