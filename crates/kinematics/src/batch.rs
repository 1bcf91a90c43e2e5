//! One Jacobian (frame, geometric or position) at one configuration or at many.

use crate::forward::{Jacobians, JointAxes, Pose};
use crate::math::Frame;
use crate::{Chain, Error};

/// Which Jacobian [`Chain::jacobian_into`] and [`Chain::jacobians_batch`] write, each
/// `rows() x n`, row-major.
#[non_exhaustive]
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum JacobianRows {
    /// The 9 x n frame Jacobian `d/dq [p; x_axis; y_axis]` of SPEC section 7 (paper
    /// eq. 26), as [`Jacobians::frame`].
    #[default]
    Frame,
    /// The 6 x n geometric Jacobian (tip linear velocity, then angular velocity), as
    /// [`Jacobians::geometric`].
    Geometric,
    /// The 3 x n position Jacobian `J_pos = d p / dq`, the first three rows of both.
    Position,
}

impl JacobianRows {
    /// The number of rows: 9, 6 or 3.
    pub const fn rows(self) -> usize {
        match self {
            JacobianRows::Frame => 9,
            JacobianRows::Geometric => 6,
            JacobianRows::Position => 3,
        }
    }

    /// The lowercase name (`frame`, `geometric`, `position`).
    pub const fn name(self) -> &'static str {
        match self {
            JacobianRows::Frame => "frame",
            JacobianRows::Geometric => "geometric",
            JacobianRows::Position => "position",
        }
    }
}

impl std::fmt::Display for JacobianRows {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Chain {
    /// The tip pose at `q`, and the Jacobian `rows` (`rows.rows() x n`, row-major, entry
    /// `(r, i)` at `out[r * n + i]`) written into `out`.
    ///
    /// The same numbers as [`Chain::jacobians_into`] (to the bit), without computing the
    /// rows not asked for. Allocates nothing for chains of 6 or 7 revolute joints; other
    /// chains use a scratch buffer per call (use [`Chain::jacobians_batch`] or
    /// [`Chain::jacobians_into`] with a reused [`Jacobians`] to avoid it).
    ///
    /// # Errors
    /// As [`Chain::forward`], and [`Error::BatchBufferSize`] if `out.len()` is not
    /// `rows.rows() * dof()`. Nothing is written on error.
    pub fn jacobian_into(
        &self,
        q: &[f64],
        rows: JacobianRows,
        out: &mut [f64],
    ) -> Result<Pose, Error> {
        self.check_configuration(q)?;
        let expected = rows.rows() * self.dof();
        if out.len() != expected {
            return Err(Error::BatchBufferSize { expected, found: out.len() });
        }
        let fast = match q.len() {
            6 => pulp::Arch::new().dispatch(One::<6> { chain: self, q, rows, out: &mut *out }),
            7 => pulp::Arch::new().dispatch(One::<7> { chain: self, q, rows, out: &mut *out }),
            _ => None,
        };
        let tip = match fast {
            Some(tip) => tip,
            None => self.general_rows(q, rows, out, &mut Jacobians::new(self.dof())),
        };
        Ok(tip.to_rigid().into())
    }

