//! The data of a constraint-learning problem, reduced to the statistics the learners need.

use faer::{Mat, MatRef};

use crate::error::{Error, Result};

/// A constraint-learning problem: the scatter matrix `M = sum_n v_n v_n^T` of the
/// constraint-space observations `v_n = J(x_n) u_n` (eq. 12: `D = I_s (x) M`), built in one
/// streaming pass over the samples, plus `G = sum_n J_n J_n^T`, whose range is the part of
/// the t-dimensional task space that the Jacobians reach (used to resolve the
/// identifiability ambiguity, see [`crate::Identifiability`]).
///
/// Partial problems built on different threads from disjoint samples [`merge`](Self::merge)
/// into the problem of all samples. The spherical LM baseline needs the individual `v_n`:
/// build with [`Problem::with_samples`] to keep them.
#[derive(Debug, Clone)]
pub struct Problem {
    t: usize,
    q: Option<usize>,
    /// Lower triangle of M, row-major t x t.
    m: Vec<f64>,
    /// Kahan compensation of `m`: naive summation of 15,000 outer products loses
    /// `~ eps sqrt(N)` relative accuracy in M, which the null-space eigenvectors amplify by
    /// `e_max / e_min+`; compensated sums keep M accurate to a few ulps.
    m_comp: Vec<f64>,
    /// Lower triangle of G, row-major t x t.
    g: Vec<f64>,
    len: usize,
    u_sum: Vec<f64>,
    u_sq: Vec<f64>,
    v: Option<Vec<f64>>,
    v_buf: Vec<f64>,
    chunk_buf: Vec<f64>,
    w_buf: Vec<f64>,
}

/// Samples per block of the accumulation.
const CHUNK: usize = 128;

impl Problem {
    /// An empty problem for a task space of dimension `t` (rows of `J`); keeps only `M`
    /// and `G` (`O(t^2)` memory whatever the number of samples).
    pub fn new(t: usize) -> Result<Self> {
        Self::build(t, false)
    }

    /// Like [`Problem::new`], but also keeps every `v_n` (needed by
    /// [`crate::Method::SphericalLm`]).
    pub fn with_samples(t: usize) -> Result<Self> {
        Self::build(t, true)
    }

    fn build(t: usize, keep: bool) -> Result<Self> {
        if t < 2 {
            return Err(Error::DimensionMismatch {
                what: "task dimension t (rows of J), at least",
                expected: 2,
                found: t,
            });
        }
        Ok(Self {
            t,
            q: None,
            m: vec![0.0; t * t],
            m_comp: vec![0.0; t * t],
            g: vec![0.0; t * t],
            len: 0,
            u_sum: Vec::new(),
            u_sq: Vec::new(),
            v: keep.then(Vec::new),
            v_buf: vec![0.0; t * CHUNK],
            chunk_buf: vec![0.0; t * t],
            w_buf: Vec::new(),
        })
    }

    /// Builds the problem of `n = u.len() / q` samples in one pass: `jacobians` holds the
    /// `n` row-major `t x q` Jacobians back to back (the `(N, t, q)` array of a data file),
    /// `u` the `n` actions of length `q` back to back.
    pub fn from_row_major(
        t: usize,
        q: usize,
        jacobians: &[f64],
        u: &[f64],
        keep_samples: bool,
    ) -> Result<Self> {
        let mut p = Self::build(t, keep_samples)?;
        p.extend_row_major(q, jacobians, u)?;
        Ok(p)
    }

    fn set_q(&mut self, q: usize) -> Result<()> {
        match self.q {
            Some(q0) if q0 != q => {
                Err(Error::DimensionMismatch { what: "action dimension q", expected: q0, found: q })
            }
            Some(_) => Ok(()),
            None => {
                if q == 0 {
                    return Err(Error::DimensionMismatch {
                        what: "action dimension q, at least",
                        expected: 1,
                        found: 0,
                    });
                }
                self.q = Some(q);
                self.w_buf = vec![0.0; self.t * q * CHUNK];
                self.u_sum = vec![0.0; q];
                self.u_sq = vec![0.0; q];
                Ok(())
            }
        }
    }

