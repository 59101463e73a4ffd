//! Levenberg-Marquardt least squares with box bounds and a finite-difference Jacobian.
//!
//! Used for parameter identification (the paper used MATLAB's fmincon) and to polish inverse
//! kinematics. Marquardt's diagonal scaling makes it indifferent to the units of the unknowns.

use nalgebra::{DMatrix, DVector};

/// How the solver searches.
#[derive(Debug, Clone)]
pub struct LmOptions {
    pub max_iterations: usize,
    /// Per-unknown lower and upper bounds; steps are projected onto them.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Per-unknown finite-difference step.
    pub step: Vec<f64>,
    /// Stop once an accepted step lowers the cost by less than this fraction.
    pub ftol: f64,
}

impl LmOptions {
    pub fn unbounded(n: usize, step: f64) -> Self {
        Self {
            max_iterations: 100,
            lower: vec![f64::NEG_INFINITY; n],
            upper: vec![f64::INFINITY; n],
            step: vec![step; n],
            ftol: 1e-12,
        }
    }
}

/// The solver's answer.
#[derive(Debug, Clone)]
pub struct LmResult {
    pub x: Vec<f64>,
    /// Half the sum of squared residuals at `x`.
    pub cost: f64,
    pub residuals: Vec<f64>,
    pub iterations: usize,
}

fn project(x: &mut [f64], opts: &LmOptions) {
    for (i, v) in x.iter_mut().enumerate() {
        *v = v.clamp(opts.lower[i], opts.upper[i]);
    }
}

/// Minimises 1/2 |r(x)|^2, where `residual(x, r)` fills `r` (length `m`) and returns false if it
/// cannot be evaluated at x (that point then counts as infinitely bad).
pub fn minimize(
    mut residual: impl FnMut(&[f64], &mut [f64]) -> bool,
    x0: &[f64],
    m: usize,
    opts: &LmOptions,
) -> Option<LmResult> {
    let n = x0.len();
    let mut x = x0.to_vec();
    project(&mut x, opts);
    let mut r = vec![0.0; m];
    if !residual(&x, &mut r) {
        return None;
    }
    let half_sq = |r: &[f64]| 0.5 * r.iter().map(|v| v * v).sum::<f64>();
    let mut cost = half_sq(&r);
    let mut lambda = 1e-3;
    let (mut r_plus, mut r_minus, mut r_try) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    let mut jacobian = DMatrix::<f64>::zeros(m, n);
    let mut iterations = 0;
    while iterations < opts.max_iterations {
        iterations += 1;
        for j in 0..n {
            let h = opts.step[j];
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[j] = (x[j] + h).min(opts.upper[j]);
            xm[j] = (x[j] - h).max(opts.lower[j]);
            let span = xp[j] - xm[j];
            if span <= 0.0 || !residual(&xp, &mut r_plus) || !residual(&xm, &mut r_minus) {
                jacobian.column_mut(j).fill(0.0);
                continue;
            }
            for i in 0..m {
                jacobian[(i, j)] = (r_plus[i] - r_minus[i]) / span;
            }
        }
        let rv = DVector::from_column_slice(&r);
        let gradient = jacobian.transpose() * &rv;
        let normal = jacobian.transpose() * &jacobian;
        let scale = normal.diagonal().max().max(1e-300);
        let mut improved = false;
        while lambda < 1e16 {
            let mut damped = normal.clone();
            for j in 0..n {
                damped[(j, j)] += lambda * normal[(j, j)].max(1e-12 * scale);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&(-&gradient))) else {
                lambda *= 10.0;
                continue;
            };
            let mut trial: Vec<f64> = x.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
            project(&mut trial, opts);
            if residual(&trial, &mut r_try) {
                let trial_cost = half_sq(&r_try);
                if trial_cost < cost {
                    let decrease = (cost - trial_cost) / cost.max(1e-300);
                    x = trial;
                    std::mem::swap(&mut r, &mut r_try);
                    cost = trial_cost;
                    lambda = (lambda / 3.0).max(1e-12);
                    improved = decrease > opts.ftol;
                    break;
                }
            }
            lambda *= 4.0;
        }
        if !improved || cost == 0.0 {
            break;
        }
    }
    Some(LmResult {
        x,
        cost,
        residuals: r,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_rosenbrock_and_respects_bounds() {
        let f = |x: &[f64], r: &mut [f64]| {
            r[0] = 10.0 * (x[1] - x[0] * x[0]);
            r[1] = 1.0 - x[0];
            true
        };
        let mut opts = LmOptions::unbounded(2, 1e-7);
        opts.max_iterations = 500;
        let res = minimize(f, &[-1.2, 1.0], 2, &opts).unwrap_or_else(|| panic!("no result"));
        assert!(
            (res.x[0] - 1.0).abs() < 1e-6 && (res.x[1] - 1.0).abs() < 1e-6,
            "{:?}",
            res.x
        );
        opts.upper = vec![0.5, 10.0];
        let res = minimize(f, &[-1.2, 1.0], 2, &opts).unwrap_or_else(|| panic!("no result"));
        assert!(res.x[0] <= 0.5 && (res.x[0] - 0.5).abs() < 1e-6, "{:?}", res.x);
    }
}
