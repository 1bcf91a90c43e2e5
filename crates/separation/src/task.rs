//! The known-Jacobian estimator: `Lambda J u = b`, with `b` smooth in time.
//!
//! # Model
//! With `A_n = Lambda J_n` and `u_n = A_n^+ b_n + N_n pi_n`, the constrained rows see only
//! the task: `Lambda v_n = b_n`, `v_n = J_n u_n`, because `A_n N_n = 0`. Within a window
//! `W` of consecutive samples of one demonstration, `b` is modelled as a polynomial of
//! degree `p` in time, `b_n = C_W phi(t_n)`. Minimising `sum_n |Lambda v_n - C_W phi(t_n)|^2`
//! over every `C_W` in closed form leaves `E(Lambda) = sum_n |Lambda ṽ_n|^2 =
//! tr(Lambda M̃ Lambda^T)`, `M̃ = sum_n ṽ_n ṽ_n^T`, `ṽ` being `v` with its polynomial
//! trend removed window by window: the objective of Section III on detrended task
//! velocities. The minimisers with orthonormal rows span the `s` smallest eigenvectors of
//! `M̃` (Ky Fan); they are taken in the metric of `G = sum_n J_n J_n^T`, restricted to its
//! range, so that directions no `J_n` reaches are never chosen. Then `ŵ_n = N̂_n u_n`.
//!
//! For the true `Lambda`, `Lambda ṽ_n` is the part of `b` a polynomial misses: zero for a
//! task velocity that is polynomial over each window (a constant push, a drift), small
//! for a smooth one. The null-space part `J w` is not polynomial over a window (it
//! circles, reaches, turns), so `M̃` keeps its directions.
//!
//! # Reference
//! SPEC section 9; the eigenvector solution of the constraint objective, Armesto et al.
//! (ICRA 2017, eq. 11-12; IJRR 2018).

use faer::{Mat, MatRef, Side};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Eigenvalues of `G` below this fraction of the largest are directions no `J_n` reaches.
/// Not round-off: a barely reached direction, whitened, becomes a row whose `J_n^T x` is
/// tiny and of arbitrary direction, and projecting it out takes a random part of `w`.
const REACH_TOLERANCE: f64 = 1e-6;
/// A task direction whose share of the raw `sum_n v_n v_n^T` (whitened) is below this is
/// one the data never excite.
const UNEXCITED: f64 = 1e-10;

/// The fit of one constraint set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskVelocityFit {
    /// Learned `Lambda` (`s x t`, row-major, orthonormal rows).
    pub lambda: Vec<f64>,
    /// Rows `s`.
    pub rows: usize,
    /// Task dimension `t`.
    pub t: usize,
    /// Eigenvalues of `M̃` in the metric of `G`, ascending, divided by their sum: the
    /// first `rows` are the objective's, a gap after them says the split is clear.
    pub spectrum: Vec<f64>,
    /// `E(Lambda) / sum_n |ṽ_n|^2`.
    pub objective: f64,
}

/// Samples `idx` (ascending) split into demonstrations: a new one starts where the
/// indices jump or the time does not increase.
pub(crate) fn demonstrations(idx: &[usize], t: Option<&[f64]>) -> Vec<Vec<usize>> {
    let mut out: Vec<Vec<usize>> = Vec::new();
    for (k, &i) in idx.iter().enumerate() {
        let new = k == 0 || idx[k - 1] + 1 != i || t.is_some_and(|t| t[i] <= t[idx[k - 1]]);
        if new {
            out.push(Vec::new());
        }
        if let Some(last) = out.last_mut() {
            last.push(i);
        }
    }
    out
}

/// Windows of `window` samples; a short remainder joins the window before it.
pub(crate) fn windows(demo: &[usize], window: usize) -> Vec<&[usize]> {
    let mut out: Vec<&[usize]> = demo.chunks(window).collect();
    if out.len() > 1 && out.last().is_some_and(|w| w.len() < window / 2) {
        let n = out.len();
        let start = demo.len() - out[n - 1].len() - out[n - 2].len();
        out.truncate(n - 2);
        out.push(&demo[start..]);
    }
    out
}

