//! The simulated body: a constant-curvature arc driven by a "truth" model richer than the
//! paper's, with second-order dynamics so that steps overshoot and settle.
//!
//! Truth: sPAM tension from the full PPAM curve (not its linear fit), slack sPAMs, sPAMs
//! stretched past their flat length as straps (the film's own stiffness), backbone
//! stiffness and rest length that depend on backbone pressure, gravity of a carried payload,
//! sPAM mounting and stiffness errors, friction hysteresis (paper Fig. 8c), and the arm's own
//! weight, which makes the true shape sag out of constant curvature ([`TruthModel::shape`]).

use super::config::BodyConfig;
use crate::model::kinematics::{robot_from_tip, tip_from_arc};
use crate::model::{ArmParams, RobotModel};
use nalgebra::{Matrix3, Vector3};

/// Standard gravity, m/s^2.
pub const G: f64 = 9.80665;

/// The axial stiffness of a flat sPAM's film, N: it is a strap past its flat length (zero or
/// negative contraction). PE film of 51 um, both layers of the 3.8 cm flat tube, E about 0.25 GPa.
pub const STRAP_EA_N: f64 = 1000.0;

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
        Self {
            model: model.clone(),
            table: TensionTable::new(model),
            body: body.clone(),
            spam_length_m: model.config.length_m,
        }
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
    pub fn tensions(
        &self,
        params: &ArmParams,
        spam_pa: [f64; 3],
        bend: [f64; 2],
        length: f64,
        friction: [f64; 3],
    ) -> [f64; 3] {
        let lengths = params.spam_lengths(bend, length);
        std::array::from_fn(|i| self.tension(i, spam_pa[i], lengths[i], friction[i]))
    }

    /// sPAM `i`'s true tension at gauge pressure `pa` and length `length_m`, with its friction:
    /// the membrane model's (scaled by the sim's stiffness error), and past its flat length the
    /// film's own, whatever the pressure.
    pub fn tension(&self, i: usize, pa: f64, length_m: f64, friction: f64) -> f64 {
        let eps = 1.0 - length_m / self.spam_length_m;
        let base = pa.max(0.0) * self.body.spam_stiffness_scale[i] * self.table.per_pa(eps.max(0.0));
        let strap = STRAP_EA_N * (-eps).max(0.0);
        (base + strap) * (1.0 + friction)
    }

    /// Generalised force on (w_x, w_y, l): minus the gradient of the elastic and gravitational
    /// energy. `payload_kg` hangs at the tip; world "down" is the robot's +x (the wall mount).
    pub fn force(&self, params: &ArmParams, spam_pa: [f64; 3], payload_kg: f64, s: &BodyState) -> Vector3<f64> {
        let d = params.spam_offset_m;
        let t = self.tensions(params, spam_pa, s.bend, s.length_m, s.friction);
        let kappa = params.backbone_bending_stiffness_nm_per_rad;
        let mut f = Vector3::new(
            -kappa * s.bend[0],
            -kappa * s.bend[1],
            -params.backbone_axial_stiffness_n_per_m * (s.length_m - params.backbone_rest_length_m),
        );
        for (i, ti) in t.iter().enumerate() {
            let (sn, c) = params.spam_angles_rad[i].sin_cos();
            f[0] += d * ti * c;
            f[1] += d * ti * sn;
            f[2] -= ti;
        }
        // Potential -g (sum of m x) over the weights (world down is robot +x): force = g grad.
        f += G * self.weight_moment_gradient(s.bend, s.length_m, payload_kg);
        f
    }

    /// Sum of mass times robot-x (down) over the arm's weights on the constant-curvature arc
    /// (bend, length): the arm's own mass at its segments' midpoints, the tip's and the payload
    /// at the tip. The Galerkin projection of gravity onto the arc's coordinates.
    /// (The physics takes its gradient, [`Self::weight_moment_gradient`]; this is what that is
    /// tested against.)
    #[cfg(test)]
    fn weight_moment_x(&self, bend: [f64; 2], length_m: f64, payload_kg: f64) -> f64 {
        let n = self.body.sag_segments.max(1);
        let per = self.body.arm_mass_kg / n as f64;
        let mut sum = (self.body.tip_mass_kg + payload_kg) * tip_from_arc(bend, length_m)[0];
        if per > 0.0 {
            for j in 0..n {
                let f = (j as f64 + 0.5) / n as f64;
                sum += per * tip_from_arc([bend[0] * f, bend[1] * f], length_m * f)[0];
            }
        }
        sum
    }

    /// The gradient of [`Self::weight_moment_x`] over (bend x, bend y, length), analytically.
    ///
    /// A weight at the fraction `f` of the arc sits at `x = b0 L f^2 s(theta f)`, with
    /// `s(u) = (1 - cos u) / u^2` (that is `tip_from_arc`'s `0.5 sinc^2(u / 2)`), so
    /// `dx/dL = b0 f^2 s`, `dx/db0 = L f^2 (s + b0^2 f s' / theta)` and
    /// `dx/db1 = L f^2 b0 b1 f s' / theta`, where `s'(u) = sin u / u^2 - 2 (1 - cos u) / u^3`.
    fn weight_moment_gradient(&self, bend: [f64; 2], length_m: f64, payload_kg: f64) -> Vector3<f64> {
        let theta = bend[0].hypot(bend[1]);
        let n = self.body.sag_segments.max(1);
        let per = self.body.arm_mass_kg / n as f64;
        let mut g = Vector3::zeros();
        let mut add = |mass: f64, f: f64| {
            let u = theta * f;
            let (s, ds_over_theta) = arc_drop(u, f);
            let f2 = f * f;
            g[0] += mass * length_m * f2 * (s + bend[0] * bend[0] * ds_over_theta);
            g[1] += mass * length_m * f2 * bend[0] * bend[1] * ds_over_theta;
            g[2] += mass * bend[0] * f2 * s;
        };
        add(self.body.tip_mass_kg + payload_kg, 1.0);
        if per > 0.0 {
            for j in 0..n {
                add(per, (j as f64 + 0.5) / n as f64);
            }
        }
        g
    }

    /// The true shape under gravity: the tip's position and frame in the robot's base frame.
    ///
    /// The body's coordinates (bend, length) are one constant-curvature arc, and they already
    /// carry gravity's mean moment along the arc ([`Self::force`]). What remains is the moment's
    /// variation: a cantilever's is largest at the root and nil at the tip. Each of the
    /// `sag_segments` arcs adds the curvature (M(s) - mean M) / EI, with EI = kappa L (kappa the
    /// whole arc's bending stiffness), so the arm droops out of constant curvature. The moments
    /// are taken on the shape itself, twice refined.
    pub fn shape(&self, params: &ArmParams, state: &BodyState, payload_kg: f64) -> TipShape {
        // Fixed-size scratch: the physics step (and so the control loop's read) allocates nothing.
        let mut frames = [(Vector3::zeros(), Matrix3::identity()); MAX_SEGMENTS + 1];
        let n = self.frames(params, state, payload_kg, &mut frames);
        let (tip_m, robot_from_tip) = frames[n];
        TipShape { tip_m, robot_from_tip }
    }

    /// The true shape's frames under gravity, base first: the position and orientation at the
    /// base and at the end of each of its `sag_segments` arcs, the last [`Self::shape`]'s tip
    /// (`sim statics` prints them).
    pub fn shape_frames(
        &self,
        params: &ArmParams,
        state: &BodyState,
        payload_kg: f64,
    ) -> Vec<(Vector3<f64>, Matrix3<f64>)> {
        let mut frames = [(Vector3::zeros(), Matrix3::identity()); MAX_SEGMENTS + 1];
        let n = self.frames(params, state, payload_kg, &mut frames);
        frames[..=n].to_vec()
    }

    /// [`Self::shape`]'s frames at the base and the end of each segment; returns the segments.
    fn frames(
        &self,
        params: &ArmParams,
        state: &BodyState,
        payload_kg: f64,
        frames: &mut [(Vector3<f64>, Matrix3<f64>); MAX_SEGMENTS + 1],
    ) -> usize {
        let n = self.body.sag_segments.clamp(1, MAX_SEGMENTS);
        let l = state.length_m;
        let ei = params.backbone_bending_stiffness_nm_per_rad.max(1e-9) * l;
        let seg_l = l / n as f64;
        // Each segment's rotation vector in its own frame: the arc's share, then the sag's.
        let base = Vector3::new(-state.bend[1], state.bend[0], 0.0) / n as f64;
        let mut omega = [base; MAX_SEGMENTS];
        integrate(&omega[..n], seg_l, frames);
        let tip_load = self.body.tip_mass_kg + payload_kg;
        let per = self.body.arm_mass_kg / n as f64;
        if tip_load > 0.0 || per > 0.0 {
            let down = Vector3::new(G, 0.0, 0.0);
            let mut moments = [Vector3::zeros(); MAX_SEGMENTS];
            for _ in 0..2 {
                // Each segment's midpoint and the weights beyond it.
                let tip = frames[n].0;
                for i in 0..n {
                    let mid = 0.5 * (frames[i].0 + frames[i + 1].0);
                    let mut m = (tip - mid).cross(&(tip_load * down));
                    for j in i + 1..n {
                        let at = 0.5 * (frames[j].0 + frames[j + 1].0);
                        m += (at - mid).cross(&(per * down));
                    }
                    // In the segment's own frame, bending components only.
                    let local = frames[i].1.transpose() * m;
                    moments[i] = Vector3::new(local[0], local[1], 0.0);
                }
                let mean = moments[..n].iter().fold(Vector3::zeros(), |a, m| a + m) / n as f64;
                for i in 0..n {
                    omega[i] = base + (moments[i] - mean) * seg_l / ei;
                }
                integrate(&omega[..n], seg_l, frames);
            }
        }
        n
    }

    /// The inertias (bending, bending, axial) that give the configured mode frequencies at the
    /// nominal backbone pressure, and the matching viscous damping.
    pub fn inertia_and_damping(&self) -> (Vector3<f64>, Vector3<f64>) {
        let p = self.params(self.model.nominal_backbone_pa());
        let wb = std::f64::consts::TAU * self.body.bending_frequency_hz;
        let wa = std::f64::consts::TAU * self.body.axial_frequency_hz;
        let (kb, ka) = (
            p.backbone_bending_stiffness_nm_per_rad,
            p.backbone_axial_stiffness_n_per_m,
        );
        let m = Vector3::new(kb / (wb * wb), kb / (wb * wb), ka / (wa * wa));
        let z = self.body.damping_ratio;
        let c = Vector3::new(
            2.0 * z * (kb * m[0]).sqrt(),
            2.0 * z * (kb * m[1]).sqrt(),
            2.0 * z * (ka * m[2]).sqrt(),
        );
        (m, c)
    }

    /// The static equilibrium of the truth model (no motion, so no friction), by damped Newton
    /// on the force with a finite-difference Jacobian. Used to start the body at rest and in tests.
    pub fn equilibrium(&self, spam_pa: [f64; 3], backbone_pa: f64, payload_kg: f64) -> BodyState {
        let params = self.params(backbone_pa);
        let mut s = BodyState {
            bend: [0.0; 2],
            length_m: params.backbone_rest_length_m,
            bend_rate: [0.0; 2],
            length_rate: 0.0,
            friction: [0.0; 3],
        };
        let f_at = |x: Vector3<f64>| {
            let st = BodyState {
                bend: [x[0], x[1]],
                length_m: x[2],
                bend_rate: [0.0; 2],
                length_rate: 0.0,
                friction: [0.0; 3],
            };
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

/// The tip's position and frame in the robot's base frame, on the true (sagging) shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipShape {
    pub tip_m: Vector3<f64>,
    pub robot_from_tip: Matrix3<f64>,
}

/// How the true (sagging) shape's tip departs from the constant-curvature arc's: an offset in
/// the base frame and a rotation in the arc tip's frame. It varies slowly with the arc, so the
/// physics step recomputes it every [`SAG_PERIOD_S`] (or after a jump), not every step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sag {
    offset_m: Vector3<f64>,
    arc_tip_from_tip: Matrix3<f64>,
    /// What it was computed at: sim time, bend, length, backbone pressure and payload.
    at: (f64, [f64; 2], f64, f64, f64),
}

