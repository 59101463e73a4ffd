//! The static-equilibrium kinematic model, paper Section III-B, Eqs. (5)-(18), with the
//! contract's sign conventions (l_i = l - theta d cos(psi_i - phi)) and slack sPAMs.
//!
//! The equilibrium is the unique minimum of the convex energy
//! `1/2 kappa |w|^2 + 1/2 K (l - l_eq)^2 + sum 1/2 p_i k_i max(0, l_i - l_i_eq)^2`
//! in the bending vector `w = theta (cos phi, sin phi)` and the backbone length `l`. The energy
//! is piecewise quadratic, so a damped Newton method ends in a few steps, and working in `w`
//! rather than (theta, phi) makes the straight configuration an ordinary point.

use nalgebra::{Matrix3, Vector3};

/// The kinematic model's parameters, effective at one backbone pressure.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ArmParams {
    /// d: distance of each sPAM's axis from the backbone axis.
    pub spam_offset_m: f64,
    /// psi_i: angle of sPAM i about z, from x.
    pub spam_angles_rad: [f64; 3],
    /// k_i of Eq. (12): the sPAM's spring constant per unit pressure.
    pub spam_stiffness_n_per_m_pa: [f64; 3],
    /// l_i_eq: the sPAM's zero-tension length.
    pub spam_rest_length_m: [f64; 3],
    /// K: the backbone's axial stiffness.
    pub backbone_axial_stiffness_n_per_m: f64,
    /// l_eq: the backbone's rest length.
    pub backbone_rest_length_m: f64,
    /// kappa: the backbone's bending stiffness (moment per radian of total bend).
    pub backbone_bending_stiffness_nm_per_rad: f64,
}

/// Why a kinematic computation has no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    #[error("sPAM {spam} pressure must be a finite gauge pressure >= 0 Pa (got {value})")]
    BadPressure { spam: usize, value: f64 },
    #[error("model parameter {name} is invalid: {value}")]
    BadParameter { name: &'static str, value: f64 },
    #[error("the equilibrium solve did not converge in {0} iterations")]
    NotConverged(usize),
}

/// The arc-space solution (theta, phi, l) with everything derived from it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Arc {
    pub theta_rad: f64,
    pub phi_rad: f64,
    pub length_m: f64,
}

/// A solved equilibrium.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equilibrium {
    /// The bending vector w = theta (cos phi, sin phi).
    pub bend: [f64; 2],
    pub length_m: f64,
    pub spam_lengths_m: [f64; 3],
    pub tension_n: [f64; 3],
    pub tip_m: [f64; 3],
    pub iterations: usize,
}

impl Equilibrium {
    pub fn arc(&self) -> Arc {
        let [wx, wy] = self.bend;
        let theta = wx.hypot(wy);
        // phi is undefined when straight; report 0 there.
        let phi = if theta > 0.0 { wy.atan2(wx) } else { 0.0 };
        Arc {
            theta_rad: theta,
            phi_rad: phi,
            length_m: self.length_m,
        }
    }
}

/// sin(x)/x, exact at and near 0.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

/// The tip of a constant-curvature arc of length `l` with bending vector `w` (Eqs. 17-18 with
/// the contract's sign): r (1 - cos theta) w_hat + r sin theta z, r = l / theta. The forms
/// (1 - cos t)/t^2 = sinc(t/2)^2 / 2 and sin t / t keep the straight limit exact.
pub fn tip_from_arc(bend: [f64; 2], length_m: f64) -> [f64; 3] {
    let theta = bend[0].hypot(bend[1]);
    let lateral = 0.5 * sinc(0.5 * theta).powi(2) * length_m;
    [lateral * bend[0], lateral * bend[1], length_m * sinc(theta)]
}

/// The inverse of [`tip_from_arc`]: the arc (bend, length) through the base, tangent to z there,
/// that ends at `tip`. `None` for a tip at or behind the base plane's origin.
pub fn arc_from_tip(tip: [f64; 3]) -> Option<([f64; 2], f64)> {
    let rho = tip[0].hypot(tip[1]);
    let z = tip[2];
    if !(rho.is_finite() && z.is_finite()) || rho.hypot(z) == 0.0 {
        return None;
    }
    // The chord subtends half the bend angle: tan(theta / 2) = rho / z.
    let theta = 2.0 * rho.atan2(z);
    let chord = rho.hypot(z);
    let length = chord / sinc(0.5 * theta);
    let bend = if rho > 0.0 {
        [theta * tip[0] / rho, theta * tip[1] / rho]
    } else {
        [0.0, 0.0]
    };
    Some((bend, length))
}

impl ArmParams {
    fn unit(&self, i: usize) -> [f64; 2] {
        let (s, c) = self.spam_angles_rad[i].sin_cos();
        [c, s]
    }

