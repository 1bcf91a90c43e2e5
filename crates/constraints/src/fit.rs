//! [`fit`]: from a [`Problem`] to a [`ConstraintModel`] and a [`FitReport`].

use std::time::Instant;

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use crate::al_newton::{self, AlSettings};
use crate::error::{Error, Result};
use crate::linalg::{sym_eigen, sym_eigenvalues, worse};
use crate::model::ConstraintModel;
use crate::params::{FitParams, Method};
use crate::problem::Problem;
use crate::spherical;

/// What the spectrum of `M` says about the uniqueness of the learned subspace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Identifiability {
    /// Eigenvalues of `M` below `null_tolerance * max` (whole task space).
    pub near_zero: usize,
    /// Directions of the task space that no `J_n` reaches (null space of `G`).
    pub unreached: usize,
    /// Dimension of the space the problem was solved in (`t - unreached` when restricted).
    pub solved_dimension: usize,
    /// Near-zero eigenvalues of `M` inside the solved space.
    pub near_zero_solved: usize,
    /// True when the `s`-dimensional minimising subspace is unique: at most `s` near-zero
    /// eigenvalues in the solved space, so the `(s+1)`-th eigenvalue is separated.
    pub unique: bool,
    /// Relative gap `(e_{s+1} - e_s) / e_max` of the solved space's spectrum.
    pub relative_gap: f64,
    /// One sentence for people.
    pub note: String,
}

/// Everything a user needs to judge a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// The learner.
    pub method: Method,
    /// Constraint rows `s` of the result.
    pub rows: usize,
    /// How `s` was chosen.
    pub rows_choice: String,
    /// Samples in the problem.
    pub samples: usize,
    /// AL-Newton: multiplier updates; spherical LM: rows searched; eigen: 0.
    pub outer_iterations: usize,
    /// AL-Newton: Newton steps; spherical LM: LM iterations; eigen: 0.
    pub inner_iterations: usize,
    /// AL-Newton: random restarts after a saddle; spherical LM: random starts in all.
    pub restarts: usize,
    /// `max |Lambda Lambda^T - I|`.
    pub max_constraint_violation: f64,
    /// Stationarity of the Lagrangian, `max |Lambda M + Z Lambda| / max |M|` with the
    /// method's multipliers `Z` (AL-Newton) or their least-squares estimate
    /// `Z = -Lambda M Lambda^T` (other methods).
    pub kkt_residual: f64,
    /// `E = 1/2 sum_n ||Lambda v_n||^2 = 1/2 tr(Lambda M Lambda^T)` (eq. 11-12).
    pub objective: f64,
    /// `2 E / tr(M)`: share of the energy of `v` the constraint rows see.
    pub normalised_error: f64,
    /// `(2 E - sum of the s smallest eigenvalues of M) / max eig`: zero at the global
    /// minimum (Ky Fan), positive otherwise.
    pub optimality_gap: f64,
    /// Eigenvalues of `M`, ascending (whole task space; the directions no `J_n` reaches
    /// are reported as exact zeros, which they are up to round-off).
    pub spectrum: Vec<f64>,
    /// Uniqueness of the answer.
    pub identifiability: Identifiability,
    /// Whether the documented final re-orthonormalisation ran.
    pub polished: bool,
    /// Wall time of the fit in seconds (from `M` to `Lambda`, spectra included).
    pub time_s: f64,
}

/// A learned constraint and its report.
#[derive(Debug, Clone)]
pub struct Fit {
    /// `Lambda`.
    pub model: ConstraintModel,
    /// How it went.
    pub report: FitReport,
}

