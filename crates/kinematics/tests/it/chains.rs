//! Chain construction: base and tip selection, fixed joints, axes, joint frames.

use nullspace_kinematics::{urdf_rs, Chain, Jacobians, JointKind, Pose};

use crate::support::{pose_distance, serial_urdf, JointSpec};

fn spec(kind: &'static str, xyz: [f64; 3], rpy: [f64; 3], axis: [f64; 3]) -> JointSpec {
    JointSpec { kind, xyz, rpy, axis }
}

#[test]
fn planar_two_link_arm_matches_the_textbook() {
    // Two unit links turning about z: p = (cos q1 + cos(q1+q2), sin q1 + sin(q1+q2), 0).
    let joints = [
        spec("revolute", [0.0; 3], [0.0; 3], [0.0, 0.0, 1.0]),
        spec("revolute", [1.0, 0.0, 0.0], [0.0; 3], [0.0, 0.0, 1.0]),
        spec("fixed", [1.0, 0.0, 0.0], [0.0; 3], [1.0, 0.0, 0.0]),
    ];
    let chain = Chain::from_urdf_str(&serial_urdf(&joints)).unwrap();
    assert_eq!(chain.dof(), 2);
    assert_eq!(chain.tip_link(), "l3");
    let (q1, q2) = (0.4f64, -1.1f64);
    let j = chain.jacobians(&[q1, q2]).unwrap();
    let p = j.pose().position;
    assert!((p[0] - (q1.cos() + (q1 + q2).cos())).abs() < 1e-15);
    assert!((p[1] - (q1.sin() + (q1 + q2).sin())).abs() < 1e-15);
    // J_pos column 1 = (-sin q1 - sin(q1+q2), cos q1 + cos(q1+q2), 0).
    let g = j.geometric();
    assert!((g[0] - (-q1.sin() - (q1 + q2).sin())).abs() < 1e-15);
    assert!((g[2] - (q1.cos() + (q1 + q2).cos())).abs() < 1e-15);
    // Angular velocity rows: both joints turn about base z.
    assert_eq!(j.geometric_row(5), &[1.0, 1.0]);
    assert_eq!(j.geometric_row(3), &[0.0, 0.0]);
}