/// Removes from the rows `v[k]` (each of length `t`) their least-squares polynomial of
/// degree `degree` in `times` (orthonormal basis by modified Gram-Schmidt, twice).
pub(crate) fn detrend(v: &mut [Vec<f64>], times: &[f64], degree: usize) {
    let len = times.len();
    let (lo, hi) =
        times.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
    let mid = 0.5 * (lo + hi);
    let half = if hi > lo { 0.5 * (hi - lo) } else { 1.0 };
    let tau: Vec<f64> = times.iter().map(|x| (x - mid) / half).collect();
    let mut basis: Vec<Vec<f64>> = Vec::new();
    for d in 0..=degree.min(len.saturating_sub(1)) {
        let mut b: Vec<f64> = tau.iter().map(|x| x.powi(d as i32)).collect();
        for _ in 0..2 {
            for e in &basis {
                let c: f64 = b.iter().zip(e).map(|(x, y)| x * y).sum();
                b.iter_mut().zip(e).for_each(|(x, y)| *x -= c * y);
            }
        }
        let norm = b.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 1e-12 {
            b.iter_mut().for_each(|x| *x /= norm);
            basis.push(b);
        }
    }
    let t = v.first().map_or(0, Vec::len);
    for col in 0..t {
        for e in &basis {
            let c: f64 = v.iter().zip(e).map(|(row, x)| row[col] * x).sum();
            v.iter_mut().zip(e).for_each(|(row, x)| row[col] -= c * x);
        }
    }
}

/// Fits `Lambda` of one constraint set from its samples `idx` (ascending).
pub(crate) fn fit_group(
    jacobian: &nullspace_data::Stack,
    u: MatRef<'_, f64>,
    time: Option<&[f64]>,
    idx: &[usize],
    params: &crate::SeparationParams,
    group: i64,
) -> Result<TaskVelocityFit> {
    let (t, q) = (jacobian.rows(), jacobian.cols());
    let needed = params.degree + 2;
    if idx.len() < needed {
        return Err(Error::TooFewSamples {
            group,
            samples: idx.len(),
            what: "polynomial task model",
            needed,
        });
    }
    let mut m = Mat::<f64>::zeros(t, t);
    let mut m_raw = Mat::<f64>::zeros(t, t);
    let mut g = Mat::<f64>::zeros(t, t);
    let mut total = 0.0;
    for demo in demonstrations(idx, time) {
        for w in windows(&demo, params.window) {
            let mut v: Vec<Vec<f64>> = w
                .iter()
                .map(|&n| {
                    let j = jacobian.matrix(n);
                    (0..t).map(|r| (0..q).map(|c| j[r * q + c] * u[(n, c)]).sum()).collect()
                })
                .collect();
            let times: Vec<f64> = match time {
                Some(time) => w.iter().map(|&n| time[n]).collect(),
                None => w.iter().map(|&n| n as f64).collect(),
            };
            for row in &v {
                for a in 0..t {
                    for b in 0..t {
                        m_raw[(a, b)] += row[a] * row[b];
                    }
                }
            }
            detrend(&mut v, &times, params.degree);
            for row in &v {
                for a in 0..t {
                    for b in 0..t {
                        m[(a, b)] += row[a] * row[b];
                    }
                }
                total += row.iter().map(|x| x * x).sum::<f64>();
            }
        }
        for &n in &demo {
            let j = jacobian.matrix(n);
            for a in 0..t {
                for b in 0..t {
                    g[(a, b)] += (0..q).map(|c| j[a * q + c] * j[b * q + c]).sum::<f64>();
                }
            }
        }
    }
    solve(&m, &m_raw, &g, total, params, group)
}