/// Learns `Lambda` from `problem` (Section III).
///
/// # Requirements
/// At least one sample with `J u != 0`; `1 <= s < t`; at least `r - s` samples (`r` the
/// dimension of the reached space); [`Method::SphericalLm`] needs a problem built with
/// [`Problem::with_samples`].
///
/// # Identifiability
/// The problem is solved inside the range of `G = sum J_n J_n^T` (unless
/// `restrict_to_reach` is off): directions no `J_n` reaches do not change `A = Lambda J`
/// but, if picked as constraint rows, would make `A` rank-deficient.
pub fn fit(problem: &Problem, params: &FitParams) -> Result<Fit> {
    let start = Instant::now();
    let p = params.check()?.0;
    let t = problem.t();
    let n = problem.len();
    if n == 0 {
        return Err(Error::TooFewSamples { needed: 1, found: 0 });
    }
    if let Some(s) = p.rows {
        if s >= t {
            return Err(Error::InvalidRows { rows: s, t });
        }
    }
    // The inputs were checked finite, so a non-finite entry (inf, or NaN from inf - inf)
    // means a sum of squares overflowed. `norm_max` would skip a NaN: scan every entry.
    let all_finite = |a: &Mat<f64>| (0..a.ncols()).all(|j| a.col(j).iter().all(|v| v.is_finite()));
    let m = problem.m();
    if !all_finite(&m) {
        return Err(Error::Overflow { what: "M = sum v v^T (v = J u)" });
    }
    let m_max = m.norm_max();
    if m_max == 0.0 {
        return Err(Error::AllZeroActions { samples: n });
    }
    if p.restrict_to_reach && !problem.reach_is_finite() {
        return Err(Error::Overflow { what: "G = sum J J^T" });
    }
    if p.method == Method::SphericalLm && problem.samples().is_none() {
        return Err(Error::SamplesRequired { method: Method::SphericalLm.name() });
    }

    // basis of the reached space (columns), or the identity
    let (basis, unreached) = if p.restrict_to_reach {
        let (gw, gu) = problem.reach_eigen()?;
        let gmax = gw.last().copied().unwrap_or(0.0);
        let keep: Vec<usize> = (0..t).filter(|&i| gw[i] > p.null_tolerance * gmax).collect();
        // With `whiten`, basis column k is scaled by sqrt(g_max / g_k): the problem becomes
        // the generalised eigenproblem M x = e G x on range(G), so directions the Jacobians
        // barely reach (tiny g_k) are not mistaken for constraint rows.
        let b = Mat::from_fn(t, keep.len(), |i, j| {
            let w = if p.whiten_by_reach { (gmax / gw[keep[j]]).sqrt() } else { 1.0 };
            gu[(i, keep[j])] * w
        });
        (Some(b), t - keep.len())
    } else {
        (None, 0)
    };
    let rdim = t - unreached;
    // s must leave at least one reached direction free; otherwise fall back to the whole space
    let (basis, unreached, rdim) = match (basis, p.rows) {
        (Some(_), Some(s)) if s >= rdim => (None, 0, t),
        (b, _) => (b, unreached, rdim),
    };
    let m_r = match &basis {
        Some(b) => b.transpose() * &m * b,
        None => m.clone(),
    };
    // eigenvectors only for the closed form (`u_r` is empty for the other methods)
    let (w_r, u_r) = if p.method == Method::Eigen {
        sym_eigen(m_r.as_ref())?
    } else {
        (sym_eigenvalues(m_r.as_ref())?, Mat::zeros(0, 0))
    };
    // Spectrum of M: v_n lies in range(J_n), so M = B M_r B^T and its eigenvalues are those
    // of M_r plus exact zeros for the unreached directions (one EVD saved).
    let spectrum: Vec<f64> = if basis.is_some() {
        let mut all: Vec<f64> = std::iter::repeat_n(0.0, t - w_r.len())
            .chain(w_r.iter().map(|&e| e.max(0.0)))
            .collect();
        all.sort_by(f64::total_cmp);
        all
    } else {
        sym_eigenvalues(m.as_ref())?
    };
    let e_max = spectrum.last().copied().unwrap_or(0.0).max(f64::MIN_POSITIVE);
    let near_zero = spectrum.iter().filter(|&&e| e <= p.null_tolerance * e_max).count();
    let w_max = w_r.last().copied().unwrap_or(0.0).max(f64::MIN_POSITIVE);
    let near_zero_solved = w_r.iter().filter(|&&e| e <= p.null_tolerance * w_max).count();
    if near_zero_solved >= rdim {
        return Err(Error::AllZeroActions { samples: n });
    }

    // rows
    let (s, rows_choice) = match p.rows {
        Some(s) => (s, format!("given: s = {s}")),
        None if p.method == Method::SphericalLm => (0, String::new()),
        None => choose_rows(&w_r, p.rows_tolerance),
    };
    if p.method != Method::SphericalLm || p.rows.is_some() {
        if s == 0 || s >= t {
            return Err(Error::InvalidRows { rows: s, t });
        }
        if n < rdim - s.min(rdim) {
            return Err(Error::TooFewSamples { needed: rdim - s, found: n });
        }
    }

    let scale = m_r.norm_max();
    let m_scaled = Mat::from_fn(rdim, rdim, |i, j| m_r[(i, j)] / scale);
    let (lam_r, z, outer, inner, restarts, polished, rows_choice) = match p.method {
        Method::Eigen => {
            let lam = Mat::from_fn(s, rdim, |i, j| u_r[(j, i)]);
            let z = ls_multipliers(m_scaled.as_ref(), &lam);
            (lam, z, 0, 0, 0, false, rows_choice)
        }
        Method::AlNewton => {
            let set = AlSettings {
                max_outer: p.max_outer_iterations,
                max_inner: p.max_inner_iterations,
                ctol: p.constraint_tolerance,
                gtol: p.stationarity_tolerance,
                rho: p.penalty,
            };
            let floor: f64 = w_r[..s].iter().sum::<f64>() / scale;
            let mut restarts = 0;
            let mut total_outer = 0;
            let mut total_inner = 0;
            let mut seed = p.seed;
            let best = loop {
                let lam0 = al_newton::random_start(s, rdim, seed);
                let out = al_newton::solve(m_scaled.as_ref(), lam0, &set)?;
                total_outer += out.outer;
                total_inner += out.inner;
                let f = trace_quadratic(m_scaled.as_ref(), &out.lambda);
                // saddle (non-minimal KKT point): Ky Fan says the minimum is `floor`
                if f - floor <= 1e-9 || restarts >= p.max_restarts {
                    break out;
                }
                restarts += 1;
                seed = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
            };
            let mut lam = best.lambda;
            if p.polish {
                reorthonormalise(&mut lam);
            }
            (lam, best.z, total_outer, total_inner, restarts, p.polish, rows_choice)
        }
        Method::SphericalLm => {
            let v = problem
                .samples()
                .ok_or(Error::SamplesRequired { method: Method::SphericalLm.name() })?;
            let v_r = match &basis {
                Some(b) => v * b,
                None => v.to_owned(),
            };
            let out = spherical::fit(
                v_r.as_ref(),
                p.rows,
                problem.action_variance(),
                &p.spherical,
                p.seed,
            )?;
            let s_found = out.lambda.nrows();
            if s_found == 0 {
                return Err(Error::AllZeroActions { samples: n });
            }
            let choice = match p.rows {
                Some(_) => rows_choice,
                None => format!(
                    "spherical LM added rows while its normalised error improved (toolbox rule): s = {s_found}, errors {:?}",
                    out.nmse
                ),
            };
            let z = ls_multipliers(m_scaled.as_ref(), &out.lambda);
            (out.lambda, z, s_found, out.iterations, out.starts, false, choice)
        }
    };
    let s = lam_r.nrows();

    // report quantities in the solved space (M = B M_r B^T, so they equal the full ones)
    let violation_solved = orthonormality_error(&lam_r);
    let kkt = kkt_residual(m_scaled.as_ref(), &lam_r, &z);
    let two_e_solved = trace_quadratic(m_r.as_ref(), &lam_r);
    let trace_m: f64 = (0..t).map(|i| m[(i, i)]).sum();
    let floor: f64 = w_r[..s.min(rdim)].iter().sum();
    let mut lambda = match &basis {
        Some(b) => &lam_r * b.transpose(),
        None => lam_r,
    };
    if p.whiten_by_reach && basis.is_some() {
        // rows of Y B^T span the answer but are not orthonormal: (L L^T)^{-1/2} L
        let (w, u) = crate::linalg::sym_eigen((&lambda * lambda.transpose()).as_ref())?;
        let inv_sqrt = Mat::from_fn(s, s, |i, j| {
            (0..s).map(|k| u[(i, k)] * u[(j, k)] / w[k].max(f64::MIN_POSITIVE).sqrt()).sum::<f64>()
        });
        lambda = inv_sqrt * lambda;
        reorthonormalise(&mut lambda);
    }
    let violation = orthonormality_error(&lambda);
    let two_e = trace_quadratic(m.as_ref(), &lambda);
    let relative_gap = if s < rdim { (w_r[s] - w_r[s - 1]) / w_max } else { 0.0 };
    let unique = near_zero_solved <= s;
    let mut note = String::new();
    if near_zero > s {
        note.push_str(&format!("M has {near_zero} near-zero eigenvalues for s = {s} rows; "));
        if unreached > 0 {
            note.push_str(&format!(
                "{unreached} of them are directions no J_n reaches, projected out (solved in the {rdim}-dimensional reached space); "
            ));
        }
    }
    if unique {
        note.push_str("the constraint subspace is unique");
    } else {
        note.push_str(&format!(
            "{near_zero_solved} near-zero eigenvalues remain in the solved space for s = {s}: the subspace is NOT unique, any {s} of those directions fit the data equally well"
        ));
    }
    let identifiability = Identifiability {
        near_zero,
        unreached,
        solved_dimension: rdim,
        near_zero_solved,
        unique,
        relative_gap,
        note,
    };
    let report = FitReport {
        method: p.method,
        rows: s,
        rows_choice,
        samples: n,
        outer_iterations: outer,
        inner_iterations: inner,
        restarts,
        max_constraint_violation: worse(violation, violation_solved),
        kkt_residual: kkt,
        objective: 0.5 * two_e,
        normalised_error: two_e / trace_m,
        optimality_gap: (two_e_solved - floor) / w_max,
        spectrum,
        identifiability,
        polished,
        time_s: start.elapsed().as_secs_f64(),
    };
    Ok(Fit { model: ConstraintModel::new(lambda)?, report })
}

