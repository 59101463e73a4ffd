//! The truth body's statics as a rod (#31): the inflated backbone as a Kirchhoff rod (no shear,
//! no torsion) of `segments` pieces of constant curvature, each with its own bending moment, and
//! the three sPAMs as tendons held on its surface by the o-rings.
//!
//! Mechanics that the paper's model does not share:
//! - **The tendons.** A tendon routed at a constant offset `r` from the centre line lies along
//!   the rod's tangent (the offset's rotation is along the axis), so cutting rod and tendons at
//!   a section, the tendon's tension `T` crosses the cut along the tangent at `r`: each sPAM
//!   puts the same bending moment `r x (-T e3)` on every section, and compresses the backbone by
//!   `T`. Its length is the fibre's, `sum ds (1 + e) + (omega x r)_z`, and its tension the
//!   membrane model's at that length ([`super::body::TruthModel::tension`]): a strap when it is
//!   stretched past its flat length.
//! - **Gravity** of the arm's own mass (spread over the segments) and of the tip's and the
//!   payload's, taken about each section on the deformed shape: the moment grows toward the base.
//! - **The inflated beam.** Each section's bending moment against its curvature follows the law
//!   of an inflated membrane tube that cannot carry compression ([`InflatedBeam`], after Comer
//!   and Levy, 1963): linear up to the wrinkling moment, where the wall's axial tension
//!   `pi P R^2 - sum T` (the pressure's end load less the sPAMs' pull) first vanishes on the
//!   concave side, `M_w = (pi P R^2 - sum T) R / 2`, then softer as the wrinkle spreads, toward
//!   the collapse moment `2 M_w`. The film's own stiffness (the backbone law's value at zero
//!   pressure) stays linear.
//!
//! The rest shape is the root of "each section's elastic moment equals the moment of what lies
//! beyond it", by Newton's method on the segments' rotation vectors with a line search.

use super::body::{TruthModel, G};
use crate::model::kinematics::{robot_from_tip, tip_from_arc};
use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3};
use std::f64::consts::PI;

/// The rod's segments unless told otherwise.
pub const DEFAULT_SEGMENTS: usize = 24;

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

/// What loads the rod: the gauge pressures, the payload at the tip, and each sPAM's friction (a
/// fraction of its tension, [`super::body::BodyState::friction`]; zero at a rest without history).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RodLoad {
    pub spam_pa: [f64; 3],
    pub backbone_pa: f64,
    pub payload_kg: f64,
    pub friction: [f64; 3],
}

/// The rod's rest shape.
#[derive(Debug, Clone, PartialEq)]
pub struct RodStatics {
    /// Position and frame at the base and at the end of every segment, robot base frame (z
    /// along the straight arm, x down).
    pub frames: Vec<(Vector3<f64>, Matrix3<f64>)>,
    /// Each segment's rotation vector in its own frame (x, y), rad.
    pub rotations: Vec<[f64; 2]>,
    /// The backbone's axial strain against its rest length.
    pub axial_strain: f64,
    /// The backbone's rest length at its pressure, m.
    pub rest_length_m: f64,
    pub tensions_n: [f64; 3],
    pub spam_lengths_m: [f64; 3],
    /// Each segment's bending moment at its middle, N m.
    pub moments_nm: Vec<f64>,
    /// Each segment's wrinkling moment there, N m.
    pub wrinkling_nm: Vec<f64>,
    /// Each segment's taut half-angle (pi: unwrinkled).
    pub taut_half_angle_rad: Vec<f64>,
    pub converged: bool,
    pub iterations: usize,
}

impl RodStatics {
    pub fn tip_m(&self) -> Vector3<f64> {
        self.frames[self.frames.len() - 1].0
    }

    /// Each segment's curvature, 1/m (of its deformed length).
    pub fn curvatures_per_m(&self) -> Vec<f64> {
        let seg_l = self.rest_length_m * (1.0 + self.axial_strain) / self.rotations.len() as f64;
        self.rotations.iter().map(|r| r[0].hypot(r[1]) / seg_l).collect()
    }

    pub fn wrinkled(&self) -> bool {
        self.taut_half_angle_rad.iter().any(|&a| a < PI)
    }

    /// A section past [`COLLAPSE_TAUT_HALF_ANGLE_RAD`], or no equilibrium found.
    pub fn collapsed(&self) -> bool {
        !self.converged
            || self
                .taut_half_angle_rad
                .iter()
                .any(|&a| a < COLLAPSE_TAUT_HALF_ANGLE_RAD)
    }
}