/// How often the physics step recomputes the sag, s of robot time.
pub const SAG_PERIOD_S: f64 = 0.002;

impl Sag {
    /// The sag of `shape` against the arc of `state`, computed at `time_s`.
    pub fn of(shape: &TipShape, state: &BodyState, time_s: f64, backbone_pa: f64, payload_kg: f64) -> Self {
        let (arc_tip, arc_frame) = arc_pose(state);
        Self {
            offset_m: shape.tip_m - arc_tip,
            arc_tip_from_tip: arc_frame.transpose() * shape.robot_from_tip,
            at: (time_s, state.bend, state.length_m, backbone_pa, payload_kg),
        }
    }

    /// Whether it still holds: younger than [`SAG_PERIOD_S`], at the same payload, and no
    /// jump of the arc (a teleport) or of the backbone pressure since.
    pub fn holds(&self, state: &BodyState, time_s: f64, backbone_pa: f64, payload_kg: f64) -> bool {
        let (t, bend, length, backbone, payload) = self.at;
        time_s - t < SAG_PERIOD_S - 1e-12
            && time_s >= t
            && payload == payload_kg
            && (bend[0] - state.bend[0]).hypot(bend[1] - state.bend[1]) < 0.02
            && (length - state.length_m).abs() < 0.002
            && (backbone - backbone_pa).abs() < 500.0
    }

