//! Each learner on the wiping-like problem, the identifiability report and the errors.

use faer::Mat;
use nullspace_constraints::{ConstraintMethod, ConstraintParams, Error, Problem};

use crate::common::{log10_nppe, row_projector, wiping};

fn params(method: ConstraintMethod, seed: u64) -> ConstraintParams {
    ConstraintParams { method, rows: Some(3), seed, ..Default::default() }
}

#[test]
fn al_newton_recovers_the_wiping_constraint() {
    let data = wiping(300, 1);
    let problem = data.problem(false);
    let truth = row_projector(data.lambda.as_ref());
    for seed in 0..5 {
        let f = params(ConstraintMethod::AlNewton, seed).fit(&problem).unwrap();
        let r = &f.report;
        assert!(r.max_constraint_violation < 1e-13, "c = {}", r.max_constraint_violation);
        assert!(r.kkt_residual < 1e-12, "kkt = {}", r.kkt_residual);
        assert!(r.optimality_gap.abs() < 1e-12, "gap = {}", r.optimality_gap);
        assert!(r.outer_iterations <= 10, "outer = {}", r.outer_iterations);
        let p = row_projector(f.model.lambda());
        assert!((&p - &truth).norm_max() < 1e-11, "subspace error {}", (&p - &truth).norm_max());
        let e = log10_nppe(&data, &f.model);
        assert!(e < -26.0, "log10 nPPE = {e}");
    }
}

#[test]
fn closed_form_matches_al_newton_and_truth() {
    let data = wiping(200, 2);
    let problem = data.problem(false);
    let e = params(ConstraintMethod::Eigen, 0).fit(&problem).unwrap();
    let a = params(ConstraintMethod::AlNewton, 9).fit(&problem).unwrap();
    let (pe, pa) = (row_projector(e.model.lambda()), row_projector(a.model.lambda()));
    assert!((&pe - &pa).norm_max() < 1e-11);
    assert!((&pe - row_projector(data.lambda.as_ref())).norm_max() < 1e-11);
    assert!(e.report.max_constraint_violation < 1e-13);
    assert!(e.report.kkt_residual < 1e-12);
    // same N̂ on a sample
    let ne = e.model.null_space_projector(data.jacobian(3)).unwrap();
    let na = a.model.null_space_projector(data.jacobian(3)).unwrap();
    assert!((&ne - &na).norm_max() < 1e-11);
}

#[test]
fn identifiability_is_detected_and_resolved() {
    let data = wiping(200, 3);
    let problem = data.problem(false);
    let f = params(ConstraintMethod::Eigen, 0).fit(&problem).unwrap();
    let id = &f.report.identifiability;
    assert_eq!(id.near_zero, 5, "{id:?}");
    assert_eq!(id.unreached, 2);
    assert_eq!(id.solved_dimension, 7);
    assert!(id.unique);
    assert!(id.note.contains("no J_n reaches"), "{}", id.note);
    // Lambda J_n keeps full rank 3
    let a = f.model.lambda() * data.jacobian(0);
    let sv = a.singular_values().unwrap();
    assert!(sv[2] > 1e-3 * sv[0]);
    // without the restriction the report says the subspace is not unique
    let loose = ConstraintParams { restrict_to_reach: false, ..params(ConstraintMethod::Eigen, 0) };
    let g = loose.fit(&problem).unwrap();
    assert!(!g.report.identifiability.unique);
    assert_eq!(g.report.identifiability.near_zero_solved, 5);
    assert!(g.report.identifiability.note.contains("NOT unique"));
}

#[test]
fn rows_are_chosen_from_the_spectrum() {
    let data = wiping(100, 4);
    let problem = data.problem(true);
    for method in
        [ConstraintMethod::AlNewton, ConstraintMethod::Eigen, ConstraintMethod::SphericalLm]
    {
        let f =
            ConstraintParams { method, rows: None, ..Default::default() }.fit(&problem).unwrap();
        assert_eq!(f.report.rows, 3, "{method}: {}", f.report.rows_choice);
        assert!(
            f.report.rows_choice.contains("chosen") || f.report.rows_choice.contains("toolbox")
        );
    }
}

#[test]
fn spherical_lm_recovers_the_wiping_constraint() {
    let data = wiping(150, 5);
    let problem = data.problem(true);
    let truth = row_projector(data.lambda.as_ref());
    let f = params(ConstraintMethod::SphericalLm, 3).fit(&problem).unwrap();
    assert_eq!(f.model.rows(), 3);
    assert!(f.report.max_constraint_violation < 1e-12);
    let p = row_projector(f.model.lambda());
    assert!((&p - &truth).norm_max() < 1e-4, "subspace error {}", (&p - &truth).norm_max());
    let e = log10_nppe(&data, &f.model);
    assert!(e < -8.0, "log10 nPPE = {e}");
    assert!(f.report.inner_iterations > 0);
}