// The report's products of the small s x r `Lambda` are summed in place: as faer products
// each allocated its result, and together they took 2.4 of a closed-form fit's 15.5 µs.

/// `lambda_i^T M lambda_j` (rows `i`, `j` of `lam`).
fn row_form(m: MatRef<'_, f64>, lam: &Mat<f64>, i: usize, j: usize) -> f64 {
    let r = lam.ncols();
    (0..r).map(|k| lam[(i, k)] * (0..r).map(|l| m[(k, l)] * lam[(j, l)]).sum::<f64>()).sum()
}

/// `tr(Lambda M Lambda^T)`.
fn trace_quadratic(m: MatRef<'_, f64>, lam: &Mat<f64>) -> f64 {
    (0..lam.nrows()).map(|i| row_form(m, lam, i, i)).sum()
}

/// Least-squares multipliers of a point with orthonormal rows: `Z = -Lambda M Lambda^T`
/// (symmetrised).
fn ls_multipliers(m: MatRef<'_, f64>, lam: &Mat<f64>) -> Mat<f64> {
    let s = lam.nrows();
    Mat::from_fn(s, s, |i, j| -0.5 * (row_form(m, lam, i, j) + row_form(m, lam, j, i)))
}

/// `max |Lambda Lambda^T - I|`.
fn orthonormality_error(lam: &Mat<f64>) -> f64 {
    let (s, r) = (lam.nrows(), lam.ncols());
    let mut e = 0.0;
    for i in 0..s {
        for j in 0..=i {
            let d: f64 = (0..r).map(|k| lam[(i, k)] * lam[(j, k)]).sum();
            e = worse(e, d - if i == j { 1.0 } else { 0.0 });
        }
    }
    e
}

