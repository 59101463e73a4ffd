//! The image Jacobian away from where it was calibrated, from the paper's model.
//!
//! The camera sees the tip's bend: image motion is A dw, where w is the bend vector (Eq. 8)
//! and A (2x2) maps it into the image; and dw = G(p) dp, where G is the model's bend Jacobian at
//! sPAM pressures p. A depends on the scene and the camera, which the model does not know, so
//! calibration measures it: J_cal = A G(p_cal). G depends on the pressures, because each sPAM's
//! tension stiffens the arm (Eq. 16), which the model does know. So
//!
//!   J(p) = J_cal + A (G(p) - G(p_cal)),  A = J_cal G(p_cal)^+,
//!
//! which is J_cal at the calibration pose. In the simulator the sPAM that a servo move pulls
//! loses a quarter of its column over a typical move, and a J that does not know it stops the
//! first push short, leaving a residual the friction makes slow to close.

use super::ImageJacobian;
use nalgebra::{Matrix2, Matrix2x3};
use softarm_hardware::model::ArmParams;

/// The pressure step of the model's finite differences, Pa.
const STEP_PA: f64 = 200.0;

/// J as a function of the sPAM pressures.
#[derive(Debug, Clone)]
pub struct JacobianSchedule {
    params: ArmParams,
    calibrated: ImageJacobian,
    /// A: image motion per unit of bend.
    camera: Matrix2<f64>,
    /// G at the calibration pose.
    bend_at_calibration: Matrix2x3<f64>,
}

/// The model's bend Jacobian dw/dp (rad/Pa) at `p`: central differences, one-sided at zero.
pub fn bend_jacobian(params: &ArmParams, p: [f64; 3]) -> Option<Matrix2x3<f64>> {
    let mut g = Matrix2x3::zeros();
    for i in 0..3 {
        let (mut lo, mut hi) = (p, p);
        lo[i] = (p[i] - STEP_PA).max(0.0);
        hi[i] = lo[i] + 2.0 * STEP_PA;
        let (a, b) = (params.solve(lo).ok()?.bend, params.solve(hi).ok()?.bend);
        g[(0, i)] = (b[0] - a[0]) / (2.0 * STEP_PA);
        g[(1, i)] = (b[1] - a[1]) / (2.0 * STEP_PA);
    }
    Some(g)
}

impl JacobianSchedule {
    /// None when the model's bend Jacobian at the calibration pose is singular.
    pub fn new(params: ArmParams, calibrated: ImageJacobian) -> Option<Self> {
        let g = bend_jacobian(&params, calibrated.at_pa)?;
        let g_pinv = g.transpose() * (g * g.transpose()).try_inverse()?;
        let camera = calibrated.px_per_pa * g_pinv;
        camera.iter().all(|v| v.is_finite()).then_some(Self {
            params,
            calibrated,
            camera,
            bend_at_calibration: g,
        })
    }

    /// How much stiffer in bending the model says the arm is at `p` than with no sPAM pressure:
    /// the backbone's kappa plus each sPAM's tension stiffness p_i k_i d^2, averaged over
    /// bending directions (half the trace of the energy's bend Hessian, Eq. 16), over kappa.
    pub fn stiffening(&self, p: [f64; 3]) -> f64 {
        let kappa = self.params.backbone_bending_stiffness_nm_per_rad;
        let d2 = self.params.spam_offset_m * self.params.spam_offset_m;
        let tension: f64 = (0..3)
            .map(|i| p[i].max(0.0) * self.params.spam_stiffness_n_per_m_pa[i] * d2)
            .sum();
        if kappa > 0.0 {
            (kappa + 0.5 * tension) / kappa
        } else {
            1.0
        }
    }

    /// J at sPAM pressures `p`; the calibrated J where the model cannot say.
    pub fn at(&self, p: [f64; 3]) -> ImageJacobian {
        let p = p.map(|v| if v.is_finite() { v.max(0.0) } else { 0.0 });
        match bend_jacobian(&self.params, p) {
            Some(g) => ImageJacobian {
                px_per_pa: self.calibrated.px_per_pa + self.camera * (g - self.bend_at_calibration),
                at_pa: p,
            },
            None => self.calibrated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softarm_hardware::model::RobotModel;

    fn params() -> ArmParams {
        let config = crate::config::load(&[]).expect("the built-in config loads");
        RobotModel::new(&config.robot)
            .and_then(|m| m.params_at(m.nominal_backbone_pa()))
            .expect("the model builds")
    }

    #[test]
    fn it_is_the_calibrated_jacobian_at_the_calibration_pose_and_the_camera_times_the_model_elsewhere() {
        let params = params();
        // A made-up camera: 150 px per radian, rotated a little.
        let camera = Matrix2::new(150.0, -20.0, 15.0, 140.0);
        let truth = |p: [f64; 3]| camera * bend_jacobian(&params, p).expect("solves");
        let at = [1500.0; 3];
        let schedule = JacobianSchedule::new(
            params,
            ImageJacobian {
                px_per_pa: truth(at),
                at_pa: at,
            },
        )
        .expect("well posed");
        assert!((schedule.at(at).px_per_pa - truth(at)).norm() < 1e-12);
        let bent = [1500.0, 9000.0, 2500.0];
        let scheduled = schedule.at(bent).px_per_pa;
        assert!(
            (scheduled - truth(bent)).norm() < 1e-9 * truth(bent).norm(),
            "{scheduled} against {}",
            truth(bent)
        );
        // And the model does change J there: pulling stiffens the arm.
        assert!(truth(bent).column(1).norm() < 0.9 * truth(at).column(1).norm());
    }
}