    /// Checks that every parameter is finite and every stiffness and length positive.
    pub fn validate(&self) -> Result<(), KinematicsError> {
        let positive = [
            ("spam_offset_m", self.spam_offset_m),
            (
                "backbone_axial_stiffness_n_per_m",
                self.backbone_axial_stiffness_n_per_m,
            ),
            ("backbone_rest_length_m", self.backbone_rest_length_m),
            (
                "backbone_bending_stiffness_nm_per_rad",
                self.backbone_bending_stiffness_nm_per_rad,
            ),
        ];
        let per_spam = (0..3).flat_map(|i| {
            [
                ("spam_stiffness_n_per_m_pa", self.spam_stiffness_n_per_m_pa[i]),
                ("spam_rest_length_m", self.spam_rest_length_m[i]),
            ]
        });
        for (name, value) in positive.into_iter().chain(per_spam) {
            if !(value.is_finite() && value > 0.0) {
                return Err(KinematicsError::BadParameter { name, value });
            }
        }
        for value in self.spam_angles_rad {
            if !value.is_finite() {
                return Err(KinematicsError::BadParameter {
                    name: "spam_angles_rad",
                    value,
                });
            }
        }
        Ok(())
    }

    /// l_i = l - d (w . u_i) = l - theta d cos(psi_i - phi): the corrected Eq. (8).
    pub fn spam_lengths(&self, bend: [f64; 2], length_m: f64) -> [f64; 3] {
        std::array::from_fn(|i| {
            let u = self.unit(i);
            length_m - self.spam_offset_m * (bend[0] * u[0] + bend[1] * u[1])
        })
    }

    /// T_i = p_i k_i max(0, l_i - l_i_eq).
    pub fn tensions(&self, pressures_pa: [f64; 3], spam_lengths_m: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|i| {
            pressures_pa[i]
                * self.spam_stiffness_n_per_m_pa[i]
                * (spam_lengths_m[i] - self.spam_rest_length_m[i]).max(0.0)
        })
    }

    fn energy(&self, p: [f64; 3], x: Vector3<f64>) -> f64 {
        let bend = [x[0], x[1]];
        let lengths = self.spam_lengths(bend, x[2]);
        let spams: f64 = (0..3)
            .map(|i| {
                0.5 * p[i]
                    * self.spam_stiffness_n_per_m_pa[i]
                    * (lengths[i] - self.spam_rest_length_m[i]).max(0.0).powi(2)
            })
            .sum();
        0.5 * self.backbone_bending_stiffness_nm_per_rad * (x[0] * x[0] + x[1] * x[1])
            + 0.5 * self.backbone_axial_stiffness_n_per_m * (x[2] - self.backbone_rest_length_m).powi(2)
            + spams
    }

    /// The force and moment residuals (Eqs. 15 and 16) at a state: (moment x, moment y, force).
    pub fn residual(&self, p: [f64; 3], bend: [f64; 2], length_m: f64) -> [f64; 3] {
        let tension = self.tensions(p, self.spam_lengths(bend, length_m));
        let kappa = self.backbone_bending_stiffness_nm_per_rad;
        let d = self.spam_offset_m;
        let mut r = [
            kappa * bend[0],
            kappa * bend[1],
            self.backbone_axial_stiffness_n_per_m * (length_m - self.backbone_rest_length_m),
        ];
        for (i, t) in tension.iter().enumerate() {
            let u = self.unit(i);
            r[0] -= d * t * u[0];
            r[1] -= d * t * u[1];
            r[2] += t;
        }
        r
    }

    /// Forward kinematics: the equilibrium at sPAM pressures `p` (Pa, gauge).
    pub fn solve(&self, p: [f64; 3]) -> Result<Equilibrium, KinematicsError> {
        for (spam, &value) in p.iter().enumerate() {
            if !(value.is_finite() && value >= 0.0) {
                return Err(KinematicsError::BadPressure { spam: spam + 1, value });
            }
        }
        self.validate()?;
        let d = self.spam_offset_m;
        let kappa = self.backbone_bending_stiffness_nm_per_rad;
        let big_k = self.backbone_axial_stiffness_n_per_m;
        let units: [[f64; 2]; 3] = std::array::from_fn(|i| self.unit(i));
        let mut x = Vector3::new(0.0, 0.0, self.backbone_rest_length_m);
        const MAX_ITERATIONS: usize = 60;
        for iteration in 1..=MAX_ITERATIONS {
            let r = self.residual(p, [x[0], x[1]], x[2]);
            let gradient = Vector3::new(r[0], r[1], r[2]);
            let lengths = self.spam_lengths([x[0], x[1]], x[2]);
            // The Hessian of the active pieces; a slack sPAM contributes nothing.
            let mut hessian = Matrix3::from_diagonal(&Vector3::new(kappa, kappa, big_k));
            for i in 0..3 {
                if lengths[i] > self.spam_rest_length_m[i] {
                    let g = Vector3::new(-d * units[i][0], -d * units[i][1], 1.0);
                    hessian += p[i] * self.spam_stiffness_n_per_m_pa[i] * g * g.transpose();
                }
            }
            let step = hessian
                .cholesky()
                .ok_or(KinematicsError::NotConverged(iteration))?
                .solve(&(-gradient));
            // Armijo backtracking keeps every step downhill; a full step is exact once the set
            // of taut sPAMs stops changing.
            let e0 = self.energy(p, x);
            let slope = gradient.dot(&step);
            let mut alpha = 1.0;
            let mut next = x + step;
            while self.energy(p, next) > e0 + 1e-4 * alpha * slope && alpha > 1e-12 {
                alpha *= 0.5;
                next = x + alpha * step;
            }
            let moved = (next - x).abs().max();
            x = next;
            if alpha == 1.0 && moved <= 1e-13 * self.backbone_rest_length_m.max(1.0) {
                return Ok(self.equilibrium(p, x, iteration));
            }
            if alpha == 1.0 {
                let taut_before = lengths.iter().zip(self.spam_rest_length_m).map(|(l, r)| *l > r);
                let after = self.spam_lengths([x[0], x[1]], x[2]);
                let same_set = taut_before
                    .zip(after.iter().zip(self.spam_rest_length_m))
                    .all(|(b, (l, r))| b == (*l > r));
                if same_set {
                    // A Newton step on an unchanged quadratic piece lands on its minimum.
                    return Ok(self.equilibrium(p, x, iteration));
                }
            }
        }
        Err(KinematicsError::NotConverged(MAX_ITERATIONS))
    }

    fn equilibrium(&self, p: [f64; 3], x: Vector3<f64>, iterations: usize) -> Equilibrium {
        let bend = [x[0], x[1]];
        let spam_lengths_m = self.spam_lengths(bend, x[2]);
        Equilibrium {
            bend,
            length_m: x[2],
            spam_lengths_m,
            tension_n: self.tensions(p, spam_lengths_m),
            tip_m: tip_from_arc(bend, x[2]),
            iterations,
        }
    }
}

