//! The error metrics of constraint and null-space policy learning (Armesto et al.,
//! ICRA 2017, eq. 4-8, after Howard et al. 2009 and Lin et al. 2015).
//!
//! Every metric is a mean squared distance between per-sample vectors divided by a
//! **total variance**: the sum over dimensions of the per-dimension sample variance
//! (N-1 denominator), as the CCL toolbox normalises.
//!
//! | metric | numerator (mean over samples of) | normaliser |
//! |---|---|---|
//! | [`nupe`] (eq. 4) | `‖π_n − π̂_n‖²` | total variance of `π` |
//! | [`ncpe`] (eq. 5) | `‖ns_u_n − N_n π̂_n‖²` (true `N`) | total variance of `π` |
//! | [`ncce`] (eq. 6) | `‖ns_u_n − P_n π̂_n‖²`, `P_n = û_n û_nᵀ` | total variance of `π` |
//! | [`nppe`] (eq. 7) | `‖N_n π_n − N̂_n π_n‖²` (true `π`) | total variance of `u` |
//! | [`npoe`] (eq. 8) | `‖ns_u_n − N̂_n ns_u_n‖²` | total variance of `u` |
//!
//! The five metric functions take the projected vectors: rows are samples, every argument
//! is an `N x q` matrix. [`project`] forms `N_n v_n` from a stack of per-sample projectors,
//! and [`policy_scores`] scores a policy's predictions on held-out data in one call. On
//! noise-free data `nUPE ≥ nCPE ≥ nCCE` and `nPPE ≥ nPOE`.
//!
//! # Example
//! ```
//! use faer::mat;
//! // Two samples of a 2-D policy and a perfect and an imperfect estimate.
//! let pi = mat![[1.0, 0.0], [0.0, 1.0]];
//! let good = pi.clone();
//! let bad = mat![[0.0, 0.0], [0.0, 1.0]];
//! assert_eq!(nullspace_eval::nupe(pi.as_ref(), good.as_ref())?, 0.0);
//! // Total variance of pi: 0.5 + 0.5 = 1; mean squared error: (1 + 0) / 2.
//! assert_eq!(nullspace_eval::nupe(pi.as_ref(), bad.as_ref())?, 0.5);
//! # Ok::<(), nullspace_eval::Error>(())
//! ```
#![warn(missing_docs)]

use faer::{Mat, MatRef};
use nullspace_data::StackRef;
use serde::{Deserialize, Serialize};

/// What went wrong when computing a metric.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Two arrays that must have the same shape do not.
    #[error(
        "{what}: expected {expected_rows} x {expected_cols}, found {found_rows} x {found_cols}"
    )]
    DimensionMismatch {
        /// Which argument.
        what: &'static str,
        /// Rows expected.
        expected_rows: usize,
        /// Columns expected.
        expected_cols: usize,
        /// Rows found.
        found_rows: usize,
        /// Columns found.
        found_cols: usize,
    },
    /// A metric needs at least two samples (the variance has an N-1 denominator).
    #[error("{what}: need at least 2 samples, found {found}")]
    TooFewSamples {
        /// Which argument.
        what: &'static str,
        /// Samples found.
        found: usize,
    },
    /// An entry is NaN or infinite.
    #[error("{what}: non-finite value at sample {row}, dimension {col}")]
    NonFinite {
        /// Which argument.
        what: &'static str,
        /// Sample index.
        row: usize,
        /// Dimension index.
        col: usize,
    },
    /// The normalising data have zero total variance, so the error is undefined.
    #[error("{what}: total variance is zero, the normalised error is undefined")]
    ZeroVariance {
        /// Which argument.
        what: &'static str,
    },
    /// The entries are finite but a sum of their squares, or the normalised error, is
    /// not: the values are too large for f64 (about 1e154 and above) or the normalising
    /// variance is tiny next to them; a metric would come out infinite, NaN, or a spurious
    /// 0 (an infinite variance in the denominator).
    #[error("{what}: overflow: a sum of squares, or the error normalised by the variance, exceeds the largest f64")]
    Overflow {
        /// Which argument (for a distance, the second of the two compared).
        what: &'static str,
    },
}

