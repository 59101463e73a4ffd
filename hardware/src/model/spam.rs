//! The sPAM actuator model, paper Section III-A, Eqs. (1)-(4), read as the contract reads them (README "The models from the command line").
//!
//! Each segment between two o-rings is a pleated PAM (Daerden). A segment too long for its tube
//! is one PPAM under load, while its bulge fits the tube; nearer zero tension the tube holds
//! the bulge, and the segment is a shorter curved PPAM and a cylindrical rest (paper Fig. 5, 6c).

use super::elliptic::{ellip_e, ellip_f, ellip_k};
use super::roots::brent;
use std::f64::consts::{FRAC_PI_2, PI};

/// Root-finding tolerance on the shape parameters (m, phi_R).
const XTOL: f64 = 1e-15;

/// The segment contractions the spring fit of Fig. 6(d) spans: where the arm's pulling sPAM
/// works (a bend of up to about 2 rad contracts it by up to 0.2). Below 0.05 the film is nearly
/// flat and the tension diverges; an sPAM stretched there is an antagonist, a strap.
pub const SPRING_FIT_EPS: (f64, f64) = (0.05, 0.2);

/// Why an sPAM computation has no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpamError {
    #[error("{name} must be a positive, finite length in metres (got {value})")]
    BadLength { name: &'static str, value: f64 },
    #[error("o-ring diameter 2R = {ring_m} m must be smaller than the tube diameter 2W/pi = {tube_m} m")]
    RingTooWide { ring_m: f64, tube_m: f64 },
    #[error("contraction must lie in (0, 1) (got {0})")]
    BadContraction(f64),
    #[error("pressure must be a finite gauge pressure >= 0 Pa (got {0})")]
    BadPressure(f64),
    #[error("the PPAM shape equations (Eq. 3) have no solution for l0/R = {aspect}, eps = {eps}")]
    NoShape { aspect: f64, eps: f64 },
}

/// The shape of one inflated PPAM segment: the solution (m, phi_R) of Eq. (3) at contraction eps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PpamShape {
    /// Contraction ratio eps = 1 - l / l0.
    pub eps: f64,
    /// Parameter (k^2) of the elliptic integrals.
    pub m: f64,
    /// Membrane angle at the o-ring, phi_R.
    pub phi_r: f64,
}

impl PpamShape {
    /// Eq. (4) divided by pi p R^2: the tension per unit pressure and unit o-ring area.
    pub fn normalized_tension(&self) -> f64 {
        let c = self.phi_r.cos();
        (1.0 - 2.0 * self.m) / (2.0 * self.m * c * c)
    }

    /// Eq. (2): the diameter of the widest cross-section, for o-ring radius `r`.
    pub fn bulge_diameter(&self, r: f64) -> f64 {
        2.0 * r / self.phi_r.cos()
    }
}

/// phi_R solving the second line of Eq. (3), F(phi|m) = (l0/R) sqrt(m) cos(phi), for one m.
fn phi_for(aspect: f64, m: f64) -> Option<f64> {
    let rhs = aspect * m.sqrt();
    brent(|phi| ellip_f(phi, m) - rhs * phi.cos(), 0.0, FRAC_PI_2, XTOL)
}

/// The contraction that the first line of Eq. (3) gives for a shape (m, phi): E/F = 1 - eps/2.
fn eps_for(m: f64, phi: f64) -> f64 {
    2.0 * (1.0 - ellip_e(phi, m) / ellip_f(phi, m))
}

/// The zero-tension (maximum-contraction) shape of a PPAM of aspect ratio l0/R: Eq. (4) = 0 at m = 1/2.
pub fn ppam_zero_tension(aspect: f64) -> Result<PpamShape, SpamError> {
    let m = 0.5;
    let phi_r = phi_for(aspect, m).ok_or(SpamError::NoShape { aspect, eps: f64::NAN })?;
    Ok(PpamShape {
        eps: eps_for(m, phi_r),
        m,
        phi_r,
    })
}

