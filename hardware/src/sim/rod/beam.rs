//! One section of the inflated backbone: its bending moment against its curvature, after Comer
//! and Levy (1963): a membrane tube that cannot carry compression, wrinkling on its concave side.

use std::f64::consts::PI;

/// A section is collapsed when its taut arc is less than a quarter of its circumference: the
/// pressurised wall then carries 94 % of its collapse moment, at 20 times the wrinkling
/// curvature (see [`InflatedBeam::moment`]).
pub const COLLAPSE_TAUT_HALF_ANGLE_RAD: f64 = PI / 4.0;

/// One section's moment-curvature law: the film's linear stiffness plus the pressurised wall's,
/// which wrinkles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InflatedBeam {
    /// The film's own bending stiffness, N m^2 (linear at any curvature).
    pub film_ei_nm2: f64,
    /// The pressurised wall's bending stiffness before it wrinkles, N m^2.
    pub wall_ei_nm2: f64,
    /// The moment at which the wall first wrinkles, N m (zero: it carries no moment).
    pub wrinkling_nm: f64,
}

impl InflatedBeam {
    /// The section of a tube of radius `radius_m` at gauge pressure `pressure_pa`, carrying an
    /// axial force `axial_n` (tension positive) besides the pressure's end load.
    pub fn new(film_ei_nm2: f64, wall_ei_nm2: f64, radius_m: f64, pressure_pa: f64, axial_n: f64) -> Self {
        let wall_tension = PI * pressure_pa * radius_m * radius_m + axial_n;
        Self {
            film_ei_nm2,
            wall_ei_nm2,
            wrinkling_nm: (0.5 * wall_tension * radius_m).max(0.0),
        }
    }

    /// The bending moment at curvature `kappa` (1/m, >= 0), and the half-angle of the wall's
    /// taut arc (pi: unwrinkled).
    ///
    /// Past wrinkling, a linear membrane whose strain vanishes at the wrinkle's edge `+-alpha`
    /// carries `N = 2 Et kappa R^2 (sin a - a cos a)` and `M = Et kappa R^3 (a - sin a cos a)`.
    /// With `N` fixed (the wall's tension), `kappa / kappa_w = pi / (sin a - a cos a)` and
    /// `M / M_w = (a - sin a cos a) / (sin a - a cos a)`: `M_w` at `a = pi`, `2 M_w` as `a -> 0`.
    pub fn moment(&self, kappa: f64) -> (f64, f64) {
        let film = self.film_ei_nm2 * kappa;
        if self.wall_ei_nm2 <= 0.0 {
            return (film, PI);
        }
        let kappa_w = self.wrinkling_nm / self.wall_ei_nm2;
        if kappa <= kappa_w {
            return (film + self.wall_ei_nm2 * kappa, PI);
        }
        if kappa_w <= 0.0 {
            return (film, 0.0);
        }
        let alpha = taut_half_angle(PI * kappa_w / kappa);
        let (s, c) = alpha.sin_cos();
        let g = s - alpha * c;
        (film + self.wrinkling_nm * (alpha - s * c) / g, alpha)
    }
}

/// The `alpha` in (0, pi] with `sin a - a cos a = g` (increasing: its derivative is `a sin a`).
fn taut_half_angle(g: f64) -> f64 {
    if g >= PI {
        return PI;
    }
    // Small alpha: g ~ a^3 / 3.
    let mut a = (3.0 * g).cbrt().min(PI);
    for _ in 0..40 {
        let (s, c) = a.sin_cos();
        let f = s - a * c - g;
        let d = a * s;
        if d <= 1e-15 {
            break;
        }
        let next = (a - f / d).clamp(0.5 * a, PI.min(a + 0.5));
        if (next - a).abs() < 1e-14 {
            return next;
        }
        a = next;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wrinkled_law_runs_from_the_wrinkling_moment_to_twice_it() {
        let beam = InflatedBeam::new(0.0, 0.05, 0.024, 10_000.0, 0.0);
        assert!((beam.wrinkling_nm - PI * 1e4 * 0.024f64.powi(3) / 2.0).abs() < 1e-12);
        let kappa_w = beam.wrinkling_nm / 0.05;
        let (at_w, alpha) = beam.moment(kappa_w);
        assert!((at_w - beam.wrinkling_nm).abs() < 1e-12 && alpha == PI);
        // Just past it, continuous; far past it, toward 2 M_w; monotone throughout.
        let mut last = at_w;
        for f in [1.0001, 1.1, 2.0, 5.0, 20.0, 100.0, 1e4] {
            let (m, a) = beam.moment(f * kappa_w);
            assert!(m > last && m < 2.0 * beam.wrinkling_nm && a < PI, "{f}: {m} {a}");
            last = m;
        }
        assert!((beam.moment(1.0001 * kappa_w).0 / at_w - 1.0).abs() < 1e-3);
        assert!(last > 1.99 * beam.wrinkling_nm);
    }

    #[test]
    fn the_taut_angle_inverts_its_function() {
        for a in [1e-3f64, 0.1, 0.7, 1.5, 2.5, 3.1] {
            let g = a.sin() - a * a.cos();
            assert!((taut_half_angle(g) - a).abs() < 1e-9, "{a}");
        }
    }
}
