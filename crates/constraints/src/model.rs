//! A learned constraint `Lambda` and what it gives for a new state: `A(x) = Lambda J(x)`
//! (eq. 9) and the null-space projector `N̂(x) = I - A(x)^+ A(x)` (eq. 2).

use faer::{Mat, MatMut, MatRef};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Relative rank tolerance of `A = Lambda J` when building `N̂`: a row of `A` whose part
/// orthogonal to the other rows is below this fraction of the largest row norm is
/// treated as dependent (the pseudo-inverse drops it), as `pinv` does for tiny singular
/// values.
pub const RANK_TOLERANCE: f64 = 1e-12;

/// Largest `max |Lambda Lambda^T - I|` a [`ConstraintModel`] accepts. Every learner here
/// returns rows orthonormal to round-off (about 1e-15); the slack admits a `Lambda`
/// written with fewer digits by another tool.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-6;

/// A constraint model `Lambda in R^{s x t}` with orthonormal rows and `1 <= s < t`
/// (eq. 9-10), checked when it is built or deserialised. It serialises as the list of the
/// rows of `Lambda`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<Vec<f64>>", into = "Vec<Vec<f64>>")]
pub struct ConstraintModel {
    lambda: Mat<f64>,
}

impl TryFrom<Vec<Vec<f64>>> for ConstraintModel {
    type Error = Error;
    fn try_from(rows: Vec<Vec<f64>>) -> Result<Self> {
        let t = rows.first().map_or(0, Vec::len);
        if let Some(bad) = rows.iter().position(|r| r.len() != t) {
            return Err(Error::DimensionMismatch {
                what: "columns of a row of lambda (t, ragged rows)",
                expected: t,
                found: rows[bad].len(),
            });
        }
        ConstraintModel::new(Mat::from_fn(rows.len(), t, |i, j| rows[i][j]))
    }
}

impl From<ConstraintModel> for Vec<Vec<f64>> {
    fn from(m: ConstraintModel) -> Self {
        let l = m.lambda;
        (0..l.nrows()).map(|i| (0..l.ncols()).map(|j| l[(i, j)]).collect()).collect()
    }
}

/// Scratch space of [`ConstraintModel::null_space_projector_into`] and
/// [`ConstraintModel::project_into`]. It grows on first use to the model's `s x q` and
/// never allocates again for the same sizes.
#[derive(Debug, Clone, Default)]
pub struct ProjectorWorkspace {
    /// Orthonormal basis of the row space of `A`, row-major `rank x q` (first `rank` rows).
    basis: Vec<f64>,
    norms: Vec<f64>,
    rank: usize,
}

impl ProjectorWorkspace {
    /// An empty workspace.
    pub fn new() -> Self {
        Self::default()
    }

    /// Rank of `A(x)` found by the last call.
    pub fn rank(&self) -> usize {
        self.rank
    }
}

impl ConstraintModel {
    /// Wraps `Lambda` (`s x t`, `1 <= s < t`, finite, rows orthonormal to
    /// [`ORTHONORMAL_TOLERANCE`]).
    ///
    /// # Errors
    /// [`Error::InvalidRows`], [`Error::NonFinite`] naming the row, [`Error::NotOrthonormal`].
    pub fn new(lambda: Mat<f64>) -> Result<Self> {
        let (s, t) = (lambda.nrows(), lambda.ncols());
        if s == 0 || s >= t {
            return Err(Error::InvalidRows { rows: s, t });
        }
        for i in 0..s {
            if (0..t).any(|j| !lambda[(i, j)].is_finite()) {
                return Err(Error::NonFinite { what: "lambda", sample: i });
            }
        }
        let mut deviation = 0.0f64;
        for a in 0..s {
            for b in 0..=a {
                let dot: f64 = (0..t).map(|j| lambda[(a, j)] * lambda[(b, j)]).sum();
                deviation = crate::linalg::worse(deviation, dot - if a == b { 1.0 } else { 0.0 });
            }
        }
        if deviation.is_nan() || deviation > ORTHONORMAL_TOLERANCE {
            return Err(Error::NotOrthonormal { deviation, tolerance: ORTHONORMAL_TOLERANCE });
        }
        Ok(Self { lambda })
    }

