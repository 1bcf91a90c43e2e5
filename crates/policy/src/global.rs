//! The global RBF policy model (the CCL toolbox's `ccl_learnp_pi`):
//! `pi(x) = sum_m beta_m(x) w_m` with normalised Gaussian features
//! `beta_m(x) = w_m(x) / sum_k w_k(x)` on the receptive fields' centres, all `w_m` (`q`
//! each) fitted jointly: `min_W sum_n ||ns_u_n - R_n W beta_n||^2 + ridge`, whose normal
//! equations are `sum_n (beta_n beta_nᵀ ⊗ R_nᵀR_n) vec(W) = sum_n beta_n ⊗ R_nᵀ ns_u_n`
//! with `vec(W)` model-major (index `m q + a`).
//!
//! A jointly fitted model is what eq. 19 computes with constant local models, so the fitted
//! policy is stored as local models with zero slope and intercept `w_m`, and predicts
//! through the same code.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch, LltError};
use faer::linalg::cholesky::llt::solve::solve_in_place;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

use crate::error::{Error, Result};
use crate::fields::WeightTable;
use crate::policy::{packed, Targets};

/// Each sample's non-negligible normalised features `beta_m(x_n)` (compressed rows: the
/// transpose of a [`WeightTable`]).
pub(crate) struct Features {
    offsets: Vec<usize>,
    models: Vec<u32>,
    betas: Vec<f64>,
}

impl Features {
    /// The normalised features of `samples` samples from their weight table.
    pub(crate) fn of(table: &WeightTable, samples: usize) -> Self {
        let mut offsets = vec![0usize; samples + 1];
        for m in 0..table.models() {
            for &s in table.model(m).0 {
                offsets[s as usize + 1] += 1;
            }
        }
        for s in 0..samples {
            offsets[s + 1] += offsets[s];
        }
        let mut fill = offsets.clone();
        let mut models = vec![0u32; offsets[samples]];
        let mut betas = vec![0.0; offsets[samples]];
        // Models in increasing order within a sample: the sum below is in a fixed order.
        for m in 0..table.models() {
            let (idx, w) = table.model(m);
            for (&s, &wt) in idx.iter().zip(w) {
                let at = fill[s as usize];
                models[at] = m as u32;
                betas[at] = wt;
                fill[s as usize] += 1;
            }
        }
        for s in 0..samples {
            let row = &mut betas[offsets[s]..offsets[s + 1]];
            let sum: f64 = row.iter().sum();
            if sum > 0.0 {
                row.iter_mut().for_each(|b| *b /= sum);
            }
        }
        Self { offsets, models, betas }
    }

    /// Models and features of sample `s`.
    pub(crate) fn sample(&self, s: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.offsets[s], self.offsets[s + 1]);
        (&self.models[a..b], &self.betas[a..b])
    }
}

/// The joint normal equations `A vec(W) = b` of a set of samples, in packed form: as for
/// the local models (`crate::policy`), `A`'s blocks only hold
/// `q(q+1)/2 x K(K+1)/2` distinct sums `sum_n (R_nᵀR_n)_ac beta_i beta_j`, accumulated as
/// one matrix product per chunk of samples.
pub(crate) struct GlobalSystem {
    /// `q(q+1)/2 x K(K+1)/2`.
    m: Mat<f64>,
    /// `q x K`: `sum_n (R_nᵀ ns_u_n) beta_nᵀ`.
    r: Mat<f64>,
    q: usize,
    k: usize,
}

/// Samples per matrix product in [`GlobalSystem::add_samples`].
const CHUNK: usize = 128;

impl GlobalSystem {
    pub(crate) fn zeros(k: usize, q: usize) -> Self {
        let (pg, pk) = (q * (q + 1) / 2, k * (k + 1) / 2);
        Self { m: Mat::zeros(pg, pk), r: Mat::zeros(q, k), q, k }
    }

    /// Adds the samples `samples` to the system.
    pub(crate) fn add_samples(
        &mut self,
        features: &Features,
        targets: &Targets,
        samples: impl Iterator<Item = usize>,
    ) {
        let (q, k) = (self.q, self.k);
        let (pg, pk) = (q * (q + 1) / 2, k * (k + 1) / 2);
        // Columns are samples: packed R_nᵀR_n, packed beta beta^T, R_nᵀ ns_u_n, beta.
        let mut yt = Mat::<f64>::zeros(pg, CHUNK);
        let mut kt = Mat::<f64>::zeros(pk, CHUNK);
        let mut ht = Mat::<f64>::zeros(q, CHUNK);
        let mut bt = Mat::<f64>::zeros(k, CHUNK);
        let mut dense = vec![0.0; k];
        let mut flush =
            |rows: usize, yt: &Mat<f64>, kt: &Mat<f64>, ht: &Mat<f64>, bt: &Mat<f64>| {
                let (y, kk) = (yt.as_ref().subcols(0, rows), kt.as_ref().subcols(0, rows));
                matmul(self.m.as_mut(), Accum::Add, y, kk.transpose(), 1.0, Par::Seq);
                let (h, b) = (ht.as_ref().subcols(0, rows), bt.as_ref().subcols(0, rows));
                matmul(self.r.as_mut(), Accum::Add, h, b.transpose(), 1.0, Par::Seq);
            };
        let mut rows = 0;
        for s in samples {
            let (models, betas) = features.sample(s);
            dense.fill(0.0);
            for (&m, &b) in models.iter().zip(betas) {
                dense[m as usize] = b;
            }
            yt.col_as_slice_mut(rows).copy_from_slice(&targets.gram[s * pg..(s + 1) * pg]);
            ht.col_as_slice_mut(rows).copy_from_slice(&targets.rhs[s * q..(s + 1) * q]);
            bt.col_as_slice_mut(rows).copy_from_slice(&dense);
            let kcol = kt.col_as_slice_mut(rows);
            let mut at = 0;
            for i in 0..k {
                let bi = dense[i];
                for (kv, bj) in kcol[at..at + k - i].iter_mut().zip(&dense[i..]) {
                    *kv = bi * bj;
                }
                at += k - i;
            }
            rows += 1;
            if rows == CHUNK {
                flush(rows, &yt, &kt, &ht, &bt);
                rows = 0;
            }
        }
        if rows > 0 {
            flush(rows, &yt, &kt, &ht, &bt);
        }
    }