fn check_finite(what: &'static str, m: MatRef<'_, f64>) -> Result<(), Error> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            if !m[(i, j)].is_finite() {
                return Err(Error::NonFinite { what, row: i, col: j });
            }
        }
    }
    Ok(())
}

fn check_same_shape(
    what: &'static str,
    reference: MatRef<'_, f64>,
    m: MatRef<'_, f64>,
) -> Result<(), Error> {
    if m.nrows() != reference.nrows() || m.ncols() != reference.ncols() {
        return Err(Error::DimensionMismatch {
            what,
            expected_rows: reference.nrows(),
            expected_cols: reference.ncols(),
            found_rows: m.nrows(),
            found_cols: m.ncols(),
        });
    }
    check_finite(what, m)
}

/// Total variance of `data` (rows are samples): the sum over columns of the sample
/// variance with an N-1 denominator.
pub fn total_variance(data: MatRef<'_, f64>) -> Result<f64, Error> {
    let n = data.nrows();
    if n < 2 {
        return Err(Error::TooFewSamples { what: "variance data", found: n });
    }
    check_finite("variance data", data)?;
    finite(total_variance_unchecked(data), "variance data")
}

/// `value`, or an overflow error naming `what` when it is not finite.
fn finite(value: f64, what: &'static str) -> Result<f64, Error> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::Overflow { what })
    }
}

/// [`total_variance`] for data already checked (finite, N >= 2).
fn total_variance_unchecked(data: MatRef<'_, f64>) -> f64 {
    let n = data.nrows();
    let mut total = 0.0;
    for j in 0..data.ncols() {
        let col = data.col(j);
        let mean = col.iter().sum::<f64>() / n as f64;
        total += col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>();
    }
    total / (n - 1) as f64
}

/// Mean over samples of `‖a_n − b_n‖²`.
pub fn mean_squared_distance(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Result<f64, Error> {
    if a.nrows() == 0 {
        return Err(Error::TooFewSamples { what: "samples", found: 0 });
    }
    check_finite("first argument", a)?;
    check_same_shape("second argument", a, b)?;
    finite(mean_squared_distance_unchecked(a, b), "second argument")
}

/// [`mean_squared_distance`] for arguments already checked (same shape, finite, N > 0).
fn mean_squared_distance_unchecked(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    let mut sum = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            let d = a[(i, j)] - b[(i, j)];
            sum += d * d;
        }
    }
    sum / a.nrows() as f64
}

/// `mean ‖a_n − b_n‖² / total_variance(normaliser)`, with the arguments named in errors.
fn normalised(
    names: [&'static str; 3],
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    normaliser: MatRef<'_, f64>,
) -> Result<f64, Error> {
    if a.nrows() < 2 {
        return Err(Error::TooFewSamples { what: names[0], found: a.nrows() });
    }
    check_finite(names[0], a)?;
    check_same_shape(names[1], a, b)?;
    check_same_shape(names[2], a, normaliser)?;
    let var = finite(total_variance_unchecked(normaliser), names[2])?;
    if var == 0.0 {
        return Err(Error::ZeroVariance { what: names[2] });
    }
    // Every argument is checked above; do not scan them a second time.
    let msd = mean_squared_distance_unchecked(a, b);
    if !msd.is_finite() {
        // Name the argument with the larger entries: that is the one out of range.
        let max_abs = |m: MatRef<'_, f64>| {
            (0..m.ncols()).flat_map(|j| m.col(j).iter().map(|v| v.abs())).fold(0.0, f64::max)
        };
        let what = if max_abs(a) > max_abs(b) { names[0] } else { names[1] };
        return Err(Error::Overflow { what });
    }
    // a finite distance over a tiny (subnormal) variance can still overflow
    finite(msd / var, names[2])
}

