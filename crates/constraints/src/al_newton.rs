//! The paper's learner (Section III, eq. 12-15): minimise `1/2 lam^T D lam` subject to
//! `lambda_i^T lambda_j = delta_ij`, with `D = I_s (x) M`, by an augmented Lagrangian
//! whose subproblems are solved by a globalised Newton method with the exact Hessian.
//!
//! With `Y_ij = mu_ij + rho c_ij` (`c = Lambda Lambda^T - I`, one entry per pair `i <= j`)
//! and `Z` equal to `Y` with its diagonal doubled, the augmented Lagrangian
//! `L = 1/2 tr(Lambda M Lambda^T) + sum mu c + rho/2 sum c^2` has
//! - gradient `Lambda M + Z Lambda` (row `i` is the block of `lambda_i`),
//! - Hessian blocks `H_ii = M + Z_ii I + rho (4 l_i l_i^T + sum_{j != i} l_j l_j^T)` and
//!   `H_ij = Z_ij I + rho l_j l_i^T` (`i != j`), i.e. `D + sum_k Y_k H_k + rho sum_k g_k g_k^T`
//!   with `D`'s part taken block by block from `M` (never an `st x st` `D`).
//!
//! The objective and the constraints are invariant under `Lambda -> Q Lambda` (`Q`
//! orthogonal), so every minimiser lies on an `s(s-1)/2`-dimensional manifold and the
//! Hessian is singular along the rotations `delta lambda_i = lambda_j`,
//! `delta lambda_j = -lambda_i` (`i < j`). Left alone, Newton drifts along that flat
//! manifold each time the multipliers change. The Newton matrix therefore gets the gauge
//! term `gamma sum_k t_k t_k^T` over the normalised rotation directions `t_k`, and the
//! inner iterations stop on the gradient with its rotation part projected out (that part
//! is `O(|Z| |c|)` and vanishes with `c`). A shift `tau I` is added only when the matrix is
//! indefinite (far from the solution), and an Armijo backtracking line search on `L`
//! globalises the step. Multipliers are updated with `mu += rho c`; `rho` grows tenfold
//! when `max |c|` fails to shrink fourfold.

use faer::{Mat, MatRef};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::Result;
use crate::linalg::Cholesky;

/// Outcome of one AL-Newton run on a (scaled) `r x r` matrix `M`.
#[derive(Debug, Clone)]
pub(crate) struct AlOutcome {
    pub lambda: Mat<f64>,
    /// Multipliers as the symmetric `s x s` matrix `Z` of the gradient formula (diagonal
    /// already doubled), so that the KKT residual is `Lambda M + Z Lambda`.
    pub z: Mat<f64>,
    pub outer: usize,
    pub inner: usize,
}

pub(crate) struct AlSettings {
    pub max_outer: usize,
    pub max_inner: usize,
    pub ctol: f64,
    pub gtol: f64,
    pub rho: f64,
}

/// Entry `(i, j)` of the packed upper-triangle index of the pair `i <= j`.
fn sym(a: &Mat<f64>, i: usize, j: usize) -> f64 {
    if i <= j {
        a[(i, j)]
    } else {
        a[(j, i)]
    }
}

struct State {
    s: usize,
    r: usize,
    c: Mat<f64>,
    z: Mat<f64>,
    grad: Mat<f64>,
}

impl State {
    /// c, Z and the gradient at `lam` for multipliers `mu` and penalty `rho`.
    fn eval(&mut self, m: MatRef<'_, f64>, lam: &Mat<f64>, mu: &Mat<f64>, rho: f64) {
        let (s, r) = (self.s, self.r);
        for i in 0..s {
            for j in i..s {
                let mut d = 0.0;
                for k in 0..r {
                    d += lam[(i, k)] * lam[(j, k)];
                }
                let c = d - if i == j { 1.0 } else { 0.0 };
                self.c[(i, j)] = c;
                self.c[(j, i)] = c;
                let y = mu[(i, j)] + rho * c;
                let zz = if i == j { 2.0 * y } else { y };
                self.z[(i, j)] = zz;
                self.z[(j, i)] = zz;
            }
        }
        for i in 0..s {
            for k in 0..r {
                let mut g = 0.0;
                for l in 0..r {
                    g += lam[(i, l)] * m[(l, k)];
                }
                for j in 0..s {
                    g += self.z[(i, j)] * lam[(j, k)];
                }
                self.grad[(i, k)] = g;
            }
        }
    }
}

