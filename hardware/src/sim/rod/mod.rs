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

mod beam;
pub mod live;

use super::body::{TruthModel, G};
use crate::model::kinematics::{robot_from_tip, tip_from_arc};
use crate::model::ArmParams;
pub use beam::{InflatedBeam, COLLAPSE_TAUT_HALF_ANGLE_RAD};
use nalgebra::{Matrix3, Vector2, Vector3};
use std::f64::consts::PI;

/// The rod's segments unless told otherwise.
pub const DEFAULT_SEGMENTS: usize = 24;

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
        wrinkled(&self.taut_half_angle_rad)
    }

    /// A section past [`COLLAPSE_TAUT_HALF_ANGLE_RAD`], or no equilibrium found.
    pub fn collapsed(&self) -> bool {
        collapsed(self.converged, &self.taut_half_angle_rad)
    }
}

/// Whether a section of these taut half-angles has wrinkled.
fn wrinkled(alphas: &[f64]) -> bool {
    alphas.iter().any(|&a| a < PI)
}

/// Whether a section is past [`COLLAPSE_TAUT_HALF_ANGLE_RAD`], or no equilibrium was found.
fn collapsed(converged: bool, alphas: &[f64]) -> bool {
    !converged || alphas.iter().any(|&a| a < COLLAPSE_TAUT_HALF_ANGLE_RAD)
}

/// The film's and the pressurised wall's bending stiffness at a backbone pressure, N m^2: the
/// backbone law's value at zero pressure and its growth with pressure, times the sim's stiffness
/// error, over the rest length.
pub fn bending_stiffness(truth: &TruthModel, backbone_pa: f64) -> (f64, f64) {
    let p = backbone_pa.clamp(0.0, truth.model.max_backbone_pa());
    let law = &truth.model.config.backbone.bending_stiffness;
    let l = truth.params(p).backbone_rest_length_m;
    let scale = truth.body.bending_stiffness_scale;
    (law.at_zero * scale * l, law.per_pa * p * scale * l)
}

/// The axial stiffness EA at a backbone pressure, N: the backbone law's K over its rest length.
pub fn axial_stiffness_n(truth: &TruthModel, backbone_pa: f64) -> f64 {
    let params = truth.params(backbone_pa);
    params.backbone_axial_stiffness_n_per_m * params.backbone_rest_length_m
}

/// A residual evaluation's results, in buffers kept between solves.
#[derive(Debug, Clone)]
struct Evaluation {
    residual: Vec<f64>,
    frames: Vec<(Vector3<f64>, Matrix3<f64>)>,
    mids: Vec<(Vector3<f64>, Matrix3<f64>)>,
    tensions: [f64; 3],
    lengths: [f64; 3],
    moments: Vec<f64>,
    wrinkling: Vec<f64>,
    alphas: Vec<f64>,
}

impl Evaluation {
    fn new(n: usize) -> Self {
        Self {
            residual: vec![0.0; 2 * n + 1],
            frames: vec![(Vector3::zeros(), Matrix3::identity()); n + 1],
            mids: vec![(Vector3::zeros(), Matrix3::identity()); n],
            tensions: [0.0; 3],
            lengths: [0.0; 3],
            moments: vec![0.0; n],
            wrinkling: vec![0.0; n],
            alphas: vec![PI; n],
        }
    }

    fn norm(&self) -> f64 {
        self.residual.iter().map(|r| r * r).sum::<f64>().sqrt()
    }
}

/// The rod's solver: its unknowns (each segment's rotation vector, x and y, then the backbone's
/// axial strain), the last Jacobian's LU factors, and scratch, all kept between solves so that a
/// warm solve allocates nothing (the live simulator solves inside the control loop's read).
///
/// Newton's method with a finite-difference Jacobian, kept while it serves (a chord step that
/// does not halve the residual refreshes it), and a line search.
#[derive(Debug, Clone)]
pub struct Rod {
    segments: usize,
    x: Vec<f64>,
    trial_x: Vec<f64>,
    step: Vec<f64>,
    lu: Vec<f64>,
    pivots: Vec<usize>,
    have_lu: bool,
    warm: bool,
    current: Evaluation,
    trial: Evaluation,
    pub converged: bool,
    pub iterations: usize,
    /// A residual this small is an equilibrium, N m.
    pub tolerance_nm: f64,
}

