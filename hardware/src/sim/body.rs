//! The simulated body: a constant-curvature arc driven by a "truth" model richer than the
//! paper's, with second-order dynamics so that steps overshoot and settle.
//!
//! Truth: sPAM tension from the full PPAM curve (not its linear fit), slack sPAMs, backbone
//! stiffness and rest length that depend on backbone pressure, gravity of a carried payload,
//! sPAM mounting and stiffness errors, and friction hysteresis (paper Fig. 8c).

use super::config::BodyConfig;
use crate::model::kinematics::tip_from_arc;
use crate::model::{ArmParams, RobotModel};
use nalgebra::{Matrix3, Vector3};

/// Standard gravity, m/s^2.
pub const G: f64 = 9.80665;

/// The PPAM tension curve of one sPAM, tabulated for speed: tension per pascal against the
/// whole sPAM's contraction.
#[derive(Debug, Clone)]
pub struct TensionTable {
    eps_max: f64,
    /// Per-pascal tension at eps = eps_max * i / (n - 1).
    values: Vec<f64>,
}

impl TensionTable {
    pub fn new(model: &RobotModel) -> Self {
        let eps_max = model.spam.analyse().map_or(0.3, |a| a.eps_max);
        let n = 2048;
        let values = (0..n)
            .map(|i| {
                // The curve diverges at eps = 0 (an inextensible flat film); start just above.
                let eps = (eps_max * i as f64 / (n - 1) as f64).max(eps_max * 2e-3);
                model.spam.tension(1.0, eps).unwrap_or(0.0)
            })
            .collect();
        Self { eps_max, values }
    }

    /// Tension per pascal at contraction `eps`; zero when slack, linear past the table's stiff end.
    pub fn per_pa(&self, eps: f64) -> f64 {
        if eps >= self.eps_max {
            return 0.0;
        }
        let n = self.values.len();
        let x = eps / self.eps_max * (n - 1) as f64;
        if x <= 1.0 {
            // Extrapolate the stiff end linearly rather than follow the divergence.
            let slope = self.values[1] - self.values[2];
            return self.values[1] + slope * (1.0 - x);
        }
        let i = x.floor() as usize;
        let f = x - i as f64;
        self.values[i] * (1.0 - f) + self.values[(i + 1).min(n - 1)] * f
    }
}

/// Everything the truth model needs at one backbone pressure.
#[derive(Debug, Clone)]
pub struct TruthModel {
    pub model: RobotModel,
    pub table: TensionTable,
    pub body: BodyConfig,
    /// sPAM length at zero contraction: the deflated length L.
    pub spam_length_m: f64,
}

/// The body's state: bending vector, backbone length, their rates, and the friction each sPAM
/// carries (Dahl's state, a fraction of its tension: it remembers the last direction of motion,
/// so a rest pose depends on the path to it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    pub bend: [f64; 2],
    pub length_m: f64,
    pub bend_rate: [f64; 2],
    pub length_rate: f64,
    pub friction: [f64; 3],
}

impl TruthModel {
    pub fn new(model: &RobotModel, body: &BodyConfig) -> Self {
        Self { model: model.clone(), table: TensionTable::new(model), body: body.clone(), spam_length_m: model.config.length_m }
    }

    /// The true parameters at a backbone pressure: the configured laws with the sim's errors.
    pub fn params(&self, backbone_pa: f64) -> ArmParams {
        let clamped = backbone_pa.clamp(0.0, self.model.max_backbone_pa());
        let mut p = self.model.params_at(clamped).unwrap_or_else(|_| self.nominal());
        p.backbone_bending_stiffness_nm_per_rad *= self.body.bending_stiffness_scale;
        for i in 0..3 {
            p.spam_angles_rad[i] += self.body.spam_angle_errors_rad[i];
        }
        p
    }