/// `L(lam; mu, rho)`.
fn lagrangian(m: MatRef<'_, f64>, lam: &Mat<f64>, mu: &Mat<f64>, rho: f64) -> f64 {
    let (s, r) = (lam.nrows(), lam.ncols());
    let mut f = 0.0;
    for i in 0..s {
        for k in 0..r {
            let mut mk = 0.0;
            for l in 0..r {
                mk += m[(k, l)] * lam[(i, l)];
            }
            f += 0.5 * lam[(i, k)] * mk;
        }
        for j in i..s {
            let mut d = 0.0;
            for k in 0..r {
                d += lam[(i, k)] * lam[(j, k)];
            }
            let c = d - if i == j { 1.0 } else { 0.0 };
            f += mu[(i, j)] * c + 0.5 * rho * c * c;
        }
    }
    f
}

fn max_abs(a: &Mat<f64>) -> f64 {
    a.norm_max()
}

/// Random initial point: Gaussian rows scaled to unit norm.
pub(crate) fn random_start(s: usize, r: usize, seed: u64) -> Mat<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut lam = Mat::from_fn(s, r, |_, _| StandardNormal.sample(&mut rng));
    for i in 0..s {
        let n: f64 = (0..r).map(|k| lam[(i, k)] * lam[(i, k)]).sum::<f64>().sqrt();
        let n = if n > 0.0 { n } else { 1.0 };
        for k in 0..r {
            lam[(i, k)] /= n;
        }
    }
    lam
}

