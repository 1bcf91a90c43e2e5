//! Forward kinematics and Jacobians of the iiwa 7, this crate beside the `k` crate.
//!
//! Both load the same file, `models/kuka_iiwa7_r800.urdf`, each with its own URDF
//! reader. Groups: `fk` (tip pose), `fk_jacobians` (pose and both Jacobians),
//! `fk_frame_jacobian` (pose and the 9 x n frame Jacobian), `batch` (64 configurations
//! per call, reported per configuration). Run with `cargo bench -p nullspace-kinematics --bench kinematics`; the
//! figures are recorded in `docs/kinematics.md`.

use std::hint::black_box;

use criterion::{criterion_group, BenchmarkId, Criterion, Throughput};
use nullspace_kinematics::{Chain, JacobianRows, Jacobians};

const URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models/kuka_iiwa7_r800.urdf");
const TIP_JOINT: &str = "iiwa7_flange_joint";

/// Configurations cycled through, so neither library sees one repeated input.
fn configurations() -> Vec<[f64; 7]> {
    (0..64)
        .map(|k| {
            let t = f64::from(k);
            std::array::from_fn(|i| 1.5 * (0.37 * t + 1.3 * i as f64).sin())
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let qs = configurations();
    let ours = Chain::from_urdf_file(URDF).expect("the shipped URDF loads");
    let theirs = k::Chain::<f64>::from_urdf_file(URDF).expect("k loads the shipped URDF");
    let arm = k::SerialChain::from_end(theirs.find(TIP_JOINT).expect("k finds the flange joint"));
    assert_eq!(arm.dof(), 7);

    let mut group = c.benchmark_group("fk");
    let mut i = 0;
    group.bench_function(BenchmarkId::new("nullspace", "iiwa7"), |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            black_box(ours.forward(black_box(&qs[i])).expect("valid q"))
        })
    });
    group.bench_function(BenchmarkId::new("k", "iiwa7"), |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            arm.set_joint_positions_unchecked(black_box(&qs[i]));
            black_box(arm.end_transform())
        })
    });
    group.finish();

    let mut group = c.benchmark_group("fk_jacobians");
    let mut out = Jacobians::new(ours.dof());
    group.bench_function(BenchmarkId::new("nullspace", "iiwa7"), |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            ours.jacobians_into(black_box(&qs[i]), &mut out).expect("valid q");
            black_box(&out);
        })
    });
    // k's least work for the same answer: `jacobian` computes the tip transform and
    // every joint's world transform itself; the tip pose is then read from its cache.
    let tip = theirs.find(TIP_JOINT).expect("k finds the flange joint");
    group.bench_function(BenchmarkId::new("k", "iiwa7"), |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            arm.set_joint_positions_unchecked(black_box(&qs[i]));
            let jacobian = k::jacobian(&arm);
            black_box((jacobian, tip.world_transform()))
        })
    });
    group.finish();

    // The surface constraint's J(x): tip pose and the 9 x n frame Jacobian only.
    let mut group = c.benchmark_group("fk_frame_jacobian");
    let mut frame = vec![0.0; 9 * ours.dof()];
    group.bench_function(BenchmarkId::new("nullspace", "iiwa7"), |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            let pose = ours
                .jacobian_into(black_box(&qs[i]), JacobianRows::Frame, &mut frame)
                .expect("valid q");
            black_box((pose, &frame));
        })
    });
    group.bench_function(BenchmarkId::new("k", "iiwa7"), |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            arm.set_joint_positions_unchecked(black_box(&qs[i]));
            let jacobian = k::jacobian(&arm);
            black_box((jacobian, tip.world_transform()))
        })
    });
    group.finish();

    // Many configurations per call; criterion reports the time per configuration.
    let flat: Vec<f64> = qs.iter().flatten().copied().collect();
    let mut group = c.benchmark_group("batch");
    group.throughput(Throughput::Elements(qs.len() as u64));
    for rows in [JacobianRows::Frame, JacobianRows::Geometric, JacobianRows::Position] {
        let mut out = vec![0.0; qs.len() * rows.rows() * ours.dof()];
        group.bench_function(
            BenchmarkId::new("nullspace", format!("iiwa7/{rows}/{}", qs.len())),
            |b| {
                b.iter(|| {
                    ours.jacobians_batch(black_box(&flat), rows, &mut out).expect("valid q");
                    black_box(&out);
                })
            },
        );
    }
    group.bench_function(BenchmarkId::new("k", format!("iiwa7/geometric/{}", qs.len())), |b| {
        b.iter(|| {
            for q in &qs {
                arm.set_joint_positions_unchecked(black_box(q));
                black_box(k::jacobian(&arm));
            }
        })
    });
    group.finish();
}

/// `KINEMATICS_PROFILE=<fk|fk_jacobians|fk_frame_jacobian> [KINEMATICS_PROFILE_ITERS=k]`:
/// one target k times without criterion (and without `k`), for instruction counts under
/// `valgrind --tool=callgrind`, which do not depend on the machine's load.
fn profile(which: &str) {
    let iters: usize =
        std::env::var("KINEMATICS_PROFILE_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(1000);
    let qs = configurations();
    let ours = Chain::from_urdf_file(URDF).expect("the shipped URDF loads");
    let mut out = Jacobians::new(ours.dof());
    let mut frame = vec![0.0; 9 * ours.dof()];
    for k in 0..iters {
        let q = black_box(&qs[k % qs.len()]);
        match which {
            "fk" => {
                black_box(ours.forward(q).expect("valid q"));
            }
            "fk_jacobians" => {
                ours.jacobians_into(q, &mut out).expect("valid q");
                black_box(&out);
            }
            "fk_frame_jacobian" => {
                let pose = ours.jacobian_into(q, JacobianRows::Frame, &mut frame).expect("valid q");
                black_box((pose, &frame));
            }
            other => panic!("unknown target {other}"),
        }
    }
    println!("{which}: {iters} iterations");
}

criterion_group!(benches, bench);

fn main() {
    if let Ok(which) = std::env::var("KINEMATICS_PROFILE") {
        profile(&which);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