/// [`nppe`]-style normalised error `mean ‖a_n − b_n‖² / total_variance(normaliser)` gathered
/// sample by sample, for data that arrive in blocks (a file read in pieces). One pass: the
/// variance by Welford's update, so the value can differ from the batch functions' two-pass
/// variance in the last bits; the errors are theirs.
#[derive(Debug, Clone)]
pub struct RunningError {
    n: usize,
    /// Running mean and sum of squared deviations of each column of the normaliser.
    mean: Vec<f64>,
    m2: Vec<f64>,
    /// `sum_n ‖a_n − b_n‖²`.
    squared: f64,
    /// Largest `|.|` of `a` and of `b` (which one overflowed).
    max_a: f64,
    max_b: f64,
}

impl RunningError {
    /// No samples yet, of `dim` columns.
    pub fn new(dim: usize) -> Self {
        Self {
            n: 0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
            squared: 0.0,
            max_a: 0.0,
            max_b: 0.0,
        }
    }

    /// Adds one sample's `a_n`, `b_n` and normaliser row.
    ///
    /// # Panics
    /// If the rows are not all of the length given to [`Self::new`] (a programming error,
    /// not a data error).
    pub fn push(&mut self, a: &[f64], b: &[f64], normaliser: &[f64]) {
        assert!(a.len() == self.mean.len() && b.len() == a.len() && normaliser.len() == a.len());
        self.n += 1;
        let count = self.n as f64;
        for ((mean, m2), &x) in self.mean.iter_mut().zip(&mut self.m2).zip(normaliser) {
            let delta = x - *mean;
            *mean += delta / count;
            *m2 += delta * (x - *mean);
        }
        for (x, y) in a.iter().zip(b) {
            let d = x - y;
            self.squared += d * d;
            self.max_a = self.max_a.max(x.abs());
            self.max_b = self.max_b.max(y.abs());
        }
    }