/// The PPAM shape at contraction `eps` (0 < eps <= zero-tension contraction), from Eq. (3).
pub fn ppam_shape(aspect: f64, eps: f64) -> Result<PpamShape, SpamError> {
    let no_shape = SpamError::NoShape { aspect, eps };
    let max = ppam_zero_tension(aspect)?;
    if !(eps > 0.0 && eps <= max.eps) {
        return if (eps - max.eps).abs() < 1e-15 {
            Ok(max)
        } else {
            Err(no_shape)
        };
    }
    // eps grows monotonically with m from 0 (m -> 0, a straight membrane) to eps_max (m = 1/2).
    let residual = |m: f64| phi_for(aspect, m).map_or(f64::NAN, |phi| eps_for(m, phi) - eps);
    let m = brent(residual, 1e-14, 0.5, XTOL).ok_or(no_shape.clone())?;
    let phi_r = phi_for(aspect, m).ok_or(no_shape)?;
    Ok(PpamShape { eps, m, phi_r })
}

/// The geometry of one sPAM: a flat tube of width W with o-rings of radius R every l0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpamGeometry {
    /// Flat (deflated) width W of the tube.
    pub width_m: f64,
    /// O-ring radius R (half the outer diameter).
    pub oring_radius_m: f64,
    /// Deflated spacing l0 between o-rings.
    pub spacing_m: f64,
}

/// Everything `softarm model spam` reports about a geometry (the contract's keys).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SpamAnalysis {
    pub d_tube_m: f64,
    /// PPAM zero-tension contraction at this spacing, ignoring the tube.
    pub ppam_eps_max: f64,
    /// Eq. (2) at `ppam_eps_max`.
    pub bulge_diameter_m: f64,
    /// Whether that bulge fits inside the tube, so the whole segment is a PPAM.
    pub ppam_valid: bool,
    /// The spacing whose zero-tension bulge equals `d_tube_m`.
    pub optimal_spacing_m: f64,
    pub optimal_eps_max: f64,
    /// The sPAM's own zero-tension contraction, counting any inactive length.
    pub eps_max: f64,
    /// The length of each segment that contracts: min(l0, optimal spacing).
    pub active_length_m: f64,
}

/// A linear spring fitted to one segment's tension curve (Fig. 6d): T = p k (l - l_eq).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SegmentSpring {
    /// k per segment, in N / (m Pa).
    pub stiffness_n_per_m_pa: f64,
    /// The segment's length at which the fitted line's tension is zero, l_eq.
    pub rest_length_m: f64,
    /// Coefficient of determination of the fit over its range.
    pub r_squared: f64,
}

impl SegmentSpring {
    /// The spring of a whole sPAM of deflated length `length_m`: its segments act in series.
    pub fn for_spam(&self, spacing_m: f64, length_m: f64) -> (f64, f64) {
        let segments = length_m / spacing_m;
        (self.stiffness_n_per_m_pa / segments, self.rest_length_m * segments)
    }
}

