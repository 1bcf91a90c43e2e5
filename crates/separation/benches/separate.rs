//! Separation of a Table II-sized data set (25 starts x 7 orientations x 150 points,
//! 26 250 samples, 10% residual): the task-velocity estimator on 1 and 2 threads, and its
//! numpy/scipy peer (`benches/separate_peer.py`, the same objective on the same data)
//! timed in the same run. Towell et al.'s NCL on one orientation, for scale.
//!
//! `cargo bench -p nullspace-separation --bench separate`

use std::process::Command;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nullspace_separation::{SeparationMethod, SeparationParams};
use nullspace_sim::{add_residual, generate, ResidualConfig, WipingConfig};

fn bench(c: &mut Criterion) {
    let mut data = match generate(&WipingConfig::default(), 25, 7, 1) {
        Ok(sim) => sim.dataset,
        Err(e) => panic!("simulating: {e}"),
    };
    if let Err(e) = add_residual(&mut data, &ResidualConfig::default(), 2) {
        panic!("residual: {e}");
    }
    let params = SeparationParams { rows: Some(3), parallel: true, ..Default::default() };
    let mut group = c.benchmark_group("separate");
    group.sample_size(10);
    for threads in [1usize, 2] {
        let pool = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
            Ok(p) => p,
            Err(e) => panic!("pool: {e}"),
        };
        group.bench_with_input(
            BenchmarkId::new("task-velocity", format!("{}x{threads}threads", data.len())),
            &data,
            |b, d| b.iter(|| pool.install(|| params.fit(d).map(|s| s.null_space))),
        );
    }
    let one = data.subset(&data.indices_of_group(0));
    let ncl = SeparationParams { method: SeparationMethod::Ncl, ..Default::default() };
    group.bench_with_input(
        BenchmarkId::new("ncl", format!("{}x1group", one.len())),
        &one,
        |b, d| b.iter(|| ncl.fit(d).map(|s| s.null_space)),
    );
    group.finish();

    // The peer, on the same data, in this run.
    let dir = std::env::temp_dir().join(format!("nullspace-separate-bench-{}", std::process::id()));
    let file = dir.join("data.npz");
    let written =
        std::fs::create_dir_all(&dir).is_ok() && nullspace_data::write(&file, &data).is_ok();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/separate_peer.py");
    let p = params.check().map(|v| *v.params());
    let out = match (written, p) {
        (true, Ok(p)) => Command::new("python3")
            .arg(script)
            .arg(&file)
            .args([p.window, p.degree, 3, 10].map(|v| v.to_string()))
            .output()
            .ok(),
        _ => None,
    };
    let rust = std::time::Instant::now();
    let ours = params.fit(&data);
    let rust = rust.elapsed().as_secs_f64();
    match (out, ours) {
        (Some(o), Ok(ours)) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let mut it = text.split_whitespace().map(|s| s.parse::<f64>().unwrap_or(f64::NAN));
            let (secs, err) = (it.next().unwrap_or(f64::NAN), it.next().unwrap_or(f64::NAN));
            let truth = data.ns_u.as_ref().map(|m| m.as_slice().to_vec()).unwrap_or_default();
            let num: f64 =
                ours.null_space.as_slice().iter().zip(&truth).map(|(a, b)| (a - b).powi(2)).sum();
            let ours_err = (num / truth.iter().map(|b| b * b).sum::<f64>()).sqrt();
            println!(
                "peer (numpy/scipy, best of 10): {secs:.4} s, error {err:.3e}; ours (one call, current pool): {rust:.4} s, error {ours_err:.3e}; ratio {:.1}x",
                secs / rust
            );
        }
        (Some(o), _) => println!("peer failed: {}", String::from_utf8_lossy(&o.stderr)),
        (None, _) => println!("peer not run (python3 with numpy and scipy needed)"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