    fn nominal(&self) -> ArmParams {
        // params_at only fails outside 0..=max, which params() clamps to.
        ArmParams {
            spam_offset_m: self.model.spam_offset_m(),
            spam_angles_rad: self.model.config.spam.angles_rad,
            spam_stiffness_n_per_m_pa: [self.model.spam_stiffness_n_per_m_pa; 3],
            spam_rest_length_m: [self.model.spam_rest_length_m; 3],
            backbone_axial_stiffness_n_per_m: self.model.config.backbone.axial_stiffness.at_zero,
            backbone_rest_length_m: self.model.config.backbone.rest_length.at_zero,
            backbone_bending_stiffness_nm_per_rad: self.model.config.backbone.bending_stiffness.at_zero,
        }
    }

    /// The true tensions at a state, with each sPAM's friction (a fraction of its tension).
    pub fn tensions(&self, params: &ArmParams, spam_pa: [f64; 3], bend: [f64; 2], length: f64, friction: [f64; 3]) -> [f64; 3] {
        let lengths = params.spam_lengths(bend, length);
        std::array::from_fn(|i| {
            let eps = 1.0 - lengths[i] / self.spam_length_m;
            let base = spam_pa[i].max(0.0) * self.body.spam_stiffness_scale[i] * self.table.per_pa(eps);
            base * (1.0 + friction[i])
        })
    }

    /// Generalised force on (w_x, w_y, l): minus the gradient of the elastic and gravitational
    /// energy. `payload_kg` hangs at the tip; world "down" is the robot's +x (the wall mount).
    pub fn force(&self, params: &ArmParams, spam_pa: [f64; 3], payload_kg: f64, s: &BodyState) -> Vector3<f64> {
        let d = params.spam_offset_m;
        let t = self.tensions(params, spam_pa, s.bend, s.length_m, s.friction);
        let kappa = params.backbone_bending_stiffness_nm_per_rad;
        let mut f = Vector3::new(-kappa * s.bend[0], -kappa * s.bend[1], -params.backbone_axial_stiffness_n_per_m * (s.length_m - params.backbone_rest_length_m));
        for (i, ti) in t.iter().enumerate() {
            let (sn, c) = params.spam_angles_rad[i].sin_cos();
            f[0] += d * ti * c;
            f[1] += d * ti * sn;
            f[2] -= ti;
        }
        if payload_kg > 0.0 {
            // Potential m g h with h = -tip_x: force = m g grad(tip_x).
            let h = 1e-6;
            let tip_x = |b: [f64; 2], l: f64| tip_from_arc(b, l)[0];
            let (b, l) = (s.bend, s.length_m);
            f[0] += payload_kg * G * (tip_x([b[0] + h, b[1]], l) - tip_x([b[0] - h, b[1]], l)) / (2.0 * h);
            f[1] += payload_kg * G * (tip_x([b[0], b[1] + h], l) - tip_x([b[0], b[1] - h], l)) / (2.0 * h);
            f[2] += payload_kg * G * (tip_x(b, l + h) - tip_x(b, l - h)) / (2.0 * h);
        }
        f
    }

    /// The inertias (bending, bending, axial) that give the configured mode frequencies at the
    /// nominal backbone pressure, and the matching viscous damping.
    pub fn inertia_and_damping(&self) -> (Vector3<f64>, Vector3<f64>) {
        let p = self.params(self.model.nominal_backbone_pa());
        let wb = std::f64::consts::TAU * self.body.bending_frequency_hz;
        let wa = std::f64::consts::TAU * self.body.axial_frequency_hz;
        let (kb, ka) = (p.backbone_bending_stiffness_nm_per_rad, p.backbone_axial_stiffness_n_per_m);
        let m = Vector3::new(kb / (wb * wb), kb / (wb * wb), ka / (wa * wa));
        let z = self.body.damping_ratio;
        let c = Vector3::new(2.0 * z * (kb * m[0]).sqrt(), 2.0 * z * (kb * m[1]).sqrt(), 2.0 * z * (ka * m[2]).sqrt());
        (m, c)
    }

