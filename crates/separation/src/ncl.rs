//! Towell et al. (2010), the CCL toolbox's `ccl_learnv_ncl`: a state-dependent model of
//! the null-space component learned through the projection objective.
//!
//! # Model
//! `ŵ(x) = W beta(x)`, `W in R^{q x K}`, `beta_k(x) = g_k(x) / sum_j g_j(x)` with
//! `g_k(x) = exp(-|x - c_k|^2 / (2 s^2))` on k-means centres `c_k`. With
//! `a_n = u_n^T ŵ_n` and `c_n = |ŵ_n|^2` the residual of sample `n` is
//! `r_n = (a_n - c_n) / sqrt(c_n)`, so `r_n^2 = ||P̂_n u_n - ŵ_n||^2` with
//! `P̂_n = ŵ_n ŵ_n^T / c_n`: zero exactly when `u_n - ŵ_n ⊥ ŵ_n`, which holds for the true
//! `w_n` since `v ⊥ w`. `E(W) = sum_n r_n^2` is minimised by Levenberg-Marquardt from the
//! least-squares fit `W_0 = argmin sum_n |u_n - W beta_n|^2`, as the toolbox starts it.
//!
//! Gradient: `dr_n/dŵ = (c_n u_n - (a_n + c_n) ŵ_n) / c_n^{3/2}` and `dŵ_n/dW_ij =
//! e_i beta_nj`, so row `n` of the Jacobian is `(dr_n/dŵ) ⊗ beta_n` (column `i K + j`).
//!
//! # Reference
//! M. Towell, M. Howard, S. Vijayakumar, *Learning nullspace policies*, IROS 2010;
//! the CCL toolbox (`ccl_learnv_ncl`, `ccl_obj_ncl`, `ccl_basis_rbf`).

use faer::linalg::solvers::Solve;
use faer::{linalg::matmul::matmul, Accum, Mat, MatRef, Par, Side};
use nullspace_policy::{kmeans, KMeansParams};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// `|ŵ|^2` below this (relative to the mean `|u|^2`) counts as zero: the direction of a
/// vanishing `ŵ` is undefined, and the residual is taken as `sqrt(c)` scaled accordingly.
const MIN_NORM2: f64 = 1e-24;

/// Normalised Gaussian RBF features `beta(x)` on fixed centres.
#[derive(Debug, Clone, PartialEq)]
pub struct RbfFeatures {
    /// Centres, `K x n`.
    pub centres: Mat<f64>,
    /// Squared width `s^2`.
    pub s2: f64,
}

impl RbfFeatures {
    /// Centres by k-means on the rows of `x` (k-means++, 3 restarts from `seed`), width
    /// `s = width * ` the mean distance of a centre to its nearest other centre.
    ///
    /// # Errors
    /// [`Error::KMeans`] when k-means refuses the data (e.g. fewer rows than `models`).
    pub fn fit(x: MatRef<'_, f64>, models: usize, width: f64, seed: u64) -> Result<Self> {
        let km = kmeans(x, &KMeansParams { clusters: models, seed, ..KMeansParams::default() })?;
        let centres = km.centres;
        let k = centres.nrows();
        let mut mean_nearest = 0.0;
        for i in 0..k {
            let mut best = f64::INFINITY;
            for j in (0..k).filter(|&j| j != i) {
                let d2: f64 =
                    (0..centres.ncols()).map(|c| (centres[(i, c)] - centres[(j, c)]).powi(2)).sum();
                best = best.min(d2);
            }
            if best.is_finite() {
                mean_nearest += best.sqrt();
            }
        }
        mean_nearest /= k.max(1) as f64;
        // One centre (or coincident centres): any width gives constant features.
        let s = if mean_nearest > 0.0 { width * mean_nearest } else { 1.0 };
        Ok(Self { centres, s2: s * s })
    }

    /// Number of features `K`.
    pub fn len(&self) -> usize {
        self.centres.nrows()
    }

    /// Whether there are no features.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `beta(x_n)` of each row of `x`, `N x K`, rows summing to 1.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] for states of another dimension.
    pub fn features(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        if x.ncols() != self.centres.ncols() {
            return Err(Error::DimensionMismatch {
                what: "columns of x (the centres' state dimension)",
                expected: self.centres.ncols(),
                found: x.ncols(),
            });
        }
        let k = self.len();
        let mut out = Mat::zeros(x.nrows(), k);
        let mut d2 = vec![0.0; k];
        for n in 0..x.nrows() {
            for (j, d) in d2.iter_mut().enumerate() {
                *d = (0..x.ncols()).map(|c| (x[(n, c)] - self.centres[(j, c)]).powi(2)).sum();
            }
            // Shift by the nearest centre so that far states do not underflow to 0/0.
            let nearest = d2.iter().copied().fold(f64::INFINITY, f64::min);
            let mut sum = 0.0;
            for (j, d) in d2.iter().enumerate() {
                let g = (-(d - nearest) / (2.0 * self.s2)).exp();
                out[(n, j)] = g;
                sum += g;
            }
            for j in 0..k {
                out[(n, j)] /= sum;
            }
        }
        Ok(out)
    }
}

