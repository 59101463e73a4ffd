//! The image Jacobian of Eq. (19): pixels per pascal of each sPAM, at the pressures where it
//! was measured; its pseudo-inverse gives the least-norm pressure step for an image error.

use nalgebra::Matrix2x3;

/// The image Jacobian, pixels per pascal of each sPAM (Eq. 19), and the sPAM pressures it
/// holds at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageJacobian {
    pub px_per_pa: Matrix2x3<f64>,
    pub at_pa: [f64; 3],
}

impl ImageJacobian {
    pub fn rows(&self) -> [[f64; 3]; 2] {
        let j = &self.px_per_pa;
        [[j[(0, 0)], j[(0, 1)], j[(0, 2)]], [j[(1, 0)], j[(1, 1)], j[(1, 2)]]]
    }

    /// The minimum-norm pseudo-inverse J^T (J J^T)^-1.
    pub fn pseudo_inverse(&self) -> Option<nalgebra::Matrix3x2<f64>> {
        pseudo_inverse(&self.px_per_pa)
    }
}

pub(super) fn pseudo_inverse(j: &Matrix2x3<f64>) -> Option<nalgebra::Matrix3x2<f64>> {
    (j * j.transpose()).try_inverse().map(|inv| j.transpose() * inv)
}
