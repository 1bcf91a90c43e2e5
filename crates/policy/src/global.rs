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
use faer::{Mat, Par};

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

/// The joint normal equations `A vec(W) = b` of a set of samples.
pub(crate) struct GlobalSystem {
    /// `K q x K q`, both triangles filled.
    pub(crate) a: Mat<f64>,
    /// `K q`.
    pub(crate) b: Vec<f64>,
}

impl GlobalSystem {
    pub(crate) fn zeros(dim: usize) -> Self {
        Self { a: Mat::zeros(dim, dim), b: vec![0.0; dim] }
    }

    /// Adds the samples `samples` to the system.
    pub(crate) fn add_samples(
        &mut self,
        features: &Features,
        targets: &Targets,
        q: usize,
        samples: impl Iterator<Item = usize>,
    ) {
        let pg = q * (q + 1) / 2;
        for s in samples {
            let (models, betas) = features.sample(s);
            let g = &targets.gram[s * pg..(s + 1) * pg];
            let h = &targets.rhs[s * q..(s + 1) * q];
            for (&m1, &b1) in models.iter().zip(betas) {
                let r1 = m1 as usize * q;
                for a in 0..q {
                    self.b[r1 + a] += b1 * h[a];
                }
                for (&m2, &b2) in models.iter().zip(betas) {
                    let (c2, bb) = (m2 as usize * q, b1 * b2);
                    for a in 0..q {
                        for c in 0..q {
                            self.a[(r1 + a, c2 + c)] += bb * g[packed(a, c, q)];
                        }
                    }
                }
            }
        }
    }

    /// Adds another system (of other samples).
    pub(crate) fn add(&mut self, other: &GlobalSystem) {
        self.a += &other.a;
        for (b, o) in self.b.iter_mut().zip(&other.b) {
            *b += o;
        }
    }

    /// `vec(W)` for the relative `ridge` (times the mean diagonal), and the condition
    /// estimate `(max L_ii / min L_ii)^2`. A system without information gives zeros.
    ///
    /// # Errors
    /// [`Error::NotPositiveDefinite`] (only without a ridge), with `model` the index of the
    /// failing feature.
    pub(crate) fn solve(&self, ridge: f64, q: usize) -> Result<(Vec<f64>, f64)> {
        let dim = self.b.len();
        let trace: f64 = (0..dim).map(|i| self.a[(i, i)]).sum();
        if !(trace > 0.0) {
            return Ok((vec![0.0; dim], f64::INFINITY));
        }
        let mut a = self.a.clone();
        let lambda = ridge * trace / dim as f64;
        for i in 0..dim {
            a[(i, i)] += lambda;
        }
        let mut mem =
            MemBuffer::new(cholesky_in_place_scratch::<f64>(dim, Par::Seq, Default::default()));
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
        let mut rhs = Mat::from_fn(dim, 1, |i, _| self.b[i]);
        solve_in_place(a.as_ref(), rhs.as_mut(), Par::Seq, MemStack::new(&mut mem));
        let (mut lmax, mut lmin) = (0.0f64, f64::INFINITY);
        for i in 0..dim {
            lmax = lmax.max(a[(i, i)]);
            lmin = lmin.min(a[(i, i)]);
        }
        Ok(((0..dim).map(|i| rhs[(i, 0)]).collect(), (lmax / lmin).powi(2)))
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
