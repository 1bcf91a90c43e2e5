//! Small dense helpers on top of faer, all sequential (`Par::Seq`) so that callers can
//! run many fits inside a rayon pool without nesting thread pools.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::cholesky::llt::solve::solve_in_place;
use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
use faer::{Mat, MatMut, MatRef, Par};

use crate::error::{Error, Result};

/// Eigendecomposition `A = U diag(w) U^T` of a symmetric matrix (lower triangle read),
/// eigenvalues ascending.
pub(crate) fn sym_eigen(a: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>)> {
    let n = a.nrows();
    let mut u = Mat::<f64>::zeros(n, n);
    let mut w = faer::diag::Diag::<f64>::zeros(n);
    let req =
        self_adjoint_evd_scratch::<f64>(n, ComputeEigenvectors::Yes, Par::Seq, Default::default());
    let mut buf = MemBuffer::new(req);
    self_adjoint_evd(
        a,
        w.as_mut(),
        Some(u.as_mut()),
        Par::Seq,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .map_err(|_| Error::Decomposition { what: "symmetric eigendecomposition" })?;
    let mut vals: Vec<f64> = (0..n).map(|i| w[i]).collect();
    // faer returns ascending eigenvalues; keep the contract explicit in case that changes.
    if vals.windows(2).any(|p| p[0] > p[1]) {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&i, &j| vals[i].total_cmp(&vals[j]));
        let u2 = Mat::from_fn(n, n, |r, c| u[(r, order[c])]);
        vals = order.iter().map(|&i| vals[i]).collect();
        u = u2;
    }
    Ok((vals, u))
}

/// Eigenvalues only, ascending.
pub(crate) fn sym_eigenvalues(a: MatRef<'_, f64>) -> Result<Vec<f64>> {
    let n = a.nrows();
    let mut w = faer::diag::Diag::<f64>::zeros(n);
    let req =
        self_adjoint_evd_scratch::<f64>(n, ComputeEigenvectors::No, Par::Seq, Default::default());
    let mut buf = MemBuffer::new(req);
    self_adjoint_evd(a, w.as_mut(), None, Par::Seq, MemStack::new(&mut buf), Default::default())
        .map_err(|_| Error::Decomposition { what: "symmetric eigendecomposition" })?;
    let mut vals: Vec<f64> = (0..n).map(|i| w[i]).collect();
    vals.sort_by(f64::total_cmp);
    Ok(vals)
}

/// Reusable Cholesky solver for `n x n` SPD systems; no allocation after construction.
pub(crate) struct Cholesky {
    factor: Mat<f64>,
    buf: MemBuffer,
}

impl std::fmt::Debug for Cholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cholesky").field("n", &self.factor.nrows()).finish()
    }
}

impl Cholesky {
    pub(crate) fn new(n: usize) -> Self {
        let req = cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default());
        Self { factor: Mat::zeros(n, n), buf: MemBuffer::new(req) }
    }

    /// Factors `h + shift I` (lower triangle of `h` read). Returns false when the matrix
    /// is not numerically positive definite.
    pub(crate) fn factor(&mut self, h: MatRef<'_, f64>, shift: f64) -> bool {
        let n = h.nrows();
        for j in 0..n {
            for i in j..n {
                self.factor[(i, j)] = h[(i, j)];
            }
            self.factor[(j, j)] += shift;
        }
        cholesky_in_place(
            self.factor.as_mut(),
            Default::default(),
            Par::Seq,
            MemStack::new(&mut self.buf),
            Default::default(),
        )
        .is_ok()
    }

    /// Solves with the last successful factorisation, in place.
    pub(crate) fn solve_in_place(&mut self, rhs: MatMut<'_, f64>) {
        solve_in_place(self.factor.as_ref(), rhs, Par::Seq, MemStack::new(&mut self.buf));
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn eigen_reconstructs_and_is_ascending() {
        let a = Mat::from_fn(4, 4, |i, j| {
            1.0 / (1.0 + i as f64 + j as f64) + if i == j { 0.5 } else { 0.0 }
        });
        let (w, u) = sym_eigen(a.as_ref()).unwrap();
        assert!(w.windows(2).all(|p| p[0] <= p[1]));
        let rec =
            &u * faer::Mat::from_fn(4, 4, |i, j| if i == j { w[i] } else { 0.0 }) * u.transpose();
        for i in 0..4 {
            for j in 0..4 {
                assert!((rec[(i, j)] - a[(i, j)]).abs() < 1e-14);
            }
        }
        let w2 = sym_eigenvalues(a.as_ref()).unwrap();
        for (x, y) in w.iter().zip(&w2) {
            assert!((x - y).abs() < 1e-14);
        }
    }

    #[test]
    fn cholesky_solves_and_detects_indefinite() {
        let a = Mat::from_fn(3, 3, |i, j| if i == j { 4.0 } else { 1.0 });
        let mut c = Cholesky::new(3);
        assert!(c.factor(a.as_ref(), 0.0));
        let mut x = Mat::from_fn(3, 1, |i, _| i as f64 + 1.0);
        c.solve_in_place(x.as_mut());
        let r = &a * &x;
        for i in 0..3 {
            assert!((r[(i, 0)] - (i as f64 + 1.0)).abs() < 1e-14);
        }
        assert!(!c.factor(a.as_ref(), -10.0));
    }
}