    /// Adds the samples of [`Problem::from_row_major`]'s layout. On error nothing is added.
    pub fn extend_row_major(&mut self, q: usize, jacobians: &[f64], u: &[f64]) -> Result<()> {
        self.set_q(q)?;
        let t = self.t;
        if u.len() % q != 0 {
            return Err(Error::DimensionMismatch {
                what: "length of u (a multiple of q)",
                expected: q * (u.len() / q + 1),
                found: u.len(),
            });
        }
        let n = u.len() / q;
        if jacobians.len() != n * t * q {
            return Err(Error::DimensionMismatch {
                what: "length of jacobians (n * t * q)",
                expected: n * t * q,
                found: jacobians.len(),
            });
        }
        // Validate first so that a bad sample leaves the problem untouched: a non-finite
        // entry of J or u makes v (or the Gram row) non-finite, but checking the raw inputs
        // is as cheap and names the culprit.
        if let Some(i) = u.chunks_exact(q).position(|r| r.iter().any(|x| !x.is_finite())) {
            return Err(Error::NonFinite { what: "u", sample: i });
        }
        if let Some(i) =
            jacobians.chunks_exact(t * q).position(|r| r.iter().any(|x| !x.is_finite()))
        {
            return Err(Error::NonFinite { what: "jacobian", sample: i });
        }
        if let Some(v) = self.v.as_mut() {
            v.reserve(n * t);
        }
        let block = t * q * CHUNK;
        for (jc, uc) in jacobians.chunks(block).zip(u.chunks(q * CHUNK)) {
            self.accumulate_chunk(jc, uc, q);
        }
        Ok(())
    }

