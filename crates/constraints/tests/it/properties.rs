//! Property tests: AL-Newton reaches a KKT point of the paper's program and the same
//! subspace (and N̂) as the closed form, on random problems.

use faer::Mat;
use nullspace_constraints::{ConstraintMethod, ConstraintParams, Problem};
use proptest::prelude::*;

use crate::common::{log10_nppe, row_projector, wiping_reached};

fn random_problem(t: usize, q: usize, n: usize, planted: usize, seed: u64) -> Problem {
    // v_n = J_n u_n with J_n random and u_n chosen so that v_n avoids `planted` fixed
    // directions (plus generic spectrum elsewhere).
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let hidden = Mat::from_fn(planted, t, |_, _| next());
    let mut p = Problem::new(t).unwrap();
    for _ in 0..n {
        let j = Mat::from_fn(t, q, |_, _| next());
        let u0 = Mat::from_fn(q, 1, |_, _| next());
        let u = if planted > 0 {
            let a = &hidden * &j;
            crate::common::null_projector(&a) * u0
        } else {
            u0
        };
        let uv: Vec<f64> = (0..q).map(|i| u[(i, 0)]).collect();
        p.push(j.as_ref(), &uv).unwrap();
    }
    p
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn al_newton_equals_closed_form(t in 3usize..9, s_frac in 0.0f64..1.0, planted in 0usize..2, n_extra in 0usize..20, seed in any::<u64>(), init in any::<u64>()) {
        let s = 1 + ((t - 2) as f64 * s_frac) as usize; // 1..t-1
        let q = t + 1;
        let planted = planted * s; // either none or exactly s hidden rows
        let problem = random_problem(t, q, t + n_extra, planted, seed);
        let base = ConstraintParams { rows: Some(s), seed: init, ..Default::default() };
        let a = ConstraintParams { method: ConstraintMethod::AlNewton, ..base }.fit(&problem).unwrap();
        let e = ConstraintParams { method: ConstraintMethod::Eigen, ..base }.fit(&problem).unwrap();
        prop_assert!(a.report.max_constraint_violation < 1e-13, "c = {}", a.report.max_constraint_violation);
        prop_assert!(a.report.kkt_residual < 1e-11, "kkt = {}", a.report.kkt_residual);
        prop_assert!(a.report.optimality_gap < 1e-10, "gap = {}", a.report.optimality_gap);
        let gap = a.report.identifiability.relative_gap.max(1e-300);
        let diff = (row_projector(a.model.lambda()) - row_projector(e.model.lambda())).norm_max();
        prop_assert!(diff < 1e-10 / gap, "subspace diff {diff}, gap {gap}");
        // same N̂ for a new Jacobian
        let j = Mat::from_fn(t, q, |i, k| ((i * q + k) as f64 * 0.77).sin());
        let na = a.model.null_space_projector(j.as_ref()).unwrap();
        let ne = e.model.null_space_projector(j.as_ref()).unwrap();
        prop_assert!((&na - &ne).norm_max() < 1e-9 / gap);
    }

    #[test]
    fn projector_laws(t in 2usize..8, q in 2usize..8, seed in any::<u64>()) {
        let mut state = seed | 1;
        let mut next = || { state ^= state << 13; state ^= state >> 7; state ^= state << 17; (state % 2000) as f64 / 1000.0 - 1.0 };
        // a model has 1 <= s < t orthonormal rows (Gram-Schmidt of random rows)
        let s = 1 + (seed as usize % (t - 1).min(q));
        let mut lam = Mat::from_fn(s, t, |_, _| next());
        for i in 0..s {
            for k in 0..i {
                let d: f64 = (0..t).map(|c| lam[(i, c)] * lam[(k, c)]).sum();
                for c in 0..t {
                    lam[(i, c)] -= d * lam[(k, c)];
                }
            }
            let norm = (0..t).map(|c| lam[(i, c)] * lam[(i, c)]).sum::<f64>().sqrt();
            prop_assume!(norm > 1e-6);
            for c in 0..t {
                lam[(i, c)] /= norm;
            }
        }
        let j = Mat::from_fn(t, q, |_, _| next());
        let model = nullspace_constraints::ConstraintModel::new(lam.clone()).unwrap();
        let n = model.null_space_projector(j.as_ref()).unwrap();
        let a = &lam * &j;
        prop_assert!((&a * &n).norm_max() < 1e-10 * (1.0 + a.norm_max()));
        prop_assert!((&n * &n - &n).norm_max() < 1e-12);
        prop_assert!((&n - n.transpose()).norm_max() < 1e-14);
    }

    /// A constraint row reached only weakly: the Jacobians of the wiping-like task are
    /// scaled by `alpha` in 1e-3 .. 1e-2 along a task direction `d` (the first constraint
    /// row, or a mix of it with another position direction). AL-Newton and the closed form
    /// agree, satisfy the KKT conditions of the generalised problem to its rounding, and
    /// recover the constraint to the rounding of the sums `M` and `G` (see
    /// docs/constraints.md). The refinement itself, at a reach of 1e-10, is tested on the
    /// Fig. 3 data in the xtask.
    #[test]
    fn weakly_reached_constraint_is_recovered_to_round_off(log_alpha in -3.0f64..-2.0, mix in 0.0f64..1.0, seed in 0u64..1000, init in any::<u64>()) {
        let alpha = 10f64.powf(log_alpha);
        let base = wiping_reached(40, seed, |_| {});
        // d: the first constraint row (the surface normal in the position block) mixed with
        // the position x axis, unit norm; the position block is fully reached before scaling
        let dir = Mat::from_fn(9, 1, |i, _| base.lambda[(0, i)] + if i == 0 { mix } else { 0.0 });
        let norm = dir.norm_l2();
        let d = Mat::from_fn(9, 1, |i, _| dir[(i, 0)] / norm);
        let data = wiping_reached(300, seed, |j| {
            // J <- (I - (1 - alpha) d d^T) J
            let dj = d.transpose() * &*j;
            for i in 0..9 {
                for k in 0..j.ncols() {
                    j[(i, k)] -= (1.0 - alpha) * d[(i, 0)] * dj[(0, k)];
                }
            }
        });
        let problem = data.problem(false);
        let p = ConstraintParams { rows: Some(3), seed: init, ..Default::default() };
        let a = ConstraintParams { method: ConstraintMethod::AlNewton, ..p }.fit(&problem).unwrap();
        let e = ConstraintParams { method: ConstraintMethod::Eigen, ..p }.fit(&problem).unwrap();
        for f in [&a, &e] {
            let r = &f.report;
            prop_assert!(r.identifiability.unique, "{}", r.identifiability.note);
            prop_assert!(r.identifiability.weakest_reach < 1e-3, "{}", r.identifiability.weakest_reach);
            let err = log10_nppe(&data, &f.model);
            // KKT of the generalised problem (residual from M and G, rounded to eps |M| in
            // task coordinates, so eps |M| g_min^{-1/2} whitened) and its constraint
            let kkt_floor = 100.0 * f64::EPSILON / r.identifiability.weakest_reach.sqrt();
            prop_assert!(r.kkt_residual < kkt_floor, "kkt = {} > {kkt_floor}", r.kkt_residual);
            prop_assert!(r.max_constraint_violation < 1e-13, "c = {}", r.max_constraint_violation);
            // the Ky Fan floor comes from the EVD of the whitened M_r, rounded to eps / g_min
            let gap_floor = 100.0 * f64::EPSILON / r.identifiability.weakest_reach;
            prop_assert!(r.optimality_gap.abs() < gap_floor, "gap = {} > {gap_floor}", r.optimality_gap);
            // The floor is the rounding of the sums M and G themselves, not the solver: the
            // same samples summed in reverse order move log10 nPPE by up to 4 decades, while
            // the true constraint scores -27 to -29 here. Those rounding errors are whitened
            // by g_min^{-1} (as above), so nPPE, a square, is bounded by about
            // (eps / g_min)^2: 6000 random fits stayed 0.9 decades or more below it.
            let nppe_floor = 2.0 * (f64::EPSILON / r.identifiability.weakest_reach).log10() + 0.5;
            prop_assert!(err < nppe_floor, "log10 nPPE = {err} > {nppe_floor} at alpha = {alpha:e}, mix = {mix}");
        }
        let diff = (row_projector(a.model.lambda()) - row_projector(e.model.lambda())).norm_max();
        prop_assert!(diff < 1e-10, "AL-Newton and closed form differ by {diff}");
    }
}