    /// The Jacobian `rows` at each of `N` configurations: `q` is `(N, n)` row-major (one
    /// configuration per row, `n = dof()`), `out` is `(N, rows.rows(), n)` row-major, so
    /// sample `k`'s Jacobian is `out[k * rows.rows() * n..][..rows.rows() * n]`.
    ///
    /// Sequential, as every evaluation in this crate; to use several cores, split `q` and
    /// `out` into matching chunks of whole samples and call this on each chunk from
    /// rayon (each sample depends only on its own row, so the result does not depend on
    /// the chunking). The instruction set is chosen once per call, not per sample.
    ///
    /// # Errors
    /// [`Error::BatchConfigurations`] if `q.len()` is not a multiple of `n`,
    /// [`Error::BatchBufferSize`] if `out.len() != N * rows.rows() * n`,
    /// [`Error::NonFiniteInBatch`] naming the first sample and joint with a NaN or
    /// infinite value. Every check runs before anything is written, so on error `out`
    /// is untouched.
    pub fn jacobians_batch(
        &self,
        q: &[f64],
        rows: JacobianRows,
        out: &mut [f64],
    ) -> Result<(), Error> {
        let n = self.dof();
        if n == 0 {
            // No joints: every Jacobian is empty, whatever N is.
            return match (q.len(), out.len()) {
                (0, 0) => Ok(()),
                (0, found) => Err(Error::BatchBufferSize { expected: 0, found }),
                (found, _) => Err(Error::BatchConfigurations { dof: 0, found }),
            };
        }
        if !q.len().is_multiple_of(n) {
            return Err(Error::BatchConfigurations { dof: n, found: q.len() });
        }
        let samples = q.len() / n;
        let block = rows.rows() * n;
        let expected = samples * block;
        if out.len() != expected {
            return Err(Error::BatchBufferSize { expected, found: out.len() });
        }
        if let Some(flat) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFiniteInBatch {
                sample: flat / n,
                index: flat % n,
                value: q[flat],
            });
        }
        match n {
            6 if self.revolute => {
                pulp::Arch::new().dispatch(Batch::<6> { chain: self, q, rows, out });
            }
            7 if self.revolute => {
                pulp::Arch::new().dispatch(Batch::<7> { chain: self, q, rows, out });
            }
            _ => {
                let mut scratch = Jacobians::new(n);
                for (qk, ok) in q.chunks_exact(n).zip(out.chunks_exact_mut(block)) {
                    self.general_rows(qk, rows, ok, &mut scratch);
                }
            }
        }
        Ok(())
    }

    /// One checked sample by the general sweep (any chain), through `scratch`.
    fn general_rows(
        &self,
        q: &[f64],
        rows: JacobianRows,
        out: &mut [f64],
        scratch: &mut Jacobians,
    ) -> Frame {
        let tip = self.general_into(q, scratch);
        let source = match rows {
            JacobianRows::Frame => &scratch.frame[..],
            JacobianRows::Geometric | JacobianRows::Position => &scratch.geometric[..],
        };
        out.copy_from_slice(&source[..out.len()]);
        tip
    }

    /// The rows of one sample on the revolute fast path; `None` if the chain is not `N`
    /// revolute joints.
    #[inline(always)]
    fn rows_revolute<const N: usize, S: pulp::Simd>(
        &self,
        simd: S,
        q: &[f64],
        rows: JacobianRows,
        out: &mut [f64],
    ) -> Option<Frame> {
        let (tip, axes): (Frame, JointAxes<N>) = self.revolute_sweep::<N>(q)?;
        axes.position(simd, &tip.origin, &mut out[..3 * N]);
        match rows {
            JacobianRows::Position => {}
            JacobianRows::Geometric => axes.angular(&mut out[3 * N..6 * N]),
            JacobianRows::Frame => {
                axes.axis_rate(simd, &tip.axes[0], &mut out[3 * N..6 * N]);
                axes.axis_rate(simd, &tip.axes[1], &mut out[6 * N..9 * N]);
            }
        }
        Some(tip)
    }
}

/// One sample of [`Chain::jacobian_into`] as a `pulp::WithSimd` (see `forward::Revolute`).
struct One<'a, const N: usize> {
    chain: &'a Chain,
    q: &'a [f64],
    rows: JacobianRows,
    out: &'a mut [f64],
}

impl<const N: usize> pulp::WithSimd for One<'_, N> {
    type Output = Option<Frame>;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) -> Option<Frame> {
        self.chain.rows_revolute::<N, S>(simd, self.q, self.rows, self.out)
    }
}

/// The loop of [`Chain::jacobians_batch`] over checked samples of a chain of `N` revolute
/// joints, dispatched once for the whole batch.
struct Batch<'a, const N: usize> {
    chain: &'a Chain,
    q: &'a [f64],
    rows: JacobianRows,
    out: &'a mut [f64],
}

impl<const N: usize> pulp::WithSimd for Batch<'_, N> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let block = self.rows.rows() * N;
        for (qk, ok) in self.q.chunks_exact(N).zip(self.out.chunks_exact_mut(block)) {
            // Each sample was checked and the chain is N revolute joints: always `Some`.
            let _ = self.chain.rows_revolute::<N, S>(simd, qk, self.rows, ok);
        }
    }
}
