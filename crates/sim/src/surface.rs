//! The surface constraint `A(x) u = b(x)` (paper eq. 24-29).

use crate::frame::EeFrame;
use crate::linalg::{dot, null_project, pinv_apply, sub3, DOF};
use crate::Error;

/// Rows `s` of the surface constraint.
pub const CONSTRAINT_ROWS: usize = 3;
/// Rows `t` of the frame Jacobian `J(x)`.
pub const TASK_ROWS: usize = 9;

/// `Lambda(n) = blkdiag(n^T, n^T, n^T)` (eq. 28), a 3 x 9 matrix with orthonormal rows
/// for a unit `n`.
pub fn lambda(normal: [f64; 3]) -> [[f64; TASK_ROWS]; CONSTRAINT_ROWS] {
    let mut l = [[0.0; TASK_ROWS]; CONSTRAINT_ROWS];
    for (i, row) in l.iter_mut().enumerate() {
        row[3 * i..3 * i + 3].copy_from_slice(&normal);
    }
    l
}

/// A planar wiping surface: unit outward normal `n` and a point `p_s` on it. The tool
/// presses on it with its z axis along `-n` (`z_ee = -n`, the flange facing the surface).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    /// Unit outward normal `n` (base frame).
    pub normal: [f64; 3],
    /// A point `p_s` of the plane (base frame, m).
    pub point: [f64; 3],
}

/// The observed action's parts at one state: `u = A^+ b + N pi` (eq. 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decomposition {
    /// Task error `te = [n^T (p_ee - p_s); n^T x_ee; n^T y_ee]` (eq. 26).
    pub task_error: [f64; 3],
    /// Task part `A^+ b`, `b = -K te`.
    pub task: [f64; DOF],
    /// Null-space part `N pi`, `N = I - A^+ A`.
    pub null_space: [f64; DOF],
}

impl Surface {
    /// `A(x) = Lambda(n) J(x)` (eq. 27): rows `n^T J_pos`, `n^T J_x`, `n^T J_y`.
    pub fn constraint_matrix(&self, frame: &EeFrame) -> [[f64; DOF]; CONSTRAINT_ROWS] {
        [
            frame.project_block(&self.normal, 0),
            frame.project_block(&self.normal, 3),
            frame.project_block(&self.normal, 6),
        ]
    }

    /// Task error `te(x)` of eq. 26.
    pub fn task_error(&self, frame: &EeFrame) -> [f64; 3] {
        [
            dot(&self.normal, &sub3(frame.position, self.point)),
            dot(&self.normal, &frame.axes[0]),
            dot(&self.normal, &frame.axes[1]),
        ]
    }

    /// `A^+ (-K te)` and `N pi` at this frame.
    ///
    /// # Errors
    /// [`Error::Singular`] when `A` loses rank.
    pub fn decompose(
        &self,
        frame: &EeFrame,
        task_gain: f64,
        pi: &[f64; DOF],
    ) -> Result<Decomposition, Error> {
        let a = self.constraint_matrix(frame);
        let te = self.task_error(frame);
        let b = [-task_gain * te[0], -task_gain * te[1], -task_gain * te[2]];
        Ok(Decomposition {
            task_error: te,
            task: pinv_apply(&a, &b, "A")?,
            null_space: null_project(&a, pi, "A")?,
        })
    }

    /// `N(x) v` for any joint velocity `v`.
    ///
    /// # Errors
    /// [`Error::Singular`] when `A` loses rank.
    pub fn project(&self, frame: &EeFrame, v: &[f64; DOF]) -> Result<[f64; DOF], Error> {
        null_project(&self.constraint_matrix(frame), v, "A")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambda_has_orthonormal_rows_and_block_structure() {
        let n = crate::linalg::normalized([0.2, -0.3, 0.9]);
        let l = lambda(n);
        for i in 0..3 {
            for j in 0..3 {
                let d: f64 = (0..9).map(|k| l[i][k] * l[j][k]).sum();
                assert!((d - f64::from(u8::from(i == j))).abs() < 1e-15);
            }
            assert_eq!(&l[i][3 * i..3 * i + 3], &n);
        }
    }
}