    /// `Lambda` (`s x t`).
    pub fn lambda(&self) -> MatRef<'_, f64> {
        self.lambda.as_ref()
    }

    /// Number of constraint rows `s`.
    pub fn rows(&self) -> usize {
        self.lambda.nrows()
    }

    /// Task-space dimension `t`.
    pub fn t(&self) -> usize {
        self.lambda.ncols()
    }

    fn check_jacobian(&self, jacobian: MatRef<'_, f64>) -> Result<()> {
        if jacobian.nrows() != self.t() {
            return Err(Error::DimensionMismatch {
                what: "rows of the jacobian (t)",
                expected: self.t(),
                found: jacobian.nrows(),
            });
        }
        Ok(())
    }

    /// `A(x) = Lambda J(x)` into `out` (`s x q`).
    pub fn constraint_matrix_into(
        &self,
        jacobian: MatRef<'_, f64>,
        mut out: MatMut<'_, f64>,
    ) -> Result<()> {
        self.check_jacobian(jacobian)?;
        let (s, q) = (self.rows(), jacobian.ncols());
        if out.nrows() != s || out.ncols() != q {
            return Err(Error::DimensionMismatch {
                what: "size of A (s x q), s * q",
                expected: s * q,
                found: out.nrows() * out.ncols(),
            });
        }
        faer::linalg::matmul::matmul(
            out.as_mut(),
            faer::Accum::Replace,
            self.lambda.as_ref(),
            jacobian,
            1.0,
            faer::Par::Seq,
        );
        Ok(())
    }

    /// Fills `ws` with an orthonormal basis of the row space of `A = Lambda J`: pivoted
    /// modified Gram-Schmidt with one re-orthogonalisation ("twice is enough"), rows whose
    /// remaining norm falls below [`RANK_TOLERANCE`] are dropped.
    fn row_space(&self, jacobian: MatRef<'_, f64>, ws: &mut ProjectorWorkspace) -> Result<()> {
        self.check_jacobian(jacobian)?;
        let (s, t, q) = (self.rows(), self.t(), jacobian.ncols());
        ws.basis.resize(s * q, 0.0);
        ws.norms.resize(s, 0.0);
        let lam = self.lambda.as_ref();
        for i in 0..s {
            for j in 0..q {
                let mut acc = 0.0;
                for k in 0..t {
                    acc += lam[(i, k)] * jacobian[(k, j)];
                }
                ws.basis[i * q + j] = acc;
            }
        }
        let mut max_norm = 0.0f64;
        for i in 0..s {
            let n = norm(&ws.basis[i * q..(i + 1) * q]);
            // `f64::max` would skip a NaN row: test each norm.
            if !n.is_finite() {
                return Err(Error::NonFinite { what: "jacobian", sample: 0 });
            }
            ws.norms[i] = n;
            max_norm = max_norm.max(n);
        }
        let tol = RANK_TOLERANCE * max_norm;
        let mut rank = 0;
        while rank < s {
            // pivot: the remaining row with the largest remaining norm
            let (p, &pn) = ws.norms[rank..s]
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map(|(i, n)| (i + rank, n))
                .unwrap_or((rank, &0.0));
            if pn <= tol || pn == 0.0 {
                break;
            }
            if p != rank {
                for j in 0..q {
                    ws.basis.swap(rank * q + j, p * q + j);
                }
                ws.norms.swap(rank, p);
            }
            let (done, rest) = ws.basis.split_at_mut(rank * q);
            let row = &mut rest[..q];
            // re-orthogonalise against the accepted basis
            for b in done.chunks_exact(q) {
                let d = dot(b, row);
                for (x, y) in row.iter_mut().zip(b) {
                    *x -= d * y;
                }
            }
            let n = norm(row);
            if n <= tol {
                break;
            }
            for x in row.iter_mut() {
                *x /= n;
            }
            // MGS update of the remaining rows
            let (head, tail) = rest.split_at_mut(q);
            for (k, other) in tail.chunks_exact_mut(q).take(s - rank - 1).enumerate() {
                let d = dot(head, other);
                for (x, y) in other.iter_mut().zip(head.iter()) {
                    *x -= d * y;
                }
                ws.norms[rank + 1 + k] = norm(other);
            }
            rank += 1;
        }
        ws.rank = rank;
        Ok(())
    }

    /// `N̂(x) = I - A^+ A` with `A = Lambda J(x)` into `out` (`q x q`), `J` being `t x q`.
    /// Allocation-free once `ws` has grown to this model's sizes.
    pub fn null_space_projector_into(
        &self,
        jacobian: MatRef<'_, f64>,
        mut out: MatMut<'_, f64>,
        ws: &mut ProjectorWorkspace,
    ) -> Result<()> {
        let q = jacobian.ncols();
        if out.nrows() != q || out.ncols() != q {
            return Err(Error::DimensionMismatch {
                what: "size of the projector (q x q), q * q",
                expected: q * q,
                found: out.nrows() * out.ncols(),
            });
        }
        self.row_space(jacobian, ws)?;
        let basis = &ws.basis[..ws.rank * q];
        for i in 0..q {
            for j in 0..q {
                let mut acc = if i == j { 1.0 } else { 0.0 };
                for b in basis.chunks_exact(q) {
                    acc -= b[i] * b[j];
                }
                out[(i, j)] = acc;
            }
        }
        Ok(())
    }

    /// Convenience allocating version of [`Self::null_space_projector_into`].
    pub fn null_space_projector(&self, jacobian: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let q = jacobian.ncols();
        let mut out = Mat::zeros(q, q);
        self.null_space_projector_into(jacobian, out.as_mut(), &mut ProjectorWorkspace::new())?;
        Ok(out)
    }

    /// `N̂(x) v` into `out` without forming `N̂` (`v`, `out` of length `q`).
    pub fn project_into(
        &self,
        jacobian: MatRef<'_, f64>,
        v: &[f64],
        out: &mut [f64],
        ws: &mut ProjectorWorkspace,
    ) -> Result<()> {
        let q = jacobian.ncols();
        if v.len() != q {
            return Err(Error::DimensionMismatch {
                what: "length of v (q)",
                expected: q,
                found: v.len(),
            });
        }
        if out.len() != q {
            return Err(Error::DimensionMismatch {
                what: "length of out (q)",
                expected: q,
                found: out.len(),
            });
        }
        self.row_space(jacobian, ws)?;
        out.copy_from_slice(v);
        for b in ws.basis[..ws.rank * q].chunks_exact(q) {
            let d = dot(b, v);
            for (o, x) in out.iter_mut().zip(b) {
                *o -= d * x;
            }
        }
        Ok(())
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn jac() -> Mat<f64> {
        Mat::from_fn(4, 5, |i, j| {
            ((i * 5 + j) as f64 * 0.37).sin() + if i == j { 1.0 } else { 0.0 }
        })
    }

    /// Gram-Schmidt on the rows.
    fn orthonormal_rows(mut m: Mat<f64>) -> Mat<f64> {
        for i in 0..m.nrows() {
            for k in 0..i {
                let d: f64 = (0..m.ncols()).map(|j| m[(i, j)] * m[(k, j)]).sum();
                for j in 0..m.ncols() {
                    m[(i, j)] -= d * m[(k, j)];
                }
            }
            let n = (0..m.ncols()).map(|j| m[(i, j)] * m[(i, j)]).sum::<f64>().sqrt();
            for j in 0..m.ncols() {
                m[(i, j)] /= n;
            }
        }
        m
    }

    #[test]
    fn projector_is_symmetric_idempotent_and_annihilated_by_a() {
        let lam = orthonormal_rows(Mat::from_fn(2, 4, |i, j| ((i * 4 + j) as f64 * 1.3).cos()));
        let model = ConstraintModel::new(lam).unwrap();
        let j = jac();
        let n = model.null_space_projector(j.as_ref()).unwrap();
        let mut a = Mat::zeros(2, 5);
        model.constraint_matrix_into(j.as_ref(), a.as_mut()).unwrap();
        assert!((&a * &n).norm_max() < 1e-14);
        assert!((&n * &n - &n).norm_max() < 1e-14);
        assert!((&n - n.transpose()).norm_max() < 1e-15);
        // trace = q - rank
        let tr: f64 = (0..5).map(|i| n[(i, i)]).sum();
        assert!((tr - 3.0).abs() < 1e-13);
        let v = [0.3, -1.0, 2.0, 0.5, 0.1];
        let mut out = [0.0; 5];
        model.project_into(j.as_ref(), &v, &mut out, &mut ProjectorWorkspace::new()).unwrap();
        for i in 0..5 {
            let want: f64 = (0..5).map(|k| n[(i, k)] * v[k]).sum();
            assert!((out[i] - want).abs() < 1e-14);
        }
    }

    #[test]
    fn rank_deficient_a_drops_dependent_rows() {
        // Lambda picks the first two task rows, and J repeats its first row: rank 1
        let lam = Mat::from_fn(2, 4, |i, j| if i == j { 1.0 } else { 0.0 });
        let model = ConstraintModel::new(lam).unwrap();
        let mut j = jac();
        for c in 0..5 {
            j[(1, c)] = j[(0, c)];
        }
        let mut ws = ProjectorWorkspace::new();
        let mut n = Mat::zeros(5, 5);
        model.null_space_projector_into(j.as_ref(), n.as_mut(), &mut ws).unwrap();
        assert_eq!(ws.rank(), 1);
        assert!((&n * &n - &n).norm_max() < 1e-14);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(matches!(ConstraintModel::new(Mat::zeros(0, 3)), Err(Error::InvalidRows { .. })));
        assert!(matches!(
            ConstraintModel::new(Mat::zeros(4, 3)),
            Err(Error::InvalidRows { rows: 4, t: 3 })
        ));
        let mut l = Mat::zeros(1, 3);
        l[(0, 1)] = f64::NAN;
        assert!(matches!(ConstraintModel::new(l), Err(Error::NonFinite { what: "lambda", .. })));
        assert!(matches!(
            ConstraintModel::new(Mat::identity(3, 3)),
            Err(Error::InvalidRows { rows: 3, t: 3 })
        ));
        let e = ConstraintModel::new(Mat::from_fn(1, 3, |_, j| j as f64)).unwrap_err();
        assert!(matches!(e, Error::NotOrthonormal { deviation, .. } if deviation == 4.0), "{e}");
        let model = ConstraintModel::new(Mat::from_fn(1, 3, |_, j| (j == 2) as u8 as f64)).unwrap();
        assert!(matches!(
            model.null_space_projector(jac().as_ref()),
            Err(Error::DimensionMismatch { .. })
        ));
    }
}
