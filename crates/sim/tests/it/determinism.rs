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
