//! The literature baseline \[18\] (Lin, Howard and Vijayakumar, ICRA 2015), as the CCL
//! toolbox learns a state-independent `Lambda`:
//!
//! - rows are found one at a time; row `k` is a unit vector `alpha(theta)` written in
//!   spherical coordinates with its first `k-1` components zero (the toolbox fixes the
//!   first `k-1` angles at `pi/2`), expressed in a rotated frame `R` whose rows `k..r`
//!   span the complement of the rows found so far: `lambda_k = R^T alpha`;
//! - the residuals are `r_n = lambda_k . v_n` with `v_n = J_n u_n`, minimised by
//!   Levenberg-Marquardt with Fletcher's rule for the damping (Marquardt scaling
//!   `D = diag(J^T J)`), from random angles in `[0, 1)`, with restarts;
//! - after row `k`, `R <- Q R` where `Q^T = G_{r-1} ... G_k` is the product of Givens
//!   rotations that maps `e_k` to `alpha` (so row `k` of the new `R` is `lambda_k`);
//! - with `s` unknown, rows are added until the normalised error
//!   `mean(r_n^2) / var(u)` stops improving (and exceeds 1e-3), the toolbox's rule.
//!
//! Differences to the toolbox, each in the method's favour: the Jacobian of the
//! residuals is analytic (the toolbox uses forward differences), it is re-evaluated at
//! every accepted point (the toolbox's lags one iteration behind), and the leading
//! components of `alpha` are exact zeros rather than `cos(pi/2) ~ 6e-17`.

use faer::{Mat, MatRef};
use rand::{Rng, SeedableRng};

use crate::error::Result;
use crate::linalg::sym_eigen;
use crate::params::SphericalLmParams;

/// Outcome of the spherical LM fit in an `r`-dimensional space.
#[derive(Debug, Clone)]
pub(crate) struct LmOutcome {
    pub lambda: Mat<f64>,
    pub iterations: usize,
    pub starts: usize,
    /// Normalised error of each accepted row count.
    pub nmse: Vec<f64>,
}

/// Unit vector of dimension `m = w.len() + 1` from spherical angles `w`.
fn unit_vector(w: &[f64], out: &mut [f64]) {
    let m = out.len();
    let mut prod = 1.0;
    for i in 0..m - 1 {
        out[i] = prod * w[i].cos();
        prod *= w[i].sin();
    }
    out[m - 1] = prod;
}

/// `d alpha / d w_j` into `out[j * m ..]`.
fn unit_vector_jacobian(w: &[f64], out: &mut [f64]) {
    let p = w.len();
    let m = p + 1;
    for j in 0..p {
        for i in 0..m {
            // alpha_i = prod_{l<i} sin w_l * (cos w_i if i < p)
            let v = if j > i {
                0.0
            } else {
                let mut prod = 1.0;
                for (l, wl) in w.iter().enumerate().take(i) {
                    prod *= if l == j { wl.cos() } else { wl.sin() };
                }
                if i < p {
                    if i == j {
                        -prod * w[i].sin()
                    } else {
                        prod * w[i].cos()
                    }
                } else {
                    prod
                }
            };
            out[j * m + i] = v;
        }
    }
}

/// Residuals `r_n = alpha(w) . y_n` where `y_n` are the last `m` components of the
/// rotated samples.
struct RowProblem<'a> {
    /// rotated samples, `N x r`
    y: &'a Mat<f64>,
    k: usize,
    alpha: Vec<f64>,
    dalpha: Vec<f64>,
}

impl RowProblem<'_> {
    fn m(&self) -> usize {
        self.y.ncols() - self.k
    }

    fn residuals(&mut self, w: &[f64], r: &mut [f64]) -> f64 {
        unit_vector(w, &mut self.alpha);
        let k = self.k;
        let mut ss = 0.0;
        for (n, rn) in r.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, a) in self.alpha.iter().enumerate() {
                acc += a * self.y[(n, k + i)];
            }
            *rn = acc;
            ss += acc * acc;
        }
        ss
    }

    /// `A = J^T J`, `g = J^T r` of the residual Jacobian at `w`.
    fn normal_equations(
        &mut self,
        w: &[f64],
        r: &[f64],
        a: &mut Mat<f64>,
        g: &mut [f64],
        jrow: &mut [f64],
    ) {
        let (p, m, k) = (w.len(), self.m(), self.k);
        unit_vector_jacobian(w, &mut self.dalpha);
        a.fill(0.0);
        g.fill(0.0);
        for (n, rn) in r.iter().enumerate() {
            for j in 0..p {
                let mut acc = 0.0;
                for i in 0..m {
                    acc += self.dalpha[j * m + i] * self.y[(n, k + i)];
                }
                jrow[j] = acc;
            }
            for j in 0..p {
                g[j] += jrow[j] * rn;
                for l in 0..=j {
                    a[(j, l)] += jrow[j] * jrow[l];
                }
            }
        }
        for j in 0..p {
            for l in 0..j {
                a[(l, j)] = a[(j, l)];
            }
        }
    }
}