/// Whitened basis of the task directions the Jacobians reach: columns `R_i / sqrt(d_i)`
/// for the eigenpairs of `G = sum_n J_n J_n^T` above [`REACH_TOLERANCE`] of the largest.
pub(crate) fn whitened_basis(g: &Mat<f64>, group: i64) -> Result<Mat<f64>> {
    let t = g.nrows();
    let eig_g = g
        .as_ref()
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| Error::Factorisation { group, what: "eigendecomposition of sum J J^T" })?;
    let top = (0..t).map(|i| eig_g.S()[i]).fold(0.0, f64::max);
    let reach: Vec<usize> = (0..t).filter(|&i| eig_g.S()[i] > REACH_TOLERANCE * top).collect();
    Ok(Mat::from_fn(t, reach.len(), |a, k| eig_g.U()[(a, reach[k])] / eig_g.S()[reach[k]].sqrt()))
}

/// The eigen part shared by both known-Jacobian estimators: the `Lambda` with orthonormal
/// rows minimising `tr(Lambda M Lambda^T)` in the metric of `G = sum_n J_n J_n^T`
/// restricted to its range, the rows taken up to the spectrum's gap and ordered inside
/// the near-null block by `m_raw`. `total` normalises the objective.
pub(crate) fn solve(
    m: &Mat<f64>,
    m_raw: &Mat<f64>,
    g: &Mat<f64>,
    total: f64,
    params: &crate::SeparationParams,
    group: i64,
) -> Result<TaskVelocityFit> {
    let t = m.nrows();
    let basis = whitened_basis(g, group)?;
    let r = basis.ncols();
    let c = basis.transpose() * m * &basis;
    let eig_c = c.as_ref().self_adjoint_eigen(Side::Lower).map_err(|_| Error::Factorisation {
        group,
        what: "eigendecomposition of the detrended M",
    })?;
    let mu: Vec<f64> = (0..r).map(|i| eig_c.S()[i].max(0.0)).collect();
    let sum: f64 = mu.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let spectrum: Vec<f64> = mu.iter().map(|x| x / sum).collect();
    // The near-null block of the detrended problem: every direction up to the gap. With
    // `s` asked, the block can hold more than the constraint: directions the data never
    // excite (harmless, see `largest_gap`) and slow null-space motion the detrending
    // emptied (harmful). The raw `sum_n v_n v_n^T` tells them apart: within the block the
    // rows are taken in ascending raw energy, the `s` asked and then any further one the
    // raw data do not move along either.
    let block = match params.rows {
        Some(s) if s >= r => return Err(Error::TooManyRows { group, rows: s, reachable: r }),
        Some(s) => largest_gap(&spectrum, s),
        None => largest_gap(&spectrum, 1),
    };
    let z = eig_c.U().subcols(0, block).to_owned();
    let c_raw = basis.transpose() * m_raw * &basis;
    let trace: f64 = (0..r).map(|i| c_raw[(i, i)]).sum::<f64>().max(f64::MIN_POSITIVE);
    let in_block = z.transpose() * &c_raw * &z;
    let eig_z = in_block
        .as_ref()
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| Error::Factorisation { group, what: "eigendecomposition of the raw M" })?;
    let asked = params.rows.unwrap_or(block);
    let rows = (asked..block).find(|&k| eig_z.S()[k] / trace > UNEXCITED).unwrap_or(block);
    // Rows: mapped back to the task space, then orthonormalised (same span).
    let x = &basis * &z * eig_z.U().subcols(0, rows);
    let mut lambda: Vec<Vec<f64>> = Vec::with_capacity(rows);
    for k in 0..rows {
        let mut row: Vec<f64> = (0..t).map(|a| x[(a, k)]).collect();
        for _ in 0..2 {
            for e in &lambda {
                let d: f64 = row.iter().zip(e).map(|(a, b)| a * b).sum();
                row.iter_mut().zip(e).for_each(|(a, b)| *a -= d * b);
            }
        }
        let norm = row.iter().map(|a| a * a).sum::<f64>().sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(Error::Factorisation { group, what: "orthonormalising Lambda" });
        }
        row.iter_mut().for_each(|a| *a /= norm);
        lambda.push(row);
    }
    let mut objective = 0.0;
    for a in 0..t {
        for b in 0..t {
            let l: f64 = lambda.iter().map(|row| row[a] * row[b]).sum();
            objective += l * m[(a, b)];
        }
    }
    Ok(TaskVelocityFit {
        lambda: lambda.concat(),
        rows,
        t,
        spectrum,
        objective: if total > 0.0 { objective / total } else { 0.0 },
    })
}