    /// The normalised error, with the arguments named in errors as `[a, b, normaliser]`.
    ///
    /// # Errors
    /// As [`nppe`]: fewer than two samples, a normaliser of zero variance, or sums that
    /// overflow.
    pub fn value(&self, names: [&'static str; 3]) -> Result<f64, Error> {
        if self.n < 2 {
            return Err(Error::TooFewSamples { what: names[0], found: self.n });
        }
        let var = finite(self.m2.iter().sum::<f64>() / (self.n - 1) as f64, names[2])?;
        if var == 0.0 {
            return Err(Error::ZeroVariance { what: names[2] });
        }
        let msd = self.squared / self.n as f64;
        if !msd.is_finite() {
            let what = if self.max_a > self.max_b { names[0] } else { names[1] };
            return Err(Error::Overflow { what });
        }
        finite(msd / var, names[2])
    }
}

/// Normalised Unconstrained Policy Error (eq. 4): `mean ‖π_n − π̂_n‖² / var(π)`.
pub fn nupe(pi: MatRef<'_, f64>, pi_hat: MatRef<'_, f64>) -> Result<f64, Error> {
    normalised(["pi", "pi_hat", "pi"], pi, pi_hat, pi)
}

/// Normalised Constrained Policy Error (eq. 5): `mean ‖ns_u_n − N_n π̂_n‖² / var(π)`,
/// with the true projector `N_n`; `true_n_times_pi_hat` holds `N_n π̂_n` per row.
pub fn ncpe(
    ns_u: MatRef<'_, f64>,
    true_n_times_pi_hat: MatRef<'_, f64>,
    pi: MatRef<'_, f64>,
) -> Result<f64, Error> {
    normalised(["ns_u", "N pi_hat", "pi"], ns_u, true_n_times_pi_hat, pi)
}

/// Normalised Constraint Consistent policy Error (eq. 6):
/// `mean ‖ns_u_n − P_n π̂_n‖² / var(π)` with `P_n = û_n û_nᵀ`; `ccl_p_times_pi_hat` holds
/// `P_n π̂_n` per row (see [`ccl_project`]).
pub fn ncce(
    ns_u: MatRef<'_, f64>,
    ccl_p_times_pi_hat: MatRef<'_, f64>,
    pi: MatRef<'_, f64>,
) -> Result<f64, Error> {
    normalised(["ns_u", "P pi_hat", "pi"], ns_u, ccl_p_times_pi_hat, pi)
}

/// Normalised Projected Policy Error (eq. 7): `mean ‖N_n π_n − N̂_n π_n‖² / var(u)`, with
/// the true policy `π`.
pub fn nppe(
    true_n_times_pi: MatRef<'_, f64>,
    learned_n_times_pi: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
) -> Result<f64, Error> {
    normalised(["N pi", "learned N pi", "u"], true_n_times_pi, learned_n_times_pi, u)
}

/// Normalised Projected Observation Error (eq. 8): `mean ‖ns_u_n − N̂_n ns_u_n‖² / var(u)`.
pub fn npoe(
    ns_u: MatRef<'_, f64>,
    learned_n_times_ns_u: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
) -> Result<f64, Error> {
    normalised(["ns_u", "learned N ns_u", "u"], ns_u, learned_n_times_ns_u, u)
}

/// The CCL projection `P v = û (ûᵀ v)` with `û = ns_u / ‖ns_u‖` (Howard et al. 2009),
/// written into `out`. A zero `ns_u` gives `P = 0`.
///
/// # Panics
/// If the three slices differ in length (a programming error, not a data error).
pub fn ccl_project(ns_u_row: &[f64], v: &[f64], out: &mut [f64]) {
    assert!(
        ns_u_row.len() == v.len() && v.len() == out.len(),
        "ccl_project: lengths differ ({}, {}, {})",
        ns_u_row.len(),
        v.len(),
        out.len()
    );
    let norm2: f64 = ns_u_row.iter().map(|a| a * a).sum();
    if norm2 == 0.0 {
        out.fill(0.0);
        return;
    }
    let dot: f64 = ns_u_row.iter().zip(v).map(|(a, b)| a * b).sum();
    let scale = dot / norm2;
    for (o, a) in out.iter_mut().zip(ns_u_row) {
        *o = scale * a;
    }
}

/// `N_n v_n` for every row `n` of `v`, with `projectors` holding one `q x q` matrix per
/// sample (the projected vectors the metrics take).
///
/// # Errors
/// [`Error::DimensionMismatch`] naming `projectors` when the stack does not hold one
/// `q x q` matrix per row of `v`.
pub fn project(projectors: StackRef<'_>, v: MatRef<'_, f64>) -> Result<Mat<f64>, Error> {
    let (n, q) = (v.nrows(), v.ncols());
    if projectors.len() != n || projectors.rows() != q || projectors.cols() != q {
        return Err(Error::DimensionMismatch {
            what: "projectors",
            expected_rows: n * q,
            expected_cols: q,
            found_rows: projectors.len() * projectors.rows(),
            found_cols: projectors.cols(),
        });
    }
    let mut out = Mat::zeros(n, q);
    for i in 0..n {
        let p = projectors.block(i);
        for a in 0..q {
            out[(i, a)] = (0..q).map(|b| p[a * q + b] * v[(i, b)]).sum();
        }
    }
    Ok(out)
}

/// `P_n v_n` for every row, `P_n = û_n û_nᵀ` from row `n` of `ns_u` ([`ccl_project`]).
fn ccl_project_rows(ns_u: MatRef<'_, f64>, v: MatRef<'_, f64>) -> Mat<f64> {
    let q = v.ncols();
    let (mut row, mut h, mut out) = (vec![0.0; q], vec![0.0; q], vec![0.0; q]);
    let mut projected = Mat::zeros(v.nrows(), q);
    for i in 0..v.nrows() {
        for a in 0..q {
            row[a] = ns_u[(i, a)];
            h[a] = v[(i, a)];
        }
        ccl_project(&row, &h, &mut out);
        for a in 0..q {
            projected[(i, a)] = out[a];
        }
    }
    projected
}

/// The ground truth a policy is scored against.
#[derive(Debug, Clone, Copy)]
pub struct PolicyTruth<'a> {
    /// `(N, q)` unconstrained policy `π(x_n)`.
    pub pi: MatRef<'a, f64>,
    /// `(N, q)` noise-free null-space component `N_n π(x_n)`.
    pub ns_u: MatRef<'a, f64>,
    /// True projectors `N_n`, one `q x q` matrix per sample; without them there is no nCPE.
    pub projectors: Option<StackRef<'a>>,
}

