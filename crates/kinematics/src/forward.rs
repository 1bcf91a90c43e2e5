//! Forward kinematics and the geometric and frame Jacobians.

use crate::chain::{Chain, Motion, Step};
use crate::math::{self, Frame, Rigid, Vec3};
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
    /// Per joint, column-wise scratch of [`Chain::jacobians_into`].
    columns: Vec<[[f64; 3]; 4]>,
}

impl Jacobians {
    /// Zeroed buffers for a chain with `dof` moving joints.
    pub fn new(dof: usize) -> Jacobians {
        Jacobians {
            dof,
            pose: Pose::IDENTITY,
            geometric: vec![0.0; 6 * dof],
            frame: vec![0.0; 9 * dof],
            columns: vec![[[0.0; 3]; 4]; dof],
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

/// Applies one joint: `frame * step.fixed * Rz(q)` (or `* Tz(q)`), in place, given
/// `(sin q, cos q)`.
#[inline(always)]
fn advance(frame: &mut Frame, step: &Step, q: f64, (s, c): (f64, f64)) {
    frame.then(&step.fixed);
    match step.motion {
        Motion::Rotation => frame.rotate_z(s, c),
        Motion::Translation => frame.translate_z(q),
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
        let frame = match q.len() {
            6 => self.sweep_fixed::<6>(q, |_, _| ()),
            7 => self.sweep_fixed::<7>(q, |_, _| ()),
            _ => self.sweep(q, |_, qi| math::sin_cos(qi), |_, _| ()),
        };
        Ok(frame.to_rigid().into())
    }

    /// The pose of every moving joint's child link frame (the URDF joint frame after its
    /// motion), base to tip, followed by the tip pose: `dof() + 1` poses.
    ///
    /// # Errors
    /// As [`Chain::forward`].
    pub fn joint_frames(&self, q: &[f64]) -> Result<Vec<Pose>, Error> {
        self.check_configuration(q)?;
        let mut poses = Vec::with_capacity(q.len() + 1);
        let tip = self.sweep(
            q,
            |_, qi| math::sin_cos(qi),
            |i, frame| {
                let undo = Rigid {
                    rotation: math::transpose(&self.steps[i].align),
                    translation: [0.0; 3],
                };
                poses.push(frame.to_rigid().compose(&undo).into());
            },
        );
        poses.push(tip.to_rigid().into());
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
        // The common arm sizes get code with the size known at compile time: loops
        // unroll and row accesses need no bounds checks (half the time of the generic
        // path for seven joints).
        let frame = match n {
            6 => self.jacobians_fixed::<6>(q, out),
            7 => self.jacobians_fixed::<7>(q, out),
            _ => {
                let columns = &mut out.columns;
                let frame = self.sweep(
                    q,
                    |_, qi| math::sin_cos(qi),
                    |i, frame| {
                        columns[i][0] = frame.origin;
                        columns[i][1] = frame.axes[2];
                    },
                );
                self.jacobian_columns(&frame, columns);
                scatter(columns, &mut out.geometric, &mut out.frame);
                frame
            }
        };
        out.pose = frame.to_rigid().into();
        Ok(())
    }

    /// [`Chain::jacobians_into`] for `N` joints.
    #[inline(always)]
    fn jacobians_fixed<const N: usize>(&self, q: &[f64], out: &mut Jacobians) -> Frame {
        let mut columns = [[[0.0; 3]; 4]; N];
        let frame = self.sweep_fixed::<N>(q, |i, frame| {
            columns[i][0] = frame.origin;
            columns[i][1] = frame.axes[2];
        });
        self.jacobian_columns(&frame, &mut columns);
        scatter_fixed(&columns, &mut out.geometric, &mut out.frame);
        frame
    }

    /// The forward sweep: `visit(i, frame)` sees joint `i`'s frame after its motion;
    /// returns the tip frame. `sin_cos(i, q_i)` supplies the joint's sine and cosine.
    #[inline(always)]
    fn sweep(
        &self,
        q: &[f64],
        mut sin_cos: impl FnMut(usize, f64) -> (f64, f64),
        mut visit: impl FnMut(usize, &Frame),
    ) -> Frame {
        let mut frame = Frame::IDENTITY;
        for (i, (step, &qi)) in self.steps.iter().zip(q).enumerate() {
            advance(&mut frame, step, qi, sin_cos(i, qi));
            visit(i, &frame);
        }
        frame.then(&self.tip_fixed);
        frame
    }

    /// [`Chain::sweep`] for `N == q.len()` joints, with all sines and cosines computed
    /// up front in one loop the compiler vectorises.
    #[inline(always)]
    fn sweep_fixed<const N: usize>(&self, q: &[f64], visit: impl FnMut(usize, &Frame)) -> Frame {
        let mut angles = [0.0; N];
        angles.copy_from_slice(&q[..N]);
        let (s, c) = math::sin_cos_array(&angles);
        self.sweep(q, |i, _| (s[i], c[i]), visit)
    }

    /// Pass 2 of [`Chain::jacobians_into`]: turns each column's `[o_i, z_i, ..]` into
    /// `[J_pos; J_rot; J_rot x x_axis; J_rot x y_axis]`, given the tip frame.
    #[inline(always)]
    fn jacobian_columns(&self, tip: &Frame, columns: &mut [[Vec3; 4]]) {
        let p = tip.origin;
        let [x_axis, y_axis, _] = tip.axes;
        for (step, column) in self.steps.iter().zip(columns.iter_mut()) {
            let [o, z, _, _] = *column;
            let (v, w) = match step.motion {
                Motion::Rotation => (math::cross(&z, &math::sub(&p, &o)), z),
                Motion::Translation => (z, [0.0; 3]),
            };
            *column = [v, w, math::cross(&w, &x_axis), math::cross(&w, &y_axis)];
        }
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

/// Row `r` of block `b` of the outputs: geometric blocks are parts 0, 1 of each column
/// (J_pos, J_rot), frame blocks are parts 0, 2, 3 (J_pos, dx, dy).
const GEOMETRIC_PARTS: [usize; 2] = [0, 1];
const FRAME_PARTS: [usize; 3] = [0, 2, 3];

/// Writes columns into the row-major 6 x n and 9 x n outputs, any n.
fn scatter(columns: &[[Vec3; 4]], geometric: &mut [f64], frame: &mut [f64]) {
    let n = columns.len();
    for (parts, buffer) in [(&GEOMETRIC_PARTS[..], geometric), (&FRAME_PARTS[..], frame)] {
        for (r, row) in buffer.chunks_exact_mut(n.max(1)).enumerate() {
            let (part, k) = (parts[r / 3], r % 3);
            for (entry, column) in row.iter_mut().zip(columns) {
                *entry = column[part][k];
            }
        }
    }
}

/// [`scatter`] for `N` columns.
#[inline(always)]
fn scatter_fixed<const N: usize>(
    columns: &[[Vec3; 4]; N],
    geometric: &mut [f64],
    frame: &mut [f64],
) {
    for (parts, buffer) in [(&GEOMETRIC_PARTS[..], geometric), (&FRAME_PARTS[..], frame)] {
        for (r, row) in buffer.chunks_exact_mut(N).enumerate() {
            let (part, k) = (parts[r / 3], r % 3);
            if let Ok(row) = <&mut [f64; N]>::try_from(row) {
                for i in 0..N {
                    row[i] = columns[i][part][k];
                }
            }
        }
    }
}