/// The tip frame's rotation in the robot frame for a constant-curvature arc with bending vector
/// `w`: a rotation by theta about (-sin phi, cos phi, 0), which turns z toward the bend.
pub fn robot_from_tip(bend: [f64; 2]) -> nalgebra::Matrix3<f64> {
    let theta = bend[0].hypot(bend[1]);
    if theta < 1e-12 {
        return nalgebra::Matrix3::identity();
    }
    let axis = nalgebra::Vector3::new(-bend[1] / theta, bend[0] / theta, 0.0);
    nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_unchecked(axis), theta).into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn params() -> ArmParams {
        ArmParams {
            spam_offset_m: 0.036,
            spam_angles_rad: [
                0.0,
                2.0 * std::f64::consts::FRAC_PI_3,
                4.0 * std::f64::consts::FRAC_PI_3,
            ],
            spam_stiffness_n_per_m_pa: [2e-3; 3],
            spam_rest_length_m: [0.27; 3],
            backbone_axial_stiffness_n_per_m: 2000.0,
            backbone_rest_length_m: 0.42,
            backbone_bending_stiffness_nm_per_rad: 0.5,
        }
    }

    #[test]
    fn zero_pressure_is_straight_at_rest_length() {
        let e = params().solve([0.0; 3]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(e.tip_m, [0.0, 0.0, 0.42]);
        assert_eq!(e.arc().theta_rad, 0.0);
    }

    #[test]
    fn tip_and_arc_are_inverse() {
        for bend in [[0.0, 0.0], [1e-9, 0.0], [0.3, -0.2], [1.5, 2.0]] {
            let tip = tip_from_arc(bend, 0.4);
            let (b, l) = arc_from_tip(tip).unwrap_or(([f64::NAN; 2], f64::NAN));
            assert!(
                (b[0] - bend[0]).abs() < 1e-9 && (b[1] - bend[1]).abs() < 1e-9 && (l - 0.4).abs() < 1e-12,
                "{bend:?}"
            );
        }
        // A quarter circle of radius r ends at (r, 0, r).
        let r = 0.4 / std::f64::consts::FRAC_PI_2;
        let tip = tip_from_arc([std::f64::consts::FRAC_PI_2, 0.0], 0.4);
        assert!((tip[0] - r).abs() < 1e-12 && tip[1].abs() < 1e-15 && (tip[2] - r).abs() < 1e-12);
    }

    #[test]
    fn bad_pressure_is_rejected() {
        assert!(matches!(
            params().solve([f64::NAN, 0.0, 0.0]),
            Err(KinematicsError::BadPressure { spam: 1, .. })
        ));
        assert!(matches!(
            params().solve([0.0, -1.0, 0.0]),
            Err(KinematicsError::BadPressure { spam: 2, .. })
        ));
    }
}