/// The rod built from the truth model: the configured backbone laws with the sim's errors.
#[derive(Debug, Clone)]
pub struct Rod<'a> {
    truth: &'a TruthModel,
    segments: usize,
}

/// Everything a residual evaluation produces.
struct Evaluation {
    residual: DVector<f64>,
    frames: Vec<(Vector3<f64>, Matrix3<f64>)>,
    tensions: [f64; 3],
    lengths: [f64; 3],
    moments: Vec<f64>,
    wrinkling: Vec<f64>,
    alphas: Vec<f64>,
}

impl<'a> Rod<'a> {
    pub fn new(truth: &'a TruthModel, segments: usize) -> Self {
        Self {
            truth,
            segments: segments.max(2),
        }
    }

    /// The film's and the pressurised wall's bending stiffness at a backbone pressure, N m^2:
    /// the backbone law's value at zero pressure and its growth with pressure, times the sim's
    /// stiffness error, over the rest length.
    pub fn stiffness(&self, backbone_pa: f64) -> (f64, f64) {
        let p = backbone_pa.clamp(0.0, self.truth.model.max_backbone_pa());
        let law = &self.truth.model.config.backbone.bending_stiffness;
        let l = self.truth.params(p).backbone_rest_length_m;
        let scale = self.truth.body.bending_stiffness_scale;
        (law.at_zero * scale * l, law.per_pa * p * scale * l)
    }

    /// The axial stiffness EA at a backbone pressure, N: the backbone law's K over its rest length.
    pub fn axial_stiffness_n(&self, backbone_pa: f64) -> f64 {
        let params = self.truth.params(backbone_pa);
        params.backbone_axial_stiffness_n_per_m * params.backbone_rest_length_m
    }

    /// The rest shape under `load`, from `warm` (an earlier solve with as many segments) or,
    /// without it, from the constant-curvature truth's equilibrium.
    pub fn solve(&self, load: &RodLoad, warm: Option<&RodStatics>) -> RodStatics {
        let n = self.segments;
        let mut x = DVector::zeros(2 * n + 1);
        match warm.filter(|w| w.rotations.len() == n) {
            Some(w) => {
                for (k, r) in w.rotations.iter().enumerate() {
                    x[2 * k] = r[0];
                    x[2 * k + 1] = r[1];
                }
                x[2 * n] = w.axial_strain;
            }
            None => {
                let s = self.truth.equilibrium(load.spam_pa, load.backbone_pa, load.payload_kg);
                for k in 0..n {
                    // The rotation vector (-b1, b0) is the bend (b0, b1).
                    x[2 * k] = -s.bend[1] / n as f64;
                    x[2 * k + 1] = s.bend[0] / n as f64;
                }
                x[2 * n] = s.length_m / self.truth.params(load.backbone_pa).backbone_rest_length_m - 1.0;
            }
        }
        let mut eval = self.evaluate(load, &x);
        let mut converged = false;
        let mut iterations = 0;
        for it in 0..60 {
            iterations = it;
            let norm = eval.residual.norm();
            if norm < 1e-10 {
                converged = true;
                break;
            }
            let mut jac = DMatrix::zeros(2 * n + 1, 2 * n + 1);
            for j in 0..=2 * n {
                let h = 1e-7 * (1.0 + x[j].abs());
                let mut xp = x.clone();
                xp[j] += h;
                let rp = self.evaluate(load, &xp).residual;
                jac.set_column(j, &((rp - &eval.residual) / h));
            }
            let Some(step) = jac.lu().solve(&(-&eval.residual)) else {
                break;
            };
            let mut alpha = 1.0;
            loop {
                let trial = &x + alpha * &step;
                let e = self.evaluate(load, &trial);
                if e.residual.norm() < norm || alpha < 1e-8 {
                    x = trial;
                    eval = e;
                    break;
                }
                alpha *= 0.5;
            }
            if alpha < 1e-8 {
                break;
            }
        }
        RodStatics {
            frames: eval.frames,
            rotations: (0..n).map(|k| [x[2 * k], x[2 * k + 1]]).collect(),
            axial_strain: x[2 * n],
            rest_length_m: self.truth.params(load.backbone_pa).backbone_rest_length_m,
            tensions_n: eval.tensions,
            spam_lengths_m: eval.lengths,
            moments_nm: eval.moments,
            wrinkling_nm: eval.wrinkling,
            taut_half_angle_rad: eval.alphas,
            converged,
            iterations,
        }
    }