/// Solves `(A + l D) d = g` with a pseudo-inverse (as the toolbox's `pinv`).
fn damped_solve(a: &Mat<f64>, diag: &[f64], l: f64, g: &[f64], d: &mut [f64]) -> Result<()> {
    let p = g.len();
    let b = Mat::from_fn(p, p, |i, j| a[(i, j)] + if i == j { l * diag[i] } else { 0.0 });
    let (w, u) = sym_eigen(b.as_ref())?;
    let wmax = w.iter().fold(0.0f64, |x, y| x.max(y.abs()));
    let tol = p as f64 * f64::EPSILON * wmax;
    d.fill(0.0);
    for (c, &wc) in w.iter().enumerate() {
        if wc.abs() > tol {
            let coef: f64 = (0..p).map(|i| u[(i, c)] * g[i]).sum::<f64>() / wc;
            for i in 0..p {
                d[i] += coef * u[(i, c)];
            }
        }
    }
    Ok(())
}

/// `max |diag(A^-1)|` (pseudo-inverse for singular `A`), for Fletcher's critical damping.
fn max_diag_inverse(a: &Mat<f64>) -> Result<f64> {
    let p = a.nrows();
    let (w, u) = sym_eigen(a.as_ref())?;
    let wmax = w.iter().fold(0.0f64, |x, y| x.max(y.abs()));
    let tol = p as f64 * f64::EPSILON * wmax;
    let mut best = 0.0f64;
    for i in 0..p {
        let v: f64 = w
            .iter()
            .enumerate()
            .filter(|(_, wc)| wc.abs() > tol)
            .map(|(c, wc)| u[(i, c)] * u[(i, c)] / wc)
            .sum();
        best = best.max(v.abs());
    }
    Ok(best)
}

/// Levenberg-Marquardt with Fletcher's damping update on one row. Returns the final
/// angles, the sum of squared residuals and the iteration count.
fn levenberg_marquardt(
    prob: &mut RowProblem<'_>,
    w0: Vec<f64>,
    opt: &SphericalLmParams,
) -> Result<(Vec<f64>, f64, usize)> {
    let p = w0.len();
    let nobs = prob.y.nrows();
    let mut x = w0;
    let mut r = vec![0.0; nobs];
    let mut rd = vec![0.0; nobs];
    let mut jrow = vec![0.0; p];
    let mut s = prob.residuals(&x, &mut r);
    let mut a = Mat::<f64>::zeros(p, p);
    let mut v = vec![0.0; p];
    prob.normal_equations(&x, &r, &mut a, &mut v, &mut jrow);
    let mut diag: Vec<f64> =
        (0..p).map(|i| if a[(i, i)] == 0.0 { 1.0 } else { a[(i, i)] }).collect();
    let (rlo, rhi) = (0.25, 0.75);
    let mut l = 1.0f64;
    let mut lc = 0.75f64;
    let mut d = vec![opt.tol_x; p];
    let mut xd = vec![0.0; p];
    let mut iter = 0;
    while iter < opt.max_iterations
        && d.iter().any(|di| di.abs() >= opt.tol_x)
        && r.iter().any(|ri| ri.abs() >= opt.tol_fun)
    {
        damped_solve(&a, &diag, l, &v, &mut d)?;
        for i in 0..p {
            xd[i] = x[i] - d[i];
        }
        let sd = prob.residuals(&xd, &mut rd);
        // predicted reduction d^T (2 v - A d)
        let mut ds = 0.0;
        for i in 0..p {
            let ad: f64 = (0..p).map(|j| a[(i, j)] * d[j]).sum();
            ds += d[i] * (2.0 * v[i] - ad);
        }
        let ratio = if ds != 0.0 { (s - sd) / ds } else { 0.0 };
        if ratio > rhi {
            l /= 2.0;
            if l < lc {
                l = 0.0;
            }
        } else if ratio < rlo {
            let dv: f64 = d.iter().zip(&v).map(|(x, y)| x * y).sum();
            let mut nu = if dv != 0.0 { (sd - s) / dv + 2.0 } else { 2.0 };
            nu = nu.clamp(2.0, 10.0);
            if l == 0.0 {
                let inv = max_diag_inverse(&a)?;
                lc = if inv > 0.0 { 1.0 / inv } else { 1.0 };
                l = lc;
                nu /= 2.0;
            }
            l *= nu;
        }
        iter += 1;
        if sd < s {
            s = sd;
            std::mem::swap(&mut x, &mut xd);
            std::mem::swap(&mut r, &mut rd);
            prob.normal_equations(&x, &r, &mut a, &mut v, &mut jrow);
            for i in 0..p {
                if a[(i, i)] != 0.0 {
                    diag[i] = a[(i, i)];
                }
            }
        }
    }
    Ok((x, s, iter))
}

