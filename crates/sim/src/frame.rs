//! The end-effector quantities one simulation step needs, read once from the kinematics.

use nullspace_kinematics::Jacobians;

use crate::linalg::{dot, DOF};
use crate::Error;

/// End-effector frame and its derivatives at one configuration: the pose `T_ee`
/// (eq. 25) and the frame Jacobian `J(x) = d/dq [p_ee; x_ee; y_ee]` (eq. 29).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EeFrame {
    /// Tip position `p_ee` (base frame, m).
    pub position: [f64; 3],
    /// Tip axes `x_ee`, `y_ee`, `z_ee` (base frame).
    pub axes: [[f64; 3]; 3],
    /// Rows of `J(x)`: `d p_ee / dq` (rows 0-2), `d x_ee / dq` (3-5), `d y_ee / dq` (6-8).
    pub frame_jacobian: [[f64; DOF]; 9],
    /// Rows of the angular velocity Jacobian `J_rot` (base frame).
    pub angular_jacobian: [[f64; DOF]; 3],
}

impl EeFrame {
    /// Reads the frame from jacobians computed by
    /// [`Chain::jacobians_into`](nullspace_kinematics::Chain::jacobians_into).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if the chain does not have 7 joints.
    pub fn from_jacobians(jac: &Jacobians) -> Result<Self, Error> {
        let frame = jac.frame();
        let geometric = jac.geometric();
        if frame.len() != 9 * DOF || geometric.len() != 6 * DOF {
            return Err(Error::DimensionMismatch {
                what: "frame Jacobian",
                expected: 9 * DOF,
                found: frame.len(),
            });
        }
        let pose = jac.pose();
        let mut axes = [[0.0; 3]; 3];
        for (j, axis) in axes.iter_mut().enumerate() {
            for (i, a) in axis.iter_mut().enumerate() {
                *a = pose.rotation[i][j];
            }
        }
        let mut frame_jacobian = [[0.0; DOF]; 9];
        for (r, row) in frame_jacobian.iter_mut().enumerate() {
            row.copy_from_slice(&frame[r * DOF..(r + 1) * DOF]);
        }
        let mut angular_jacobian = [[0.0; DOF]; 3];
        for (r, row) in angular_jacobian.iter_mut().enumerate() {
            row.copy_from_slice(&geometric[(3 + r) * DOF..(4 + r) * DOF]);
        }
        Ok(Self { position: pose.position, axes, frame_jacobian, angular_jacobian })
    }

    /// `v^T M` for a 3-vector `v` and the 3 x 7 block `rows[offset..offset+3]` of `J(x)`.
    pub(crate) fn project_block(&self, v: &[f64; 3], offset: usize) -> [f64; DOF] {
        let mut out = [0.0; DOF];
        for (k, o) in out.iter_mut().enumerate() {
            *o = (0..3).map(|i| v[i] * self.frame_jacobian[offset + i][k]).sum();
        }
        out
    }

    /// `J_xy = [x_ee^T J_pos; y_ee^T J_pos]` (2 x 7): the tip velocity along the
    /// end-effector x and y axes (eq. 20).
    pub fn wiping_jacobian(&self) -> [[f64; DOF]; 2] {
        [self.project_block(&self.axes[0], 0), self.project_block(&self.axes[1], 0)]
    }

    /// The wiping centre `c` (base frame) expressed in the end-effector x-y plane:
    /// `p_ts = [x_ee^T (c - p_ee); y_ee^T (c - p_ee)]`, the last two state entries.
    pub fn centre_in_plane(&self, centre: &[f64; 3]) -> [f64; 2] {
        let d = crate::linalg::sub3(*centre, self.position);
        [dot(&self.axes[0], &d), dot(&self.axes[1], &d)]
    }
}
