//! Encode and decode speed of the two formats on a data set shaped like the paper's
//! Table I data (100 configurations x 4 constraints x 150 points = 60000 samples; x 9-D,
//! q = 7, J 9 x 7, every ground-truth array present). `.npz` is the peer of `.bin`.
//!
//! `cargo bench -p nullspace-data --bench io`
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use nullspace_data::{
    from_bin_bytes, from_npz_bytes, to_bin_bytes, to_npz_bytes, Dataset, Matrix, Metadata, Stack,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn wiping_like(n: usize) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut v = |len: usize| (0..len).map(|_| rng.random_range(-1.0..1.0)).collect::<Vec<f64>>();
    let mut m = |cols: usize| Matrix::new(n, cols, v(n * cols)).unwrap();
    let (x, u, pi, ns_u, u_obs, ts_u) = (m(9), m(7), m(7), m(7), m(7), m(7));
    Dataset {
        x,
        u,
        jacobian: Some(
            Stack::new(n, 9, 7, (0..n * 63).map(|i| (i as f64 * 0.37).sin()).collect()).unwrap(),
        ),
        t: None,
        group: Some((0..n).map(|i| (i / 150 % 4) as i64).collect()),
        pi: Some(pi),
        ns_u: Some(ns_u),
        lambda: Some(Stack::new(4, 3, 9, (0..108).map(|i| i as f64).collect()).unwrap()),
        u_obs: Some(u_obs),
        ts_u: Some(ts_u),
        pi_hat: None,
        meta: Metadata::new("bench"),
    }
}

fn io(c: &mut Criterion) {
    let n = 60_000;
    let d = wiping_like(n);
    let bin = to_bin_bytes(&d).unwrap();
    let npz = to_npz_bytes(&d).unwrap();
    let mut g = c.benchmark_group("encode");
    g.sample_size(10).throughput(Throughput::Bytes(bin.len() as u64));
    g.bench_with_input(BenchmarkId::new("bin", n), &d, |b, d| b.iter(|| to_bin_bytes(d).unwrap()));
    g.bench_with_input(BenchmarkId::new("npz", n), &d, |b, d| b.iter(|| to_npz_bytes(d).unwrap()));
    g.finish();
    let mut g = c.benchmark_group("decode");
    g.sample_size(10).throughput(Throughput::Bytes(bin.len() as u64));
    g.bench_with_input(BenchmarkId::new("bin", n), &bin, |b, x| {
        b.iter(|| from_bin_bytes(x).unwrap())
    });
    g.bench_with_input(BenchmarkId::new("npz", n), &npz, |b, x| {
        b.iter(|| from_npz_bytes(x).unwrap())
    });
    g.finish();
}

criterion_group!(benches, io);
criterion_main!(benches);
