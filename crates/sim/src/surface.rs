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
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nullspace_kinematics::{Chain, Jacobians};

    fn frame_at(chain: &Chain, q: &[f64; DOF], jac: &mut Jacobians) -> EeFrame {
        chain.jacobians_into(q, jac).unwrap();
        EeFrame::from_jacobians(jac).unwrap()
    }

    /// `A(x) = Lambda(n) J(x)` must be the Jacobian of the task error `te(x)` (eq. 26-29):
    /// otherwise `b = -K te` would not drive `te` to zero. Central differences, h = 1e-6.
    #[test]
    fn constraint_matrix_is_the_jacobian_of_the_task_error() {
        let chain = Chain::iiwa7();
        let mut jac = Jacobians::new(DOF);
        let q = [0.3, 0.7, -0.2, -1.3, 0.4, 1.0, 0.8];
        let surface =
            Surface { normal: crate::linalg::normalized([0.2, -0.3, 0.9]), point: [0.5, 0.1, 0.2] };
        let a = surface.constraint_matrix(&frame_at(&chain, &q, &mut jac));
        let h = 1e-6;
        for k in 0..DOF {
            let (mut qp, mut qm) = (q, q);
            qp[k] += h;
            qm[k] -= h;
            let tp = surface.task_error(&frame_at(&chain, &qp, &mut jac));
            let tm = surface.task_error(&frame_at(&chain, &qm, &mut jac));
            for r in 0..CONSTRAINT_ROWS {
                let fd = (tp[r] - tm[r]) / (2.0 * h);
                assert!((fd - a[r][k]).abs() < 1e-8, "row {r} joint {k}: {fd} vs {}", a[r][k]);
            }
        }
    }

    /// `u = A^+ b + N pi` (eq. 1): `A (A^+ b) = b` with `b = -K te`, `A N pi = 0`, and the
    /// two parts are orthogonal (`A^+ b` lies in the row space of `A`).
    #[test]
    fn decomposition_realises_the_task_and_keeps_the_policy_in_the_null_space() {
        let chain = Chain::iiwa7();
        let mut jac = Jacobians::new(DOF);
        let q = [-0.4, 0.9, 0.3, -1.1, -0.6, 0.8, -0.5];
        let f = frame_at(&chain, &q, &mut jac);
        // A point 1 cm off the tip, so that te (and b) is not zero.
        let normal = crate::linalg::normalized([0.1, 0.2, 1.0]);
        let point = [0, 1, 2].map(|i| f.position[i] + 0.01 * normal[i]);
        let surface = Surface { normal, point };
        let pi = [0.3, -0.2, 0.5, 0.1, -0.7, 0.4, 0.2];
        let gain = 5.0;
        let d = surface.decompose(&f, gain, &pi).unwrap();
        assert_eq!(d.task_error, surface.task_error(&f));
        assert!(d.task_error[0].abs() > 1e-3);
        let a = surface.constraint_matrix(&f);
        for (r, row) in a.iter().enumerate() {
            assert!((dot(row, &d.task) + gain * d.task_error[r]).abs() < 1e-12, "row {r}");
            assert!(dot(row, &d.null_space).abs() < 1e-12, "row {r}");
        }
        assert!(dot(&d.task, &d.null_space).abs() < 1e-12);
        // N pi is pi minus its row-space part: N (N pi) = N pi.
        let again = surface.project(&f, &d.null_space).unwrap();
        assert!(again.iter().zip(&d.null_space).all(|(x, y)| (x - y).abs() < 1e-12));
    }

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