/// A fitted model `ŵ(x) = W beta(x)`.
#[derive(Debug, Clone, PartialEq)]
pub struct NclModel {
    /// The features.
    pub features: RbfFeatures,
    /// `W`, `q x K`.
    pub weights: Mat<f64>,
}

impl NclModel {
    /// `ŵ(x_n)` of each row of `x`, `N x q`.
    ///
    /// # Errors
    /// As [`RbfFeatures::features`].
    pub fn predict(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let beta = self.features.features(x)?;
        Ok(&beta * self.weights.transpose())
    }
}

/// What the Levenberg-Marquardt run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LmReport {
    /// `E(W)` at the start and after each accepted step (non-increasing).
    pub objective_history: Vec<f64>,
    /// Iterations (accepted and rejected steps).
    pub iterations: usize,
    /// Whether a stopping test other than the iteration limit ended the run.
    pub converged: bool,
}

/// The residuals `r_n` of `E(W) = sum r_n^2` at `W` (`q x K`), features `beta` (`N x K`)
/// and actions `u` (`N x q`).
pub fn residuals(weights: MatRef<'_, f64>, beta: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Vec<f64> {
    let w_hat = beta * weights.transpose();
    (0..u.nrows())
        .map(|n| {
            let (a, c) = dots(u, w_hat.as_ref(), n);
            (a - c) / c.max(MIN_NORM2).sqrt()
        })
        .collect()
}

fn dots(u: MatRef<'_, f64>, w_hat: MatRef<'_, f64>, n: usize) -> (f64, f64) {
    let (mut a, mut c) = (0.0, 0.0);
    for i in 0..u.ncols() {
        a += u[(n, i)] * w_hat[(n, i)];
        c += w_hat[(n, i)] * w_hat[(n, i)];
    }
    (a, c)
}

/// The residuals and their Jacobian `dr_n / dW_ij` (`N x qK`, column `i K + j`).
pub fn residuals_and_jacobian(
    weights: MatRef<'_, f64>,
    beta: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
) -> (Vec<f64>, Mat<f64>) {
    let (q, k) = (weights.nrows(), weights.ncols());
    let w_hat = beta * weights.transpose();
    let mut r = vec![0.0; u.nrows()];
    let mut jac = Mat::zeros(u.nrows(), q * k);
    for n in 0..u.nrows() {
        let (a, c) = dots(u, w_hat.as_ref(), n);
        let c = c.max(MIN_NORM2);
        let sc = c.sqrt();
        r[n] = (a - c) / sc;
        let scale = 1.0 / (c * sc);
        for i in 0..q {
            let g = (c * u[(n, i)] - (a + c) * w_hat[(n, i)]) * scale;
            for j in 0..k {
                jac[(n, i * k + j)] = g * beta[(n, j)];
            }
        }
    }
    (r, jac)
}

/// The toolbox's start: least squares `W_0 = U^T B (B^T B)^+` on the eigenvalues of
/// `B^T B` above 1e-8 (relative), as `ccl_learnv_ncl`'s `learn_model_dir`.
fn initial_weights(beta: MatRef<'_, f64>, u: MatRef<'_, f64>, group: i64) -> Result<Mat<f64>> {
    let k = beta.ncols();
    let mut h = Mat::zeros(k, k);
    matmul(h.as_mut(), Accum::Replace, beta.transpose(), beta, 1.0, Par::Seq);
    let g = u.transpose() * beta; // q x K
    let eig = h
        .as_ref()
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| Error::Factorisation { group, what: "eigendecomposition of B^T B" })?;
    let (s, v) = (eig.S(), eig.U());
    let top = (0..k).map(|i| s[i]).fold(0.0, f64::max);
    let mut pinv = Mat::<f64>::zeros(k, k);
    for m in 0..k {
        if s[m] > 1e-8 * top.max(f64::MIN_POSITIVE) {
            let inv = 1.0 / s[m];
            for i in 0..k {
                for j in 0..k {
                    pinv[(i, j)] += v[(i, m)] * v[(j, m)] * inv;
                }
            }
        }
    }
    Ok(g * pinv)
}