/// `max |Lambda M + Z Lambda|`, the stationarity of the Lagrangian.
fn kkt_residual(m: MatRef<'_, f64>, lam: &Mat<f64>, z: &Mat<f64>) -> f64 {
    let (s, r) = (lam.nrows(), lam.ncols());
    let mut e = 0.0;
    for i in 0..s {
        for k in 0..r {
            let g = (0..r).map(|l| lam[(i, l)] * m[(l, k)]).sum::<f64>()
                + (0..s).map(|j| z[(i, j)] * lam[(j, k)]).sum::<f64>();
            e = worse(e, g);
        }
    }
    e
}

/// `Lambda <- (I - c/2 + 3c^2/8) Lambda` with `c = Lambda Lambda^T - I`, twice: the
/// series of `(Lambda Lambda^T)^{-1/2} Lambda`, which maps rows off by `|c| ~ 1e-14` to
/// orthonormality at round-off while moving them by `O(|c|)`.
fn reorthonormalise(lam: &mut Mat<f64>) {
    const S: usize = 6;
    const R: usize = 12;
    let (s, r) = (lam.nrows(), lam.ncols());
    if s > S || r > R {
        for _ in 0..2 {
            let c = &*lam * lam.transpose() - Mat::<f64>::identity(s, s);
            let f = Mat::<f64>::identity(s, s) - &c * 0.5 + &c * &c * 0.375;
            *lam = f * &*lam;
        }
        return;
    }
    // the same on the stack (the fit's small sizes): no allocation
    let mut l = [[0.0f64; R]; S];
    for (i, row) in l.iter_mut().enumerate().take(s) {
        for (k, x) in row.iter_mut().enumerate().take(r) {
            *x = lam[(i, k)];
        }
    }
    for _ in 0..2 {
        let mut c = [[0.0f64; S]; S];
        for i in 0..s {
            for j in 0..=i {
                let d: f64 =
                    (0..r).map(|k| l[i][k] * l[j][k]).sum::<f64>() - if i == j { 1.0 } else { 0.0 };
                c[i][j] = d;
                c[j][i] = d;
            }
        }
        let mut f = [[0.0f64; S]; S];
        for i in 0..s {
            for j in 0..s {
                let cc: f64 = (0..s).map(|k| c[i][k] * c[k][j]).sum();
                f[i][j] = if i == j { 1.0 } else { 0.0 } - 0.5 * c[i][j] + 0.375 * cc;
            }
        }
        let mut out = [[0.0f64; R]; S];
        for i in 0..s {
            for k in 0..r {
                out[i][k] = (0..s).map(|j| f[i][j] * l[j][k]).sum();
            }
        }
        l = out;
    }
    for (i, row) in l.iter().enumerate().take(s) {
        for (k, x) in row.iter().enumerate().take(r) {
            lam[(i, k)] = *x;
        }
    }
}

