//! Forward kinematics and the geometric and frame Jacobians.

use crate::chain::{Chain, Motion, Step};
use crate::math::{self, Frame, Rigid};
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
    pub(crate) pose: Pose,
    pub(crate) geometric: Vec<f64>,
    pub(crate) frame: Vec<f64>,
    /// Scratch of [`Chain::jacobians_into`] for chains of unusual size.
    joints: JointRows<Vec<f64>>,
}

impl Jacobians {
    /// Zeroed buffers for a chain with `dof` moving joints.
    pub fn new(dof: usize) -> Jacobians {
        Jacobians {
            dof,
            pose: Pose::IDENTITY,
            geometric: vec![0.0; 6 * dof],
            frame: vec![0.0; 9 * dof],
            joints: JointRows::with_joints(dof),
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

    /// The 9 x n frame Jacobian `J(q) = d/dq [p; x_axis; y_axis]` (Armesto et al. 2017, eq. 26)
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
            6 => self.sweep_fixed::<6>(q, |_, _, _| ()),
            7 => self.sweep_fixed::<7>(q, |_, _, _| ()),
            _ => self.sweep(q, |_, qi| math::sin_cos(qi), |_, _, _| ()),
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
            |_, step, frame| {
                let undo = Rigid { rotation: math::transpose(&step.align), translation: [0.0; 3] };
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
    /// # Reference
    /// The frame Jacobian is the `J(x)` of the paper's surface constraint
    /// `A(x) = Lambda(n) J(x)` (Armesto et al. 2017, eq. 24-29);
    /// `docs/kinematics.md` derives it.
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
        let tip = match n {
            6 => pulp::Arch::new().dispatch(Revolute::<6> { chain: self, q, out }),
            7 => pulp::Arch::new().dispatch(Revolute::<7> { chain: self, q, out }),
            _ => None,
        };
        let tip = match tip {
            Some(tip) => tip,
            None => self.general_into(q, out),
        };
        out.pose = tip.to_rigid().into();
        Ok(())
    }

    /// Both Jacobians of a checked `q` by the general sweep (any joints, any number);
    /// leaves `out.pose` alone and returns the tip frame.
    pub(crate) fn general_into(&self, q: &[f64], out: &mut Jacobians) -> Frame {
        let joints = &mut out.joints;
        let tip = self.sweep(
            q,
            |_, qi| math::sin_cos(qi),
            |i, step, frame| joints.record(i, step, frame),
        );
        joints.assemble(&tip, &mut out.geometric, &mut out.frame);
        tip
    }

    /// [`Chain::jacobians_into`] for a chain of `N` revolute joints, or `None` if the
    /// chain is not one.
    #[inline(always)]
    fn jacobians_revolute<const N: usize, S: pulp::Simd>(
        &self,
        simd: S,
        q: &[f64],
        out: &mut Jacobians,
    ) -> Option<Frame> {
        let (tip, axes) = self.revolute_sweep::<N>(q)?;
        axes.position(simd, &tip.origin, &mut out.geometric[..3 * N]);
        axes.angular(&mut out.geometric[3 * N..6 * N]);
        out.frame[..3 * N].copy_from_slice(&out.geometric[..3 * N]);
        axes.axis_rate(simd, &tip.axes[0], &mut out.frame[3 * N..6 * N]);
        axes.axis_rate(simd, &tip.axes[1], &mut out.frame[6 * N..9 * N]);
        Some(tip)
    }

    /// The forward sweep of a chain of `N` revolute joints (`None` for any other chain),
    /// specialised so that the sines and cosines are computed in one loop, every array
    /// has its size at compile time and each joint's axis and origin go straight into
    /// the rows the Jacobians are written from.
    #[inline(always)]
    pub(crate) fn revolute_sweep<const N: usize>(
        &self,
        q: &[f64],
    ) -> Option<(Frame, JointAxes<N>)> {
        if !self.revolute {
            return None;
        }
        let steps: &[Step; N] = self.steps.as_slice().try_into().ok()?;
        let q: &[f64; N] = q.try_into().ok()?;
        let (s, c) = math::sin_cos_array(q);
        let mut frame = Frame::IDENTITY;
        let mut axes = JointAxes { z: [[0.0; PADDED]; 3], o: [[0.0; PADDED]; 3] };
        // Unrolled by hand (LLVM keeps the loop, whose body holds the branches of
        // `Frame::then`): with constant indices the frame and the joint axes stay in
        // registers instead of going through the stack on every joint.
        macro_rules! joints {
            ($($i:literal)*) => {$(
                if let (Some(step), Some(&si), Some(&ci)) = (steps.get($i), s.get($i), c.get($i)) {
                    frame.then(&step.fixed);
                    frame.rotate_z(si, ci);
                    for k in 0..3 {
                        if let (Some(z), Some(o)) = (axes.z[k].get_mut($i), axes.o[k].get_mut($i)) {
                            (*z, *o) = (frame.axes[2][k], frame.origin[k]);
                        }
                    }
                }
            )*};
        }
        const { assert!(N <= PADDED, "joints! below unrolls eight joints") };
        joints!(0 1 2 3 4 5 6 7);
        frame.then(&self.tip_fixed);
        Some((frame, axes))
    }

    /// The forward sweep: `visit(i, step, frame)` sees joint `i`'s frame after its motion;
    /// returns the tip frame. `sin_cos(i, q_i)` supplies the joint's sine and cosine.
    #[inline(always)]
    fn sweep(
        &self,
        q: &[f64],
        mut sin_cos: impl FnMut(usize, f64) -> (f64, f64),
        mut visit: impl FnMut(usize, &Step, &Frame),
    ) -> Frame {
        let mut frame = Frame::IDENTITY;
        for (i, (step, &qi)) in self.steps.iter().zip(q).enumerate() {
            advance(&mut frame, step, qi, sin_cos(i, qi));
            visit(i, step, &frame);
        }
        frame.then(&self.tip_fixed);
        frame
    }

    /// [`Chain::sweep`] for `N == q.len()` joints, with all sines and cosines computed
    /// up front in one loop the compiler vectorises.
    #[inline(always)]
    fn sweep_fixed<const N: usize>(
        &self,
        q: &[f64],
        visit: impl FnMut(usize, &Step, &Frame),
    ) -> Frame {
        let mut angles = [0.0; N];
        angles.copy_from_slice(&q[..N]);
        let (s, c) = math::sin_cos_array(&angles);
        self.sweep(q, |i, _| (s[i], c[i]), visit)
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

/// [`Chain::jacobians_revolute`] as a `pulp::WithSimd` (a struct, not a closure, so the
/// inlined sweep and row loops are compiled for the widest instruction set the CPU has:
/// on AVX2 the sines and cosines and the Jacobian rows go four joints at a time). No
/// fused multiply-adds are formed, so the result is the same on every instruction set.
struct Revolute<'a, const N: usize> {
    chain: &'a Chain,
    q: &'a [f64],
    out: &'a mut Jacobians,
}

impl<const N: usize> pulp::WithSimd for Revolute<'_, N> {
    type Output = Option<Frame>;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) -> Option<Frame> {
        self.chain.jacobians_revolute::<N, S>(simd, self.q, self.out)
    }
}

/// Lanes of the joint rows of [`JointAxes`]: chains of up to eight joints are padded to
/// eight, two AVX2 registers, so that every row is whole vectors with no scalar tail.
pub(crate) const PADDED: usize = 8;

/// The world axis `z_i` and origin `o_i` of each of `N` revolute joints, as rows over
/// the joints (structure of arrays), so that each Jacobian row is one loop. Rows are
/// [`PADDED`] long (zero beyond joint `N`): a row of seven took a vector of four and
/// three scalar lanes, the padded one two vectors, and the zero lanes are never written
/// out.
#[derive(Clone, Copy, Debug)]
pub(crate) struct JointAxes<const N: usize> {
    z: [[f64; PADDED]; 3],
    o: [[f64; PADDED]; 3],
}

/// `z x d` lane by lane, as three rows: `z` the joint axes, `d(k, c)` the register `c`
/// of coordinate `k` of the other vectors. Written with `pulp`'s vector operations:
/// LLVM left the same loops over plain arrays scalar (four instructions per entry).
/// Multiplies and subtractions, no fused multiply-add: the same bits on every
/// instruction set.
#[inline(always)]
fn cross_rows<S: pulp::Simd>(
    simd: S,
    z: &[[f64; PADDED]; 3],
    d: impl Fn(usize, usize) -> S::f64s,
) -> [[f64; PADDED]; 3] {
    let mut rows = [[0.0; PADDED]; 3];
    let (zx, _) = S::as_simd_f64s(&z[0]);
    let (zy, _) = S::as_simd_f64s(&z[1]);
    let (zz, _) = S::as_simd_f64s(&z[2]);
    let [r0, r1, r2] = &mut rows;
    let (r0, _) = S::as_mut_simd_f64s(r0);
    let (r1, _) = S::as_mut_simd_f64s(r1);
    let (r2, _) = S::as_mut_simd_f64s(r2);
    for (c, ((((x, y), z), (o0, o1)), o2)) in
        zx.iter().zip(zy).zip(zz).zip(r0.iter_mut().zip(r1.iter_mut())).zip(r2).enumerate()
    {
        let (dx, dy, dz) = (d(0, c), d(1, c), d(2, c));
        *o0 = simd.sub_f64s(simd.mul_f64s(*y, dz), simd.mul_f64s(*z, dy));
        *o1 = simd.sub_f64s(simd.mul_f64s(*z, dx), simd.mul_f64s(*x, dz));
        *o2 = simd.sub_f64s(simd.mul_f64s(*x, dy), simd.mul_f64s(*y, dx));
    }
    rows
}

/// Rows of [`PADDED`] lanes into `out`, `N` entries each (the padding dropped).
#[inline(always)]
fn put_rows<const N: usize>(out: &mut [f64], rows: &[[f64; PADDED]]) {
    for (o, row) in out.chunks_exact_mut(N).zip(rows) {
        o.copy_from_slice(&row[..N]);
    }
}

impl<const N: usize> JointAxes<N> {
    /// The 3 x N position Jacobian `z_i x (p - o_i)` into `out` (length `3 N`).
    #[inline(always)]
    pub(crate) fn position<S: pulp::Simd>(&self, simd: S, p: &[f64; 3], out: &mut [f64]) {
        let o = [
            S::as_simd_f64s(&self.o[0]).0,
            S::as_simd_f64s(&self.o[1]).0,
            S::as_simd_f64s(&self.o[2]).0,
        ];
        let p = [simd.splat_f64s(p[0]), simd.splat_f64s(p[1]), simd.splat_f64s(p[2])];
        let rows = cross_rows(simd, &self.z, |k, c| simd.sub_f64s(p[k], o[k][c]));
        put_rows::<N>(&mut out[..3 * N], &rows);
    }