/// nUPE, nCPE and nCCE of one set of predictions.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PolicyScores {
    /// nUPE (eq. 4).
    pub nupe: f64,
    /// nCPE (eq. 5), when the true projectors are known.
    pub ncpe: Option<f64>,
    /// nCCE (eq. 6).
    pub ncce: f64,
}

/// Scores predictions `pi_hat` (`(N, q)`, one row per sample of `truth`).
///
/// # Errors
/// As the metrics: shapes that disagree (naming the argument), non-finite values, fewer
/// than two samples, a constant `pi`.
pub fn policy_scores(
    truth: &PolicyTruth<'_>,
    pi_hat: MatRef<'_, f64>,
) -> Result<PolicyScores, Error> {
    check_same_shape("pi_hat", truth.pi, pi_hat)?;
    let ncpe = match truth.projectors {
        Some(projectors) => {
            Some(ncpe(truth.ns_u, project(projectors, pi_hat)?.as_ref(), truth.pi)?)
        }
        None => None,
    };
    check_same_shape("ns_u", truth.pi, truth.ns_u)?;
    let ncce = ncce(truth.ns_u, ccl_project_rows(truth.ns_u, pi_hat).as_ref(), truth.pi)?;
    Ok(PolicyScores { nupe: nupe(truth.pi, pi_hat)?, ncpe, ncce })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use faer::mat;

    #[test]
    fn running_error_agrees_with_the_batch_metric_and_names_the_same_inputs() {
        // Values far from zero, where a one-pass variance done naively would lose digits.
        let a = Mat::from_fn(50, 3, |i, j| 1e3 + ((i * 7 + j * 3) % 11) as f64);
        let b = Mat::from_fn(50, 3, |i, j| a[(i, j)] + 0.1 * ((i + j) % 5) as f64 - 0.2);
        let u = Mat::from_fn(50, 3, |i, j| 1e4 + ((i * 5 + j) % 13) as f64 * 0.5);
        let mut running = RunningError::new(3);
        let row = |m: &Mat<f64>, i: usize| -> Vec<f64> { (0..3).map(|j| m[(i, j)]).collect() };
        for i in 0..50 {
            running.push(&row(&a, i), &row(&b, i), &row(&u, i));
        }
        let names = ["N pi", "learned N pi", "u"];
        let batch = nppe(a.as_ref(), b.as_ref(), u.as_ref()).unwrap();
        let streamed = running.value(names).unwrap();
        assert!((streamed - batch).abs() <= 1e-12 * batch, "{streamed:e} against {batch:e}");
        // The batch function's errors, for the same inputs.
        let mut one = RunningError::new(3);
        one.push(&row(&a, 0), &row(&b, 0), &row(&u, 0));
        assert_eq!(one.value(names), Err(Error::TooFewSamples { what: "N pi", found: 1 }));
        let mut flat = RunningError::new(3);
        for i in 0..3 {
            flat.push(&row(&a, i), &row(&b, i), &[1.0, 2.0, 3.0]);
        }
        assert_eq!(flat.value(names), Err(Error::ZeroVariance { what: "u" }));
        let mut huge = RunningError::new(1);
        huge.push(&[1e200], &[1.0], &[0.0]);
        huge.push(&[0.0], &[0.0], &[1.0]);
        assert_eq!(huge.value(names), Err(Error::Overflow { what: "N pi" }));
    }

    #[test]
    fn policy_scores_agree_with_the_metrics_on_projected_rows() {
        // Sample n is constrained along axis n % 2 of a 2-D action.
        let pi = mat![[1.0, 2.0], [-1.0, 0.5], [0.3, -2.0], [2.0, 1.0]];
        let pi_hat = mat![[0.9, 2.2], [-1.1, 0.4], [0.2, -1.5], [2.5, 0.5]];
        let mut blocks = Vec::new();
        let mut ns_u = Mat::zeros(4, 2);
        for i in 0..4 {
            let keep = [(i % 2) as f64, 1.0 - (i % 2) as f64];
            blocks.extend_from_slice(&[keep[0], 0.0, 0.0, keep[1]]);
            ns_u[(i, 0)] = keep[0] * pi[(i, 0)];
            ns_u[(i, 1)] = keep[1] * pi[(i, 1)];
        }
        let projectors = StackRef::new(&blocks, 4, 2, 2).unwrap();
        let truth =
            PolicyTruth { pi: pi.as_ref(), ns_u: ns_u.as_ref(), projectors: Some(projectors) };
        let s = policy_scores(&truth, pi_hat.as_ref()).unwrap();
        let npi = project(projectors, pi_hat.as_ref()).unwrap();
        // N = diag(keep) keeps one coordinate of pi_hat per row.
        assert_eq!(npi[(0, 0)], 0.0);
        assert_eq!(npi[(0, 1)], 2.2);
        assert_eq!(npi[(1, 0)], -1.1);
        assert_eq!(s.ncpe, Some(ncpe(ns_u.as_ref(), npi.as_ref(), pi.as_ref()).unwrap()));
        assert_eq!(s.nupe, nupe(pi.as_ref(), pi_hat.as_ref()).unwrap());
        // For a rank-1 null space P = N, so nCCE equals nCPE here.
        assert!((s.ncce - s.ncpe.unwrap()).abs() < 1e-15);
        let no_n = PolicyTruth { projectors: None, ..truth };
        assert_eq!(policy_scores(&no_n, pi_hat.as_ref()).unwrap().ncpe, None);
        let short = StackRef::new(&blocks[..12], 3, 2, 2).unwrap();
        assert!(matches!(
            project(short, pi_hat.as_ref()),
            Err(Error::DimensionMismatch { what: "projectors", .. })
        ));
    }

    #[test]
    fn total_variance_by_hand() {
        // Column 0: 1, 2, 3 -> var 1; column 1: 0, 0, 6 -> mean 2, var (4+4+16)/2 = 12.
        let d = mat![[1.0, 0.0], [2.0, 0.0], [3.0, 6.0]];
        assert!((total_variance(d.as_ref()).unwrap() - 13.0).abs() < 1e-14);
    }

    #[test]
    fn hand_computed_values() {
        let pi = mat![[1.0, 0.0], [0.0, 2.0], [-1.0, 0.0]];
        // var: col0 mean 0 -> (1+0+1)/2 = 1; col1 mean 2/3 -> (4/9+16/9+4/9)/2 = 4/3.
        let var = 1.0 + 4.0 / 3.0;
        let est = mat![[1.0, 1.0], [0.0, 2.0], [-1.0, 0.0]];
        let v = nupe(pi.as_ref(), est.as_ref()).unwrap();
        assert!((v - (1.0 / 3.0) / var).abs() < 1e-15);
        let v = npoe(pi.as_ref(), est.as_ref(), pi.as_ref()).unwrap();
        assert!((v - (1.0 / 3.0) / var).abs() < 1e-15);
    }

    /// Eq. 4-8: nUPE, nCPE, nCCE divide by the variance of `pi`, nPPE and nPOE by
    /// that of `u`, and the numerator is the mean squared distance of the first two.
    #[test]
    fn each_metric_divides_by_its_documented_normaliser() {
        let a = mat![[1.0, 0.0], [0.0, 2.0], [-1.0, 0.5]];
        let b = mat![[0.5, 0.0], [0.0, 1.0], [-1.0, 0.0]];
        let norm = mat![[3.0, 1.0], [0.0, -2.0], [1.0, 4.0]];
        let msd = mean_squared_distance(a.as_ref(), b.as_ref()).unwrap();
        let var = total_variance(norm.as_ref()).unwrap();
        let expect = msd / var;
        let (a, b, norm) = (a.as_ref(), b.as_ref(), norm.as_ref());
        let close = |v: f64| (v - expect).abs() < 1e-15 * expect;
        assert!(close(ncpe(a, b, norm).unwrap()));
        assert!(close(ncce(a, b, norm).unwrap()));
        assert!(close(nppe(a, b, norm).unwrap()));
        assert!(close(npoe(a, b, norm).unwrap()));
        // nUPE normalises by its first argument, pi.
        let upe = nupe(a, b).unwrap();
        assert!((upe - msd / total_variance(a).unwrap()).abs() < 1e-15 * upe);
        // A wrong-shaped normaliser is named.
        let short = mat![[1.0, 2.0], [3.0, 4.0]];
        assert!(matches!(
            nppe(a, b, short.as_ref()),
            Err(Error::DimensionMismatch { what: "u", found_rows: 2, .. })
        ));
    }

    #[test]
    fn ccl_projection_is_rank_one_projector() {
        let ns = [3.0, 4.0];
        let mut out = [0.0; 2];
        ccl_project(&ns, &[1.0, 0.0], &mut out);
        assert!((out[0] - 9.0 / 25.0).abs() < 1e-15 && (out[1] - 12.0 / 25.0).abs() < 1e-15);
        let mut twice = [0.0; 2];
        ccl_project(&ns, &out, &mut twice);
        assert!((twice[0] - out[0]).abs() < 1e-15 && (twice[1] - out[1]).abs() < 1e-15);
        ccl_project(&[0.0, 0.0], &[1.0, 2.0], &mut out);
        assert_eq!(out, [0.0, 0.0]);
    }

    #[test]
    fn errors_name_the_input() {
        let a = mat![[1.0, 0.0], [0.0, 1.0]];
        let b = mat![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(matches!(
            nupe(a.as_ref(), b.as_ref()),
            Err(Error::DimensionMismatch { what: "pi_hat", found_cols: 3, .. })
        ));
        let nan = mat![[f64::NAN, 0.0], [0.0, 1.0]];
        assert!(matches!(
            nupe(a.as_ref(), nan.as_ref()),
            Err(Error::NonFinite { what: "pi_hat", row: 0, col: 0 })
        ));
        let constant = mat![[1.0, 1.0], [1.0, 1.0]];
        assert!(matches!(
            nupe(constant.as_ref(), a.as_ref()),
            Err(Error::ZeroVariance { what: "pi" })
        ));
        let one = mat![[1.0, 1.0]];
        assert!(matches!(
            nupe(one.as_ref(), one.as_ref()),
            Err(Error::TooFewSamples { found: 1, .. })
        ));
    }

    #[test]
    fn overflow_is_an_error_not_a_spurious_score() {
        // Finite entries whose squares overflow: the variance is infinite, so the old
        // code returned msd / inf = 0, a "perfect" score.
        let huge = mat![[1e300, 0.0], [-1e300, 1.0]];
        let small = mat![[0.0, 0.0], [1.0, 1.0]];
        assert!(matches!(nupe(huge.as_ref(), huge.as_ref()), Err(Error::Overflow { what: "pi" })));
        // A finite variance but an overflowing distance.
        let far = mat![[1e300, 0.0], [1.0, -1e300]];
        assert!(matches!(
            nupe(small.as_ref(), far.as_ref()),
            Err(Error::Overflow { what: "pi_hat" })
        ));
        assert!(matches!(total_variance(huge.as_ref()), Err(Error::Overflow { .. })));
        assert!(matches!(
            mean_squared_distance(small.as_ref(), far.as_ref()),
            Err(Error::Overflow { what: "second argument" })
        ));
        let text = Error::Overflow { what: "pi" }.to_string();
        assert!(text.contains("pi") && text.contains("overflow"), "{text}");
        // The huge one is named, whichever side it is on.
        assert!(matches!(nupe(far.as_ref(), small.as_ref()), Err(Error::Overflow { what: "pi" })));
        let tiny = mat![[0.0, 0.0], [1e-160, 0.0]];
        let off = mat![[1.0, 0.0], [0.0, 0.0]];
        assert!(matches!(nupe(tiny.as_ref(), off.as_ref()), Err(Error::Overflow { what: "pi" })));
        // Large but representable values still give a number.
        let big = mat![[1e150, 0.0], [-1e150, 1.0]];
        assert!(nupe(big.as_ref(), big.as_ref()).unwrap() == 0.0);
    }
}
