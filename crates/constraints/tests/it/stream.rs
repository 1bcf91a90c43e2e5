//! The grouped learner and scorer fed block by block: the same bits as the whole data in
//! one call, whatever the blocks (1 sample, blocks that split a group's runs, chunks of
//! the kernel and one more, everything), with groups that interleave and come back.

use faer::MatRef;
use nullspace_constraints::{
    ConstraintMethod, ConstraintParams, ConstraintTruth, GroupedConstraints, GroupedLearner,
};
use nullspace_data::StackRef;

use crate::common::wiping;

/// Three wiping sets with ids 5, 0, 2 in runs of 37, 5 and 300 samples (blocks split the
/// last into several chunks), revisited.
struct Mixed {
    jac: Vec<f64>,
    u: Vec<f64>,
    pi: Vec<f64>,
    groups: Vec<i64>,
}

fn mixed() -> Mixed {
    let sets =
        [(5i64, wiping(300, 11), 37usize), (0, wiping(300, 12), 5), (2, wiping(300, 13), 300)];
    let mut next = [0usize; 3];
    let mut m = Mixed { jac: Vec::new(), u: Vec::new(), pi: Vec::new(), groups: Vec::new() };
    while next.iter().any(|&k| k < 300) {
        for (s, (id, set, run)) in sets.iter().enumerate() {
            let (a, b) = (next[s], (next[s] + run).min(300));
            m.jac.extend_from_slice(&set.jacobians[a * 63..b * 63]);
            m.u.extend_from_slice(&set.u[a * 7..b * 7]);
            m.pi.extend_from_slice(&set.pi[a * 7..b * 7]);
            m.groups.extend(std::iter::repeat_n(*id, b - a));
            next[s] = b;
        }
    }
    m
}

#[test]
fn blocks_of_any_size_learn_and_score_the_same_bits_as_one_call() {
    let m = mixed();
    let n = m.groups.len();
    assert_eq!(n, 900);
    let jac = StackRef::new(&m.jac, n, 9, 7).unwrap();
    let u = MatRef::from_row_major_slice(&m.u, n, 7);
    let pi = MatRef::from_row_major_slice(&m.pi, n, 7);
    // the wiping data are noise-free: ns_u is u
    let truth = ConstraintTruth { pi, ns_u: u, u };
    for method in
        [ConstraintMethod::AlNewton, ConstraintMethod::Eigen, ConstraintMethod::SphericalLm]
    {
        let params = ConstraintParams { method, rows: Some(3), seed: 2, ..Default::default() };
        let mut whole = GroupedConstraints::learn(jac, u, Some(&m.groups), &params).unwrap();
        let scores = whole.scores(jac, Some(&m.groups), &truth).unwrap();
        assert_eq!(scores.iter().map(|s| s.0).collect::<Vec<_>>(), [0, 2, 5]);
        for (g, s) in &scores {
            assert!(s.nppe < 1e-20 || method == ConstraintMethod::SphericalLm, "{g}: {s:?}");
        }
        whole.set_scores(&scores);
        let expected = whole.to_json().unwrap();
        for rows in [1, 7, 36, 128, 129, 500, n] {
            let mut learner = GroupedLearner::new(9, 7, method);
            for a in (0..n).step_by(rows) {
                let b = (a + rows).min(n);
                let block = StackRef::new(&m.jac[a * 63..b * 63], b - a, 9, 7).unwrap();
                learner.push(block, &m.u[a * 7..b * 7], Some(&m.groups[a..b])).unwrap();
            }
            assert_eq!(learner.len(), n);
            let mut streamed = learner.learn(&params).unwrap();
            let mut scorer = streamed.scorer(9, 7);
            for a in (0..n).step_by(rows) {
                let b = (a + rows).min(n);
                let block = StackRef::new(&m.jac[a * 63..b * 63], b - a, 9, 7).unwrap();
                let (us, ps) = (&m.u[a * 7..b * 7], &m.pi[a * 7..b * 7]);
                scorer.push(block, Some(&m.groups[a..b]), ps, us, us).unwrap();
            }
            let s = scorer.finish().unwrap();
            assert_eq!(s, scores, "{method:?}, blocks of {rows}");
            streamed.set_scores(&s);
            assert_eq!(streamed.to_json().unwrap(), expected, "{method:?}, blocks of {rows}");
        }
    }
}

#[test]
fn streamed_scores_agree_with_the_metrics_of_eval() {
    // The scorer sums row by row (Welford's variance); eval sums column by column: the
    // same numbers to round-off.
    let m = mixed();
    let n = m.groups.len();
    let jac = StackRef::new(&m.jac, n, 9, 7).unwrap();
    let u = MatRef::from_row_major_slice(&m.u, n, 7);
    let pi = MatRef::from_row_major_slice(&m.pi, n, 7);
    // a learned constraint that is not exact, so that the errors are not round-off
    let params = ConstraintParams { rows: Some(2), ..Default::default() };
    let learned = GroupedConstraints::learn(jac, u, Some(&m.groups), &params).unwrap();
    let truth = ConstraintTruth { pi, ns_u: u, u };
    for (g, s) in learned.scores(jac, Some(&m.groups), &truth).unwrap() {
        let idx: Vec<usize> = (0..n).filter(|&i| m.groups[i] == g).collect();
        let pick = |v: &[f64]| {
            idx.iter().flat_map(|&i| v[i * 7..(i + 1) * 7].to_vec()).collect::<Vec<_>>()
        };
        let (ju, uu, pu) = (
            idx.iter().flat_map(|&i| m.jac[i * 63..(i + 1) * 63].to_vec()).collect::<Vec<_>>(),
            pick(&m.u),
            pick(&m.pi),
        );
        let k = idx.len();
        let truth = ConstraintTruth {
            pi: MatRef::from_row_major_slice(&pu, k, 7),
            ns_u: MatRef::from_row_major_slice(&uu, k, 7),
            u: MatRef::from_row_major_slice(&uu, k, 7),
        };
        let alone = learned
            .model_of(g)
            .unwrap()
            .scores(StackRef::new(&ju, k, 9, 7).unwrap(), &truth)
            .unwrap();
        assert!(s.nppe > 1e-6, "{g}: {s:?}");
        assert!((s.nppe - alone.nppe).abs() <= 1e-12 * alone.nppe, "{g}: {s:?} {alone:?}");
        assert!((s.npoe - alone.npoe).abs() <= 1e-12 * alone.npoe, "{g}: {s:?} {alone:?}");
    }
}

#[test]
fn bad_blocks_are_refused_before_anything_is_added() {
    let m = mixed();
    let mut learner = GroupedLearner::new(9, 7, ConstraintMethod::Eigen);
    let block = StackRef::new(&m.jac[..10 * 63], 10, 9, 7).unwrap();
    learner.push(block, &m.u[..70], Some(&m.groups[..10])).unwrap();
    let mut u = m.u[70..140].to_vec();
    u[3 * 7 + 2] = f64::NAN;
    let block = StackRef::new(&m.jac[10 * 63..20 * 63], 10, 9, 7).unwrap();
    // the sample is counted over every block pushed
    assert!(matches!(
        learner.push(block, &u, Some(&m.groups[10..20])),
        Err(nullspace_constraints::Error::NonFinite { what: "u", sample: 13 })
    ));
    assert!(learner.push(block, &u[..63], None).is_err());
    assert!(learner.push(block, &m.u[70..140], Some(&m.groups[..3])).is_err());
    assert_eq!(learner.len(), 10);
}