    /// Each section's elastic moment less the moment of what lies beyond it, at the segments'
    /// rotation vectors `x` (x0, y0, x1, y1, ...).
    fn evaluate(&self, load: &RodLoad, x: &DVector<f64>) -> Evaluation {
        let n = self.segments;
        let truth = self.truth;
        let params = truth.params(load.backbone_pa);
        let d = params.spam_offset_m;
        let ds0 = params.backbone_rest_length_m / n as f64;
        let radius = 0.5 * truth.model.config.backbone.diameter_m;
        let (film_ei, wall_ei) = self.stiffness(load.backbone_pa);
        let ea = self.axial_stiffness_n(load.backbone_pa);
        let rot = |k: usize| Vector3::new(x[2 * k], x[2 * k + 1], 0.0);
        // The backbone's axial strain is the last unknown: the sPAMs' lengths depend on it, and
        // their pull (a flat sPAM pulled straight is a stiff strap) sets it.
        let strain = x[2 * n];
        let lengths: [f64; 3] = std::array::from_fn(|i| {
            let (s, c) = params.spam_angles_rad[i].sin_cos();
            let bend: f64 = (0..n).map(|k| x[2 * k] * s - x[2 * k + 1] * c).sum();
            ds0 * n as f64 * (1.0 + strain) + d * bend
        });
        let tensions: [f64; 3] =
            std::array::from_fn(|i| truth.tension(i, load.spam_pa[i], lengths[i], load.friction[i]));
        let compression: f64 = tensions.iter().sum();

        // The shape: segment k rotates by its vector over its length ds0 (1 + e).
        let seg_l = ds0 * (1.0 + strain);
        let mut frames = Vec::with_capacity(n + 1);
        let (mut p, mut r) = (Vector3::zeros(), Matrix3::identity());
        frames.push((p, r));
        let mut mids = Vec::with_capacity(n);
        for k in 0..n {
            let w = rot(k);
            let bend = [w[1], -w[0]];
            let half = [0.5 * bend[0], 0.5 * bend[1]];
            mids.push((
                p + r * Vector3::from(tip_from_arc(half, 0.5 * seg_l)),
                r * robot_from_tip(half),
            ));
            p += r * Vector3::from(tip_from_arc(bend, seg_l));
            r *= robot_from_tip(bend);
            frames.push((p, r));
        }

        // The weights beyond each segment's middle: suffix sums of m and m p (the segment's own
        // mass counts half, at three quarters along it).
        let per = truth.body.arm_mass_kg / n as f64;
        let tip_mass = truth.body.tip_mass_kg + load.payload_kg;
        let down = Vector3::new(G, 0.0, 0.0);
        let mut mass_beyond = tip_mass;
        let mut moment_beyond = tip_mass * frames[n].0;
        let mut gravity = vec![Vector3::zeros(); n];
        let mut axial = vec![0.0; n];
        for k in (0..n).rev() {
            let (mid, frame) = mids[k];
            let three_quarters = 0.5 * (mid + frames[k + 1].0);
            let m_here = mass_beyond + 0.5 * per;
            let mp_here = moment_beyond + 0.5 * per * three_quarters;
            // sum m_j (p_j - mid) x g = (sum m_j p_j - m mid) x g.
            gravity[k] = frame.transpose() * (mp_here - m_here * mid).cross(&down);
            axial[k] = m_here * down.dot(&frame.column(2).into_owned());
            mass_beyond += per;
            moment_beyond += per * mid;
        }

        let tendon = tensions.iter().enumerate().fold(Vector2::zeros(), |acc, (i, t)| {
            let (s, c) = params.spam_angles_rad[i].sin_cos();
            acc + t * d * Vector2::new(-s, c)
        });
        let mut residual = DVector::zeros(2 * n + 1);
        // Axially, in moment units (times the sPAMs' offset): EA e = -sum T + the weights' pull.
        let weights = axial.iter().sum::<f64>() / n as f64;
        residual[2 * n] = d * (ea * strain + compression - weights);
        let mut moments = Vec::with_capacity(n);
        let mut wrinkling = Vec::with_capacity(n);
        let mut alphas = Vec::with_capacity(n);
        for k in 0..n {
            let external = tendon + Vector2::new(gravity[k][0], gravity[k][1]);
            let beam = InflatedBeam::new(film_ei, wall_ei, radius, load.backbone_pa, axial[k] - compression);
            let w = Vector2::new(x[2 * k], x[2 * k + 1]);
            // The backbone's stiffness is a law of its pressure, not of its strain: the moment is
            // EI times the curvature of the deformed segment.
            let kappa = w.norm() / seg_l;
            let (m, alpha) = beam.moment(kappa);
            let elastic = if kappa > 0.0 {
                w * (m / (kappa * seg_l))
            } else {
                Vector2::zeros()
            };
            let r = elastic - external;
            residual[2 * k] = r[0];
            residual[2 * k + 1] = r[1];
            moments.push(external.norm());
            wrinkling.push(beam.wrinkling_nm);
            alphas.push(alpha);
        }
        Evaluation {
            residual,
            frames,
            tensions,
            lengths,
            moments,
            wrinkling,
            alphas,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(weightless: bool) -> TruthModel {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/default.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
        let table: toml::Table = text.parse().unwrap_or_else(|e| panic!("{e}"));
        let robot: crate::config::RobotConfig = table["robot"].clone().try_into().unwrap_or_else(|e| panic!("{e}"));
        let mut sim: super::super::config::SimConfig =
            table["sim"].clone().try_into().unwrap_or_else(|e| panic!("{e}"));
        if weightless {
            sim.body.arm_mass_kg = 0.0;
            sim.body.tip_mass_kg = 0.0;
        }
        TruthModel::new(
            &crate::model::RobotModel::new(&robot).unwrap_or_else(|e| panic!("{e}")),
            &sim.body,
        )
    }

    #[test]
    fn weightless_and_taut_the_rod_is_the_constant_curvature_truth() {
        // Without gravity every section carries the sPAMs' moment alone, so below wrinkling the
        // rod is one arc: the constant-curvature truth's equilibrium, up to the backbone's
        // strain (the rod's moment is EI times the deformed arc's curvature, the arc model's
        // kappa times the bend, which differ by the strain's per cent or so).
        let truth = truth(true);
        let rod = Rod::new(&truth, 12);
        for spam in [[6000.0, 0.0, 0.0], [2000.0, 9000.0, 0.0], [3000.0, 3000.0, 8000.0]] {
            let load = RodLoad {
                spam_pa: spam,
                backbone_pa: 30_000.0,
                payload_kg: 0.0,
                friction: [0.0; 3],
            };
            let rest = rod.solve(&load, None);
            assert!(rest.converged && !rest.wrinkled(), "{spam:?}: {rest:?}");
            let pcc = truth.equilibrium(spam, 30_000.0, 0.0);
            let pcc_tip = Vector3::from(tip_from_arc(pcc.bend, pcc.length_m));
            assert!(
                (rest.tip_m() - pcc_tip).norm() < 1e-3,
                "{spam:?}: {} against {pcc_tip}",
                rest.tip_m()
            );
            let bend = rest.rotations.iter().fold([0.0; 2], |a, r| [a[0] + r[1], a[1] - r[0]]);
            let ratio = bend[0].hypot(bend[1]) / pcc.bend[0].hypot(pcc.bend[1]);
            // Stiffer by at most the strain (the sPAMs' tension, falling as they shorten, makes up
            // part of it).
            assert!(
                ratio < 1.0 && ratio > 1.0 + rest.axial_strain - 1e-3,
                "{spam:?}: bend {bend:?} against {:?}, strain {}",
                pcc.bend,
                rest.axial_strain
            );
            let first = rest.rotations[0];
            assert!(rest
                .rotations
                .iter()
                .all(|r| (r[0] - first[0]).hypot(r[1] - first[1]) < 1e-9));
            // A warm start from the answer converges at once.
            let again = rod.solve(&load, Some(&rest));
            assert!(again.converged && again.iterations <= 1, "{again:?}");
        }
    }

    #[test]
    fn gravity_bends_the_root_more_than_the_tip() {
        let truth = truth(false);
        let rest = Rod::new(&truth, 24).solve(
            &RodLoad {
                spam_pa: [0.0; 3],
                backbone_pa: 20_000.0,
                payload_kg: 0.02,
                friction: [0.0; 3],
            },
            None,
        );
        let k = rest.curvatures_per_m();
        assert!(rest.converged && k[0] > 3.0 * k[23] && rest.tip_m()[0] > 0.0, "{k:?}");
    }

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
