//! Forward kinematics and the geometric and frame Jacobians.

use crate::chain::{Chain, Motion, Step};
use crate::math::{self, Mat3, Rigid, Vec3};
use crate::Error;

/// A rigid pose of a frame in the base frame.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// Rotation, row-major: column `j` is the frame's axis `j` (x, y, z) in base coordinates.
    pub rotation: [[f64; 3]; 3],
    /// Origin of the frame in base coordinates.
    pub position: [f64; 3],
}

impl Pose {
    /// The identity pose.
    pub const IDENTITY: Pose = Pose { rotation: math::IDENTITY, position: [0.0; 3] };

    /// Column `j` of the rotation: the frame's x (0), y (1) or z (2) axis.
    ///
    /// # Panics
    /// If `j > 2`.
    pub fn axis(&self, j: usize) -> [f64; 3] {
        [self.rotation[0][j], self.rotation[1][j], self.rotation[2][j]]
    }

    /// The 4 x 4 homogeneous matrix `[R p; 0 1]`, row-major.
    pub fn to_homogeneous(&self) -> [[f64; 4]; 4] {
        let (r, p) = (&self.rotation, &self.position);
        [
            [r[0][0], r[0][1], r[0][2], p[0]],
            [r[1][0], r[1][1], r[1][2], p[1]],
            [r[2][0], r[2][1], r[2][2], p[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

impl From<Rigid> for Pose {
    fn from(t: Rigid) -> Pose {
        Pose { rotation: t.rotation, position: t.translation }
    }
}

/// Caller-owned output of [`Chain::jacobians_into`]: the tip pose and both Jacobians.
///
/// Allocate it once per chain with [`Jacobians::new`] and reuse it; filling it allocates
/// nothing.
#[derive(Clone, Debug)]
pub struct Jacobians {
    dof: usize,
    pose: Pose,
    geometric: Vec<f64>,
    frame: Vec<f64>,
}

impl Jacobians {
    /// Zeroed buffers for a chain with `dof` moving joints.
    pub fn new(dof: usize) -> Jacobians {
        Jacobians {
            dof,
            pose: Pose::IDENTITY,
            geometric: vec![0.0; 6 * dof],
            frame: vec![0.0; 9 * dof],
        }
    }

    /// The number of columns, `n`.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The tip pose.
    pub fn pose(&self) -> &Pose {
        &self.pose
    }

    /// The 6 x n geometric Jacobian, row-major: rows `vx, vy, vz` (linear velocity of the
    /// tip origin) then `wx, wy, wz` (angular velocity), base frame. Entry `(r, i)` is
    /// `geometric()[r * n + i]`.
    pub fn geometric(&self) -> &[f64] {
        &self.geometric
    }

    /// The 9 x n frame Jacobian `J(q) = d/dq [p; x_axis; y_axis]` of SPEC section 5
    /// (paper eq. 26), row-major: rows `J_pos`, then `-[x]_x J_rot`, then `-[y]_x J_rot`.
    pub fn frame(&self) -> &[f64] {
        &self.frame
    }

    /// Row `r` of the geometric Jacobian (`r < 6`).
    ///
    /// # Panics
    /// If `r >= 6`.
    pub fn geometric_row(&self, r: usize) -> &[f64] {
        &self.geometric[r * self.dof..(r + 1) * self.dof]
    }

    /// Row `r` of the frame Jacobian (`r < 9`).
    ///
    /// # Panics
    /// If `r >= 9`.
    pub fn frame_row(&self, r: usize) -> &[f64] {
        &self.frame[r * self.dof..(r + 1) * self.dof]
    }
}

/// Applies one joint: `frame * step.fixed * Rz(q)` (or `* Tz(q)`), in place.
#[inline(always)]
fn advance(frame: &mut Rigid, step: &Step, q: f64) {
    *frame = frame.compose(&step.fixed);
    let r = &mut frame.rotation;
    match step.motion {
        Motion::Rotation => {
            // R Rz(q): columns x' = c x + s y, y' = c y - s x.
            let (s, c) = math::sin_cos(q);
            for row in r.iter_mut() {
                let (x, y) = (row[0], row[1]);
                row[0] = c * x + s * y;
                row[1] = c * y - s * x;
            }
        }
        Motion::Translation => {
            for (t, row) in frame.translation.iter_mut().zip(r.iter()) {
                *t += q * row[2];
            }
        }
    }
}

impl Chain {
    /// The tip pose at configuration `q`.
    ///
    /// # Errors
    /// [`Error::ConfigurationLength`] if `q.len() != self.dof()`,
    /// [`Error::NonFiniteConfiguration`] if an entry is NaN or infinite.
    pub fn forward(&self, q: &[f64]) -> Result<Pose, Error> {
        self.check_configuration(q)?;
        let mut frame = Rigid::IDENTITY;
        for (step, &qi) in self.steps.iter().zip(q) {
            advance(&mut frame, step, qi);
        }
        Ok(frame.compose(&self.tip_fixed).into())
    }

    /// The pose of every moving joint's child link frame (the URDF joint frame after its
    /// motion), base to tip, followed by the tip pose: `dof() + 1` poses.
    ///
    /// # Errors
    /// As [`Chain::forward`].
    pub fn joint_frames(&self, q: &[f64]) -> Result<Vec<Pose>, Error> {
        self.check_configuration(q)?;
        let mut poses = Vec::with_capacity(q.len() + 1);
        let mut frame = Rigid::IDENTITY;
        for (step, &qi) in self.steps.iter().zip(q) {
            advance(&mut frame, step, qi);
            let undo = Rigid { rotation: math::transpose(&step.align), translation: [0.0; 3] };
            poses.push(frame.compose(&undo).into());
        }
        poses.push(frame.compose(&self.tip_fixed).into());
        Ok(poses)
    }

    /// Tip pose, geometric Jacobian and frame Jacobian at `q`, written into `out`.
    ///
    /// For a revolute joint `i` with world axis `z_i` through `o_i`, and tip position `p`:
    /// `J_pos,i = z_i x (p - o_i)`, `J_rot,i = z_i`; for a prismatic joint
    /// `J_pos,i = z_i`, `J_rot,i = 0`. The frame Jacobian adds
    /// `d x_axis / dq_i = J_rot,i x x_axis` and the same for `y_axis`.
    ///
    /// # Errors
    /// As [`Chain::forward`], and [`Error::BufferSize`] if `out` was made for another
    /// number of joints.
    pub fn jacobians_into(&self, q: &[f64], out: &mut Jacobians) -> Result<(), Error> {
        self.check_configuration(q)?;
        let n = self.dof();
        if out.dof != n {
            return Err(Error::BufferSize { expected: n, found: out.dof });
        }
        // First pass: the joint origins o_i and axes z_i, parked in the frame buffer's
        // rows 0-2 and 3-5 (overwritten in the second pass) so no scratch is needed.
        let mut frame = Rigid::IDENTITY;
        let f = &mut out.frame;
        for (i, (step, &qi)) in self.steps.iter().zip(q).enumerate() {
            advance(&mut frame, step, qi);
            for k in 0..3 {
                f[k * n + i] = frame.translation[k];
                f[(3 + k) * n + i] = frame.rotation[k][2];
            }
        }
        let tip = frame.compose(&self.tip_fixed);
        let p = tip.translation;
        let x_axis = column(&tip.rotation, 0);
        let y_axis = column(&tip.rotation, 1);
        let g = &mut out.geometric;
        for (i, step) in self.steps.iter().enumerate() {
            let o = [f[i], f[n + i], f[2 * n + i]];
            let z = [f[3 * n + i], f[4 * n + i], f[5 * n + i]];
            let (v, w) = match step.motion {
                Motion::Rotation => (math::cross(&z, &math::sub(&p, &o)), z),
                Motion::Translation => (z, [0.0; 3]),
            };
            let dx = math::cross(&w, &x_axis);
            let dy = math::cross(&w, &y_axis);
            for k in 0..3 {
                g[k * n + i] = v[k];
                g[(3 + k) * n + i] = w[k];
                f[k * n + i] = v[k];
                f[(3 + k) * n + i] = dx[k];
                f[(6 + k) * n + i] = dy[k];
            }
        }
        out.pose = tip.into();
        Ok(())
    }

    /// [`Chain::jacobians_into`] into fresh buffers.
    ///
    /// # Errors
    /// As [`Chain::forward`].
    pub fn jacobians(&self, q: &[f64]) -> Result<Jacobians, Error> {
        let mut out = Jacobians::new(self.dof());
        self.jacobians_into(q, &mut out)?;
        Ok(out)
    }
}

fn column(r: &Mat3, j: usize) -> Vec3 {
    [r[0][j], r[1][j], r[2][j]]
}
