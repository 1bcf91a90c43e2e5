//! Same seed, same data, whatever the number of threads.

use nullspace_sim::{generate, WipingConfig};

fn run_in(threads: usize) -> nullspace_sim::Simulation {
    let cfg = WipingConfig { points: 40, noise: 0.05, ..WipingConfig::default() };
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| generate(&cfg, 3, 2, 5))
        .unwrap()
}

#[test]
fn one_and_two_threads_give_identical_datasets_and_bytes() {
    let (a, b) = (run_in(1), run_in(2));
    assert_eq!(a.dataset, b.dataset);
    assert_eq!(a.report, b.report);
    assert_eq!(a.episodes, b.episodes);
    let dir = tempfile::tempdir().unwrap();
    for ext in ["npz", "bin"] {
        let (pa, pb) = (dir.path().join(format!("a.{ext}")), dir.path().join(format!("b.{ext}")));
        nullspace_data::write(&pa, &a.dataset).unwrap();
        nullspace_data::write(&pb, &b.dataset).unwrap();
        assert_eq!(std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap(), "{ext} differs");
        assert_eq!(nullspace_data::read(&pa).unwrap(), a.dataset);
    }
}

#[test]
fn different_seeds_differ() {
    let cfg = WipingConfig { points: 20, ..WipingConfig::default() };
    let a = generate(&cfg, 2, 1, 1).unwrap();
    let b = generate(&cfg, 2, 1, 2).unwrap();
    assert_ne!(a.dataset.x, b.dataset.x);
    assert_ne!(a.normals, b.normals);
}

#[test]
fn more_configurations_or_sets_extend_rather_than_reshuffle() {
    let cfg = WipingConfig { points: 15, ..WipingConfig::default() };
    let small = generate(&cfg, 2, 1, 9).unwrap();
    let large = generate(&cfg, 3, 2, 9).unwrap();
    // Set 0 keeps its normal; its first two episodes are the same trajectories.
    assert_eq!(small.normals[0], large.normals[0]);
    let n = small.dataset.len();
    assert_eq!(small.dataset.x.as_slice(), &large.dataset.x.as_slice()[..n * 9]);
    assert_eq!(small.dataset.u.as_slice(), &large.dataset.u.as_slice()[..n * 7]);
    assert_eq!(
        nullspace_sim::surface_normals(&cfg, 1, 9).unwrap(),
        nullspace_sim::surface_normals(&cfg, 4, 9).unwrap()[..1]
    );
}