    /// The tip on the sagging shape for the arc of `state`.
    pub fn apply(&self, state: &BodyState) -> TipShape {
        let (arc_tip, arc_frame) = arc_pose(state);
        TipShape {
            tip_m: arc_tip + self.offset_m,
            robot_from_tip: arc_frame * self.arc_tip_from_tip,
        }
    }
}

/// The constant-curvature arc's tip and frame.
fn arc_pose(state: &BodyState) -> (Vector3<f64>, Matrix3<f64>) {
    (
        Vector3::from(tip_from_arc(state.bend, state.length_m)),
        robot_from_tip(state.bend),
    )
}

/// The most segments [`TruthModel::shape`] uses (the config allows no more).
pub const MAX_SEGMENTS: usize = 64;

/// `s(u) = (1 - cos u) / u^2` at `u = theta f`, and `f s'(u) / theta` (`s'` its derivative),
/// the latter as `f^2 s'(u) / u` so that it stays finite on a straight arm. Series below 1e-3.
fn arc_drop(u: f64, f: f64) -> (f64, f64) {
    if u.abs() < 1e-3 {
        let u2 = u * u;
        // s = 1/2 - u^2/24 + u^4/720; s'(u) / u = -1/12 + u^2/180.
        return (0.5 - u2 / 24.0 + u2 * u2 / 720.0, f * f * (-1.0 / 12.0 + u2 / 180.0));
    }
    let (sn, c) = u.sin_cos();
    let s = (1.0 - c) / (u * u);
    let ds = sn / (u * u) - 2.0 * (1.0 - c) / (u * u * u);
    (s, f * f * ds / u)
}