impl SpamGeometry {
    /// Checks the geometry: positive finite lengths, and o-rings narrower than the tube.
    pub fn new(width_m: f64, oring_radius_m: f64, spacing_m: f64) -> Result<Self, SpamError> {
        for (name, value) in [
            ("width", width_m),
            ("o-ring radius", oring_radius_m),
            ("spacing", spacing_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SpamError::BadLength { name, value });
            }
        }
        let geometry = Self {
            width_m,
            oring_radius_m,
            spacing_m,
        };
        if 2.0 * oring_radius_m >= geometry.d_tube() {
            return Err(SpamError::RingTooWide {
                ring_m: 2.0 * oring_radius_m,
                tube_m: geometry.d_tube(),
            });
        }
        Ok(geometry)
    }

    /// The inflated tube's diameter, 2W/pi (paper Section II-A).
    pub fn d_tube(&self) -> f64 {
        2.0 * self.width_m / PI
    }

    /// The zero-tension shape whose bulge just fills the tube, and the spacing that gives it.
    ///
    /// At m = 1/2, Eq. (2) fixes cos(phi_R) = 2R / d_tube and Eq. (3) then gives l0 in closed form.
    pub fn optimal(&self) -> (f64, PpamShape) {
        let phi_r = (2.0 * self.oring_radius_m / self.d_tube()).acos();
        let m = 0.5;
        let aspect = ellip_f(phi_r, m) / (m.sqrt() * phi_r.cos());
        (
            aspect * self.oring_radius_m,
            PpamShape {
                eps: eps_for(m, phi_r),
                m,
                phi_r,
            },
        )
    }

    /// The length of each segment that contracts.
    pub fn active_length(&self) -> f64 {
        self.spacing_m.min(self.optimal().0)
    }

    pub fn analyse(&self) -> Result<SpamAnalysis, SpamError> {
        let r = self.oring_radius_m;
        let ppam = ppam_zero_tension(self.spacing_m / r)?;
        let bulge = ppam.bulge_diameter(r);
        let (optimal_spacing, optimal) = self.optimal();
        let ppam_valid = bulge <= self.d_tube();
        let eps_max = if ppam_valid {
            ppam.eps
        } else {
            optimal.eps * optimal_spacing / self.spacing_m
        };
        Ok(SpamAnalysis {
            d_tube_m: self.d_tube(),
            ppam_eps_max: ppam.eps,
            bulge_diameter_m: bulge,
            ppam_valid,
            optimal_spacing_m: optimal_spacing,
            optimal_eps_max: optimal.eps,
            eps_max,
            active_length_m: self.active_length(),
        })
    }

    /// The shape of a segment under load at contraction `eps`: the whole segment as one PPAM
    /// while its bulge fits the tube, and beyond that a PPAM whose bulge the tube holds at
    /// `d_tube` over a curved (active) length `l_a <= l0`, with a cylindrical rest. Answers the
    /// shape and its active length. `None` at or beyond `eps_max`, where the sPAM is slack.
    pub fn shape_under_load(&self, eps: f64) -> Result<Option<(PpamShape, f64)>, SpamError> {
        if !(eps > 0.0 && eps < 1.0) {
            return Err(SpamError::BadContraction(eps));
        }
        let (r, l0) = (self.oring_radius_m, self.spacing_m);
        if eps >= self.analyse()?.eps_max {
            return Ok(None);
        }
        let Some((phi_r, m_switch)) = self.constrained_switch() else {
            // The whole segment's zero-tension bulge fits the tube: one PPAM at every load.
            return Ok(Some((ppam_shape(l0 / r, eps)?, l0)));
        };
        if eps <= eps_for(m_switch, phi_r) {
            return Ok(Some((ppam_shape(l0 / r, eps)?, l0)));
        }
        // The bulge is held at the tube: cos phi_R = 2R / d_tube (Eq. 2). The curved part of
        // length l_a(m) contracts by eps_a(m) (Eq. 3), and together they take the segment's
        // contraction: l_a(m) eps_a(m) = eps l0, monotone in m from the switch to m = 1/2.
        let no_shape = SpamError::NoShape { aspect: l0 / r, eps };
        let shortening = |m: f64| 2.0 * r * (ellip_f(phi_r, m) - ellip_e(phi_r, m)) / (m.sqrt() * phi_r.cos());
        let m = brent(|m| shortening(m) - eps * l0, m_switch, 0.5, XTOL).ok_or(no_shape)?;
        Ok(Some((
            PpamShape {
                eps: eps_for(m, phi_r),
                m,
                phi_r,
            },
            self.curved_length(phi_r, m),
        )))
    }

    /// The curved length of a PPAM whose o-ring angle is `phi_r`, at parameter `m` (Eq. 3).
    fn curved_length(&self, phi_r: f64, m: f64) -> f64 {
        self.oring_radius_m * ellip_f(phi_r, m) / (m.sqrt() * phi_r.cos())
    }

    /// Where an over-long segment's bulge first meets the tube under load: the tube's o-ring
    /// angle, and the parameter `m` at which the curved length is the whole segment. `None`
    /// when the segment is not over-long (its zero-tension bulge fits the tube).
    fn constrained_switch(&self) -> Option<(f64, f64)> {
        let (optimal_spacing, optimal) = self.optimal();
        if self.spacing_m <= optimal_spacing {
            return None;
        }
        let phi_r = optimal.phi_r;
        // The curved length falls monotonically with m, to the optimal spacing at m = 1/2.
        let m = brent(|m| self.curved_length(phi_r, m) - self.spacing_m, 1e-14, 0.5, XTOL)?;
        Some((phi_r, m))
    }

    /// The segment contraction at which an over-long segment's bulge meets the tube (where the
    /// tension switches to the constrained branch); `None` when it never does.
    pub fn constrained_from(&self) -> Option<f64> {
        self.constrained_switch().map(|(phi_r, m)| eps_for(m, phi_r))
    }

    /// Tension of the sPAM (N) at gauge pressure `p` and segment contraction `eps`: Eq. (4) at
    /// the segment's shape under load ([`Self::shape_under_load`]). Zero at or beyond eps_max,
    /// where the sPAM is slack.
    pub fn tension(&self, pressure_pa: f64, eps: f64) -> Result<f64, SpamError> {
        if !(pressure_pa.is_finite() && pressure_pa >= 0.0) {
            return Err(SpamError::BadPressure(pressure_pa));
        }
        let Some((shape, _)) = self.shape_under_load(eps)? else {
            return Ok(0.0);
        };
        Ok(PI * pressure_pa * self.oring_radius_m.powi(2) * shape.normalized_tension())
    }

    /// The tension-contraction curve at pressure `p` (Fig. 6d): `n` points from near full
    /// extension to eps_max, as (segment contraction, tension in N).
    pub fn tension_curve(&self, pressure_pa: f64, n: usize) -> Result<Vec<(f64, f64)>, SpamError> {
        let eps_max = self.analyse()?.eps_max;
        let n = n.max(2);
        (0..n)
            .map(|i| {
                let eps = eps_max * (0.02 + 0.98 * i as f64 / (n - 1) as f64);
                let tension = if i + 1 == n {
                    0.0
                } else {
                    self.tension(pressure_pa, eps)?
                };
                Ok((eps, tension))
            })
            .collect()
    }

    /// The linear spring `T = p k (l - l_eq)` that best fits the tension curve over the
    /// contractions the arm works at ([`SPRING_FIT_EPS`]), least squares in both `k` and `l_eq`;
    /// this is how the paper gets k_i and l_i_eq (Fig. 6d), over the range where it is used.
    pub fn spring_fit(&self) -> Result<SegmentSpring, SpamError> {
        let eps_max = self.analyse()?.eps_max;
        let l0 = self.spacing_m;
        // The fit range, clipped to below eps_max for a short segment that contracts less.
        let (lo, hi) = (SPRING_FIT_EPS.0.min(0.5 * eps_max), SPRING_FIT_EPS.1.min(0.9 * eps_max));
        let n = 40;
        let mut points = Vec::with_capacity(n);
        for i in 0..n {
            let eps = lo + (hi - lo) * i as f64 / (n - 1) as f64;
            points.push((l0 * (1.0 - eps), self.tension(1.0, eps)?));
        }
        let count = n as f64;
        let (mx, my) = (
            points.iter().map(|p| p.0).sum::<f64>() / count,
            points.iter().map(|p| p.1).sum::<f64>() / count,
        );
        let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let k = sxy / sxx;
        let rest = mx - my / k;
        let ss_tot: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
        let ss_res: f64 = points.iter().map(|p| (p.1 - k * (p.0 - rest)).powi(2)).sum();
        Ok(SegmentSpring {
            stiffness_n_per_m_pa: k,
            rest_length_m: rest,
            r_squared: 1.0 - ss_res / ss_tot,
        })
    }
}