/// Runs AL-Newton from `lam0` on `m` (symmetric `r x r`, scaled to `max |m| = 1`).
pub(crate) fn solve(m: MatRef<'_, f64>, lam0: Mat<f64>, set: &AlSettings) -> Result<AlOutcome> {
    let (s, r) = (lam0.nrows(), lam0.ncols());
    let n = s * r;
    let mut lam = lam0;
    let mut mu = Mat::<f64>::zeros(s, s);
    let mut rho = set.rho;
    let mut st = State { s, r, c: Mat::zeros(s, s), z: Mat::zeros(s, s), grad: Mat::zeros(s, r) };
    let mut h = vec![0.0f64; n * n];
    let mut step = Mat::<f64>::zeros(n, 1);
    let mut trial = Mat::<f64>::zeros(s, r);
    let mut chol = Cholesky::new(n);
    let mut rot = Mat::<f64>::zeros(n, s * (s - 1) / 2);
    let mut wbuf = Mat::<f64>::zeros(n, s * (s - 1) / 2);
    let mut sbuf = Mat::<f64>::zeros(s * (s - 1) / 2, s * (s - 1) / 2);
    let mut ubuf = Mat::<f64>::zeros(n, s * (s - 1) / 2);
    let mut gbuf = vec![0.0f64; n];
    let mut gram = vec![0.0f64; r * r];
    let mut inner_total = 0;
    let mut outer = 0;
    let mut prev_c = f64::INFINITY;
    let mut last_tau = 0.0f64;
    let mut prev_kkt = f64::INFINITY;
    let mut stalled = 0;
    while outer < set.max_outer {
        outer += 1;
        let mut prev_step = f64::INFINITY;
        for _ in 0..set.max_inner {
            st.eval(m, &lam, &mu, rho);
            rotations(&lam, &mut rot);
            let gnorm = projected_max(&st.grad, &rot, &mut gbuf);
            if gnorm <= set.gtol * 0.1 {
                break;
            }
            inner_total += 1;
            build_hessian_into(m, &lam, &st.z, rho, &mut h, &mut gram);
            gauge_fix(&rot, GAUGE, &mut h, &mut wbuf, &mut sbuf, &mut ubuf);
            let hscale = h.iter().fold(1.0f64, |a, b| a.max(b.abs()));
            // shift only when H is not positive definite (descent direction)
            // warm start: the shift that worked last time, a hundredfold smaller
            let mut tau = (last_tau * 0.01).max(1e-14 * hscale);
            while !chol.factor(&h, tau) {
                tau = (tau * 10.0).max(1e-8 * hscale);
                if tau > 1e12 * hscale {
                    break;
                }
            }
            last_tau = if tau > 1e-13 * hscale { tau } else { 0.0 };
            for i in 0..s {
                for k in 0..r {
                    step[(i * r + k, 0)] = -st.grad[(i, k)];
                }
            }
            project_out(&rot, &mut step);
            chol.solve_in_place(step.as_mut());
            let slope: f64 = (0..s)
                .flat_map(|i| (0..r).map(move |k| (i, k)))
                .map(|(i, k)| st.grad[(i, k)] * step[(i * r + k, 0)])
                .sum();
            let f0 = lagrangian(m, &lam, &mu, rho);
            let mut alpha = 1.0;
            let mut accepted = false;
            for _ in 0..40 {
                for i in 0..s {
                    for k in 0..r {
                        trial[(i, k)] = lam[(i, k)] + alpha * step[(i * r + k, 0)];
                    }
                }
                let f1 = lagrangian(m, &trial, &mu, rho);
                // the slack of a few ulps lets quadratically convergent steps through when
                // L no longer changes in floating point
                if f1 <= f0 + 1e-4 * alpha * slope + 8.0 * f64::EPSILON * f0.abs().max(1.0) {
                    accepted = true;
                    break;
                }
                alpha *= 0.5;
            }
            if !accepted {
                break;
            }
            let step_norm = max_abs(&step) * alpha;
            std::mem::swap(&mut lam, &mut trial);
            // After a Newton step this small the error is O(step^2): converged. A step that
            // no longer contracts means the iterate sits at the round-off floor (gradient
            // noise ~ eps max|M| divided by the smallest curvature): stop there too.
            if step_norm <= 1e-13
                || (alpha == 1.0 && step_norm <= 1e-11 && step_norm >= 0.5 * prev_step)
            {
                break;
            }
            prev_step = step_norm;
        }
        // multiplier update mu += rho c
        st.eval(m, &lam, &mu, rho);
        for i in 0..s {
            for j in i..s {
                let v = mu[(i, j)] + rho * st.c[(i, j)];
                mu[(i, j)] = v;
                mu[(j, i)] = v;
            }
        }
        let cmax = max_abs(&st.c);
        // stationarity of the Lagrangian with the updated multipliers = the AL gradient
        let kkt = max_abs(&st.grad);
        stalled = if cmax <= set.ctol && kkt >= 0.5 * prev_kkt { stalled + 1 } else { 0 };
        if cmax <= set.ctol && (kkt <= set.gtol || stalled >= 3) {
            // converged, or feasible with a stationarity that no longer improves (the
            // round-off floor): more multiplier updates would not help
            break;
        }
        if cmax > 0.25 * prev_c && cmax > set.ctol {
            rho = (rho * 10.0).min(1e8);
        }
        prev_c = cmax;
        prev_kkt = kkt;
    }
    // Z of the Lagrangian (mu only)
    let mut z = Mat::<f64>::zeros(s, s);
    for i in 0..s {
        for j in 0..s {
            z[(i, j)] = if i == j { 2.0 * sym(&mu, i, j) } else { sym(&mu, i, j) };
        }
    }
    Ok(AlOutcome { lambda: lam, z, outer, inner: inner_total })
}

/// Weight of the gauge term (the scaled `M` has `max |M| = 1`).
const GAUGE: f64 = 1.0;

/// Orthonormal basis (columns, `sr x s(s-1)/2`) of the rotation directions
/// `{Omega Lambda : Omega skew}` at `lam`, by Gram-Schmidt.
fn rotations(lam: &Mat<f64>, rot: &mut Mat<f64>) {
    let (s, r) = (lam.nrows(), lam.ncols());
    let mut col = 0;
    for i in 0..s {
        for j in i + 1..s {
            for a in 0..s {
                for k in 0..r {
                    rot[(a * r + k, col)] = if a == i {
                        lam[(j, k)]
                    } else if a == j {
                        -lam[(i, k)]
                    } else {
                        0.0
                    };
                }
            }
            for _ in 0..2 {
                for prev in 0..col {
                    let d: f64 = (0..s * r).map(|x| rot[(x, prev)] * rot[(x, col)]).sum();
                    for x in 0..s * r {
                        rot[(x, col)] -= d * rot[(x, prev)];
                    }
                }
            }
            let nrm: f64 = (0..s * r).map(|x| rot[(x, col)] * rot[(x, col)]).sum::<f64>().sqrt();
            let nrm = if nrm > 0.0 { nrm } else { 1.0 };
            for x in 0..s * r {
                rot[(x, col)] /= nrm;
            }
            col += 1;
        }
    }
}

