//! Towell et al.'s estimator: gradient against finite differences, recovery of a known
//! `w`, monotone Levenberg-Marquardt, determinism.

use faer::Mat;
use nullspace_data::{Dataset, Matrix};
use nullspace_separation::ncl::{fit_ncl, residuals, residuals_and_jacobian};
use nullspace_separation::{SeparationMethod, SeparationParams};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]
    /// dr_n/dW against central differences, at random W, features and actions.
    #[test]
    fn jacobian_matches_finite_differences(
        w in proptest::collection::vec(-1.0f64..1.0, 3 * 4),
        u in proptest::collection::vec(-1.0f64..1.0, 5 * 3),
        b in proptest::collection::vec(0.05f64..1.0, 5 * 4),
    ) {
        let w = Mat::from_fn(3, 4, |i, j| w[i * 4 + j]);
        let u = Mat::from_fn(5, 3, |i, j| u[i * 3 + j]);
        let beta = Mat::from_fn(5, 4, |i, j| b[i * 4 + j]);
        let w_hat = &beta * w.transpose();
        // Keep away from |ŵ| = 0, where r is not differentiable.
        prop_assume!((0..5).all(|n| (0..3).map(|i| w_hat[(n, i)].powi(2)).sum::<f64>() > 1e-2));
        let (r, jac) = residuals_and_jacobian(w.as_ref(), beta.as_ref(), u.as_ref());
        prop_assert_eq!(&r, &residuals(w.as_ref(), beta.as_ref(), u.as_ref()));
        let h = 1e-6;
        for c in 0..12 {
            let (i, j) = (c / 4, c % 4);
            let mut plus = w.clone();
            plus[(i, j)] += h;
            let mut minus = w.clone();
            minus[(i, j)] -= h;
            let rp = residuals(plus.as_ref(), beta.as_ref(), u.as_ref());
            let rm = residuals(minus.as_ref(), beta.as_ref(), u.as_ref());
            for n in 0..5 {
                let fd = (rp[n] - rm[n]) / (2.0 * h);
                let scale = 1.0 + fd.abs().max(jac[(n, c)].abs());
                prop_assert!((fd - jac[(n, c)]).abs() < 1e-5 * scale, "n {} c {}: fd {} analytic {}", n, c, fd, jac[(n, c)]);
            }
        }
    }
}

/// A constraint that turns with the state: `x = theta in [0, 2 pi)`, `A(theta) =
/// [-sin, cos]`, `w(theta) = r(theta) [cos, sin]` (so `A w = 0`), and each of `demos`
/// demonstrations pushes along `A^T` with its own task `b_d(theta)`.
fn turning(demos: usize, per_demo: usize) -> (Dataset, Vec<f64>) {
    let (mut x, mut u, mut w) = (Vec::new(), Vec::new(), Vec::new());
    for d in 0..demos {
        for k in 0..per_demo {
            let theta = std::f64::consts::TAU * (k as f64 + 0.37 * d as f64) / per_demo as f64;
            let r = 1.0 + 0.3 * theta.sin();
            let b = (d as f64 - 0.5 * demos as f64) * 0.4 + 0.2 * (2.0 * theta + d as f64).cos();
            let wn = [r * theta.cos(), r * theta.sin()];
            x.push(theta);
            u.extend([wn[0] - b * theta.sin(), wn[1] + b * theta.cos()]);
            w.extend(wn);
        }
    }
    let n = demos * per_demo;
    let data =
        Dataset::from_states(Matrix::new(n, 1, x).unwrap(), Matrix::new(n, 2, u).unwrap()).unwrap();
    (data, w)
}

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    (num / b.iter().map(|y| y * y).sum::<f64>()).sqrt()
}

#[test]
fn recovers_a_known_null_space_component() {
    let (data, w) = turning(6, 80);
    let raw = relative_error(data.u.as_slice(), &w);
    let p = SeparationParams { method: SeparationMethod::Ncl, models: 12, ..Default::default() };
    let s = p.fit(&data).unwrap();
    let err = relative_error(s.null_space.as_slice(), &w);
    assert!(raw > 0.5, "the task part is not small: {raw}");
    assert!(err < 2e-2, "relative error of ŵ {err} (raw u: {raw})");
    // v ⊥ w: the estimated task part is orthogonal to the estimate, on average.
    let mean_dot = (0..data.len())
        .map(|n| {
            let (a, b) = (s.null_space.row(n), s.task.row(n));
            (a[0] * b[0] + a[1] * b[1]).abs()
        })
        .sum::<f64>()
        / data.len() as f64;
    assert!(mean_dot < 1e-2, "mean |ŵ·(u-ŵ)| = {mean_dot}");
}

#[test]
fn levenberg_marquardt_decreases_the_objective_monotonically() {
    let (data, _) = turning(5, 60);
    let x = data.x.view();
    let u = data.u.view();
    let p = SeparationParams { models: 10, ..Default::default() };
    let (_, report) = fit_ncl(x, u, &p, 0).unwrap();
    let h = &report.objective_history;
    assert!(h.len() > 3, "too few accepted steps: {h:?}");
    assert!(h.windows(2).all(|w| w[1] <= w[0]), "{h:?}");
    assert!(h[h.len() - 1] < 1e-2 * h[0], "E fell only from {} to {}", h[0], h[h.len() - 1]);
}

#[test]
fn separation_is_deterministic_and_independent_of_parallelism() {
    let (data, _) = turning(4, 50);
    let mut groups = vec![0i64; 100];
    groups.extend(vec![1i64; 100]);
    let mut data = data;
    data.group = Some(groups);
    let p = SeparationParams { method: SeparationMethod::Ncl, models: 8, ..Default::default() };
    let a = p.fit(&data).unwrap();
    let b = SeparationParams { parallel: true, ..p }.fit(&data).unwrap();
    assert_eq!(a.null_space, b.null_space);
    assert_eq!(a.report.groups, b.report.groups);
}

#[test]
fn too_few_samples_for_the_model_is_an_error_naming_the_group() {
    let (data, _) = turning(1, 10);
    let p = SeparationParams { method: SeparationMethod::Ncl, models: 20, ..Default::default() };
    assert!(matches!(
        p.fit(&data),
        Err(nullspace_separation::Error::TooFewSamples { group: 0, samples: 10, needed: 20, .. })
    ));
}

/// With the groups separated in parallel, the error is the first group's, whatever thread
/// meets its error first (rayon's collect into a `Result` keeps the first one met). Group 0
/// is large, so its error comes after copying its samples, when the small groups' errors
/// have long been met on the other threads.
#[test]
fn the_error_of_a_parallel_separation_names_the_first_failing_group() {
    let (big, _) = turning(1, 400_000);
    let (small, _) = turning(15, 10);
    let cat = |a: &Matrix, b: &Matrix| {
        let v = [a.as_slice(), b.as_slice()].concat();
        Matrix::new(a.rows() + b.rows(), a.cols(), v).unwrap()
    };
    let mut data = Dataset::from_states(cat(&big.x, &small.x), cat(&big.u, &small.u)).unwrap();
    let groups = (0..big.len()).map(|_| 0).chain((0..small.len()).map(|i| 1 + i as i64 / 10));
    data.group = Some(groups.collect());
    let p = SeparationParams {
        method: SeparationMethod::Ncl,
        models: 500_000,
        parallel: true,
        ..Default::default()
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
    for _ in 0..5 {
        let e = pool.install(|| p.fit(&data));
        assert!(
            matches!(e, Err(nullspace_separation::Error::TooFewSamples { group: 0, .. })),
            "{e:?}"
        );
    }
}
