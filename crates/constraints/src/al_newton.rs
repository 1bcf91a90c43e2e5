//! The AL-Newton solver. Its mathematics is documented on the public item it serves,
//! [`ConstraintMethod::AlNewton`](crate::ConstraintMethod::AlNewton).
//!
//! The iteration works on row-major slices held in one [`Work`] (no allocation after set-up)
//! and runs inside a `pulp` dispatch, so that its loops are compiled for the widest
//! instruction set of the machine (AVX2 on most x86-64). No loop relies on fused
//! multiply-adds or reordered sums for that, so every instruction set gives the same bits.

use faer::{Mat, MatRef};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::Result;
use crate::linalg::{dot, max_abs, Cholesky};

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

/// Calls `$f(d)` with `d` a literal for the Table I sizes (s = 3 rows in a 7- or 9-dimensional
/// solved space), so that the inlined loops have compile-time lengths; other sizes run the
/// same code with `d` at run time.
macro_rules! with_dims {
    ($d:expr, |$v:ident| $f:expr) => {
        match ($d.s, $d.r) {
            (3, 7) => {
                let $v = Dims { s: 3, r: 7, n: 21, k: 3 };
                $f
            }
            (3, 9) => {
                let $v = Dims { s: 3, r: 9, n: 27, k: 3 };
                $f
            }
            _ => {
                let $v = $d;
                $f
            }
        }
    };
}

/// Sizes: `s` rows of length `r`, `n = s r` unknowns, `k = s(s-1)/2` rotations.
#[derive(Debug, Clone, Copy)]
struct Dims {
    s: usize,
    r: usize,
    n: usize,
    k: usize,
}

/// `c = Lambda Lambda^T - I`, `Z` and the gradient `Lambda M + Z Lambda` at `lam`
/// (row-major `s x s`, `s x s`, `s x r`; `m` row-major `r x r`, `mu` row-major `s x s`).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn eval(
    d: Dims,
    m: &[f64],
    lam: &[f64],
    mu: &[f64],
    rho: f64,
    c: &mut [f64],
    z: &mut [f64],
    grad: &mut [f64],
) {
    let (s, r) = (d.s, d.r);
    for i in 0..s {
        for j in i..s {
            let cij = dot(&lam[i * r..(i + 1) * r], &lam[j * r..(j + 1) * r])
                - if i == j { 1.0 } else { 0.0 };
            c[i * s + j] = cij;
            c[j * s + i] = cij;
            let y = mu[i * s + j] + rho * cij;
            let zz = if i == j { 2.0 * y } else { y };
            z[i * s + j] = zz;
            z[j * s + i] = zz;
        }
    }
    for i in 0..s {
        let g = &mut grad[i * r..(i + 1) * r];
        g.fill(0.0);
        for l in 0..r {
            let a = lam[i * r + l];
            for (gk, mk) in g.iter_mut().zip(&m[l * r..(l + 1) * r]) {
                *gk += a * mk;
            }
        }
        for j in 0..s {
            let a = z[i * s + j];
            for (gk, lk) in g.iter_mut().zip(&lam[j * r..(j + 1) * r]) {
                *gk += a * lk;
            }
        }
    }
}

/// `L(lam; mu, rho)`.
#[inline(always)]
fn lagrangian(d: Dims, m: &[f64], lam: &[f64], mu: &[f64], rho: f64) -> f64 {
    let (s, r) = (d.s, d.r);
    let mut f = 0.0;
    for i in 0..s {
        let li = &lam[i * r..(i + 1) * r];
        for k in 0..r {
            f += 0.5 * li[k] * dot(&m[k * r..(k + 1) * r], li);
        }
        for j in i..s {
            let c = dot(li, &lam[j * r..(j + 1) * r]) - if i == j { 1.0 } else { 0.0 };
            f += mu[i * s + j] * c + 0.5 * rho * c * c;
        }
    }
    f
}