/// A residual this small is an equilibrium, N m, unless told otherwise ([`Rod::tolerance_nm`]).
pub const TOLERANCE_NM: f64 = 1e-10;

impl Rod {
    pub fn new(segments: usize) -> Self {
        let n = segments.max(2);
        let m = 2 * n + 1;
        Self {
            segments: n,
            x: vec![0.0; m],
            trial_x: vec![0.0; m],
            step: vec![0.0; m],
            lu: vec![0.0; m * m],
            pivots: vec![0; m],
            have_lu: false,
            warm: false,
            current: Evaluation::new(n),
            trial: Evaluation::new(n),
            converged: false,
            iterations: 0,
            tolerance_nm: TOLERANCE_NM,
        }
    }

    /// The next solve starts from the constant-curvature truth's equilibrium, not the last answer.
    pub fn forget(&mut self) {
        self.warm = false;
        self.have_lu = false;
    }

    /// Solves for the rest shape under `load`, from the last answer (or, the first time, the
    /// constant-curvature truth's equilibrium). Whether it converged.
    pub fn solve(&mut self, truth: &TruthModel, load: &RodLoad) -> bool {
        let n = self.segments;
        if !self.warm {
            let s = truth.equilibrium(load.spam_pa, load.backbone_pa, load.payload_kg);
            for k in 0..n {
                // The rotation vector (-b1, b0) is the bend (b0, b1).
                self.x[2 * k] = -s.bend[1] / n as f64;
                self.x[2 * k + 1] = s.bend[0] / n as f64;
            }
            self.x[2 * n] = s.length_m / truth.params(load.backbone_pa).backbone_rest_length_m - 1.0;
            self.have_lu = false;
        }
        let setting = Setting::new(truth, load);
        evaluate(&setting, n, &self.x, &mut self.current);
        self.converged = false;
        self.iterations = 0;
        let mut fresh = false;
        while self.iterations < 60 {
            let norm = self.current.norm();
            if norm < self.tolerance_nm {
                self.converged = true;
                break;
            }
            self.iterations += 1;
            if !self.have_lu {
                self.refresh_jacobian(&setting);
                fresh = true;
            }
            self.step
                .iter_mut()
                .zip(&self.current.residual)
                .for_each(|(s, r)| *s = -r);
            lu_solve(&self.lu, &self.pivots, &mut self.step);
            let mut alpha = 1.0;
            let accepted = loop {
                for ((t, x), s) in self.trial_x.iter_mut().zip(&self.x).zip(&self.step) {
                    *t = x + alpha * s;
                }
                evaluate(&setting, n, &self.trial_x, &mut self.trial);
                let trial = self.trial.norm();
                // A chord step (an old Jacobian) must halve the residual; a fresh one, lower it.
                if trial < if fresh { norm } else { 0.5 * norm } {
                    break true;
                }
                if !fresh {
                    break false;
                }
                alpha *= 0.5;
                if alpha < 1e-8 {
                    break false;
                }
            };
            if accepted {
                std::mem::swap(&mut self.x, &mut self.trial_x);
                std::mem::swap(&mut self.current, &mut self.trial);
                fresh = false;
            } else if fresh {
                break;
            } else {
                self.have_lu = false;
            }
        }
        self.warm = self.converged;
        self.converged
    }

    fn refresh_jacobian(&mut self, setting: &Setting) {
        let m = 2 * self.segments + 1;
        self.trial_x.copy_from_slice(&self.x);
        for j in 0..m {
            let h = 1e-7 * (1.0 + self.x[j].abs());
            self.trial_x[j] = self.x[j] + h;
            evaluate(setting, self.segments, &self.trial_x, &mut self.trial);
            self.trial_x[j] = self.x[j];
            for i in 0..m {
                self.lu[i * m + j] = (self.trial.residual[i] - self.current.residual[i]) / h;
            }
        }
        lu_factor(&mut self.lu, &mut self.pivots, m);
        self.have_lu = true;
    }