    /// The static equilibrium of the truth model (no motion, so no friction), by damped Newton
    /// on the force with a finite-difference Jacobian. Used to start the body at rest and in tests.
    pub fn equilibrium(&self, spam_pa: [f64; 3], backbone_pa: f64, payload_kg: f64) -> BodyState {
        let params = self.params(backbone_pa);
        let mut s = BodyState { bend: [0.0; 2], length_m: params.backbone_rest_length_m, bend_rate: [0.0; 2], length_rate: 0.0, friction: [0.0; 3] };
        let f_at = |x: Vector3<f64>| {
            let st = BodyState { bend: [x[0], x[1]], length_m: x[2], bend_rate: [0.0; 2], length_rate: 0.0, friction: [0.0; 3] };
            self.force(&params, spam_pa, payload_kg, &st)
        };
        let mut x = Vector3::new(0.0, 0.0, s.length_m);
        for _ in 0..100 {
            let f = f_at(x);
            if f.norm() < 1e-11 {
                break;
            }
            let mut jac = Matrix3::zeros();
            for k in 0..3 {
                let h = 1e-7;
                let mut xp = x;
                xp[k] += h;
                let mut xm = x;
                xm[k] -= h;
                jac.set_column(k, &((f_at(xp) - f_at(xm)) / (2.0 * h)));
            }
            let Some(step) = jac.lu().solve(&(-f)) else { break };
            let mut alpha = 1.0;
            while alpha > 1e-6 && f_at(x + alpha * step).norm() >= f.norm() {
                alpha *= 0.5;
            }
            x += alpha * step;
        }
        s.bend = [x[0], x[1]];
        s.length_m = x[2];
        s
    }
}

/// The body integrator: semi-implicit Euler on M q'' = F(q, q') - C q'.
#[derive(Debug, Clone)]
pub struct Body {
    pub truth: TruthModel,
    pub state: BodyState,
    inertia: Vector3<f64>,
    damping: Vector3<f64>,
}

impl Body {
    pub fn new(truth: TruthModel) -> Self {
        let (inertia, damping) = truth.inertia_and_damping();
        let params = truth.params(0.0);
        let state = BodyState { bend: [0.0; 2], length_m: params.backbone_rest_length_m, bend_rate: [0.0; 2], length_rate: 0.0, friction: [0.0; 3] };
        Self { truth, state, inertia, damping }
    }

    /// Advances by `dt` under the given gauge pressures (backbone, sPAM 1-3).
    pub fn step(&mut self, dt: f64, pressures_pa: [f64; 4], payload_kg: f64) {
        let params = self.truth.params(pressures_pa[0]);
        let spam = [pressures_pa[1], pressures_pa[2], pressures_pa[3]];
        let f = self.truth.force(&params, spam, payload_kg, &self.state);
        let s = &mut self.state;
        let v = Vector3::new(s.bend_rate[0], s.bend_rate[1], s.length_rate);
        let a = (f - self.damping.component_mul(&v)).component_div(&self.inertia);
        let v = v + a * dt;
        s.bend_rate = [v[0], v[1]];
        s.length_rate = v[2];
        // Dahl friction: over each sPAM's length change dx, its friction moves toward
        // +-hysteresis (the sign of dx: more tension while being stretched, less while
        // returning) by |dx| / friction_length; at rest it stays where the motion left it.
        let (h, lambda) = (self.truth.body.hysteresis, self.truth.body.friction_length_m.max(1e-6));
        for i in 0..3 {
            let (sn, c) = params.spam_angles_rad[i].sin_cos();
            let dx = (v[2] - params.spam_offset_m * (v[0] * c + v[1] * sn)) * dt;
            let z = &mut s.friction[i];
            *z += (dx.abs() / lambda).min(1.0) * (h * dx.signum() - *z);
        }
        s.bend[0] += v[0] * dt;
        s.bend[1] += v[1] * dt;
        // The backbone cannot fold into nothing.
        s.length_m = (s.length_m + v[2] * dt).max(0.2 * params.backbone_rest_length_m);
    }

    pub fn tip_m(&self) -> [f64; 3] {
        tip_from_arc(self.state.bend, self.state.length_m)
    }
}
