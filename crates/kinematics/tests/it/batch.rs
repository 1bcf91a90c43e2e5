//! `jacobian_into` and `jacobians_batch`: the same numbers as `jacobians_into`, checked
//! inputs, nothing written on error.

use nullspace_kinematics::{Chain, Error, JacobianRows};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::support::{serial_urdf, JointSpec};

const ALL: [JacobianRows; 3] =
    [JacobianRows::Frame, JacobianRows::Geometric, JacobianRows::Position];

/// The rows `rows` of `jacobians_into`'s output at `q`.
fn reference(chain: &Chain, q: &[f64], rows: JacobianRows) -> Vec<f64> {
    let both = chain.jacobians(q).unwrap();
    let n = chain.dof();
    match rows {
        JacobianRows::Frame => both.frame().to_vec(),
        JacobianRows::Geometric => both.geometric().to_vec(),
        JacobianRows::Position => both.geometric()[..3 * n].to_vec(),
        _ => unreachable!("a new JacobianRows variant needs a reference here"),
    }
}

/// A 3-joint chain with a prismatic joint and a tilted axis: the general path.
fn mixed_chain() -> Chain {
    let joints = [
        JointSpec {
            kind: "revolute",
            xyz: [0.0, 0.0, 0.3],
            rpy: [0.2, 0.0, 0.0],
            axis: [0.0, 0.0, 1.0],
        },
        JointSpec { kind: "prismatic", xyz: [0.1, 0.0, 0.0], rpy: [0.0; 3], axis: [1.0, 1.0, 0.0] },
        JointSpec {
            kind: "continuous",
            xyz: [0.0, 0.2, 0.0],
            rpy: [0.0, 0.5, 0.0],
            axis: [0.0, 1.0, 0.0],
        },
    ];
    Chain::from_urdf_str(&serial_urdf(&joints)).unwrap()
}

/// Both specialised sizes on and off the fast path: the iiwa 7, the LWR 4, six
/// revolute joints (the iiwa from link 1), seven joints one of which slides, and the
/// general path's three joints.
fn chains() -> Vec<Chain> {
    let xml = nullspace_kinematics::models::IIWA7_URDF;
    let six = Chain::from_urdf_str_between(xml, Some("iiwa7_link_1"), None).unwrap();
    let mut seven_mixed =
        vec![JointSpec { kind: "prismatic", xyz: [0.0; 3], rpy: [0.0; 3], axis: [0.0, 0.0, 1.0] }];
    for i in 0..6 {
        seven_mixed.push(JointSpec {
            kind: "revolute",
            xyz: [0.0, 0.0, 0.1 * f64::from(i)],
            rpy: [std::f64::consts::FRAC_PI_2, 0.0, 0.0],
            axis: [0.0, 0.0, 1.0],
        });
    }
    let seven_mixed = Chain::from_urdf_str(&serial_urdf(&seven_mixed)).unwrap();
    assert_eq!(seven_mixed.dof(), 7);
    vec![Chain::iiwa7(), Chain::lwr4(), six, seven_mixed, mixed_chain()]
}

fn random_q(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-3.0..3.0)).collect()
}

#[test]
fn one_jacobian_is_the_rows_of_jacobians_into() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for chain in chains() {
        let n = chain.dof();
        for _ in 0..20 {
            let q = random_q(&mut rng, n);
            for rows in ALL {
                let mut out = vec![f64::NAN; rows.rows() * n];
                let pose = chain.jacobian_into(&q, rows, &mut out).unwrap();
                assert_eq!(out, reference(&chain, &q, rows), "{} {rows}", chain.robot_name());
                assert_eq!(pose, chain.forward(&q).unwrap());
            }
        }
    }
}

#[test]
fn a_batch_is_its_samples_one_by_one() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    for chain in chains() {
        let n = chain.dof();
        let samples = 37;
        let q: Vec<f64> = random_q(&mut rng, samples * n);
        for rows in ALL {
            let block = rows.rows() * n;
            let mut out = vec![f64::NAN; samples * block];
            chain.jacobians_batch(&q, rows, &mut out).unwrap();
            for (k, (qk, ok)) in q.chunks(n).zip(out.chunks(block)).enumerate() {
                assert_eq!(ok, &reference(&chain, qk, rows)[..], "sample {k}, {rows}");
            }
        }
    }
}