    /// The tip's position and frame in the robot's base frame.
    pub fn tip(&self) -> (Vector3<f64>, Matrix3<f64>) {
        self.current.frames[self.segments]
    }

    /// The backbone's axial strain against its rest length.
    pub fn axial_strain(&self) -> f64 {
        self.x[2 * self.segments]
    }

    /// Whether a section has wrinkled, and whether one has collapsed (or no equilibrium was found).
    pub fn wrinkled_collapsed(&self) -> (bool, bool) {
        (
            wrinkled(&self.current.alphas),
            collapsed(self.converged, &self.current.alphas),
        )
    }

    /// The last solve's answer in full.
    pub fn statics(&self, truth: &TruthModel, backbone_pa: f64) -> RodStatics {
        let n = self.segments;
        RodStatics {
            frames: self.current.frames.clone(),
            rotations: (0..n).map(|k| [self.x[2 * k], self.x[2 * k + 1]]).collect(),
            axial_strain: self.axial_strain(),
            rest_length_m: truth.params(backbone_pa).backbone_rest_length_m,
            tensions_n: self.current.tensions,
            spam_lengths_m: self.current.lengths,
            moments_nm: self.current.moments.clone(),
            wrinkling_nm: self.current.wrinkling.clone(),
            taut_half_angle_rad: self.current.alphas.clone(),
            converged: self.converged,
            iterations: self.iterations,
        }
    }
}

/// What a solve's evaluations share: the load and the rod's parameters at its backbone pressure.
struct Setting<'a> {
    truth: &'a TruthModel,
    load: &'a RodLoad,
    params: ArmParams,
    /// Each sPAM's (sin, cos) of its angle.
    angles: [(f64, f64); 3],
    radius_m: f64,
    film_ei: f64,
    wall_ei: f64,
    ea: f64,
}

impl<'a> Setting<'a> {
    fn new(truth: &'a TruthModel, load: &'a RodLoad) -> Self {
        let params = truth.params(load.backbone_pa);
        let (film_ei, wall_ei) = bending_stiffness(truth, load.backbone_pa);
        Self {
            truth,
            load,
            angles: params.spam_angles_rad.map(f64::sin_cos),
            radius_m: 0.5 * truth.model.config.backbone.diameter_m,
            film_ei,
            wall_ei,
            ea: axial_stiffness_n(truth, load.backbone_pa),
            params,
        }
    }
}

