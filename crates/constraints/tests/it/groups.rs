//! One model per constraint set: learning, projectors, scores and the file.

use faer::{Mat, MatRef};
use nullspace_constraints::{
    ConstraintMethod, ConstraintParams, ConstraintTruth, Error, GroupedConstraints,
};
use nullspace_data::StackRef;

use crate::common::{log10_nppe, wiping, Wiping};

/// Two wiping-like sets, interleaved so that neither group's samples are contiguous.
struct Interleaved {
    jac: Vec<f64>,
    u: Vec<f64>,
    pi: Vec<f64>,
    groups: Vec<i64>,
    sets: [Wiping; 2],
}

fn two_sets() -> Interleaved {
    let sets = [wiping(120, 3), wiping(120, 4)];
    let (mut jac, mut u, mut pi, mut groups) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for k in 0..120 {
        for (g, set) in sets.iter().enumerate() {
            jac.extend_from_slice(&set.jacobians[k * 63..(k + 1) * 63]);
            u.extend_from_slice(&set.u[k * 7..(k + 1) * 7]);
            pi.extend_from_slice(&set.pi[k * 7..(k + 1) * 7]);
            groups.push(g as i64);
        }
    }
    Interleaved { jac, u, pi, groups, sets }
}

#[test]
fn each_group_gets_the_fit_of_its_own_samples_to_the_bit() {
    let Interleaved { jac, u, groups, sets, .. } = two_sets();
    let params = ConstraintParams { rows: Some(3), seed: 5, ..Default::default() };
    let jac = StackRef::new(&jac, 240, 9, 7).unwrap();
    let u = MatRef::from_row_major_slice(&u, 240, 7);
    let learned = GroupedConstraints::learn(jac, u, Some(&groups), &params).unwrap();
    assert_eq!(learned.groups().len(), 2);
    for (g, set) in sets.iter().enumerate() {
        let seed = nullspace_data::derive_seed(5, 1 + g as u64);
        let alone = ConstraintParams { seed, ..params }.fit(&set.problem(false)).unwrap();
        let model = learned.model_of(g as i64).unwrap();
        assert_eq!(model, &alone.model, "group {g}");
        assert_eq!(learned.groups()[g].report.as_ref(), Some(&alone.report));
        assert!(log10_nppe(set, model) < -20.0);
    }
    assert!(matches!(learned.model_of(2), Err(Error::UnknownGroup { group: 2, .. })));
}

#[test]
fn projectors_and_scores_follow_each_samples_group() {
    let Interleaved { jac, u, pi, groups, .. } = two_sets();
    let params = ConstraintParams { rows: Some(3), ..Default::default() };
    let jac = StackRef::new(&jac, 240, 9, 7).unwrap();
    let (u, pi) =
        (MatRef::from_row_major_slice(&u, 240, 7), MatRef::from_row_major_slice(&pi, 240, 7));
    let learned = GroupedConstraints::learn(jac, u, Some(&groups), &params).unwrap();
    let projectors = learned.projectors(jac, Some(&groups)).unwrap();
    for i in [0, 1, 77, 239] {
        let model = learned.model_of(groups[i]).unwrap();
        let want = model.null_space_projector(jac.matrix(i)).unwrap();
        assert_eq!(projectors.view().matrix(i), want.as_ref(), "sample {i}");
    }
    // noise-free data: u is ns_u, and the learned N̂ keeps it
    let truth = ConstraintTruth { pi, ns_u: u, u };
    let scores = learned.scores(jac, Some(&groups), &truth).unwrap();
    assert_eq!(scores.iter().map(|(g, _)| *g).collect::<Vec<_>>(), vec![0, 1]);
    for (_, s) in &scores {
        assert!(s.nppe >= s.npoe, "nPPE {} < nPOE {}", s.nppe, s.npoe);
        assert!(s.nppe < 1e-20);
    }
    // one group without a model
    let only0 = GroupedConstraints::learn(
        StackRef::new(&jac.as_slice()[..63], 1, 9, 7).unwrap(),
        u.subrows(0, 1),
        None,
        &ConstraintParams { rows: Some(3), method: ConstraintMethod::Eigen, ..Default::default() },
    );
    assert!(only0.is_err(), "one sample cannot pin down 3 rows");
    let truth_models = GroupedConstraints::from_lambdas(
        StackRef::new(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0], 2, 1, 3).unwrap(),
    )
    .unwrap();
    let bad_groups = vec![0, 1, 5];
    let j3 = vec![0.0; 3 * 9];
    assert!(matches!(
        truth_models.projectors(StackRef::new(&j3, 3, 3, 3).unwrap(), Some(&bad_groups)),
        Err(Error::UnknownGroup { group: 5, sample: 2 })
    ));
    assert!(matches!(
        truth_models.projectors(StackRef::new(&j3, 3, 3, 3).unwrap(), Some(&bad_groups[..2])),
        Err(Error::DimensionMismatch { .. })
    ));
    // a non-finite Jacobian is named by its sample
    let mut nan = vec![1.0; 3 * 9];
    nan[2 * 9 + 4] = f64::NAN;
    assert!(matches!(
        truth_models.projectors(StackRef::new(&nan, 3, 3, 3).unwrap(), Some(&[0, 1, 1])),
        Err(Error::NonFinite { what: "jacobian", sample: 2 })
    ));
}