/// Random initial point: Gaussian rows, orthonormalised by Gram-Schmidt (twice, for
/// orthogonality at round-off), so a uniformly random point of the feasible set.
pub(crate) fn random_start(s: usize, r: usize, seed: u64) -> Mat<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut lam: Vec<f64> = (0..s * r).map(|_| StandardNormal.sample(&mut rng)).collect();
    for i in 0..s {
        let (done, rest) = lam.split_at_mut(i * r);
        orthonormalise_against(done, &mut rest[..r]);
    }
    Mat::from_fn(s, r, |i, k| lam[i * r + k])
}

/// Gram-Schmidt step: `v` minus its components along the orthonormal vectors stored one
/// after another in `basis` (two passes, for orthogonality at round-off), then normalised
/// (a zero `v` stays zero).
#[inline(always)]
fn orthonormalise_against(basis: &[f64], v: &mut [f64]) {
    for _ in 0..2 {
        for b in basis.chunks_exact(v.len()) {
            let d = dot(b, v);
            v.iter_mut().zip(b).for_each(|(x, y)| *x -= d * y);
        }
    }
    let norm = dot(v, v).sqrt();
    let norm = if norm > 0.0 { norm } else { 1.0 };
    v.iter_mut().for_each(|x| *x /= norm);
}

/// Every buffer of one run, allocated once.
struct Work {
    d: Dims,
    /// `M`, row-major `r x r`.
    m: Vec<f64>,
    lam: Vec<f64>,
    trial: Vec<f64>,
    mu: Vec<f64>,
    c: Vec<f64>,
    z: Vec<f64>,
    grad: Vec<f64>,
    /// The Newton matrix, row-major `n x n`.
    h: Vec<f64>,
    step: Vec<f64>,
    /// Orthonormal rotation directions, `k` columns of length `n` (column `c` at `c n`).
    rot: Vec<f64>,
    gbuf: Vec<f64>,
    gram: Vec<f64>,
    chol: Cholesky,
}

impl Work {
    fn new(m: MatRef<'_, f64>, lam0: &Mat<f64>) -> Self {
        let (s, r) = (lam0.nrows(), lam0.ncols());
        let d = Dims { s, r, n: s * r, k: s * (s - 1) / 2 };
        let (n, k) = (d.n, d.k);
        Self {
            d,
            m: (0..r * r).map(|x| m[(x / r, x % r)]).collect(),
            lam: (0..n).map(|x| lam0[(x / r, x % r)]).collect(),
            trial: vec![0.0; n],
            mu: vec![0.0; s * s],
            c: vec![0.0; s * s],
            z: vec![0.0; s * s],
            grad: vec![0.0; n],
            h: vec![0.0; n * n],
            step: vec![0.0; n],
            rot: vec![0.0; n * k],
            gbuf: vec![0.0; n],
            gram: vec![0.0; r * r],
            chol: Cholesky::new(n),
        }
    }

    #[inline(always)]
    fn eval(&mut self, rho: f64) {
        with_dims!(self.d, |d| eval(
            d,
            &self.m,
            &self.lam,
            &self.mu,
            rho,
            &mut self.c,
            &mut self.z,
            &mut self.grad
        ));
    }
}

/// The iteration as a `pulp::WithSimd` (a struct, not a closure, so that the inlined loops
/// are compiled for the instruction set `pulp` dispatches to).
struct Run<'a> {
    work: &'a mut Work,
    set: &'a AlSettings,
}

impl pulp::WithSimd for Run<'_> {
    type Output = (usize, usize);
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> (usize, usize) {
        iterate(self.work, self.set)
    }
}

/// Runs AL-Newton from `lam0` on `m` (symmetric `r x r`, scaled to `max |m| = 1`).
pub(crate) fn solve(m: MatRef<'_, f64>, lam0: Mat<f64>, set: &AlSettings) -> Result<AlOutcome> {
    let mut work = Work::new(m, &lam0);
    let (outer, inner) = pulp::Arch::new().dispatch(Run { work: &mut work, set });
    let Dims { s, r, .. } = work.d;
    let lambda = Mat::from_fn(s, r, |i, k| work.lam[i * r + k]);
    // Z of the Lagrangian (mu only)
    let z = Mat::from_fn(s, s, |i, j| if i == j { 2.0 } else { 1.0 } * work.mu[i * s + j]);
    Ok(AlOutcome { lambda, z, outer, inner })
}