/// `s` from the spectrum `w` (ascending) of `M`: the largest `s` whose normalised error
/// `sum_{k<=s} w_k / sum w` is below `tol`; if none is, the largest gap of `log w`.
fn choose_rows(w: &[f64], tol: f64) -> (usize, String) {
    let total: f64 = w.iter().map(|x| x.max(0.0)).sum();
    let mut cum = 0.0;
    let mut s = 0;
    for (k, &x) in w.iter().enumerate().take(w.len() - 1) {
        cum += x.max(0.0);
        if cum / total <= tol {
            s = k + 1;
        }
    }
    if s > 0 {
        let err = w[..s].iter().map(|x| x.max(0.0)).sum::<f64>() / total;
        return (s, format!("chosen: largest s with normalised error sum_(k<=s) e_k / tr(M) <= {tol:e} (s = {s}, error {err:.3e})"));
    }
    let floor = f64::MIN_POSITIVE;
    let mut best = (1, f64::NEG_INFINITY);
    for k in 0..w.len() - 1 {
        let gap = (w[k + 1].max(floor)).ln() - (w[k].max(floor)).ln();
        if gap > best.1 {
            best = (k + 1, gap);
        }
    }
    (best.0, format!("chosen: no s has normalised error <= {tol:e}; s = {} at the largest gap of log eigenvalues", best.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_from_spectrum() {
        let (s, how) = choose_rows(&[1e-20, 2e-19, 1e-18, 0.5, 1.0, 2.0], 1e-6);
        assert_eq!(s, 3);
        assert!(how.contains("normalised error"));
        let (s, how) = choose_rows(&[0.01, 0.02, 10.0, 11.0], 1e-6);
        assert_eq!(s, 2);
        assert!(how.contains("gap"));
    }

    #[test]
    fn reorthonormalise_reaches_round_off() {
        let mut lam = Mat::from_fn(2, 4, |i, j| {
            if i == j {
                1.0 + 1e-9
            } else if j == 3 {
                1e-9
            } else {
                0.0
            }
        });
        reorthonormalise(&mut lam);
        let c = &lam * lam.transpose() - Mat::<f64>::identity(2, 2);
        assert!(c.norm_max() < 1e-15);
    }
}
