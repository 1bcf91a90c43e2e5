//! Small dense helpers on top of faer, all sequential (`Par::Seq`) so that callers can
//! run many fits inside a rayon pool without nesting thread pools.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
use faer::{Mat, MatRef, Par};

use crate::error::{Error, Result};

/// Eigendecomposition `A = U diag(w) U^T` of a symmetric matrix (lower triangle read),
/// eigenvalues ascending.
pub(crate) fn sym_eigen(a: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>)> {
    let n = a.nrows();
    if n <= JACOBI_MAX {
        let (w, u) = jacobi_eigen(a);
        if w.iter().all(|x| x.is_finite()) {
            return Ok((w, u));
        }
    }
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

/// Largest dimension solved by [`jacobi_eigen`] instead of faer's EVD.
pub(crate) const JACOBI_MAX: usize = 16;

/// Cyclic Jacobi eigendecomposition of a small symmetric matrix (lower triangle read),
/// eigenvalues ascending, eigenvectors as columns of `u`.
///
/// Used for `n <= JACOBI_MAX` in place of faer's self-adjoint EVD, whose set-up costs
/// ~10 µs at n = 9 on this project's machine (a fit needs two or three of them, against a
/// 10 µs budget for the closed form). Jacobi also computes the small eigenvalues of a
/// positive semi-definite matrix to high relative accuracy (Demmel and Veselić 1992),
/// which is what the null space of `M` needs. Checked against faer in the tests.
pub(crate) fn jacobi_eigen(a: MatRef<'_, f64>) -> (Vec<f64>, Mat<f64>) {
    jacobi(a, true)
}

/// [`jacobi_eigen`] with the eigenvectors, or without them (`vectors` false: a `0 x 0`
/// matrix). The eigenvalues are the same bits either way: the vectors never feed back.
fn jacobi(a: MatRef<'_, f64>, vectors: bool) -> (Vec<f64>, Mat<f64>) {
    let n = a.nrows();
    let mut m = [[0.0f64; JACOBI_MAX]; JACOBI_MAX];
    let mut v = [[0.0f64; JACOBI_MAX]; JACOBI_MAX];
    for i in 0..n {
        for j in 0..=i {
            m[i][j] = a[(i, j)];
            m[j][i] = a[(i, j)];
        }
        v[i][i] = 1.0;
    }
    let mut norm2 = 0.0;
    for i in 0..n {
        for j in 0..n {
            norm2 += m[i][j] * m[i][j];
        }
    }
    // rotations below this leave the matrix unchanged to working precision
    let tiny = 1e-2 * f64::EPSILON * norm2.sqrt();
    for _sweep in 0..20 {
        let mut off = 0.0f64;
        for i in 0..n {
            for j in 0..i {
                off = off.max(m[i][j].abs());
            }
        }
        if off <= tiny {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = m[p][q];
                if apq.abs() <= tiny {
                    continue;
                }
                let (app, aqq) = (m[p][p], m[q][q]);
                let theta = (aqq - app) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // Rutishauser's update: the diagonal from t, (p, q) annihilated exactly (the
                // two-sided rotation leaves rounding residue of order eps max(|a_pp|, |a_qq|)
                // there, which can sit above `tiny` for ever and run every sweep to the
                // limit), and rows and columns p, q rotated once, mirrored by symmetry.
                m[p][p] = app - t * apq;
                m[q][q] = aqq + t * apq;
                m[p][q] = 0.0;
                m[q][p] = 0.0;
                for k in (0..n).filter(|&k| k != p && k != q) {
                    let (mkp, mkq) = (m[k][p], m[k][q]);
                    let (np, nq) = (c * mkp - s * mkq, s * mkp + c * mkq);
                    m[k][p] = np;
                    m[p][k] = np;
                    m[k][q] = nq;
                    m[q][k] = nq;
                }
                if vectors {
                    for row in v.iter_mut().take(n) {
                        let (vkp, vkq) = (row[p], row[q]);
                        row[p] = c * vkp - s * vkq;
                        row[q] = s * vkp + c * vkq;
                    }
                }
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| m[i][i].total_cmp(&m[j][j]));
    let vals = order.iter().map(|&i| m[i][i]).collect();
    let k = if vectors { n } else { 0 };
    let u = Mat::from_fn(k, k, |r, c| v[r][order[c]]);
    (vals, u)
}

/// Eigenvalues only, ascending.
pub(crate) fn sym_eigenvalues(a: MatRef<'_, f64>) -> Result<Vec<f64>> {
    let n = a.nrows();
    if n <= JACOBI_MAX {
        let (w, _) = jacobi(a, false);
        if w.iter().all(|x| x.is_finite()) {
            return Ok(w);
        }
    }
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

/// Calls `$f(n)` with `n` a literal for the sizes of s = 2, 3 rows in a 7- or 9-dimensional
/// solved space (the Table I fit: 21): the inlined loops then have compile-time lengths,
/// which made the factorisation 20% faster; other sizes run the same code with `n` at
/// run time.
macro_rules! with_size {
    ($n:expr, |$v:ident| $f:expr) => {
        with_size!(@ $n, $v, $f, 14, 18, 21, 27)
    };
    (@ $n:expr, $v:ident, $f:expr, $($size:literal),*) => {
        match $n {
            $($size => {
                let $v = $size;
                $f
            })*
            $v => $f,
        }
    };
}

/// Reusable Cholesky solver for the small (`st <= ~60`) SPD Newton systems of AL-Newton;
/// no allocation after construction.
///
/// Hand-written rather than faer's blocked `cholesky_in_place`: at n = 21 faer's
/// per-call set-up dominated the AL-Newton iteration (several microseconds per
/// factorisation), while the plain `n^3/6` loop takes well under one. The unit test checks
/// it against faer's `Llt`.
///
/// The factor is stored by columns and computed right-looking (outer products): every
/// update is an `axpy` on a contiguous column, independent across elements, which the
/// compiler vectorises.
#[derive(Debug)]
pub(crate) struct Cholesky {
    n: usize,
    /// Column-major lower factor: `L[i, j]` at `j * n + i`.
    l: Vec<f64>,
}

impl Cholesky {
    pub(crate) fn new(n: usize) -> Self {
        Self { n, l: vec![0.0; n * n] }
    }

    /// Factors `h + shift I` (`h` row-major `n x n`, lower triangle read). Returns false
    /// when the matrix is not numerically positive definite.
    #[inline(always)]
    pub(crate) fn factor(&mut self, h: &[f64], shift: f64) -> bool {
        with_size!(self.n, |n| factor_n(n, &mut self.l, h, shift))
    }

    /// Solves with the last successful factorisation, in place (`x` holds `n` values).
    #[inline(always)]
    pub(crate) fn solve_in_place(&self, x: &mut [f64]) {
        with_size!(self.n, |n| solve_n(n, &self.l, x))
    }
}

/// [`Cholesky::solve_in_place`] with the factor `l` of size `n`.
#[inline(always)]
fn solve_n(n: usize, l: &[f64], x: &mut [f64]) {
    // forward: L y = b, column by column (axpy updates on contiguous columns)
    for k in 0..n {
        let col = &l[k * n..(k + 1) * n];
        let yk = x[k] / col[k];
        x[k] = yk;
        for (xi, lik) in x[k + 1..].iter_mut().zip(&col[k + 1..]) {
            *xi -= yk * lik;
        }
    }
    // backward: L^T x = y, each row of L^T is a contiguous column of L
    for i in (0..n).rev() {
        let col = &l[i * n..(i + 1) * n];
        x[i] = (x[i] - dot(&col[i + 1..], &x[i + 1..])) / col[i];
    }
}

/// [`Cholesky::factor`] (column-major lower factor in `l`).
#[inline(always)]
fn factor_n(n: usize, l: &mut [f64], h: &[f64], shift: f64) -> bool {
    for j in 0..n {
        for i in j..n {
            l[j * n + i] = h[i * n + j];
        }
        l[j * n + j] += shift;
    }
    for k in 0..n {
        let (done, rest) = l.split_at_mut((k + 1) * n);
        let col_k = &mut done[k * n..];
        let d = col_k[k];
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let lkk = d.sqrt();
        col_k[k] = lkk;
        let inv = 1.0 / lkk;
        col_k[k + 1..].iter_mut().for_each(|x| *x *= inv);
        // trailing update: column j (> k) loses L[j, k] * L[j.., k]
        for (c, col_j) in rest.chunks_exact_mut(n).enumerate() {
            let j = k + 1 + c;
            let ljk = col_k[j];
            for (x, lik) in col_j[j..].iter_mut().zip(&col_k[j..]) {
                *x -= ljk * lik;
            }
        }
    }
    true
}

/// The larger of `|a|` and `worst`, NaN once either is NaN (`f64::max` skips NaN, so a
/// residual folded with it can hide one).
#[inline(always)]
pub(crate) fn worse(worst: f64, a: f64) -> f64 {
    if a.is_nan() || a.abs() > worst {
        a.abs()
    } else {
        worst
    }
}

/// `max |a_i|`, NaN if any entry is NaN (`f64::max` would skip it and let a NaN gradient
/// pass the convergence tests).
#[inline(always)]
pub(crate) fn max_abs(a: &[f64]) -> f64 {
    a.iter().fold(0.0f64, |m, &x| worse(m, x))
}

/// The entries of `m` row by row.
pub(crate) fn row_major(m: MatRef<'_, f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(m.nrows() * m.ncols());
    for i in 0..m.nrows() {
        out.extend((0..m.ncols()).map(|j| m[(i, j)]));
    }
    out
}

/// `sum a_k b_k` over the shorter length, in eight partial sums added in a fixed order (the
/// same bits on every instruction set). The compiler may not reorder a single running sum,
/// so that form neither vectorises nor overlaps its additions; at the AL-Newton's lengths
/// (7 to 27) the two measured the same, the partial sums pay off on longer vectors. The
/// result differs from the sequential sum only by rounding.
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    let mut acc = [0.0f64; 8];
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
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
    fn jacobi_agrees_with_faer() {
        for n in [1usize, 2, 5, 9, 16] {
            let b = Mat::from_fn(n, n + 2, |i, j| ((i * 7 + j * 3) as f64 * 0.61).sin());
            let a = &b * b.transpose();
            let (w, u) = jacobi_eigen(a.as_ref());
            let f = a.as_ref().self_adjoint_eigen(faer::Side::Lower).unwrap();
            let scale = a.norm_max().max(1.0);
            for i in 0..n {
                assert!((w[i] - f.S()[i]).abs() < 1e-13 * scale, "n {n} eig {i}");
            }
            let d = Mat::from_fn(n, n, |i, j| if i == j { w[i] } else { 0.0 });
            assert!((&u * d * u.transpose() - &a).norm_max() < 1e-13 * scale);
            assert!((u.transpose() * &u - Mat::<f64>::identity(n, n)).norm_max() < 1e-14);
        }
        // rank-deficient PSD: the zero eigenvalues come out at round-off
        let b = Mat::from_fn(9, 4, |i, j| ((i * 4 + j) as f64 * 0.9).cos());
        let (w, _) = jacobi_eigen((&b * b.transpose()).as_ref());
        assert!(w[..5].iter().all(|x| x.abs() < 1e-14));
    }

    /// Every size, those with compile-time lengths and the others, factors and solves as
    /// faer's `Llt` does, and refuses an indefinite matrix.
    #[test]
    fn cholesky_agrees_with_faer_at_every_size() {
        use faer::linalg::solvers::SolveCore;
        for n in [1usize, 5, 14, 18, 20, 21, 27, 30] {
            let b = Mat::from_fn(n, n, |i, j| ((i * n + j) as f64 * 0.37).sin());
            let spd = &b * b.transpose() + Mat::<f64>::identity(n, n);
            let h: Vec<f64> = (0..n * n).map(|k| spd[(k / n, k % n)]).collect();
            let mut c = Cholesky::new(n);
            assert!(c.factor(&h, 0.0), "n = {n}");
            let mut x: Vec<f64> = (0..n).map(|i| i as f64 - 2.0).collect();
            c.solve_in_place(&mut x);
            let mut y = Mat::from_fn(n, 1, |i, _| i as f64 - 2.0);
            spd.as_ref()
                .llt(faer::Side::Lower)
                .unwrap()
                .solve_in_place_with_conj(faer::Conj::No, y.as_mut());
            for i in 0..n {
                assert!((x[i] - y[(i, 0)]).abs() < 1e-10, "n = {n}, x[{i}]");
            }
            let mut indefinite = h.clone();
            indefinite[(n / 2) * n + n / 2] = -1e3;
            assert!(!c.factor(&indefinite, 0.0), "n = {n}");
        }
    }

    #[test]
    fn cholesky_solves_and_detects_indefinite() {
        let a = Mat::from_fn(3, 3, |i, j| if i == j { 4.0 } else { 1.0 });
        let a_rm: Vec<f64> = (0..9).map(|k| a[(k / 3, k % 3)]).collect();
        let mut c = Cholesky::new(3);
        assert!(c.factor(&a_rm, 0.0));
        let mut x = Mat::from_fn(3, 1, |i, _| i as f64 + 1.0);
        c.solve_in_place(x.col_as_slice_mut(0));
        let r = &a * &x;
        for i in 0..3 {
            assert!((r[(i, 0)] - (i as f64 + 1.0)).abs() < 1e-14);
        }
        assert!(!c.factor(&a_rm, -10.0));
        // agrees with faer's Llt on a larger SPD matrix
        let b = Mat::from_fn(21, 21, |i, j| ((i * 21 + j) as f64 * 0.37).sin());
        let spd = &b * b.transpose() + Mat::<f64>::identity(21, 21);
        let mut c = Cholesky::new(21);
        let spd_rm: Vec<f64> = (0..441).map(|k| spd[(k / 21, k % 21)]).collect();
        assert!(c.factor(&spd_rm, 0.0));
        let mut x = Mat::from_fn(21, 1, |i, _| i as f64);
        c.solve_in_place(x.col_as_slice_mut(0));
        let mut y = Mat::from_fn(21, 1, |i, _| i as f64);
        use faer::linalg::solvers::SolveCore;
        spd.as_ref()
            .llt(faer::Side::Lower)
            .unwrap()
            .solve_in_place_with_conj(faer::Conj::No, y.as_mut());
        assert!((&x - &y).norm_max() < 1e-12);
    }
}