/// The outer (multiplier) and inner (Newton) loops; returns their iteration counts.
#[inline(always)]
fn iterate(w: &mut Work, set: &AlSettings) -> (usize, usize) {
    let s = w.d.s;
    let mut rho = set.rho;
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
            w.eval(rho);
            rotations(w.d, &w.lam, &mut w.rot);
            let gnorm = projected_max(w.d, &w.grad, &w.rot, &mut w.gbuf);
            if gnorm <= set.gtol * 0.1 {
                break;
            }
            inner_total += 1;
            let Some(tau) = newton_step(w, rho, last_tau) else {
                // only a non-finite H gets here; never step with a half-built factor
                break;
            };
            last_tau = tau;
            let slope = dot(&w.grad, &w.step);
            let f0 = lagrangian(w.d, &w.m, &w.lam, &w.mu, rho);
            let mut alpha = 1.0;
            let mut accepted = false;
            for _ in 0..40 {
                for ((t, l), x) in w.trial.iter_mut().zip(&w.lam).zip(&w.step) {
                    *t = l + alpha * x;
                }
                let f1 = lagrangian(w.d, &w.m, &w.trial, &w.mu, rho);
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
            let step_norm = max_abs(&w.step) * alpha;
            std::mem::swap(&mut w.lam, &mut w.trial);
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
        w.eval(rho);
        for i in 0..s {
            for j in i..s {
                let v = w.mu[i * s + j] + rho * w.c[i * s + j];
                w.mu[i * s + j] = v;
                w.mu[j * s + i] = v;
            }
        }
        let cmax = max_abs(&w.c);
        // stationarity of the Lagrangian with the updated multipliers = the AL gradient
        let kkt = max_abs(&w.grad);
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
    (outer, inner_total)
}

/// Sets `w.step` to the Newton direction `-P (H + gamma T T^T + tau I)^-1 P g` at the
/// current point (its gradient, `Z` and rotation basis evaluated). The shift `tau` is added
/// only when the matrix is not positive definite (far from the solution), warm-started at a
/// hundredth of the last one; returns the shift to remember (0 when none was needed), or
/// `None` when no shift up to `1e12 max|H|` makes the matrix factorise.
#[inline(always)]
fn newton_step(w: &mut Work, rho: f64, last_tau: f64) -> Option<f64> {
    with_dims!(w.d, |d| build_hessian(d, &w.m, &w.lam, &w.z, rho, &mut w.h, &mut w.gram));
    add_gauge(w.d, &w.rot, GAUGE, &mut w.h);
    let hscale = w.h.iter().fold(1.0f64, |a, b| a.max(b.abs()));
    let mut tau = (last_tau * 0.01).max(1e-14 * hscale);
    let mut factored = w.chol.factor(&w.h, tau);
    while !factored && tau <= 1e12 * hscale {
        tau = (tau * 10.0).max(1e-8 * hscale);
        factored = w.chol.factor(&w.h, tau);
    }
    if !factored {
        return None;
    }
    for (x, g) in w.step.iter_mut().zip(&w.grad) {
        *x = -g;
    }
    project_out(w.d, &w.rot, &mut w.step);
    w.chol.solve_in_place(&mut w.step);
    project_out(w.d, &w.rot, &mut w.step);
    Some(if tau > 1e-13 * hscale { tau } else { 0.0 })
}

/// Weight of the gauge term (the scaled `M` has `max |M| = 1`).
const GAUGE: f64 = 1.0;

/// Orthonormal basis (`k` columns of length `n`) of the rotation directions
/// `{Omega Lambda : Omega skew}` at `lam`, by Gram-Schmidt.
#[inline(always)]
fn rotations(d: Dims, lam: &[f64], rot: &mut [f64]) {
    let Dims { s, r, n, .. } = d;
    let mut col = 0;
    for i in 0..s {
        for j in i + 1..s {
            let (done, rest) = rot.split_at_mut(col * n);
            let cur = &mut rest[..n];
            cur.fill(0.0);
            cur[i * r..(i + 1) * r].copy_from_slice(&lam[j * r..(j + 1) * r]);
            for (x, l) in cur[j * r..(j + 1) * r].iter_mut().zip(&lam[i * r..(i + 1) * r]) {
                *x = -l;
            }
            orthonormalise_against(done, cur);
            col += 1;
        }
    }
}

/// `max |g - T T^T g|` (gradient without its rotation part).
#[inline(always)]
fn projected_max(d: Dims, grad: &[f64], rot: &[f64], g: &mut [f64]) -> f64 {
    g.copy_from_slice(grad);
    project_out(d, rot, g);
    max_abs(g)
}

/// `v <- (I - T T^T) v`.
#[inline(always)]
fn project_out(d: Dims, rot: &[f64], v: &mut [f64]) {
    for t in rot.chunks_exact(d.n).take(d.k) {
        let dd = dot(t, v);
        for (x, tx) in v.iter_mut().zip(t) {
            *x -= dd * tx;
        }
    }
}

/// `H <- H + gamma T T^T` (`T` the `k` orthonormal rotation directions): curvature along
/// the flat rotations, so that the matrix is non-singular at the solution.
#[inline(always)]
fn add_gauge(d: Dims, rot: &[f64], gamma: f64, h: &mut [f64]) {
    for t in rot.chunks_exact(d.n).take(d.k) {
        for (row, ta) in h.chunks_exact_mut(d.n).zip(t) {
            let g = gamma * ta;
            for (hv, tb) in row.iter_mut().zip(t) {
                *hv += g * tb;
            }
        }
    }
}

/// The Hessian of the augmented Lagrangian (row-major `n x n` into `h`); `gram` is an
/// `r x r` buffer.
#[inline(always)]
fn build_hessian(
    d: Dims,
    m: &[f64],
    lam: &[f64],
    z: &[f64],
    rho: f64,
    h: &mut [f64],
    gram: &mut [f64],
) {
    let Dims { s, r, n, .. } = d;
    // Gauss-Newton part of the Gram block: sum_j l_j l_j^T (+3 l_a l_a^T on the diagonal block)
    gram.fill(0.0);
    for lj in lam.chunks_exact(r) {
        for (k, &ljk) in lj.iter().enumerate() {
            for (g, ljl) in gram[k * r..(k + 1) * r].iter_mut().zip(lj) {
                *g += ljk * ljl;
            }
        }
    }
    for a in 0..s {
        let la = &lam[a * r..(a + 1) * r];
        for b in 0..s {
            let zab = z[a * s + b];
            let lb = &lam[b * r..(b + 1) * r];
            for k in 0..r {
                let start = (a * r + k) * n + b * r;
                let row = &mut h[start..start + r];
                if a == b {
                    let (mk, gk, lak) = (&m[k * r..(k + 1) * r], &gram[k * r..(k + 1) * r], la[k]);
                    for (((hv, mv), gv), lal) in row.iter_mut().zip(mk).zip(gk).zip(la) {
                        *hv = mv + rho * (gv + 3.0 * lak * lal);
                    }
                } else {
                    let lbk = lb[k];
                    for (hv, lal) in row.iter_mut().zip(la) {
                        *hv = rho * lbk * lal;
                    }
                }
                row[k] += zab;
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

    fn row_major(a: &Mat<f64>) -> Vec<f64> {
        crate::linalg::row_major(a.as_ref())
    }

    /// Finite differences of the Lagrangian match the analytic gradient and Hessian.
    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let d = Dims { s: 2, r: 5, n: 10, k: 1 };
        let m = row_major(&test_m());
        let lam = row_major(&random_start(2, 5, 3));
        let mu = row_major(&Mat::from_fn(2, 2, |i, j| 0.1 * (i + j) as f64 + 0.05));
        let rho = 3.0;
        let grad_at = |l: &[f64]| {
            let (mut c, mut z, mut g) = (vec![0.0; 4], vec![0.0; 4], vec![0.0; 10]);
            eval(d, &m, l, &mu, rho, &mut c, &mut z, &mut g);
            (z, g)
        };
        let (z, grad) = grad_at(&lam);
        let mut h = vec![0.0; 100];
        build_hessian(d, &m, &lam, &z, rho, &mut h, &mut [0.0; 25]);
        let eps = 1e-6;
        for idx in 0..10 {
            let mut p = lam.clone();
            p[idx] += eps;
            let mut q = lam.clone();
            q[idx] -= eps;
            let fd =
                (lagrangian(d, &m, &p, &mu, rho) - lagrangian(d, &m, &q, &mu, rho)) / (2.0 * eps);
            assert!((fd - grad[idx]).abs() < 1e-8, "gradient {idx}");
            let (gp, gq) = (grad_at(&p).1, grad_at(&q).1);
            for jdx in 0..10 {
                let fdh = (gp[jdx] - gq[jdx]) / (2.0 * eps);
                assert!((fdh - h[jdx * 10 + idx]).abs() < 1e-7, "hessian {jdx},{idx}");
            }
        }
    }

    /// The rotation basis `T` is orthonormal and spans the rotations `Omega Lambda`
    /// (`Omega` skew), and the gauge term is `gamma T T^T`.
    #[test]
    fn rotation_basis_and_gauge_term() {
        let d = Dims { s: 3, r: 4, n: 12, k: 3 };
        let lam = row_major(&random_start(3, 4, 5));
        let mut rot = vec![0.0; 36];
        rotations(d, &lam, &mut rot);
        let t = Mat::from_fn(12, 3, |a, c| rot[c * 12 + a]);
        assert!((t.transpose() * &t - Mat::<f64>::identity(3, 3)).norm_max() < 1e-14);
        // every rotation direction lies in the span of T
        let p = Mat::<f64>::identity(12, 12) - &t * t.transpose();
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            let dir = Mat::from_fn(12, 1, |x, _| {
                let (a, k) = (x / 4, x % 4);
                if a == i {
                    lam[j * 4 + k]
                } else if a == j {
                    -lam[i * 4 + k]
                } else {
                    0.0
                }
            });
            assert!((&p * &dir).norm_max() < 1e-14, "rotation ({i}, {j})");
        }
        let b = Mat::from_fn(12, 12, |i, j| ((i * 12 + j) as f64 * 0.37).sin());
        let hm = &b + b.transpose();
        let mut h = row_major(&hm);
        add_gauge(d, &rot, 0.7, &mut h);
        let want = &hm + &t * t.transpose() * 0.7;
        for i in 0..12 {
            for j in 0..12 {
                assert!((h[i * 12 + j] - want[(i, j)]).abs() < 1e-14, "({i}, {j})");
            }
        }
    }

    /// Steps never move along the rotations: each is orthogonal to the rotation basis
    /// at the point it starts from.
    #[test]
    fn steps_are_orthogonal_to_the_rotations() {
        let m = row_major(&test_m());
        let d = Dims { s: 2, r: 5, n: 10, k: 1 };
        let start = random_start(2, 5, 9);
        let mut w = Work::new(MatRef::from_row_major_slice(&m, 5, 5), &start);
        // unit rows that are not orthogonal: an indefinite Newton matrix, a shifted step
        for k in 0..5 {
            w.lam[5 + k] = (w.lam[5 + k] + w.lam[k]) / std::f64::consts::SQRT_2;
        }
        w.eval(1.0);
        rotations(d, &w.lam, &mut w.rot);
        assert!(newton_step(&mut w, 1.0, 0.0).is_some());
        assert!(dot(&w.rot, &w.step).abs() < 1e-15);
        assert!(dot(&w.grad, &w.step) < 0.0, "a descent direction");
    }

    /// A Newton matrix that no shift makes positive definite (here: NaN in `M`) ends the
    /// run where it started instead of stepping with a half-built factor.
    #[test]
    fn non_finite_newton_matrix_takes_no_step() {
        let mut m = test_m();
        m[(1, 2)] = f64::NAN;
        m[(2, 1)] = f64::NAN;
        let set = AlSettings { max_outer: 3, max_inner: 5, ctol: 1e-14, gtol: 1e-13, rho: 1.0 };
        let start = random_start(2, 5, 7);
        let out = solve(m.as_ref(), start.clone(), &set).unwrap();
        assert_eq!(out.inner, 3, "one attempted step per outer iteration");
        assert!((&out.lambda - &start).norm_max() == 0.0);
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