/// `s` in `at_least..len` maximising `spectrum[s] / spectrum[s - 1]`, both floored at
/// round-off.
///
/// More rows than the constraint has are harmless here when the extra directions are
/// null too: a task direction `d` with `d^T J_n u_n = 0` for every sample (one the data
/// never excite) adds a row `J_n^T d` orthogonal to `w_n`, so `N̂_n w_n = w_n` still. The
/// wiping data have one such direction; taking the rows up to the gap keeps it from
/// displacing a true row, which a fixed `s` would let it do.
fn largest_gap(spectrum: &[f64], at_least: usize) -> usize {
    // The spectrum sums to 1: below this it is round-off, and ratios of round-off are noise.
    let floor = 1e-14;
    (at_least.max(1)..spectrum.len())
        .max_by(|&a, &b| {
            let ra = spectrum[a] / spectrum[a - 1].max(floor);
            let rb = spectrum[b] / spectrum[b - 1].max(floor);
            ra.total_cmp(&rb)
        })
        .unwrap_or(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demonstrations_split_at_jumps_and_time_resets() {
        let t = [0.0, 0.1, 0.2, 0.0, 0.1, 5.0, 6.0];
        let d = demonstrations(&[0, 1, 2, 3, 4, 6], Some(&t));
        assert_eq!(d, vec![vec![0, 1, 2], vec![3, 4], vec![6]]);
        assert_eq!(demonstrations(&[0, 1, 2, 3], None), vec![vec![0, 1, 2, 3]]);
    }

    #[test]
    fn windows_fold_a_short_remainder_into_the_last() {
        let demo: Vec<usize> = (0..23).collect();
        let w = windows(&demo, 10);
        assert_eq!(w.iter().map(|w| w.len()).collect::<Vec<_>>(), vec![10, 13]);
        let w = windows(&demo, 8);
        assert_eq!(w.iter().map(|w| w.len()).collect::<Vec<_>>(), vec![8, 8, 7]);
    }

    #[test]
    fn detrend_removes_a_polynomial_and_keeps_what_is_orthogonal() {
        let times: Vec<f64> = (0..20).map(|k| k as f64 * 0.1).collect();
        let mut v: Vec<Vec<f64>> =
            times.iter().map(|&x| vec![1.0 - 2.0 * x + 0.5 * x * x * x, 3.0]).collect();
        detrend(&mut v, &times, 3);
        assert!(v.iter().flatten().all(|x| x.abs() < 1e-12));
        let mut s: Vec<Vec<f64>> = times.iter().map(|&x| vec![(9.0 * x).sin()]).collect();
        detrend(&mut s, &times, 1);
        assert!(s.iter().map(|r| r[0] * r[0]).sum::<f64>() > 1.0);
    }

    #[test]
    fn largest_gap_finds_the_jump() {
        assert_eq!(largest_gap(&[1e-20, 2e-20, 1e-19, 0.3, 0.7], 1), 3);
        assert_eq!(largest_gap(&[0.0, 0.5, 0.5], 1), 1);
        // Round-off ratios do not count: 1e-9 over 0 is no gap, 0.4 over 1e-9 is.
        assert_eq!(largest_gap(&[0.0, 1e-9, 0.4, 0.6], 1), 2);
        assert_eq!(largest_gap(&[0.0, 1e-9, 0.4, 0.6], 3), 3);
    }
}