/// PPAM zero-tension contraction in the slender limit R -> 0 (phi_R -> pi/2): 2 (1 - E(1/2)/K(1/2)).
pub fn slender_limit_eps_max() -> f64 {
    2.0 * (1.0 - super::elliptic::ellip_ecomplete(0.5) / ellip_k(0.5))
}

/// The pouch motor's zero-tension contraction in the model of Niiyama et al. (the paper's [10]):
/// each sheet of the deflated length l0 inflates into a half circle, so l = 2 l0 / pi.
pub fn pouch_eps_max() -> f64 {
    1.0 - 2.0 / PI
}

/// The pouch motor's contraction measured mid-width, with its side seams (paper Fig. 8b, 9):
/// softarm's own model, not the paper's.
///
/// The model of [10] assumes an infinitely wide pouch. A real one of width D is sealed along its
/// sides too, and across the width its two sheets (each D wide) can at most inflate into a half
/// circle: the pouch is at most 2D/pi thick. Along the length, sheets of arc length l0 bowing
/// through a half-angle theta are (l0/theta)(1 - cos theta) thick, so for D < l0 the side seams
/// stop the bowing at (1 - cos theta)/theta = (2/pi)(D/l0) and the contraction is
/// 1 - sin(theta)/theta. It reaches the model's constant 1 - 2/pi at D = l0, which is where the
/// paper measured the pouch to approach its maximum.
pub fn pouch_sealed_eps_max(width_over_length: f64) -> Result<f64, SpamError> {
    if !(width_over_length.is_finite() && width_over_length > 0.0) {
        return Err(SpamError::BadLength {
            name: "pouch width / length",
            value: width_over_length,
        });
    }
    if width_over_length >= 1.0 {
        return Ok(pouch_eps_max());
    }
    let bound = 2.0 / PI * width_over_length;
    // (1 - cos t) / t rises monotonically from 0 to 2/pi over (0, pi/2].
    let theta = brent(|t| (1.0 - t.cos()) / t - bound, 1e-9, FRAC_PI_2, XTOL).ok_or(SpamError::NoShape {
        aspect: width_over_length,
        eps: f64::NAN,
    })?;
    Ok(1.0 - theta.sin() / theta)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sealed_pouch_reaches_the_models_constant_at_a_square_and_contracts_less_when_narrow() {
        assert!((pouch_eps_max() - 0.3634).abs() < 1e-4);
        assert!((pouch_sealed_eps_max(1.0).unwrap() - pouch_eps_max()).abs() < 1e-12);
        assert!(
            (pouch_sealed_eps_max(0.999).unwrap() - pouch_eps_max()).abs() < 2e-3,
            "continuous at the square"
        );
        let narrow: Vec<f64> = [0.2, 0.4, 0.6, 0.8]
            .iter()
            .map(|&r| pouch_sealed_eps_max(r).unwrap())
            .collect();
        assert!(narrow.windows(2).all(|w| w[0] < w[1]), "{narrow:?}");
        assert!(narrow[0] < 0.05 && narrow[3] < pouch_eps_max(), "{narrow:?}");
        assert!(pouch_sealed_eps_max(0.0).is_err() && pouch_sealed_eps_max(f64::NAN).is_err());
    }

    fn paper_robot() -> SpamGeometry {
        SpamGeometry::new(0.038, 0.00223, 0.035).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn eps_max_tends_to_0_5431_as_r_goes_to_zero() {
        assert!((slender_limit_eps_max() - 0.5431).abs() < 5e-5);
        let eps = ppam_zero_tension(1e5).map(|s| s.eps).unwrap_or(f64::NAN);
        assert!((eps - 0.5431).abs() < 1e-3, "eps_max at l0/R = 1e5: {eps}");
        // The approach is monotone: more slender, more contraction.
        let a = ppam_zero_tension(10.0).map(|s| s.eps).unwrap_or(f64::NAN);
        let b = ppam_zero_tension(100.0).map(|s| s.eps).unwrap_or(f64::NAN);
        assert!(a < b && b < slender_limit_eps_max());
    }

    #[test]
    fn zero_tension_is_m_one_half() {
        let g = paper_robot();
        let aspect = g.active_length() / g.oring_radius_m;
        let zero = ppam_zero_tension(aspect).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(zero.m, 0.5);
        assert!(zero.normalized_tension().abs() < 1e-15);
        // Solving Eq. (3) at the zero-tension contraction lands back on m = 1/2.
        let shape = ppam_shape(aspect, zero.eps * (1.0 - 1e-12)).unwrap_or_else(|e| panic!("{e}"));
        assert!((shape.m - 0.5).abs() < 1e-6, "m = {}", shape.m);
    }

    #[test]
    fn shape_solves_both_lines_of_eq_3() {
        let aspect = 12.0;
        for &eps in &[0.01, 0.1, 0.3, 0.45] {
            let s = ppam_shape(aspect, eps).unwrap_or_else(|e| panic!("{e}"));
            let denom = s.m.sqrt() * s.phi_r.cos();
            assert!((ellip_f(s.phi_r, s.m) / denom - aspect).abs() < 1e-9);
            assert!((ellip_e(s.phi_r, s.m) / denom - aspect * (1.0 - eps / 2.0)).abs() < 1e-9);
            assert!(s.m < 0.5 && s.normalized_tension() > 0.0);
        }
    }

    #[test]
    fn fig_8a_spam_peaks_near_0_45_to_0_48() {
        let g = SpamGeometry::new(0.0444, 0.0025, 0.03).unwrap_or_else(|e| panic!("{e}"));
        let (spacing, optimal) = g.optimal();
        assert!((0.45..=0.48).contains(&optimal.eps), "peak {}", optimal.eps);
        // Scanning the spacing finds the same peak, at the optimal spacing.
        let mut best = (0.0, 0.0);
        for i in 1..400 {
            let l0 = 0.0002 * f64::from(i);
            let eps = SpamGeometry::new(0.0444, 0.0025, l0)
                .and_then(|g| g.analyse())
                .map_or(0.0, |a| a.eps_max);
            if eps > best.1 {
                best = (l0, eps);
            }
        }
        assert!(
            (best.1 - optimal.eps).abs() < 2e-3 && (best.0 - spacing).abs() < 5e-4,
            "{best:?}"
        );
        // Eq. (3) as written puts the optimum at l0 / W of about 0.72 (the paper's text says 1.5).
        assert!((spacing / 0.0444 - 0.72).abs() < 0.02, "l0/W = {}", spacing / 0.0444);
    }

    #[test]
    fn over_long_segment_contracts_as_one_over_l0() {
        let g = paper_robot();
        let a = g.analyse().unwrap_or_else(|e| panic!("{e}"));
        assert!(!a.ppam_valid, "the paper's 3.5 cm spacing is over-long by Eq. (3)");
        assert!(a.bulge_diameter_m > a.d_tube_m);
        assert!((a.eps_max - a.optimal_eps_max * a.optimal_spacing_m / 0.035).abs() < 1e-15);
        let short = SpamGeometry::new(0.038, 0.00223, 0.02)
            .and_then(|g| g.analyse())
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(short.ppam_valid && short.eps_max == short.ppam_eps_max);
    }

    #[test]
    fn tension_falls_to_zero_at_eps_max_and_is_nearly_linear() {
        let g = paper_robot();
        let eps_max = g.analyse().map(|a| a.eps_max).unwrap_or(f64::NAN);
        let t = |eps: f64| g.tension(10_000.0, eps).unwrap_or(f64::NAN);
        assert!(t(0.2 * eps_max) > t(0.5 * eps_max) && t(0.5 * eps_max) > t(0.9 * eps_max));
        assert!(t(0.999_999 * eps_max) < 1e-3 && t(eps_max) == 0.0 && t(0.99) == 0.0);
        // Tension is proportional to pressure (Eq. 1).
        let ratio = g.tension(20_000.0, 0.5 * eps_max).unwrap_or(f64::NAN) / t(0.5 * eps_max);
        assert!((ratio - 2.0).abs() < 1e-12);
        let fit = g.spring_fit().unwrap_or_else(|e| panic!("{e}"));
        assert!(fit.r_squared > 0.95, "r^2 = {}", fit.r_squared);
        assert!(fit.stiffness_n_per_m_pa > 0.0);
    }

    #[test]
    fn the_robots_spam_under_load_matches_independent_values() {
        // Independent values (a scipy membrane calculation that shares no code with softarm)
        // for the robot's sPAM (W 3.8 cm, R 2.23 mm, l0 3.5 cm) at 10 kPa.
        let g = paper_robot();
        let t = |eps: f64| g.tension(10_000.0, eps).unwrap_or(f64::NAN);
        assert!((t(0.08) - 8.79).abs() < 0.01, "{}", t(0.08));
        let switch = g.constrained_from().unwrap_or(f64::NAN);
        assert!((switch - 0.234).abs() < 5e-4, "{switch}");
        assert!((t(switch) - 4.23).abs() < 0.01, "{}", t(switch));
        assert!((t(0.30) - 1.43).abs() < 0.01, "{}", t(0.30));
        assert!((g.analyse().map(|a| a.eps_max).unwrap_or(f64::NAN) - 0.366).abs() < 5e-4);
        // The whole segment is one PPAM up to the switch, its bulge within the tube; beyond, the
        // tube holds the bulge and the curved part shortens toward the optimal spacing.
        for eps in [0.02, 0.1, 0.2, 0.23] {
            let (shape, active) = g
                .shape_under_load(eps)
                .ok()
                .flatten()
                .unwrap_or_else(|| panic!("no shape at {eps}"));
            assert!(
                active == g.spacing_m && shape.bulge_diameter(g.oring_radius_m) <= g.d_tube() + 1e-12,
                "{eps}"
            );
        }
        for eps in [0.24, 0.3, 0.36] {
            let (shape, active) = g
                .shape_under_load(eps)
                .ok()
                .flatten()
                .unwrap_or_else(|| panic!("no shape at {eps}"));
            assert!(
                (shape.bulge_diameter(g.oring_radius_m) - g.d_tube()).abs() < 1e-12,
                "{eps}"
            );
            assert!(active < g.spacing_m && active > g.optimal().0, "{eps}: {active}");
        }
        // Continuous in tension at the switch.
        assert!((t(switch - 1e-7) - t(switch + 1e-7)).abs() < 1e-3);
        assert!(g.shape_under_load(0.0).is_err() && g.shape_under_load(-0.1).is_err());
    }

    #[test]
    fn the_spring_fit_spans_the_arms_working_range() {
        let g = paper_robot();
        let fit = g.spring_fit().unwrap_or_else(|e| panic!("{e}"));
        // Over contractions 0.05-0.2 the line T = p k (l - l_eq) fits the PPAM to r^2 0.98.
        assert!(fit.r_squared > 0.97, "r^2 = {}", fit.r_squared);
        let (k, _) = fit.for_spam(g.spacing_m, 0.42);
        assert!((7.5e-3..9e-3).contains(&k), "k = {k}");
        // The line passes near the curve inside its range.
        for eps in [0.08, 0.15] {
            let line = fit.stiffness_n_per_m_pa * (g.spacing_m * (1.0 - eps) - fit.rest_length_m);
            let curve = g.tension(1.0, eps).unwrap_or(f64::NAN);
            assert!((line / curve - 1.0).abs() < 0.12, "{eps}: {line} against {curve}");
        }
    }

    #[test]
    fn bad_geometry_is_rejected() {
        assert!(matches!(
            SpamGeometry::new(-1.0, 0.001, 0.03),
            Err(SpamError::BadLength { .. })
        ));
        assert!(matches!(
            SpamGeometry::new(0.038, f64::NAN, 0.03),
            Err(SpamError::BadLength { .. })
        ));
        assert!(matches!(
            SpamGeometry::new(0.01, 0.005, 0.03),
            Err(SpamError::RingTooWide { .. })
        ));
        let g = paper_robot();
        assert!(matches!(g.tension(1.0, 0.0), Err(SpamError::BadContraction(_))));
        assert!(matches!(g.tension(-1.0, 0.1), Err(SpamError::BadPressure(_))));
    }
}