    /// The 3 x N angular Jacobian (the axes `z_i`) into `out` (length `3 N`).
    #[inline(always)]
    pub(crate) fn angular(&self, out: &mut [f64]) {
        put_rows::<N>(&mut out[..3 * N], &self.z);
    }

    /// The 3 x N rate of a tip axis `a`, `z_i x a`, into `out` (length `3 N`).
    #[inline(always)]
    pub(crate) fn axis_rate<S: pulp::Simd>(&self, simd: S, a: &[f64; 3], out: &mut [f64]) {
        let a = [simd.splat_f64s(a[0]), simd.splat_f64s(a[1]), simd.splat_f64s(a[2])];
        let rows = cross_rows(simd, &self.z, |k, _| a[k]);
        put_rows::<N>(&mut out[..3 * N], &rows);
    }
}

/// What pass 2 of [`Chain::jacobians_into`] needs of every joint, as rows over joints
/// (structure of arrays), so each output row is one loop over contiguous data:
/// `w` the angular velocity direction (the axis of a rotation, else zero), `u` the
/// translation direction (the axis of a translation, else zero), `o` the joint origin.
#[derive(Clone, Debug)]
pub(crate) struct JointRows<R> {
    w: [R; 3],
    u: [R; 3],
    o: [R; 3],
}

impl JointRows<Vec<f64>> {
    pub(crate) fn with_joints(n: usize) -> Self {
        let row = || vec![0.0; n];
        JointRows { w: [row(), row(), row()], u: [row(), row(), row()], o: [row(), row(), row()] }
    }
}

impl<R: AsRef<[f64]> + AsMut<[f64]>> JointRows<R> {
    /// Stores joint `i` (frame after its motion).
    #[inline(always)]
    fn record(&mut self, i: usize, step: &Step, frame: &Frame) {
        let z = frame.axes[2];
        let (w, u) = match step.motion {
            Motion::Rotation => (z, [0.0; 3]),
            Motion::Translation => ([0.0; 3], z),
        };
        for k in 0..3 {
            if let (Some(wk), Some(uk), Some(ok)) = (
                self.w[k].as_mut().get_mut(i),
                self.u[k].as_mut().get_mut(i),
                self.o[k].as_mut().get_mut(i),
            ) {
                (*wk, *uk, *ok) = (w[k], u[k], frame.origin[k]);
            }
        }
    }