/// Chains arcs of one length, each given by its rotation vector in its own frame: the frame
/// (position, rotation) at the base and at the end of every arc, into `out[..=omega.len()]`.
fn integrate(omega: &[Vector3<f64>], seg_l: f64, out: &mut [(Vector3<f64>, Matrix3<f64>)]) {
    let (mut p, mut r) = (Vector3::zeros(), Matrix3::identity());
    out[0] = (p, r);
    for (k, w) in omega.iter().enumerate() {
        // The rotation vector (-b1, b0, 0) is the arc's bend (b0, b1).
        let bend = [w[1], -w[0]];
        p += r * Vector3::from(tip_from_arc(bend, seg_l));
        r *= robot_from_tip(bend);
        out[k + 1] = (p, r);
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
        let state = BodyState {
            bend: [0.0; 2],
            length_m: params.backbone_rest_length_m,
            bend_rate: [0.0; 2],
            length_rate: 0.0,
            friction: [0.0; 3],
        };
        Self {
            truth,
            state,
            inertia,
            damping,
        }
    }

    /// Advances by `dt` under the given gauge pressures (backbone, sPAM 1-3) and an external
    /// generalised force on (bend x, bend y, length) (a contact's).
    pub fn step(&mut self, dt: f64, pressures_pa: [f64; 4], payload_kg: f64, external: Vector3<f64>) {
        let params = self.truth.params(pressures_pa[0]);
        let spam = crate::rig::spams(&pressures_pa);
        let f = self.truth.force(&params, spam, payload_kg, &self.state) + external;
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
            s.friction[i] = dahl(s.friction[i], dx, h, lambda);
        }
        s.bend[0] += v[0] * dt;
        s.bend[1] += v[1] * dt;
        // The backbone cannot fold into nothing.
        s.length_m = (s.length_m + v[2] * dt).max(0.2 * params.backbone_rest_length_m);
    }
}

