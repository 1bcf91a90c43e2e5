//! Integration tests: the metric orderings nUPE >= nCPE >= nCCE, nPPE >= nPOE on random constrained data.
#![allow(clippy::unwrap_used)]

use faer::{Mat, MatRef};
use nullspace_eval::{ccl_project, ncce, ncpe, npoe, nppe, nupe};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `I - A^+ A` for a random full-rank `s x q` constraint.
///
/// Built as `I - Q Q^T` from a QR of `A^T`, so the projector is symmetric and idempotent
/// to rounding whatever the conditioning of `A`: the orderings below are exact only for
/// an exact projector, and a normal-equations construction (`A^T (A A^T)^-1 A`) breaks
/// them by `cond(A A^T)` times machine epsilon.
fn random_projector(rng: &mut ChaCha8Rng, s: usize, q: usize) -> Mat<f64> {
    let a_t = Mat::<f64>::from_fn(q, s, |_, _| rng.random_range(-1.0..1.0));
    let basis = a_t.qr().compute_thin_Q();
    Mat::<f64>::identity(q, q) - &basis * basis.transpose()
}

fn apply_rows(ps: &[Mat<f64>], v: MatRef<'_, f64>) -> Mat<f64> {
    let q = v.ncols();
    Mat::from_fn(v.nrows(), q, |i, j| (0..q).map(|k| ps[i][(j, k)] * v[(i, k)]).sum())
}

/// A random policy, one row per projector, each row resampled until at least 1e-3 of it
/// passes its projector: the CCL projection onto an almost-zero `ns_u` row is
/// ill-conditioned, and one such row would widen the tolerance of the whole test.
fn visible_policy(rng: &mut ChaCha8Rng, projectors: &[Mat<f64>]) -> Mat<f64> {
    let q = projectors.first().map_or(0, |p| p.nrows());
    let mut pi = Mat::<f64>::zeros(projectors.len(), q);
    for (i, p) in projectors.iter().enumerate() {
        loop {
            let row = Mat::<f64>::from_fn(q, 1, |_, _| rng.random_range(-1.0..1.0));
            if (p * &row).norm_l2() >= 1e-3 * row.norm_l2() {
                pi.row_mut(i).copy_from(row.col(0).transpose());
                break;
            }
        }
    }
    pi
}

/// The largest `|pi_n| / |ns_u_n|` over the rows, at least 1 (at most 1e3 with
/// [`visible_policy`]).
fn worst_amplification(pi: MatRef<'_, f64>, ns_u: MatRef<'_, f64>) -> f64 {
    let norm = |m: MatRef<'_, f64>, i: usize| m.row(i).iter().map(|x| x * x).sum::<f64>().sqrt();
    (0..pi.nrows()).map(|i| norm(pi, i) / norm(ns_u, i)).fold(1.0, f64::max)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// On noise-free data nUPE >= nCPE >= nCCE and nPPE >= nPOE, for any estimate.
    #[test]
    fn orderings_hold(seed in any::<u64>(), q in 2usize..7, n in 2usize..40, noise in 0.0f64..2.0) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = rng.random_range(1..q);
        let projectors: Vec<_> = (0..n).map(|_| random_projector(&mut rng, s, q)).collect();
        let learned: Vec<_> = (0..n).map(|_| random_projector(&mut rng, s, q)).collect();
        let pi = visible_policy(&mut rng, &projectors);
        let pi_hat = Mat::from_fn(n, q, |i, j| pi[(i, j)] + noise * rng.random_range(-1.0..1.0));
        let ns_u = apply_rows(&projectors, pi.as_ref());
        let n_pi_hat = apply_rows(&projectors, pi_hat.as_ref());
        let mut p_pi_hat = Mat::<f64>::zeros(n, q);
        for i in 0..n {
            let ns: Vec<f64> = (0..q).map(|j| ns_u[(i, j)]).collect();
            let v: Vec<f64> = (0..q).map(|j| pi_hat[(i, j)]).collect();
            let mut out = vec![0.0; q];
            ccl_project(&ns, &v, &mut out);
            for j in 0..q { p_pi_hat[(i, j)] = out[j]; }
        }
        let upe = nupe(pi.as_ref(), pi_hat.as_ref()).unwrap();
        let cpe = ncpe(ns_u.as_ref(), n_pi_hat.as_ref(), pi.as_ref()).unwrap();
        let cce = ncce(ns_u.as_ref(), p_pi_hat.as_ref(), pi.as_ref()).unwrap();
        // The CCL projection onto a row of `ns_u` turns rounding in that row's direction
        // into an error `|pi| / |ns_u|` times larger, so the tolerance carries that factor.
        let tol = 1e-12 * (1.0 + upe) * worst_amplification(pi.as_ref(), ns_u.as_ref());
        prop_assert!(upe + tol >= cpe, "nUPE {upe} < nCPE {cpe}");
        prop_assert!(cpe + tol >= cce, "nCPE {cpe} < nCCE {cce}");

        let learned_pi = apply_rows(&learned, pi.as_ref());
        let learned_ns = apply_rows(&learned, ns_u.as_ref());
        // Random projected data have non-zero variance, so both metrics must exist: an
        // error here is a failure, not a case to skip.
        let ppe = nppe(ns_u.as_ref(), learned_pi.as_ref(), ns_u.as_ref()).unwrap();
        let poe = npoe(ns_u.as_ref(), learned_ns.as_ref(), ns_u.as_ref()).unwrap();
        prop_assert!(ppe + 1e-12 * (1.0 + ppe) >= poe, "nPPE {ppe} < nPOE {poe}");
    }

    /// The true projector gives zero projection errors; a wrong one does not.
    #[test]
    fn true_projector_scores_zero(seed in any::<u64>()) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (n, q) = (20, 5);
        let projectors: Vec<_> = (0..n).map(|_| random_projector(&mut rng, 2, q)).collect();
        let pi = Mat::<f64>::from_fn(n, q, |_, _| rng.random_range(-1.0..1.0));
        let ns_u = apply_rows(&projectors, pi.as_ref());
        let again = apply_rows(&projectors, ns_u.as_ref());
        prop_assert!(nppe(ns_u.as_ref(), ns_u.as_ref(), ns_u.as_ref()).unwrap() == 0.0);
        prop_assert!(npoe(ns_u.as_ref(), again.as_ref(), ns_u.as_ref()).unwrap() < 1e-25);
        let identity: Vec<_> = (0..n).map(|_| Mat::<f64>::identity(q, q)).collect();
        let unprojected = apply_rows(&identity, pi.as_ref());
        prop_assert!(nppe(ns_u.as_ref(), unprojected.as_ref(), ns_u.as_ref()).unwrap() > 1e-3);
    }
}