/// `Q` with `Q^T = G_{r-1} ... G_k` (0-based `k`), so that `Q^T e_k = alpha` and `Q`
/// leaves `e_0 .. e_{k-1}` alone.
fn rotation(k: usize, r: usize, w: &[f64]) -> Mat<f64> {
    // P = G_{r-2} ... G_k acting on (i, i+1) planes with angles w[i - k]; apply to I.
    let mut pm = Mat::<f64>::identity(r, r);
    for i in k..r - 1 {
        let (sn, cs) = w[i - k].sin_cos();
        // left-multiply by G_i: rows i and i+1
        for c in 0..r {
            let (a, b) = (pm[(i, c)], pm[(i + 1, c)]);
            pm[(i, c)] = cs * a - sn * b;
            pm[(i + 1, c)] = sn * a + cs * b;
        }
    }
    // Q = P^T
    pm.transpose().to_owned()
}

/// Fits up to `rows` rows (or, with `rows = None`, until the normalised error stops
/// improving) to the samples `v` (`N x r`), normalising by `var_u`.
pub(crate) fn fit(
    v: MatRef<'_, f64>,
    rows: Option<usize>,
    var_u: f64,
    opt: &SphericalLmParams,
    seed: u64,
) -> Result<LmOutcome> {
    let (nobs, r) = (v.nrows(), v.ncols());
    let max_rows = rows.unwrap_or(r - 1).min(r - 1);
    let var = if var_u > 0.0 { var_u } else { 1.0 };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut rot = Mat::<f64>::identity(r, r);
    let mut y = v.to_owned();
    let mut lambda_rows: Vec<Vec<f64>> = Vec::new();
    let mut nmse_hist = Vec::new();
    let mut best_nmse = f64::INFINITY;
    let mut iterations = 0;
    let mut starts = 0;
    for k in 0..max_rows {
        let m = r - k;
        let p = m - 1;
        let mut prob = RowProblem { y: &y, k, alpha: vec![0.0; m], dalpha: vec![0.0; p * m] };
        let mut best: Option<(Vec<f64>, f64)> = None;
        for _ in 0..opt.starts {
            starts += 1;
            let w0: Vec<f64> = (0..p).map(|_| rng.random::<f64>()).collect();
            let (w, ss, it) = levenberg_marquardt(&mut prob, w0, opt)?;
            iterations += it;
            let nmse = ss / nobs as f64 / var;
            if best.as_ref().is_none_or(|b| nmse < b.1) {
                best = Some((w, nmse));
            }
            if best.as_ref().is_some_and(|b| b.1 < opt.restart_above) {
                break;
            }
        }
        let Some((w, nmse)) = best else { break };
        if rows.is_none() && nmse > best_nmse && nmse > 1e-3 {
            break;
        }
        best_nmse = nmse;
        nmse_hist.push(nmse);
        let mut alpha = vec![0.0; m];
        unit_vector(&w, &mut alpha);
        // lambda_k = R^T [0; alpha]
        let row: Vec<f64> =
            (0..r).map(|c| (0..m).map(|i| alpha[i] * rot[(k + i, c)]).sum()).collect();
        lambda_rows.push(row);
        let q = rotation(k, r, &w);
        rot = &q * &rot;
        y = v * rot.transpose();
    }
    let s = lambda_rows.len();
    let lambda = Mat::from_fn(s, r, |i, j| lambda_rows[i][j]);
    Ok(LmOutcome { lambda, iterations, starts, nmse: nmse_hist })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn unit_vector_jacobian_matches_finite_differences() {
        let w = [0.3, 1.1, -0.4, 2.0];
        let mut jac = vec![0.0; 4 * 5];
        unit_vector_jacobian(&w, &mut jac);
        let mut a = [0.0; 5];
        let mut b = [0.0; 5];
        for j in 0..4 {
            let mut wp = w;
            wp[j] += 1e-7;
            let mut wm = w;
            wm[j] -= 1e-7;
            unit_vector(&wp, &mut a);
            unit_vector(&wm, &mut b);
            for i in 0..5 {
                assert!(((a[i] - b[i]) / 2e-7 - jac[j * 5 + i]).abs() < 1e-7);
            }
        }
        unit_vector(&w, &mut a);
        assert!((a.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn rotation_maps_e_k_to_alpha_and_is_orthogonal() {
        let w = [0.4, 1.3, 0.2];
        let (r, k) = (5, 1);
        let q = rotation(k, r, &w);
        assert!((&q * q.transpose() - Mat::<f64>::identity(r, r)).norm_max() < 1e-15);
        let mut alpha = [0.0; 4];
        unit_vector(&w, &mut alpha);
        for i in 0..4 {
            assert!((q[(k, k + i)] - alpha[i]).abs() < 1e-15);
        }
        assert!((q[(0, 0)] - 1.0).abs() < 1e-15);
    }
}
