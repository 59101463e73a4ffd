//! Incomplete elliptic integrals of the first and second kind, F(phi|m) and E(phi|m).
//!
//! Carlson's symmetric forms R_F and R_D, duplication to convergence, then the fifth-order
//! series (B. C. Carlson, "Numerical computation of real or complex elliptic integrals",
//! Numerical Algorithms 10, 1995). Relative accuracy is about 1e-15 for the arguments the sPAM
//! model uses (0 <= m <= 1, |phi| <= pi/2); the tests check 1e-12 against quadrature.

use std::f64::consts::FRAC_PI_2;

/// Convergence tolerance of the duplication: the series error is about TOL^6.
const TOL: f64 = 1e-3;

/// Carlson's R_F(x, y, z) for non-negative arguments, at most one of them zero.
pub fn carlson_rf(x: f64, y: f64, z: f64) -> f64 {
    let (mut x, mut y, mut z) = (x, y, z);
    loop {
        let (sx, sy, sz) = (x.sqrt(), y.sqrt(), z.sqrt());
        let lambda = sx * (sy + sz) + sy * sz;
        x = 0.25 * (x + lambda);
        y = 0.25 * (y + lambda);
        z = 0.25 * (z + lambda);
        let mean = (x + y + z) / 3.0;
        let (dx, dy, dz) = ((mean - x) / mean, (mean - y) / mean, (mean - z) / mean);
        if dx.abs().max(dy.abs()).max(dz.abs()) < TOL {
            let e2 = dx * dy - dz * dz;
            let e3 = dx * dy * dz;
            return (1.0 + (e2 / 24.0 - 0.1 - 3.0 / 44.0 * e3) * e2 + e3 / 14.0) / mean.sqrt();
        }
    }
}

/// Carlson's R_D(x, y, z) for non-negative x, y (at most one zero) and positive z.
pub fn carlson_rd(x: f64, y: f64, z: f64) -> f64 {
    let (mut x, mut y, mut z) = (x, y, z);
    let mut sum = 0.0;
    let mut factor = 1.0;
    loop {
        let (sx, sy, sz) = (x.sqrt(), y.sqrt(), z.sqrt());
        let lambda = sx * (sy + sz) + sy * sz;
        sum += factor / (sz * (z + lambda));
        factor *= 0.25;
        x = 0.25 * (x + lambda);
        y = 0.25 * (y + lambda);
        z = 0.25 * (z + lambda);
        let mean = 0.2 * (x + y + 3.0 * z);
        let (dx, dy, dz) = ((mean - x) / mean, (mean - y) / mean, (mean - z) / mean);
        if dx.abs().max(dy.abs()).max(dz.abs()) < TOL {
            let (c1, c2, c3, c4) = (3.0 / 14.0, 1.0 / 6.0, 9.0 / 22.0, 3.0 / 26.0);
            let (c5, c6) = (0.25 * c3, 1.5 * c4);
            let ea = dx * dy;
            let eb = dz * dz;
            let ec = ea - eb;
            let ed = ea - 6.0 * eb;
            let ee = ed + ec + ec;
            let series = 1.0 + ed * (-c1 + c5 * ed - c6 * dz * ee) + dz * (c2 * ee + dz * (-c3 * ec + dz * c4 * ea));
            return 3.0 * sum + factor * series / (mean * mean.sqrt());
        }
    }
}

/// F(phi|m) on the principal range |phi| <= pi/2, where the symmetric form applies directly.
fn f_principal(phi: f64, m: f64) -> f64 {
    let (s, c) = phi.sin_cos();
    s * carlson_rf(c * c, 1.0 - m * s * s, 1.0)
}

/// E(phi|m) on the principal range |phi| <= pi/2.
fn e_principal(phi: f64, m: f64) -> f64 {
    let (s, c) = phi.sin_cos();
    if m == 1.0 {
        // R_F and R_D both diverge at phi = pi/2 here; the integrand is cos t.
        return s;
    }
    let (x, y) = (c * c, 1.0 - m * s * s);
    s * carlson_rf(x, y, 1.0) - m / 3.0 * s * s * s * carlson_rd(x, y, 1.0)
}

/// Splits phi into n*pi + r with |r| <= pi/2, for the quasi-periodicity F(r + n pi) = F(r) + 2nK.
fn reduce(phi: f64) -> (f64, f64) {
    let n = (phi / std::f64::consts::PI).round();
    (n, phi - n * std::f64::consts::PI)
}