/// `max |g - T T^T g|` (gradient without its rotation part).
fn projected_max(grad: &Mat<f64>, rot: &Mat<f64>, g: &mut [f64]) -> f64 {
    let (s, r) = (grad.nrows(), grad.ncols());
    for (x, gx) in g.iter_mut().enumerate().take(s * r) {
        *gx = grad[(x / r, x % r)];
    }
    let g = &mut g[..s * r];
    for c in 0..rot.ncols() {
        let d: f64 = (0..s * r).map(|x| rot[(x, c)] * g[x]).sum();
        for (x, gx) in g.iter_mut().enumerate() {
            *gx -= d * rot[(x, c)];
        }
    }
    g.iter().fold(0.0f64, |a, b| a.max(b.abs()))
}

/// `step <- (I - T T^T) step`.
fn project_out(rot: &Mat<f64>, step: &mut Mat<f64>) {
    let n = step.nrows();
    for c in 0..rot.ncols() {
        let d: f64 = (0..n).map(|x| rot[(x, c)] * step[(x, 0)]).sum();
        for x in 0..n {
            step[(x, 0)] -= d * rot[(x, c)];
        }
    }
}

/// `H <- P H P + gamma T T^T` with `P = I - T T^T`: Newton restricted to the complement
/// of the rotation directions (the solution of `(P H P + gamma T T^T) d = -P g` is
/// orthogonal to every `t_k`), non-singular at the solution.
fn gauge_fix(
    rot: &Mat<f64>,
    gamma: f64,
    h: &mut [f64],
    w: &mut Mat<f64>,
    sm: &mut Mat<f64>,
    u: &mut Mat<f64>,
) {
    // P H P = H - W T^T - T W^T + T S T^T with W = H T, S = T^T H T (O(n^2 k), k rotations);
    // with U = T S - W + gamma T: P H P + gamma T T^T = H + U T^T - T W^T.
    let (n, k) = (rot.nrows(), rot.ncols());
    // columns of the (column-major) faer matrices as contiguous slices: no index checks,
    // and the rank-2k update below vectorises along the rows of H
    for c in 0..k {
        let rc = rot.col_as_slice(c);
        let wc = w.col_as_slice_mut(c);
        for (a, wa) in wc.iter_mut().enumerate() {
            *wa = h[a * n..(a + 1) * n].iter().zip(rc).map(|(x, y)| x * y).sum();
        }
    }
    for c in 0..k {
        for d in 0..k {
            sm[(c, d)] =
                rot.col_as_slice(c).iter().zip(w.col_as_slice(d)).map(|(x, y)| x * y).sum();
        }
    }
    for a in 0..n {
        for c in 0..k {
            let ts: f64 = (0..k).map(|d| rot[(a, d)] * sm[(d, c)]).sum();
            u[(a, c)] = ts - w[(a, c)] + gamma * rot[(a, c)];
        }
    }
    for c in 0..k {
        let (uc, rc, wc) = (u.col_as_slice(c), rot.col_as_slice(c), w.col_as_slice(c));
        for (a, row) in h.chunks_exact_mut(n).enumerate() {
            let (ua, ra) = (uc[a], rc[a]);
            for ((hv, rb), wb) in row.iter_mut().zip(rc).zip(wc) {
                *hv += ua * rb - ra * wb;
            }
        }
    }
}

#[cfg(test)]
fn build_hessian(m: MatRef<'_, f64>, lam: &Mat<f64>, z: &Mat<f64>, rho: f64, h: &mut [f64]) {
    let mut gram = vec![0.0f64; lam.ncols() * lam.ncols()];
    build_hessian_into(m, lam, z, rho, h, &mut gram);
}

