//! The task-attractor estimator: `Lambda J u = b` with `b` a linear attractor in the
//! constrained task coordinates, one gain for the constraint set and one target per
//! demonstration.
//!
//! # Model
//! Many tasks drive the constrained coordinates `z = Lambda r(q)` (`r` the task-space
//! coordinates whose Jacobian is `J`) to a set point: reaching, `b = K (target - p)`
//! (Towell et al. 2010), or the paper's surface task, `b = -K te` (eq. 26). Then
//! `Lambda v_n = c_d - K Lambda r_n` in demonstration `d`, `v_n = J_n u_n`, with the same
//! gain `K` throughout and `c_d = K z_target` its own per demonstration. `r_n` is not
//! observed, but its change along the recorded path is: `y_n = sum_k (J_k + J_{k+1})/2
//! (q_{k+1} - q_k)` (the trapezoidal rule on the joint positions, the first `q` columns of
//! `x`), and an offset of `r` joins `c_d`. Eliminating `c_d` (centring `v` and `y` per
//! demonstration) leaves `E(Lambda, K) = tr(Lambda M(K) Lambda^T)`,
//! `M(K) = sum_n (ṽ_n + K ỹ_n)(ṽ_n + K ỹ_n)^T`. For a fixed `K` the minimisers are the
//! eigenvectors of [`crate::task`]'s problem; `K` is the minimiser of the normalised
//! objective `sum_{i<s} mu_i(K) / sum_i mu_i(K)` over a log grid of `K T` in
//! `[1e-2, 1e3]` (`T` the mean demonstration length) and `K = 0`, every local minimum of
//! the grid refined by golden section. `K = 0` is a task velocity constant per demonstration.
//!
//! Null-space motion follows the null-space policy, not an attractor with the task's
//! gain towards a per-demonstration target in the task coordinates, so `M(K)` keeps its
//! directions. Unlike [`crate::task`] it needs no time scale separation between `b` and
//! the null-space motion, only this model of `b`.

use faer::{Mat, MatRef, Side};
use nullspace_data::Stack;

use crate::error::{Error, Result};
use crate::task::{demonstrations, solve, whitened_basis, TaskVelocityFit};

/// Grid points of `log10(K T)` over `[-2, 3]`.
const GRID: usize = 401;
/// Golden-section iterations around each local minimum of the grid.
const REFINE: usize = 60;

/// The centred second moments of one constraint set.
struct Moments {
    vv: Mat<f64>,
    vy: Mat<f64>,
    yy: Mat<f64>,
    g: Mat<f64>,
}

impl Moments {
    fn at(&self, k: f64) -> Mat<f64> {
        let t = self.vv.nrows();
        Mat::from_fn(t, t, |a, b| {
            self.vv[(a, b)] + k * (self.vy[(a, b)] + self.vy[(b, a)]) + k * k * self.yy[(a, b)]
        })
    }
}

/// `sum_{i<s} mu_i / sum_i mu_i` of `basis^T M basis` (ascending eigenvalues `mu`).
fn share(m: &Mat<f64>, basis: &Mat<f64>, s: usize, group: i64) -> Result<f64> {
    let c = basis.transpose() * m * basis;
    let mu = c
        .as_ref()
        .self_adjoint_eigenvalues(Side::Lower)
        .map_err(|_| Error::Factorisation { group, what: "eigenvalues of M(K)" })?;
    let sum: f64 = mu.iter().map(|v| v.max(0.0)).sum();
    if sum <= 0.0 {
        return Ok(0.0);
    }
    Ok(mu.iter().take(s).map(|v| v.max(0.0)).sum::<f64>() / sum)
}