/// Fits `ŵ(x) = W beta(x)` to one constraint set's states `x` (`N x n`) and actions `u`
/// (`N x q`).
///
/// Levenberg-Marquardt with Marquardt's scaling (`J^T J + mu diag(J^T J)`), the gain-ratio
/// update of `mu` (Nielsen), and only decreasing steps accepted, so `E` never increases.
///
/// # Errors
/// [`Error::TooFewSamples`] for fewer samples than `models`, [`Error::KMeans`],
/// [`Error::Factorisation`].
pub fn fit_ncl(
    x: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
    params: &crate::SeparationParams,
    group: i64,
) -> Result<(NclModel, LmReport)> {
    if x.nrows() < params.models {
        return Err(Error::TooFewSamples {
            group,
            samples: x.nrows(),
            what: "RBF model (models)",
            needed: params.models,
        });
    }
    let features = RbfFeatures::fit(x, params.models, params.width, params.seed)?;
    let beta = features.features(x)?;
    let mut w = initial_weights(beta.as_ref(), u, group)?;
    let (q, k) = (w.nrows(), w.ncols());
    let p = q * k;
    let sq = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    let (mut r, mut jac) = residuals_and_jacobian(w.as_ref(), beta.as_ref(), u);
    let mut e = sq(&r);
    let mut history = vec![e];
    let mut a = Mat::<f64>::zeros(p, p);
    let mut fresh = true;
    let mut grad = vec![0.0; p];
    let (mut mu, mut nu) = (1e-3, 2.0);
    let mut converged = false;
    let mut iterations = 0;
    while iterations < params.max_iterations {
        iterations += 1;
        if fresh {
            matmul(a.as_mut(), Accum::Replace, jac.transpose(), jac.as_ref(), 1.0, Par::Seq);
            for (c, g) in grad.iter_mut().enumerate() {
                *g = (0..r.len()).map(|n| jac[(n, c)] * r[n]).sum();
            }
            fresh = false;
        }
        let gmax = grad.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        if e == 0.0 || gmax <= 1e-15 * e.max(1e-300).sqrt() {
            converged = true;
            break;
        }
        let mut damped = a.clone();
        let top = (0..p).map(|i| a[(i, i)]).fold(0.0, f64::max);
        for i in 0..p {
            // A feature no sample reaches has a zero column: floor its scale.
            damped[(i, i)] += mu * a[(i, i)].max(1e-12 * top);
        }
        let rhs = Mat::from_fn(p, 1, |i, _| -grad[i]);
        let step = match damped.as_ref().llt(Side::Lower) {
            Ok(llt) => llt.solve(rhs.as_ref()),
            Err(_) => {
                mu *= nu;
                nu *= 2.0;
                continue;
            }
        };
        let trial = Mat::from_fn(q, k, |i, j| w[(i, j)] + step[(i * k + j, 0)]);
        let r_trial = residuals(trial.as_ref(), beta.as_ref(), u);
        let e_trial = sq(&r_trial);
        // Predicted decrease of |r|^2 by the linear model: -2 d^T g - d^T A d.
        let ad = &a * &step;
        let predicted: f64 =
            (0..p).map(|i| -2.0 * step[(i, 0)] * grad[i] - step[(i, 0)] * ad[(i, 0)]).sum();
        if e_trial.is_finite() && e_trial < e {
            let rho = if predicted > 0.0 { (e - e_trial) / predicted } else { 0.0 };
            mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
            nu = 2.0;
            let decrease = (e - e_trial) / e;
            w = trial;
            (r, jac) = residuals_and_jacobian(w.as_ref(), beta.as_ref(), u);
            e = sq(&r);
            history.push(e);
            fresh = true;
            if decrease < params.tolerance {
                converged = true;
                break;
            }
        } else {
            mu *= nu;
            nu *= 2.0;
            if mu > 1e16 {
                // No step of any length lowers E: a stationary point to round-off.
                converged = true;
                break;
            }
        }
    }
    Ok((
        NclModel { features, weights: w },
        LmReport { objective_history: history, iterations, converged },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_are_normalised_and_peak_at_their_centre() {
        let x = Mat::from_fn(40, 2, |i, j| ((i * 3 + j * 7) as f64 * 0.37).sin());
        let f = RbfFeatures::fit(x.as_ref(), 5, 1.0, 1).unwrap_or_else(|e| panic!("{e}"));
        let b = f.features(f.centres.as_ref()).unwrap_or_else(|e| panic!("{e}"));
        for n in 0..5 {
            let sum: f64 = (0..5).map(|j| b[(n, j)]).sum();
            assert!((sum - 1.0).abs() < 1e-14);
            let best = (0..5).max_by(|&i, &j| b[(n, i)].total_cmp(&b[(n, j)]));
            assert_eq!(best, Some(n));
        }
        assert!(matches!(
            f.features(Mat::<f64>::zeros(1, 3).as_ref()),
            Err(Error::DimensionMismatch { found: 3, .. })
        ));
    }

    #[test]
    fn residual_is_the_projection_error() {
        // r_n^2 = ||P̂ u - ŵ||^2 with P̂ = ŵŵ^T/|ŵ|^2.
        let beta = Mat::from_fn(6, 3, |i, j| 1.0 / 3.0 + 0.1 * ((i + 2 * j) as f64).sin());
        let w = Mat::from_fn(2, 3, |i, j| ((i * 3 + j) as f64 * 0.7).cos());
        let u = Mat::from_fn(6, 2, |i, j| ((i * 2 + j) as f64 * 1.3).sin());
        let r = residuals(w.as_ref(), beta.as_ref(), u.as_ref());
        let w_hat = &beta * w.transpose();
        for n in 0..6 {
            let (a, c) = dots(u.as_ref(), w_hat.as_ref(), n);
            let err2: f64 = (0..2).map(|i| (a / c * w_hat[(n, i)] - w_hat[(n, i)]).powi(2)).sum();
            assert!((r[n] * r[n] - err2).abs() < 1e-12 * (1.0 + err2));
        }
    }
}
