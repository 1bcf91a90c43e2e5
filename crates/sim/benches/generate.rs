//! Generation speed of the wiping data sets; 100x4 is the Table I set (60,000 samples).
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nullspace_sim::{generate, WipingConfig};

fn bench(c: &mut Criterion) {
    let config = WipingConfig::default();
    let mut group = c.benchmark_group("generate");
    group.sample_size(10);
    for (configs, constraints) in [(10usize, 4usize), (100, 4)] {
        group.bench_with_input(
            BenchmarkId::new("configs_x_constraints", format!("{configs}x{constraints}")),
            &(configs, constraints),
            |b, &(cf, cs)| b.iter(|| generate(&config, cf, cs, 1)),
        );
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