/// The Hessian of the augmented Lagrangian (row-major `sr x sr` into `h`); `gram` is an
/// `r x r` buffer.
fn build_hessian_into(
    m: MatRef<'_, f64>,
    lam: &Mat<f64>,
    z: &Mat<f64>,
    rho: f64,
    h: &mut [f64],
    gram: &mut [f64],
) {
    let (s, r) = (lam.nrows(), lam.ncols());
    let n = s * r;
    // Gauss-Newton part of the Gram block: sum_j l_j l_j^T (+3 l_a l_a^T on the diagonal block)
    gram.iter_mut().for_each(|x| *x = 0.0);
    for j in 0..s {
        for k in 0..r {
            for l in 0..r {
                gram[k * r + l] += lam[(j, k)] * lam[(j, l)];
            }
        }
    }
    for a in 0..s {
        for b in 0..s {
            let zab = z[(a, b)];
            for k in 0..r {
                let row = &mut h[(a * r + k) * n + b * r..(a * r + k) * n + b * r + r];
                for (l, hv) in row.iter_mut().enumerate() {
                    let mut v = if k == l { zab } else { 0.0 };
                    if a == b {
                        v += m[(k, l)] + rho * (gram[k * r + l] + 3.0 * lam[(a, k)] * lam[(a, l)]);
                    } else {
                        v += rho * lam[(b, k)] * lam[(a, l)];
                    }
                    *hv = v;
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn test_m() -> Mat<f64> {
        let b = Mat::from_fn(5, 5, |i, j| ((i * 5 + j) as f64 * 0.71).sin());
        let w = [0.0, 0.1, 0.5, 1.0, 2.0];
        let d = Mat::from_fn(5, 5, |i, j| if i == j { w[i] } else { 0.0 });
        // M = Q diag(w) Q^T with Q from a QR of b
        let q = b.qr().compute_Q();
        &q * d * q.transpose()
    }

    /// Finite differences of the Lagrangian match the analytic gradient and Hessian.
    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let m = test_m();
        let lam = random_start(2, 5, 3);
        let mu = Mat::from_fn(2, 2, |i, j| 0.1 * (i + j) as f64 + 0.05);
        let rho = 3.0;
        let mut st =
            State { s: 2, r: 5, c: Mat::zeros(2, 2), z: Mat::zeros(2, 2), grad: Mat::zeros(2, 5) };
        st.eval(m.as_ref(), &lam, &mu, rho);
        let mut hv = vec![0.0; 100];
        build_hessian(m.as_ref(), &lam, &st.z, rho, &mut hv);
        let h = Mat::from_fn(10, 10, |i, j| hv[i * 10 + j]);
        let eps = 1e-6;
        for idx in 0..10 {
            let (i, k) = (idx / 5, idx % 5);
            let mut p = lam.clone();
            p[(i, k)] += eps;
            let mut q = lam.clone();
            q[(i, k)] -= eps;
            let fd = (lagrangian(m.as_ref(), &p, &mu, rho) - lagrangian(m.as_ref(), &q, &mu, rho))
                / (2.0 * eps);
            assert!((fd - st.grad[(i, k)]).abs() < 1e-8, "gradient {idx}");
            let mut sp = State {
                s: 2,
                r: 5,
                c: Mat::zeros(2, 2),
                z: Mat::zeros(2, 2),
                grad: Mat::zeros(2, 5),
            };
            let mut sq = State {
                s: 2,
                r: 5,
                c: Mat::zeros(2, 2),
                z: Mat::zeros(2, 2),
                grad: Mat::zeros(2, 5),
            };
            sp.eval(m.as_ref(), &p, &mu, rho);
            sq.eval(m.as_ref(), &q, &mu, rho);
            for jdx in 0..10 {
                let fdh = (sp.grad[(jdx / 5, jdx % 5)] - sq.grad[(jdx / 5, jdx % 5)]) / (2.0 * eps);
                assert!((fdh - h[(jdx, idx)]).abs() < 1e-7, "hessian {jdx},{idx}");
            }
        }
    }

    #[test]
    fn converges_to_orthonormal_kkt_point() {
        let m = test_m();
        let set =
            AlSettings { max_outer: 30, max_inner: 100, ctol: 1e-14, gtol: 1e-13, rho: 100.0 };
        let out = solve(m.as_ref(), random_start(2, 5, 11), &set).unwrap();
        let lam = &out.lambda;
        let c = lam * lam.transpose() - Mat::<f64>::identity(2, 2);
        assert!(c.norm_max() < 1e-13, "c = {}", c.norm_max());
        let kkt = lam * &m + &out.z * lam;
        assert!(kkt.norm_max() < 1e-12, "kkt = {}", kkt.norm_max());
        // objective = sum of the two smallest eigenvalues (0 + 0.1)
        let f: f64 = (lam * &m * lam.transpose()).diagonal().column_vector().iter().sum();
        assert!((f - 0.1).abs() < 1e-12, "f = {f}");
        assert!(out.outer <= 10);
    }
}