#[test]
fn prismatic_and_continuous_joints() {
    let joints = [
        spec("prismatic", [0.0; 3], [0.0; 3], [0.0, 2.0, 0.0]),
        spec("continuous", [0.0, 0.0, 1.0], [0.0; 3], [1.0, 0.0, 0.0]),
    ];
    let chain = Chain::from_urdf_str(&serial_urdf(&joints)).unwrap();
    assert_eq!(chain.joints()[0].kind, JointKind::Prismatic);
    assert_eq!(chain.joints()[1].kind, JointKind::Continuous);
    assert_eq!(chain.joint_axes()[0], [0.0, 1.0, 0.0], "axis is normalised");
    // Sliding 0.5 along y, then turning 0.3 about x.
    let pose = chain.forward(&[0.5, 0.3]).unwrap();
    assert!(
        pose_distance(&pose, &Pose { rotation: rot_x(0.3), position: [0.0, 0.5, 1.0] }) < 1e-15
    );
    let j = chain.jacobians(&[0.5, 0.3]).unwrap();
    // The prismatic column is its axis in J_pos and zero in J_rot.
    assert_eq!(
        (0..6).map(|r| j.geometric_row(r)[0]).collect::<Vec<_>>(),
        vec![0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    );
}

fn rot_x(a: f64) -> [[f64; 3]; 3] {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

#[test]
fn joint_frames_are_the_urdf_child_frames() {
    // A tilted axis: the joint frame must still be origin * Rot(axis, q), not the
    // internal z-aligned frame.
    let axis = [0.0, 0.6, 0.8];
    let joints = [spec("revolute", [0.1, 0.2, 0.3], [0.0; 3], axis)];
    let chain = Chain::from_urdf_str(&serial_urdf(&joints)).unwrap();
    let q = 0.7f64;
    let frames = chain.joint_frames(&[q]).unwrap();
    assert_eq!(frames.len(), 2);
    // Rodrigues: R = c I + s [a]_x + (1 - c) a a^T.
    let (s, c) = q.sin_cos();
    let a = axis;
    let mut r = [[0.0; 3]; 3];
    let skew = [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]];
    for i in 0..3 {
        for k in 0..3 {
            r[i][k] = if i == k { c } else { 0.0 } + s * skew[i][k] + (1.0 - c) * a[i] * a[k];
        }
    }
    let want = Pose { rotation: r, position: [0.1, 0.2, 0.3] };
    assert!(pose_distance(&frames[0], &want) < 1e-15, "{:?}", frames[0]);
    assert_eq!(frames[1], chain.forward(&[q]).unwrap());
}

#[test]
fn iiwa7_joint_frames_end_at_the_flange() {
    let chain = Chain::iiwa7();
    let q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
    let frames = chain.joint_frames(&q).unwrap();
    assert_eq!(frames.len(), 8);
    assert_eq!(chain.joint_links()[6], "iiwa7_link_7");
    // The flange is 0.126 m along link 7's z axis.
    let (l7, flange) = (frames[6], frames[7]);
    for k in 0..3 {
        assert!((flange.position[k] - l7.position[k] - 0.126 * l7.rotation[k][2]).abs() < 1e-15);
    }
}

#[test]
fn sub_chain_between_links() {
    let xml = nullspace_kinematics::models::IIWA7_URDF;
    let full = Chain::iiwa7();
    let lower = Chain::from_urdf_str_between(xml, None, Some("iiwa7_link_4")).unwrap();
    let upper = Chain::from_urdf_str_between(xml, Some("iiwa7_link_4"), None).unwrap();
    assert_eq!((lower.dof(), upper.dof()), (4, 3));
    assert_eq!(upper.joints()[0].name, "iiwa7_joint_5");
    let q = [0.3, -0.5, 0.8, 1.2, -0.4, 0.9, 0.2];
    // base->link4 composed with link4->flange is the full chain.
    let a = lower.forward(&q[..4]).unwrap().to_homogeneous();
    let b = upper.forward(&q[4..]).unwrap().to_homogeneous();
    let full_pose = full.forward(&q).unwrap().to_homogeneous();
    for i in 0..4 {
        for j in 0..4 {
            let ab: f64 = (0..4).map(|k| a[i][k] * b[k][j]).sum();
            assert!((ab - full_pose[i][j]).abs() < 1e-14);
        }
    }
}

#[test]
fn from_robot_and_try_from_agree() {
    let robot = urdf_rs::read_from_string(nullspace_kinematics::models::LWR4_URDF).unwrap();
    let a = Chain::from_robot(&robot, None, None).unwrap();
    let b = Chain::try_from(&robot).unwrap();
    let q = [0.5; 7];
    assert_eq!(a.forward(&q).unwrap(), b.forward(&q).unwrap());
    assert_eq!(a.robot_name(), "kuka_lwr4");
}

#[test]
fn a_chain_without_moving_joints_is_a_constant() {
    let joints = [spec("fixed", [0.0, 0.0, 2.0], [0.0, 0.0, 0.5], [1.0, 0.0, 0.0])];
    let chain = Chain::from_urdf_str(&serial_urdf(&joints)).unwrap();
    assert_eq!(chain.dof(), 0);
    let mut out = Jacobians::new(0);
    chain.jacobians_into(&[], &mut out).unwrap();
    assert_eq!(out.pose().position, [0.0, 0.0, 2.0]);
    assert!(out.geometric().is_empty() && out.frame().is_empty());
}

#[test]
fn limit_violations_are_reported_by_index() {
    let chain = Chain::iiwa7();
    assert_eq!(chain.first_limit_violation(&[0.0; 7]).unwrap(), None);
    let mut q = [0.0; 7];
    q[3] = -2.2; // A4 is limited to +-120 deg = +-2.094 rad.
    assert_eq!(chain.first_limit_violation(&q).unwrap(), Some(3));
}

#[test]
fn chain_is_send_and_sync() {
    fn assert_send_sync<T: Send + Sync + Clone>() {}
    assert_send_sync::<Chain>();
    assert_send_sync::<Jacobians>();
}