/// One step of Dahl friction over a length change `dx`: the friction (a fraction of the tension)
/// moves toward `+-hysteresis` (the sign of `dx`) by `|dx| / friction_length_m` of the way.
///
/// The paper's loop is asymmetric (Fig. 8c: the stretch on Eq. (4), the return below it); this
/// one is not yet (#31). Tried: `0` stretching and `-h` returning halves the loop and its damping
/// (a lightly damped arm rang for 8 s in `servo.rs`); `-2h` keeps the width but lowers the mean
/// tension by `h`, and the paper's law and the slow-valves robot then missed their bands.
pub fn dahl(friction: f64, dx: f64, hysteresis: f64, friction_length_m: f64) -> f64 {
    friction + (dx.abs() / friction_length_m.max(1e-6)).min(1.0) * (hysteresis * dx.signum() - friction)
}

/// Paper Fig. 8(c) on the bench, with the simulated robot's friction: one sPAM of geometry `g`
/// at `pressure_pa`, held at one end and stretched from its zero-tension length by a linear
/// actuator in `steps` increments up to `max_stretch_m`, then returned the same way. Answers
/// (stretch, measured tension, stretching) at each increment: Eq. (4)'s tension with the body's
/// Dahl friction, more while stretching and less on the way back.
pub fn stretch_test(
    body: &BodyConfig,
    g: &crate::model::SpamGeometry,
    pressure_pa: f64,
    max_stretch_m: f64,
    steps: usize,
) -> Result<Vec<(f64, f64, bool)>, crate::model::SpamError> {
    let eps_max = g.analyse()?.eps_max;
    let steps = steps.max(2);
    let mut friction = 0.0;
    let mut out = Vec::with_capacity(2 * steps + 1);
    let mut last = 0.0;
    let out_and_back = (0..=steps)
        .map(|k| (k, true))
        .chain((0..steps).rev().map(|k| (k, false)));
    for (k, stretching) in out_and_back {
        let x = max_stretch_m * k as f64 / steps as f64;
        friction = dahl(friction, x - last, body.hysteresis, body.friction_length_m);
        last = x;
        let eps = eps_max - x / g.spacing_m;
        let tension = if eps >= eps_max {
            0.0
        } else {
            g.tension(pressure_pa, eps)?
        };
        out.push((x, tension * (1.0 + friction), stretching));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> TruthModel {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/default.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
        let table: toml::Table = text.parse().unwrap_or_else(|e| panic!("{e}"));
        let robot: crate::config::RobotConfig = table["robot"].clone().try_into().unwrap_or_else(|e| panic!("{e}"));
        let sim: super::super::config::SimConfig = table["sim"].clone().try_into().unwrap_or_else(|e| panic!("{e}"));
        TruthModel::new(&RobotModel::new(&robot).unwrap_or_else(|e| panic!("{e}")), &sim.body)
    }

    #[test]
    fn the_weights_gradient_is_the_weight_moments_derivative() {
        let truth = truth();
        let h = 1e-6;
        for (bend, length) in [
            ([0.0, 0.0], 0.4),
            ([1e-4, -2e-4], 0.41),
            ([0.3, 0.1], 0.39),
            ([1.8, -0.4], 0.42),
        ] {
            for payload in [0.0, 0.05] {
                let g = truth.weight_moment_gradient(bend, length, payload);
                let m = |b: [f64; 2], l: f64| truth.weight_moment_x(b, l, payload);
                let fd = Vector3::new(
                    (m([bend[0] + h, bend[1]], length) - m([bend[0] - h, bend[1]], length)) / (2.0 * h),
                    (m([bend[0], bend[1] + h], length) - m([bend[0], bend[1] - h], length)) / (2.0 * h),
                    (m(bend, length + h) - m(bend, length - h)) / (2.0 * h),
                );
                assert!(
                    (g - fd).norm() < 1e-8 * (1.0 + fd.norm()),
                    "{bend:?} {length}: {g} against {fd}"
                );
            }
        }
    }
}