/// Each section's elastic moment less the moment of what lies beyond it, at the unknowns `x`
/// (x0, y0, x1, y1, ..., strain), into `out`.
fn evaluate(setting: &Setting, n: usize, x: &[f64], out: &mut Evaluation) {
    let (truth, load, params, angles) = (setting.truth, setting.load, &setting.params, &setting.angles);
    let (radius, film_ei, wall_ei, ea) = (setting.radius_m, setting.film_ei, setting.wall_ei, setting.ea);
    let d = params.spam_offset_m;
    let ds0 = params.backbone_rest_length_m / n as f64;
    // The backbone's axial strain is the last unknown: the sPAMs' lengths depend on it, and
    // their pull (a flat sPAM pulled straight is a stiff strap) sets it.
    let strain = x[2 * n];
    out.lengths = std::array::from_fn(|i| {
        let (s, c) = angles[i];
        let bend: f64 = (0..n).map(|k| x[2 * k] * s - x[2 * k + 1] * c).sum();
        ds0 * n as f64 * (1.0 + strain) + d * bend
    });
    out.tensions = std::array::from_fn(|i| truth.tension(i, load.spam_pa[i], out.lengths[i], load.friction[i]));
    let compression: f64 = out.tensions.iter().sum();

    // The shape: segment k rotates by its vector over its length ds0 (1 + e).
    let seg_l = ds0 * (1.0 + strain);
    let (mut p, mut r) = (Vector3::zeros(), Matrix3::identity());
    out.frames[0] = (p, r);
    for k in 0..n {
        let bend = [x[2 * k + 1], -x[2 * k]];
        let half = [0.5 * bend[0], 0.5 * bend[1]];
        out.mids[k] = (
            p + r * Vector3::from(tip_from_arc(half, 0.5 * seg_l)),
            r * robot_from_tip(half),
        );
        p += r * Vector3::from(tip_from_arc(bend, seg_l));
        r *= robot_from_tip(bend);
        out.frames[k + 1] = (p, r);
    }

    // The weights beyond each segment's middle, by suffix sums of m and m p (the segment's own
    // mass counts half, at three quarters along it).
    let per = truth.body.arm_mass_kg / n as f64;
    let tip_mass = truth.body.tip_mass_kg + load.payload_kg;
    let down = Vector3::new(G, 0.0, 0.0);
    let mut mass_beyond = tip_mass;
    let mut moment_beyond = tip_mass * out.frames[n].0;
    let mut weights = 0.0;
    let tendon = out.tensions.iter().enumerate().fold(Vector2::zeros(), |acc, (i, t)| {
        let (s, c) = angles[i];
        acc + t * d * Vector2::new(-s, c)
    });
    for k in (0..n).rev() {
        let (mid, frame) = out.mids[k];
        let three_quarters = 0.5 * (mid + out.frames[k + 1].0);
        let m_here = mass_beyond + 0.5 * per;
        let mp_here = moment_beyond + 0.5 * per * three_quarters;
        // sum m_j (p_j - mid) x g = (sum m_j p_j - m mid) x g, in the segment's frame.
        let gravity = frame.transpose() * (mp_here - m_here * mid).cross(&down);
        let axial = m_here * down.dot(&frame.column(2).into_owned());
        weights += axial;
        mass_beyond += per;
        moment_beyond += per * mid;

        let external = tendon + Vector2::new(gravity[0], gravity[1]);
        let beam = InflatedBeam::new(film_ei, wall_ei, radius, load.backbone_pa, axial - compression);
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
        out.residual[2 * k] = elastic[0] - external[0];
        out.residual[2 * k + 1] = elastic[1] - external[1];
        out.moments[k] = external.norm();
        out.wrinkling[k] = beam.wrinkling_nm;
        out.alphas[k] = alpha;
    }
    // Axially, in moment units (times the sPAMs' offset): EA e = -sum T + the weights' pull.
    out.residual[2 * n] = d * (ea * strain + compression - weights / n as f64);
}

/// LU factors of the `m` x `m` row-major matrix `a`, in place, with partial pivoting.
fn lu_factor(a: &mut [f64], pivots: &mut [usize], m: usize) {
    for k in 0..m {
        let p = (k..m)
            .max_by(|&i, &j| a[i * m + k].abs().total_cmp(&a[j * m + k].abs()))
            .unwrap_or(k);
        pivots[k] = p;
        if p != k {
            for j in 0..m {
                a.swap(k * m + j, p * m + j);
            }
        }
        let pivot = a[k * m + k];
        if pivot == 0.0 {
            continue;
        }
        for i in k + 1..m {
            let f = a[i * m + k] / pivot;
            a[i * m + k] = f;
            for j in k + 1..m {
                a[i * m + j] -= f * a[k * m + j];
            }
        }
    }
}

/// Solves `A x = b` in place from [`lu_factor`]'s factors (a zero pivot gives a zero component).
fn lu_solve(a: &[f64], pivots: &[usize], b: &mut [f64]) {
    let m = b.len();
    for (k, &p) in pivots.iter().enumerate() {
        b.swap(k, p);
    }
    for i in 0..m {
        let s: f64 = (0..i).map(|j| a[i * m + j] * b[j]).sum();
        b[i] -= s;
    }
    for i in (0..m).rev() {
        let s: f64 = (i + 1..m).map(|j| a[i * m + j] * b[j]).sum();
        let d = a[i * m + i];
        b[i] = if d == 0.0 { 0.0 } else { (b[i] - s) / d };
    }
}

#[cfg(test)]
mod tests;