#[test]
fn spherical_lm_on_a_single_hidden_direction() {
    // J = I in R^4, constraint along a fixed unit vector w: u orthogonal to w.
    let w = [0.5, -0.5, 0.5, 0.5];
    let mut p = Problem::with_samples(4).unwrap();
    let eye = Mat::<f64>::identity(4, 4);
    let mut state = 12345u64;
    for _ in 0..40 {
        let r: Vec<f64> = (0..4)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state % 10_000) as f64 / 5_000.0 - 1.0
            })
            .collect();
        let d: f64 = r.iter().zip(&w).map(|(a, b)| a * b).sum();
        let u: Vec<f64> = r.iter().zip(&w).map(|(a, b)| a - d * b).collect();
        p.push(eye.as_ref(), &u).unwrap();
    }
    let f = ConstraintParams {
        method: ConstraintMethod::SphericalLm,
        rows: None,
        ..Default::default()
    }
    .fit(&p)
    .unwrap();
    assert_eq!(f.model.rows(), 1, "{}", f.report.rows_choice);
    let dot: f64 = (0..4).map(|i| f.model.lambda()[(0, i)] * w[i]).sum();
    assert!((dot.abs() - 1.0).abs() < 1e-10, "dot = {dot}");
}

#[test]
fn bad_inputs_are_typed_errors() {
    let data = wiping(30, 6);
    let problem = data.problem(false);
    assert!(matches!(
        ConstraintParams { rows: Some(9), ..Default::default() }.fit(&problem),
        Err(Error::InvalidRows { rows: 9, t: 9 })
    ));
    assert!(matches!(
        params(ConstraintMethod::SphericalLm, 0).fit(&problem),
        Err(Error::SamplesRequired { method: "spherical-lm" })
    ));
    let empty = Problem::new(9).unwrap();
    assert!(matches!(
        params(ConstraintMethod::Eigen, 0).fit(&empty),
        Err(Error::TooFewSamples { .. })
    ));
    let zeros =
        Problem::from_row_major(9, 7, &data.jacobians[..63 * 5], &[0.0; 35], false).unwrap();
    assert!(matches!(
        params(ConstraintMethod::AlNewton, 0).fit(&zeros),
        Err(Error::AllZeroActions { samples: 5 })
    ));
    // Finite inputs whose squares overflow: named as overflow, not as zero actions.
    let mut u_huge = data.u[..35].to_vec();
    u_huge[3] = 1e300;
    let huge = Problem::from_row_major(9, 7, &data.jacobians[..63 * 5], &u_huge, false).unwrap();
    let err = params(ConstraintMethod::AlNewton, 0).fit(&huge).unwrap_err();
    assert!(matches!(err, Error::Overflow { what } if what.starts_with("M ")), "{err:?}");
    assert!(err.to_string().contains("overflow"));
    let mut j_huge = data.jacobians[..63 * 5].to_vec();
    j_huge[10] = 1e300;
    let mut u_zero_there = data.u[..35].to_vec();
    u_zero_there[..7].iter_mut().for_each(|v| *v = 0.0);
    let huge_j = Problem::from_row_major(9, 7, &j_huge, &u_zero_there, false).unwrap();
    assert!(matches!(
        params(ConstraintMethod::Eigen, 0).fit(&huge_j),
        Err(Error::Overflow { what: "G = sum J J^T" })
    ));
    let few =
        Problem::from_row_major(9, 7, &data.jacobians[..63 * 2], &data.u[..14], false).unwrap();
    assert!(matches!(
        params(ConstraintMethod::Eigen, 0).fit(&few),
        Err(Error::TooFewSamples { needed: 4, found: 2 })
    ));
    let bad = ConstraintParams { penalty: 0.0, ..Default::default() };
    assert!(matches!(bad.fit(&problem), Err(Error::InvalidParameter { name: "penalty", .. })));
}

#[test]
fn partial_problems_merge_to_the_same_fit() {
    let data = wiping(120, 7);
    let whole = data.problem(false);
    let mut a = Problem::from_row_major(9, 7, &data.jacobians[..60 * 63], &data.u[..60 * 7], false)
        .unwrap();
    let b = Problem::from_row_major(9, 7, &data.jacobians[60 * 63..], &data.u[60 * 7..], false)
        .unwrap();
    a.merge(&b).unwrap();
    let fa = params(ConstraintMethod::Eigen, 0).fit(&a).unwrap();
    let fw = params(ConstraintMethod::Eigen, 0).fit(&whole).unwrap();
    assert!(
        (row_projector(fa.model.lambda()) - row_projector(fw.model.lambda())).norm_max() < 1e-11
    );
}