#[test]
fn the_file_reads_back_equal_and_bad_files_say_why() {
    let Interleaved { jac, u, groups, .. } = two_sets();
    let params = ConstraintParams { rows: Some(3), ..Default::default() };
    let jac = StackRef::new(&jac, 240, 9, 7).unwrap();
    let u = MatRef::from_row_major_slice(&u, 240, 7);
    let learned = GroupedConstraints::learn(jac, u, Some(&groups), &params).unwrap();
    let text = learned.to_json().unwrap();
    assert_eq!(GroupedConstraints::from_json(&text).unwrap(), learned);
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json["format_version"], 1);
    assert_eq!(json["method"], "al-newton");
    assert_eq!(json["groups"][1]["group"], 1);
    assert_eq!(json["groups"][0]["lambda"].as_array().unwrap().len(), 3);
    // a file written before format_version existed still reads
    let old = r#"{"method": "eigen", "groups": [{"group": 4, "lambda": [[0.0, 1.0, 0.0]]}]}"#;
    let read = GroupedConstraints::from_json(old).unwrap();
    assert_eq!(read.method(), Some(ConstraintMethod::Eigen));
    assert_eq!(read.model_of(4).unwrap().lambda()[(0, 1)], 1.0);
    for (bad, says) in [
        (r#"{"format_version": 2, "groups": []}"#, "format version 2"),
        (r#"{"groups": []}"#, "no groups"),
        (r#"{"groups": [{"group": 0, "lambda": [[1.0, 1.0, 0.0]]}]}"#, "not orthonormal"),
        (r#"{"groups": [{"group": 0, "lambda": [[1.0, 0.0], [0.0]]}]}"#, "ragged"),
        (r#"{"groups": [{"group": 0, "lambda": [[1.0, 0.0], [0.0, 1.0]]}]}"#, "1 <= s < t"),
        (
            r#"{"groups": [{"group": 0, "lambda": [[1.0, 0.0]]}, {"group": 0, "lambda": [[0.0, 1.0]]}]}"#,
            "appears twice",
        ),
        (r#"{"groups": [{"group": 0}]}"#, "lambda"),
        ("not json", "expected"),
    ] {
        let e = GroupedConstraints::from_json(bad).unwrap_err().to_string();
        assert!(e.contains(says), "{bad}: {e}");
    }
}

#[test]
fn a_model_that_is_not_orthonormal_is_refused_where_it_is_built() {
    let e = nullspace_constraints::ConstraintModel::new(Mat::from_fn(2, 3, |i, j| (i + j) as f64));
    assert!(matches!(e, Err(Error::NotOrthonormal { .. })));
}
