//! Agreement with the `k` crate (the benchmark's peer) on the same URDF file.

use nullspace_kinematics::{Chain, JacobianRows};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn iiwa7_pose_and_geometric_jacobian_agree_with_k() {
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/models/kuka_iiwa7_r800.urdf");
    let ours = Chain::from_urdf_file(urdf).unwrap();
    let theirs = k::Chain::<f64>::from_urdf_file(urdf).unwrap();
    let arm = k::SerialChain::from_end(theirs.find("iiwa7_flange_joint").unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let q: Vec<f64> = (0..7).map(|_| rng.random_range(-2.0..2.0)).collect();
        arm.set_joint_positions_unchecked(&q);
        let tip = arm.end_transform();
        let jacobian = k::jacobian(&arm);
        let mut geometric = vec![0.0; 6 * 7];
        let pose = ours.jacobian_into(&q, JacobianRows::Geometric, &mut geometric).unwrap();
        let rotation = tip.rotation.to_rotation_matrix();
        for r in 0..3 {
            worst = worst.max((pose.position[r] - tip.translation.vector[r]).abs());
            for c in 0..3 {
                worst = worst.max((pose.rotation[r][c] - rotation[(r, c)]).abs());
            }
        }
        for r in 0..6 {
            for i in 0..7 {
                worst = worst.max((geometric[r * 7 + i] - jacobian[(r, i)]).abs());
            }
        }
    }
    assert!(worst < 1e-12, "worst deviation from k: {worst:e}");
}
