//! The shipped URDF models agree with their Denavit-Hartenberg tables.

use nullspace_kinematics::models::{IIWA7_DH, LWR4_DH};
use nullspace_kinematics::{dh_forward, Chain, DhRow};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::support::pose_distance;

fn agrees_with_dh(chain: &Chain, table: &[DhRow], seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut worst = 0.0f64;
    for _ in 0..1000 {
        // Inside the limits, and well beyond them: the model is the same function.
        let q: Vec<f64> = chain
            .joints()
            .iter()
            .map(|j| {
                let l = j.limits.unwrap();
                rng.random_range(l.lower..=l.upper) * rng.random_range(0.5..1.5)
            })
            .collect();
        let ours = chain.forward(&q).unwrap();
        let reference = dh_forward(table, &q).unwrap();
        worst = worst.max(pose_distance(&ours, &reference));
    }
    assert!(worst <= 1e-12, "{}: worst deviation {worst:e}", chain.robot_name());
}

#[test]
fn iiwa7_matches_its_dh_table() {
    agrees_with_dh(&Chain::iiwa7(), &IIWA7_DH, 1);
}

#[test]
fn lwr4_matches_its_dh_table() {
    agrees_with_dh(&Chain::lwr4(), &LWR4_DH, 2);
}

#[test]
fn shipped_files_load_from_disk_like_the_embedded_text() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/models");
    let q = [0.3, -0.2, 1.1, -1.4, 0.5, 0.9, -2.0];
    for (file, chain) in
        [("kuka_iiwa7_r800.urdf", Chain::iiwa7()), ("kuka_lwr4.urdf", Chain::lwr4())]
    {
        let loaded = Chain::from_urdf_file(format!("{dir}/{file}")).unwrap();
        assert_eq!(loaded.forward(&q).unwrap(), chain.forward(&q).unwrap());
        assert_eq!(loaded.joints(), chain.joints());
    }
}

#[test]
fn limits_are_the_spec_values_in_radians() {
    let deg = |v: f64| v.to_radians();
    let cases: [(Chain, [f64; 7], [f64; 7]); 2] = [
        (
            Chain::iiwa7(),
            [170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0],
            [98.0, 98.0, 100.0, 130.0, 140.0, 180.0, 180.0],
        ),
        (
            Chain::lwr4(),
            [170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0],
            [110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0],
        ),
    ];
    for (chain, position, velocity) in cases {
        for ((joint, p), v) in chain.joints().iter().zip(position).zip(velocity) {
            let l = joint.limits.unwrap();
            assert!((l.upper - deg(p)).abs() < 1e-15, "{}", joint.name);
            assert!((l.lower + deg(p)).abs() < 1e-15, "{}", joint.name);
            assert!((l.velocity - deg(v)).abs() < 1e-15, "{}", joint.name);
        }
    }
}

#[test]
fn iiwa7_flange_height_at_zero() {
    // Stretched straight up: 0.34 + 0.40 + 0.40 + 0.126 m, tool z up.
    let pose = Chain::iiwa7().forward(&[0.0; 7]).unwrap();
    assert!((pose.position[2] - 1.266).abs() < 1e-15);
    assert!((pose.rotation[2][2] - 1.0).abs() < 1e-15);
}