    /// Adds another system (of other samples).
    pub(crate) fn add(&mut self, other: &GlobalSystem) {
        self.m += &other.m;
        self.r += &other.r;
    }

    /// The full `K q` square system, model-major.
    fn expand(&self) -> (Mat<f64>, Vec<f64>) {
        let (q, k) = (self.q, self.k);
        let dim = k * q;
        let mut a = Mat::zeros(dim, dim);
        for m1 in 0..k {
            for m2 in 0..k {
                let mm = packed(m1, m2, k);
                for i in 0..q {
                    for j in 0..q {
                        a[(m1 * q + i, m2 * q + j)] = self.m[(packed(i, j, q), mm)];
                    }
                }
            }
        }
        let b = (0..dim).map(|i| self.r[(i % q, i / q)]).collect();
        (a, b)
    }

    /// `vec(W)` for the relative `ridge` (times the mean diagonal), and the condition
    /// estimate `(max L_ii / min L_ii)^2`. A system without information gives zeros.
    ///
    /// # Errors
    /// [`Error::NotPositiveDefinite`] (only without a ridge), with `model` the index of the
    /// failing feature.
    pub(crate) fn solve(&self, ridge: f64) -> Result<(Vec<f64>, f64)> {
        let mut one = self.solve_ridges(&[ridge]);
        one.pop().unwrap_or(Err(Error::EmptyData { what: "ridges" }))
    }

    /// [`Self::solve`] for each of `ridges`, expanding the packed system once.
    pub(crate) fn solve_ridges(&self, ridges: &[f64]) -> Vec<Result<(Vec<f64>, f64)>> {
        let q = self.q;
        let (normal, b) = self.expand();
        let dim = b.len();
        let trace: f64 = (0..dim).map(|i| normal[(i, i)]).sum();
        if !(trace > 0.0) {
            return ridges.iter().map(|_| Ok((vec![0.0; dim], f64::INFINITY))).collect();
        }
        let mut mem =
            MemBuffer::new(cholesky_in_place_scratch::<f64>(dim, Par::Seq, Default::default()));
        let mut a = normal.clone();
        let mut rhs = Mat::<f64>::zeros(dim, 1);
        ridges
            .iter()
            .map(|&ridge| {
                a.copy_from(&normal);
                let lambda = ridge * trace / dim as f64;
                for i in 0..dim {
                    a[(i, i)] += lambda;
                }
                match cholesky_in_place(
                    a.as_mut(),
                    Default::default(),
                    Par::Seq,
                    MemStack::new(&mut mem),
                    Default::default(),
                ) {
                    Ok(_) => {}
                    Err(LltError::NonPositivePivot { index }) => {
                        return Err(Error::NotPositiveDefinite { model: index / q, pivot: index });
                    }
                }
                for (i, v) in b.iter().enumerate() {
                    rhs[(i, 0)] = *v;
                }
                solve_in_place(a.as_ref(), rhs.as_mut(), Par::Seq, MemStack::new(&mut mem));
                let (mut lmax, mut lmin) = (0.0f64, f64::INFINITY);
                for i in 0..dim {
                    lmax = lmax.max(a[(i, i)]);
                    lmin = lmin.min(a[(i, i)]);
                }
                Ok(((0..dim).map(|i| rhs[(i, 0)]).collect(), (lmax / lmin).powi(2)))
            })
            .collect()
    }
}

/// `W beta(x_s)` for one sample, into `out` (`q`).
pub(crate) fn predict_sample(features: &Features, w: &[f64], q: usize, s: usize, out: &mut [f64]) {
    out.fill(0.0);
    let (models, betas) = features.sample(s);
    for (&m, &b) in models.iter().zip(betas) {
        let wm = &w[m as usize * q..(m as usize + 1) * q];
        for (o, v) in out.iter_mut().zip(wm) {
            *o += b * v;
        }
    }
}

/// `vec(W)` as local models of zero slope: `B_m` rows `[0 ... 0 w_ma]`.
pub(crate) fn as_local_coefficients(w: &[f64], q: usize, state_dim: usize) -> Vec<f64> {
    let p = state_dim + 1;
    let models = w.len() / q;
    let mut out = vec![0.0; models * q * p];
    for m in 0..models {
        for a in 0..q {
            out[(m * q + a) * p + state_dim] = w[m * q + a];
        }
    }
    out
}