/// Incomplete elliptic integral of the first kind, F(phi|m) = int_0^phi dt / sqrt(1 - m sin^2 t).
///
/// `m` is the parameter (k^2). Defined for m * sin^2(phi) < 1; NaN outside.
pub fn ellip_f(phi: f64, m: f64) -> f64 {
    if !(phi.is_finite() && m.is_finite()) {
        return f64::NAN;
    }
    let (n, r) = reduce(phi);
    if n == 0.0 {
        return f_principal(r, m);
    }
    if m >= 1.0 {
        return f64::NAN;
    }
    f_principal(r, m) + 2.0 * n * f_principal(FRAC_PI_2, m)
}

/// Incomplete elliptic integral of the second kind, E(phi|m) = int_0^phi sqrt(1 - m sin^2 t) dt.
pub fn ellip_e(phi: f64, m: f64) -> f64 {
    if !(phi.is_finite() && m.is_finite()) {
        return f64::NAN;
    }
    let (n, r) = reduce(phi);
    if n == 0.0 {
        return e_principal(r, m);
    }
    e_principal(r, m) + 2.0 * n * e_principal(FRAC_PI_2, m)
}

/// Complete elliptic integral of the first kind K(m).
pub fn ellip_k(m: f64) -> f64 {
    f_principal(FRAC_PI_2, m)
}

/// Complete elliptic integral of the second kind E(m).
pub fn ellip_ecomplete(m: f64) -> f64 {
    e_principal(FRAC_PI_2, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Composite 8-point Gauss-Legendre quadrature: an independent reference.
    fn quad(f: impl Fn(f64) -> f64, a: f64, b: f64) -> f64 {
        const X: [f64; 4] = [
            0.183_434_642_495_649_8,
            0.525_532_409_916_329,
            0.796_666_477_413_626_7,
            0.960_289_856_497_536_3,
        ];
        const W: [f64; 4] = [
            0.362_683_783_378_362,
            0.313_706_645_877_887_3,
            0.222_381_034_453_374_5,
            0.101_228_536_290_376_3,
        ];
        let panels = 400;
        let h = (b - a) / f64::from(panels);
        let mut sum = 0.0;
        for i in 0..panels {
            let mid = a + (f64::from(i) + 0.5) * h;
            for (x, w) in X.iter().zip(W) {
                sum += w * (f(mid + 0.5 * h * x) + f(mid - 0.5 * h * x));
            }
        }
        0.5 * h * sum
    }

    #[test]
    fn complete_integrals_match_tabulated_values() {
        // Abramowitz & Stegun Table 17.1, m = 0.5.
        assert!((ellip_k(0.5) - 1.854_074_677_301_372).abs() < 1e-14);
        assert!((ellip_ecomplete(0.5) - 1.350_643_881_047_675_5).abs() < 1e-14);
        assert!((ellip_k(0.0) - FRAC_PI_2).abs() < 1e-15);
        assert!((ellip_ecomplete(1.0) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn legendre_relation_holds() {
        for &m in &[0.01, 0.2, 0.5, 0.7, 0.93] {
            let (k, e) = (ellip_k(m), ellip_ecomplete(m));
            let (k1, e1) = (ellip_k(1.0 - m), ellip_ecomplete(1.0 - m));
            assert!((e * k1 + e1 * k - k * k1 - FRAC_PI_2).abs() < 1e-13, "m = {m}");
        }
    }

    #[test]
    fn incomplete_integrals_match_quadrature_to_1e12() {
        for &m in &[0.0, 0.1, 0.3, 0.5, 0.75, 0.95] {
            for &phi in &[0.05, 0.4, 0.9, 1.2, 1.45, 1.56] {
                let f_ref = quad(|t| 1.0 / (1.0 - m * t.sin().powi(2)).sqrt(), 0.0, phi);
                let e_ref = quad(|t| (1.0 - m * t.sin().powi(2)).sqrt(), 0.0, phi);
                let (f, e) = (ellip_f(phi, m), ellip_e(phi, m));
                assert!(
                    (f - f_ref).abs() < 1e-12 * f_ref.max(1.0),
                    "F({phi}|{m}) {f} vs {f_ref}"
                );
                assert!(
                    (e - e_ref).abs() < 1e-12 * e_ref.max(1.0),
                    "E({phi}|{m}) {e} vs {e_ref}"
                );
            }
        }
    }

    #[test]
    fn quasi_periodicity_and_oddness() {
        let m = 0.4;
        assert!((ellip_f(-0.7, m) + ellip_f(0.7, m)).abs() < 1e-15);
        let f = ellip_f(0.3 + std::f64::consts::PI, m);
        assert!((f - ellip_f(0.3, m) - 2.0 * ellip_k(m)).abs() < 1e-13);
        assert!(ellip_f(f64::NAN, m).is_nan());
    }
}