#[test]
fn an_empty_batch_writes_nothing() {
    let chain = Chain::iiwa7();
    chain.jacobians_batch(&[], JacobianRows::Frame, &mut []).unwrap();
    // No joints: every Jacobian is empty.
    let fixed = [JointSpec { kind: "fixed", xyz: [0.0; 3], rpy: [0.0; 3], axis: [1.0, 0.0, 0.0] }];
    let still = Chain::from_urdf_str(&serial_urdf(&fixed)).unwrap();
    still.jacobians_batch(&[], JacobianRows::Geometric, &mut []).unwrap();
    assert!(matches!(
        still.jacobians_batch(&[0.1], JacobianRows::Frame, &mut []),
        Err(Error::BatchConfigurations { dof: 0, found: 1 })
    ));
}

#[test]
fn batch_errors_name_the_problem_and_write_nothing() {
    let chain = Chain::iiwa7();
    let mut q = vec![0.2; 3 * 7];
    let mut out = vec![-1.0; 3 * 9 * 7];
    let err = chain.jacobians_batch(&q[..20], JacobianRows::Frame, &mut out).unwrap_err();
    assert!(matches!(err, Error::BatchConfigurations { dof: 7, found: 20 }), "{err}");
    let err = chain.jacobians_batch(&q, JacobianRows::Geometric, &mut out).unwrap_err();
    assert!(matches!(err, Error::BatchBufferSize { expected: 126, found: 189 }), "{err}");
    q[2 * 7 + 4] = f64::NAN;
    let err = chain.jacobians_batch(&q, JacobianRows::Frame, &mut out).unwrap_err();
    assert!(matches!(err, Error::NonFiniteInBatch { sample: 2, index: 4, .. }), "{err}");
    assert!(err.to_string().contains("configuration 2"), "{err}");
    assert!(out.iter().all(|&v| v == -1.0), "nothing written");

    let mut one = vec![-1.0; 6 * 7];
    let err = chain.jacobian_into(&[0.0; 7], JacobianRows::Frame, &mut one).unwrap_err();
    assert!(matches!(err, Error::BatchBufferSize { expected: 63, found: 42 }));
    let err = chain.jacobian_into(&[0.0; 6], JacobianRows::Geometric, &mut one).unwrap_err();
    assert!(matches!(err, Error::ConfigurationLength { expected: 7, found: 6 }));
    assert!(one.iter().all(|&v| v == -1.0), "nothing written");
}

#[test]
fn rows_are_named_as_the_cli_spells_them() {
    let names: Vec<String> = ALL.iter().map(ToString::to_string).collect();
    assert_eq!(names, ["frame", "geometric", "position"]);
    assert_eq!(ALL.map(JacobianRows::rows), [9, 6, 3]);
    assert_eq!(JacobianRows::default(), JacobianRows::Frame);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Splitting a batch anywhere gives the same numbers: what a parallel caller relies on.
    #[test]
    fn chunking_does_not_change_a_batch(
        q in prop::collection::vec(-3.0..3.0f64, 7 * 12),
        split in 0usize..=12,
    ) {
        let chain = Chain::lwr4();
        let block = 9 * 7;
        let mut whole = vec![0.0; 12 * block];
        chain.jacobians_batch(&q, JacobianRows::Frame, &mut whole).unwrap();
        let mut parts = vec![0.0; 12 * block];
        let (qa, qb) = q.split_at(split * 7);
        let (oa, ob) = parts.split_at_mut(split * block);
        chain.jacobians_batch(qa, JacobianRows::Frame, oa).unwrap();
        chain.jacobians_batch(qb, JacobianRows::Frame, ob).unwrap();
        prop_assert_eq!(whole, parts);
    }
}