/// `Lambda` and the gain `K` of one constraint set from its samples `idx` (ascending).
pub(crate) fn fit_group_attractor(
    jacobian: &Stack,
    x: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
    time: Option<&[f64]>,
    idx: &[usize],
    params: &crate::SeparationParams,
    group: i64,
) -> Result<(TaskVelocityFit, f64)> {
    let (t, q) = (jacobian.rows(), jacobian.cols());
    if x.ncols() < q {
        return Err(Error::DimensionMismatch {
            what: "columns of x (the joint positions the Jacobian's columns differentiate)",
            expected: q,
            found: x.ncols(),
        });
    }
    if idx.len() < 3 {
        return Err(Error::TooFewSamples {
            group,
            samples: idx.len(),
            what: "task attractor",
            needed: 3,
        });
    }
    let mut mo = Moments {
        vv: Mat::zeros(t, t),
        vy: Mat::zeros(t, t),
        yy: Mat::zeros(t, t),
        g: Mat::zeros(t, t),
    };
    let mut duration = 0.0;
    let demos = demonstrations(idx, time);
    for demo in &demos {
        let mut v: Vec<Vec<f64>> = Vec::with_capacity(demo.len());
        let mut y: Vec<Vec<f64>> = Vec::with_capacity(demo.len());
        let mut r = vec![0.0; t];
        for (k, &n) in demo.iter().enumerate() {
            let j = jacobian.matrix(n);
            if k > 0 {
                let prev = jacobian.matrix(demo[k - 1]);
                for (a, ra) in r.iter_mut().enumerate() {
                    *ra += (0..q)
                        .map(|c| {
                            0.5 * (j[a * q + c] + prev[a * q + c])
                                * (x[(n, c)] - x[(demo[k - 1], c)])
                        })
                        .sum::<f64>();
                }
            }
            v.push((0..t).map(|a| (0..q).map(|c| j[a * q + c] * u[(n, c)]).sum()).collect());
            y.push(r.clone());
            for a in 0..t {
                for b in 0..t {
                    mo.g[(a, b)] += (0..q).map(|c| j[a * q + c] * j[b * q + c]).sum::<f64>();
                }
            }
        }
        duration += match time {
            Some(time) => time[demo[demo.len() - 1]] - time[demo[0]],
            None => (demo.len() - 1) as f64,
        };
        let centre = |rows: &mut Vec<Vec<f64>>| {
            let len = rows.len() as f64;
            for a in 0..t {
                let mean = rows.iter().map(|row| row[a]).sum::<f64>() / len;
                rows.iter_mut().for_each(|row| row[a] -= mean);
            }
        };
        centre(&mut v);
        centre(&mut y);
        for (vn, yn) in v.iter().zip(&y) {
            for a in 0..t {
                for b in 0..t {
                    mo.vv[(a, b)] += vn[a] * vn[b];
                    mo.vy[(a, b)] += vn[a] * yn[b];
                    mo.yy[(a, b)] += yn[a] * yn[b];
                }
            }
        }
    }
    let basis = whitened_basis(&mo.g, group)?;
    let s = params.rows.unwrap_or(1);
    if s >= basis.ncols() {
        return Err(Error::TooManyRows { group, rows: s, reachable: basis.ncols() });
    }
    let scale = (duration / demos.len().max(1) as f64).max(f64::MIN_POSITIVE);
    let f = |k: f64| share(&mo.at(k), &basis, s, group);
    let grid: Vec<f64> =
        (0..GRID).map(|i| 10f64.powf(-2.0 + 5.0 * i as f64 / (GRID - 1) as f64) / scale).collect();
    let values: Vec<f64> = grid.iter().map(|&k| f(k)).collect::<Result<_>>()?;
    let mut best = (0.0, f(0.0)?);
    // Every local minimum of the grid is refined: the true gain's basin is narrow (the
    // objective grows as (K - K_true)^2), and a broad shallow minimum elsewhere can beat
    // the grid point next to it.
    for i in 0..GRID {
        let left = i == 0 || values[i] <= values[i - 1];
        let right = i + 1 == GRID || values[i] <= values[i + 1];
        if !(left && right) {
            continue;
        }
        if values[i] < best.1 {
            best = (grid[i], values[i]);
        }
        let (mut lo, mut hi) = (grid[i.saturating_sub(1)].ln(), grid[(i + 1).min(GRID - 1)].ln());
        let ratio = (5f64.sqrt() - 1.0) / 2.0;
        let (mut a, mut b) = (hi - ratio * (hi - lo), lo + ratio * (hi - lo));
        let (mut fa, mut fb) = (f(a.exp())?, f(b.exp())?);
        for _ in 0..REFINE {
            if fa < fb {
                hi = b;
                (b, fb) = (a, fa);
                a = hi - ratio * (hi - lo);
                fa = f(a.exp())?;
            } else {
                lo = a;
                (a, fa) = (b, fb);
                b = lo + ratio * (hi - lo);
                fb = f(b.exp())?;
            }
        }
        let (k, e) = if fa < fb { (a.exp(), fa) } else { (b.exp(), fb) };
        if e < best.1 {
            best = (k, e);
        }
    }
    let m = mo.at(best.0);
    let total: f64 = (0..t).map(|a| m[(a, a)]).sum();
    Ok((solve(&m, &m, &mo.g, total, params, group)?, best.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A point moving in the plane (J = I, 3 task rows): x towards its target at rate 2,
    /// (y, z) circling at rate 3; the constraint is the first row.
    fn plane(targets: &[f64]) -> (Stack, Mat<f64>, Mat<f64>, Vec<f64>) {
        let (dt, points) = (0.02, 100);
        let n = targets.len() * points;
        let (mut x, mut u, mut time) = (Mat::zeros(n, 3), Mat::zeros(n, 3), Vec::new());
        for (d, &target) in targets.iter().enumerate() {
            let mut p = [0.0, 1.0 + d as f64 * 0.1, 0.0];
            for k in 0..points {
                let i = d * points + k;
                let v = [2.0 * (target - p[0]), -3.0 * p[2], 3.0 * p[1]];
                for c in 0..3 {
                    x[(i, c)] = p[c];
                    u[(i, c)] = v[c];
                }
                time.push(k as f64 * dt);
                // Exact flow of the linear system over one step: the samples are a
                // trajectory of the continuous model, not of its Euler discretisation.
                let e = (-2.0 * dt).exp();
                p[0] = target + (p[0] - target) * e;
                let (c, s) = ((3.0 * dt).cos(), (3.0 * dt).sin());
                (p[1], p[2]) = (c * p[1] - s * p[2], s * p[1] + c * p[2]);
            }
        }
        let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0].repeat(n);
        (Stack::new(n, 3, 3, eye).unwrap_or_else(|e| panic!("{e}")), x, u, time)
    }

    #[test]
    fn finds_the_gain_and_the_attracted_row() {
        let (jac, x, u, time) = plane(&[1.0, -0.5, 2.0]);
        let idx: Vec<usize> = (0..x.nrows()).collect();
        let params = crate::SeparationParams { rows: Some(1), ..Default::default() };
        let (fit, k) =
            fit_group_attractor(&jac, x.as_ref(), u.as_ref(), Some(&time), &idx, &params, 0)
                .unwrap_or_else(|e| panic!("{e}"));
        // The trapezoidal path integral of the circling rows and the exact exponential
        // of the attracted one: K within the trapezoid's error of 2.
        assert!((k - 2.0).abs() < 1e-3, "K = {k}");
        assert_eq!(fit.rows, 1);
        assert!((fit.lambda[0].abs() - 1.0).abs() < 1e-6, "{:?}", fit.lambda);
    }

    #[test]
    fn refuses_states_without_the_joint_positions() {
        let (jac, x, u, time) = plane(&[1.0]);
        let idx: Vec<usize> = (0..x.nrows()).collect();
        let short = x.as_ref().subcols(0, 2);
        let params = crate::SeparationParams::default();
        let r = fit_group_attractor(&jac, short, u.as_ref(), Some(&time), &idx, &params, 0);
        assert!(matches!(r, Err(Error::DimensionMismatch { expected: 3, found: 2, .. })));
    }
}
