//! Laws of the kinematics, as property tests: Jacobians equal finite differences of the
//! forward kinematics, rotations stay orthonormal, and the frame Jacobian is made of the
//! geometric one.

use nullspace_kinematics::{Chain, Jacobians, Pose};
use proptest::prelude::*;

use crate::support::{assert_all_close, finite_differences, serial_urdf, JointSpec};

fn assert_rotation(pose: &Pose) {
    let r = &pose.rotation;
    for a in 0..3 {
        for b in 0..3 {
            let dot: f64 = (0..3).map(|k| r[k][a] * r[k][b]).sum();
            let want = if a == b { 1.0 } else { 0.0 };
            assert!((dot - want).abs() < 1e-12, "R^T R [{a}][{b}] = {dot}");
        }
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    assert!((det - 1.0).abs() < 1e-12, "det {det}");
}

/// All laws at one configuration.
fn check_laws(chain: &Chain, q: &[f64]) {
    let n = chain.dof();
    let mut out = Jacobians::new(n);
    chain.jacobians_into(q, &mut out).unwrap();
    assert_eq!(out.pose(), &chain.forward(q).unwrap());
    for pose in chain.joint_frames(q).unwrap() {
        assert_rotation(&pose);
    }

    let (fd_frame, fd_angular) = finite_differences(chain, q, 1e-6);
    assert_all_close(out.frame(), &fd_frame, 1e-7, "frame Jacobian vs finite differences");
    assert_all_close(&out.geometric()[..3 * n], &fd_frame[..3 * n], 1e-7, "J_pos vs FD");
    assert_all_close(&out.geometric()[3 * n..], &fd_angular, 1e-7, "J_rot vs FD");

    // Rows 0-2 are J_pos; rows 3-5 and 6-8 are -[x]_x J_rot and -[y]_x J_rot.
    let g = out.geometric();
    let f = out.frame();
    assert_eq!(&f[..3 * n], &g[..3 * n]);
    for (block, axis) in [(1, out.pose().axis(0)), (2, out.pose().axis(1))] {
        for i in 0..n {
            let w = [g[3 * n + i], g[4 * n + i], g[5 * n + i]];
            // -[a]_x w = w x a
            let expect = [
                w[1] * axis[2] - w[2] * axis[1],
                w[2] * axis[0] - w[0] * axis[2],
                w[0] * axis[1] - w[1] * axis[0],
            ];
            for k in 0..3 {
                let got = f[(3 * block + k) * n + i];
                assert!((got - expect[k]).abs() < 1e-15, "frame row {} col {i}", 3 * block + k);
            }
        }
    }
}

fn configuration(n: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-3.0..3.0f64, n)
}

fn joint_spec() -> impl Strategy<Value = JointSpec> {
    let kind = prop_oneof![
        3 => Just("revolute"),
        1 => Just("continuous"),
        2 => Just("prismatic"),
        1 => Just("fixed"),
    ];
    let coordinate_axis = prop_oneof![
        Just([0.0, 0.0, 1.0]),
        Just([0.0, 0.0, -1.0]),
        Just([1.0, 0.0, 0.0]),
        Just([0.0, -1.0, 0.0]),
    ];
    // Unnormalised on purpose: the chain must normalise.
    let any_axis = prop::array::uniform3(-2.0..2.0f64)
        .prop_filter("axis away from zero", |a| a.iter().map(|v| v * v).sum::<f64>() > 0.01);
    let axis = prop_oneof![coordinate_axis, any_axis];
    (kind, prop::array::uniform3(-0.5..0.5f64), prop::array::uniform3(-3.2..3.2f64), axis)
        .prop_map(|(kind, xyz, rpy, axis)| JointSpec { kind, xyz, rpy, axis })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn iiwa7_laws(q in configuration(7)) {
        check_laws(&Chain::iiwa7(), &q);
    }

    #[test]
    fn lwr4_laws(q in configuration(7)) {
        check_laws(&Chain::lwr4(), &q);
    }

    #[test]
    fn random_chain_laws(
        (joints, q) in prop::collection::vec(joint_spec(), 1..8).prop_flat_map(|joints| {
            let n = joints.iter().filter(|j| j.kind != "fixed").count();
            (Just(joints), configuration(n))
        })
    ) {
        let chain = Chain::from_urdf_str(&serial_urdf(&joints)).unwrap();
        prop_assert_eq!(chain.dof(), q.len());
        check_laws(&chain, &q);
    }
}