    /// Adds one sample `(J_n, u_n)`, `J_n` being `t x q`.
    pub fn push(&mut self, jacobian: MatRef<'_, f64>, u: &[f64]) -> Result<()> {
        let t = self.t;
        if jacobian.nrows() != t {
            return Err(Error::DimensionMismatch {
                what: "rows of the jacobian (t)",
                expected: t,
                found: jacobian.nrows(),
            });
        }
        if jacobian.ncols() != u.len() {
            return Err(Error::DimensionMismatch {
                what: "columns of the jacobian (length of u)",
                expected: u.len(),
                found: jacobian.ncols(),
            });
        }
        let q = u.len();
        self.set_q(q)?;
        if u.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite { what: "u", sample: self.len });
        }
        let mut row_major = [0.0; 256];
        if t * q <= row_major.len() {
            for i in 0..t {
                for j in 0..q {
                    row_major[i * q + j] = jacobian[(i, j)];
                }
            }
            let jn = &row_major[..t * q];
            if jn.iter().any(|x| !x.is_finite()) {
                return Err(Error::NonFinite { what: "jacobian", sample: self.len });
            }
            self.accumulate_chunk(jn, u, q);
        } else {
            let jn: Vec<f64> = (0..t * q).map(|k| jacobian[(k / q, k % q)]).collect();
            if jn.iter().any(|x| !x.is_finite()) {
                return Err(Error::NonFinite { what: "jacobian", sample: self.len });
            }
            self.accumulate_chunk(&jn, u, q);
        }
        Ok(())
    }

    /// The hot loop over up to [`CHUNK`] samples: `v_n = J_n u_n` into a buffer, the
    /// Jacobians side by side into `W = [J_1 ... J_n]`, then the chunk's `V^T V` and
    /// `W W^T` by faer's matrix products, and
    /// a Kahan-compensated add of the chunk's `M` into the total: blocked summation keeps `M`
    /// accurate to a few ulps (naive sums over 15,000 samples lose `~ eps sqrt(N)`, which
    /// the null-space eigenvectors amplify by `e_max / e_min+`).
    fn accumulate_chunk(&mut self, jc: &[f64], uc: &[f64], q: usize) {
        use faer::linalg::matmul::matmul;
        use faer::{Accum, MatMut, Par};
        let t = self.t;
        let n = uc.len() / q;
        for (k, (jn, un)) in jc.chunks_exact(t * q).zip(uc.chunks_exact(q)).enumerate() {
            for a in 0..t {
                let row = &jn[a * q..a * q + q];
                self.v_buf[k * t + a] = row.iter().zip(un).map(|(x, y)| x * y).sum();
            }
            for ((s, sq), x) in self.u_sum.iter_mut().zip(self.u_sq.iter_mut()).zip(un) {
                *s += x;
                *sq += x * x;
            }
        }
        let v = MatRef::from_row_major_slice(&self.v_buf[..n * t], n, t);
        let mut chunk = MatMut::from_row_major_slice_mut(&mut self.chunk_buf, t, t);
        matmul(chunk.as_mut(), Accum::Replace, v.transpose(), v, 1.0, Par::Seq);
        for a in 0..t {
            for b in 0..=a {
                // Kahan: y = term - c; s' = s + y; c = (s' - s) - y
                let idx = a * t + b;
                let y = chunk[(a, b)] - self.m_comp[idx];
                let sum = self.m[idx] + y;
                self.m_comp[idx] = (sum - self.m[idx]) - y;
                self.m[idx] = sum;
            }
        }
        // W = [J_1 ... J_n] (t x nq): G += W W^T
        let w_cols = n * q;
        for (k, jn) in jc.chunks_exact(t * q).enumerate() {
            for a in 0..t {
                self.w_buf[a * w_cols + k * q..a * w_cols + k * q + q]
                    .copy_from_slice(&jn[a * q..a * q + q]);
            }
        }
        let w = MatRef::from_row_major_slice(&self.w_buf[..t * w_cols], t, w_cols);
        let mut g = MatMut::from_row_major_slice_mut(&mut self.g, t, t);
        matmul(g.as_mut(), Accum::Add, w, w.transpose(), 1.0, Par::Seq);
        if let Some(store) = self.v.as_mut() {
            store.extend_from_slice(&self.v_buf[..n * t]);
        }
        self.len += n;
    }

    /// Adds the samples of `other` (built from other samples, e.g. on another thread).
    pub fn merge(&mut self, other: &Problem) -> Result<()> {
        if other.t != self.t {
            return Err(Error::IncompatibleMerge { reason: "different task dimensions t" });
        }
        if self.v.is_some() != other.v.is_some() {
            return Err(Error::IncompatibleMerge {
                reason: "one problem keeps its samples, the other does not",
            });
        }
        if let Some(q) = other.q {
            self.set_q(q).map_err(|_| Error::IncompatibleMerge {
                reason: "different action dimensions q",
            })?;
            for (a, b) in self.u_sum.iter_mut().zip(&other.u_sum) {
                *a += b;
            }
            for (a, b) in self.u_sq.iter_mut().zip(&other.u_sq) {
                *a += b;
            }
        }
        for (((a, ca), b), cb) in
            self.m.iter_mut().zip(self.m_comp.iter_mut()).zip(&other.m).zip(&other.m_comp)
        {
            let y = b - cb - *ca;
            let sum = *a + y;
            *ca = (sum - *a) - y;
            *a = sum;
        }
        for (a, b) in self.g.iter_mut().zip(&other.g) {
            *a += b;
        }
        if let (Some(a), Some(b)) = (self.v.as_mut(), other.v.as_ref()) {
            a.extend_from_slice(b);
        }
        self.len += other.len;
        Ok(())
    }

    /// Task-space dimension `t`.
    pub fn t(&self) -> usize {
        self.t
    }

    /// Action dimension `q` (None before the first sample).
    pub fn q(&self) -> Option<usize> {
        self.q
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no sample was added.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn full(&self, lower: &[f64]) -> Mat<f64> {
        let t = self.t;
        Mat::from_fn(t, t, |i, j| if j <= i { lower[i * t + j] } else { lower[j * t + i] })
    }

    /// `M = sum_n v_n v_n^T` (`t x t`, symmetric).
    pub fn m(&self) -> Mat<f64> {
        let corrected: Vec<f64> = self.m.iter().zip(&self.m_comp).map(|(s, c)| s - c).collect();
        self.full(&corrected)
    }

    /// `G = sum_n J_n J_n^T` (`t x t`, symmetric): its range is what the Jacobians reach.
    pub fn reach(&self) -> Mat<f64> {
        self.full(&self.g)
    }

    /// The kept samples `v_n` as an `N x t` matrix, if the problem keeps them.
    pub fn samples(&self) -> Option<MatRef<'_, f64>> {
        self.v.as_ref().map(|v| MatRef::from_row_major_slice(v, self.len, self.t))
    }

    /// Total variance of the actions `u` (sum over dimensions of the sample variance,
    /// N-1 denominator), the normaliser of the CCL toolbox's errors.
    pub fn action_variance(&self) -> f64 {
        let n = self.len as f64;
        if self.len < 2 {
            return 0.0;
        }
        self.u_sum
            .iter()
            .zip(&self.u_sq)
            .map(|(s, sq)| ((sq - s * s / n) / (n - 1.0)).max(0.0))
            .sum()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn data() -> (Vec<f64>, Vec<f64>) {
        let j: Vec<f64> = (0..4 * 3 * 2).map(|k| ((k * 7 % 11) as f64) - 5.0).collect();
        let u: Vec<f64> = (0..4 * 2).map(|k| (k as f64) * 0.5 - 1.0).collect();
        (j, u)
    }

    #[test]
    fn m_is_sum_of_outer_products() {
        let (j, u) = data();
        let p = Problem::from_row_major(3, 2, &j, &u, true).unwrap();
        let m = p.m();
        let v = p.samples().unwrap();
        for a in 0..3 {
            for b in 0..3 {
                let want: f64 = (0..4).map(|n| v[(n, a)] * v[(n, b)]).sum();
                assert!((m[(a, b)] - want).abs() < 1e-12);
            }
        }
        // v_0 = J_0 u_0 by hand
        let v00 = j[0] * u[0] + j[1] * u[1];
        assert!((v[(0, 0)] - v00).abs() < 1e-15);
    }

    #[test]
    fn merge_equals_one_pass() {
        let (j, u) = data();
        let all = Problem::from_row_major(3, 2, &j, &u, false).unwrap();
        let mut a = Problem::from_row_major(3, 2, &j[..12], &u[..4], false).unwrap();
        let b = Problem::from_row_major(3, 2, &j[12..], &u[4..], false).unwrap();
        a.merge(&b).unwrap();
        assert_eq!(a.len(), 4);
        for (x, y) in a
            .m()
            .col_iter()
            .flat_map(|c| c.iter().copied().collect::<Vec<_>>())
            .zip(all.m().col_iter().flat_map(|c| c.iter().copied().collect::<Vec<_>>()))
        {
            assert!((x - y).abs() < 1e-12);
        }
        assert!((a.action_variance() - all.action_variance()).abs() < 1e-12);
    }

    #[test]
    fn push_equals_row_major() {
        let (j, u) = data();
        let all = Problem::from_row_major(3, 2, &j, &u, false).unwrap();
        let mut p = Problem::new(3).unwrap();
        for n in 0..4 {
            let jn = MatRef::from_row_major_slice(&j[n * 6..n * 6 + 6], 3, 2);
            p.push(jn, &u[n * 2..n * 2 + 2]).unwrap();
        }
        assert!((&p.m() - &all.m()).norm_max() < 1e-12);
        assert!((&p.reach() - &all.reach()).norm_max() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let (j, mut u) = data();
        assert!(matches!(Problem::new(1), Err(Error::DimensionMismatch { .. })));
        assert!(
            matches!(Problem::from_row_major(3, 2, &j[..10], &u, false), Err(Error::DimensionMismatch { what, .. }) if what.contains("jacobians"))
        );
        u[5] = f64::NAN;
        assert!(matches!(
            Problem::from_row_major(3, 2, &j, &u, false),
            Err(Error::NonFinite { what: "u", sample: 2 })
        ));
        let mut p = Problem::new(3).unwrap();
        p.extend_row_major(2, &j[..6], &[1.0, 2.0]).unwrap();
        assert!(matches!(
            p.extend_row_major(3, &j[..9], &[1.0, 2.0, 3.0]),
            Err(Error::DimensionMismatch { what: "action dimension q", .. })
        ));
        let other = Problem::with_samples(3).unwrap();
        assert!(matches!(p.merge(&other), Err(Error::IncompatibleMerge { .. })));
    }
}