    /// Writes the 6 x n geometric and 9 x n frame Jacobians, row by row:
    /// `J_pos = w x (p - o) + u`, `J_rot = w`, `dx = w x x_axis`, `dy = w x y_axis`.
    #[inline(always)]
    fn assemble(&self, tip: &Frame, geometric: &mut [f64], frame: &mut [f64]) {
        let n = self.w[0].as_ref().len();
        if n == 0 {
            return;
        }
        let [p0, p1, p2] = tip.origin;
        let [x_axis, y_axis, _] = tip.axes;
        let (w, u, o) = (&self.w, &self.u, &self.o);
        let (wx, wy, wz) = (head(&w[0], n), head(&w[1], n), head(&w[2], n));
        let (ux, uy, uz) = (head(&u[0], n), head(&u[1], n), head(&u[2], n));
        let (ox, oy, oz) = (head(&o[0], n), head(&o[1], n), head(&o[2], n));
        let mut g = geometric.chunks_exact_mut(n);
        let mut f = frame.chunks_exact_mut(n);
        let (Some(g0), Some(g1), Some(g2), Some(g3), Some(g4), Some(g5)) =
            (g.next(), g.next(), g.next(), g.next(), g.next(), g.next())
        else {
            return;
        };
        // J_pos = w x (p - o) + u.
        fill(g0, |i| wy[i] * (p2 - oz[i]) - wz[i] * (p1 - oy[i]) + ux[i]);
        fill(g1, |i| wz[i] * (p0 - ox[i]) - wx[i] * (p2 - oz[i]) + uy[i]);
        fill(g2, |i| wx[i] * (p1 - oy[i]) - wy[i] * (p0 - ox[i]) + uz[i]);
        g3.copy_from_slice(wx);
        g4.copy_from_slice(wy);
        g5.copy_from_slice(wz);
        for source in [&*g0, &*g1, &*g2] {
            let Some(row) = f.next() else { return };
            row.copy_from_slice(source);
        }
        // d axis / dq = w x axis.
        for [a0, a1, a2] in [x_axis, y_axis] {
            let (Some(f0), Some(f1), Some(f2)) = (f.next(), f.next(), f.next()) else { return };
            fill(f0, |i| wy[i] * a2 - wz[i] * a1);
            fill(f1, |i| wz[i] * a0 - wx[i] * a2);
            fill(f2, |i| wx[i] * a1 - wy[i] * a0);
        }
    }
}

/// `row[i] = entry(i)` for every `i`.
#[inline(always)]
fn fill(row: &mut [f64], entry: impl Fn(usize) -> f64) {
    for (i, e) in row.iter_mut().enumerate() {
        *e = entry(i);
    }
}

/// The first `n` entries of a row of [`JointRows`] (all rows have `n`).
#[inline(always)]
fn head<R: AsRef<[f64]>>(row: &R, n: usize) -> &[f64] {
    &row.as_ref()[..n]
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// The general sweep's answer, which the specialised paths must reproduce.
    fn general(chain: &Chain, q: &[f64]) -> Jacobians {
        let mut out = Jacobians::new(chain.dof());
        let joints = &mut out.joints;
        let tip = chain.sweep(
            q,
            |_, qi| math::sin_cos(qi),
            |i, step, frame| joints.record(i, step, frame),
        );
        joints.assemble(&tip, &mut out.geometric, &mut out.frame);
        out.pose = tip.to_rigid().into();
        out
    }

    #[test]
    fn revolute_path_is_the_general_sweep() {
        let sub =
            Chain::from_urdf_str_between(crate::models::IIWA7_URDF, Some("iiwa7_link_1"), None)
                .unwrap();
        for chain in [Chain::iiwa7(), Chain::lwr4(), sub] {
            assert!(chain.revolute && matches!(chain.dof(), 6 | 7));
            for k in 0..50 {
                let q: Vec<f64> = (0..chain.dof())
                    .map(|i| 2.5 * (0.7 * f64::from(k) + 1.9 * i as f64).sin())
                    .collect();
                let want = general(&chain, &q);
                let got = chain.jacobians(&q).unwrap();
                assert_eq!(got.pose(), want.pose());
                // Equal but for the sign of zeros: the general path adds `+ 0.0`.
                for (a, b) in got.frame.iter().zip(&want.frame) {
                    assert!(a == b, "{a} vs {b}");
                }
                for (a, b) in got.geometric.iter().zip(&want.geometric) {
                    assert!(a == b, "{a} vs {b}");
                }
            }
        }
    }
}
