//! Criterion benchmarks of constraint learning (Table I sizes: 15,000 samples, t = 9,
//! q = 7, s = 3): building M, AL-Newton from M, the closed form and spherical LM on the
//! same fit, in the same run. After criterion, the numpy peer of building M and G
//! (`benches/build_m_peer.py`) runs on the same arrays and is compared with ours, best of
//! 20 each, in the same run.
//!
//! `cargo bench -p nullspace-constraints --bench constraints`

use criterion::{criterion_group, BenchmarkId, Criterion};
use nullspace_constraints::{ConstraintMethod, ConstraintParams, Problem};

/// Wiping-like samples: frame Jacobians `[Jp; -[x]_x Jw; -[y]_x Jw]` with the tool frame
/// rotating about a fixed normal and `u` in the null space of `blkdiag(n^T) J`.
fn data(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut state = 0x1234_5678_9abc_def0u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let nv = [0.0, 0.0, 1.0];
    let (t, q) = (9, 7);
    let mut jac = Vec::with_capacity(n * t * q);
    let mut us = Vec::with_capacity(n * q);
    for _ in 0..n {
        let th = next() * 3.0;
        let (x, y) = ([th.cos(), th.sin(), 0.0], [-th.sin(), th.cos(), 0.0]);
        let jp: Vec<f64> = (0..3 * q).map(|_| next()).collect();
        let jw: Vec<f64> = (0..3 * q).map(|_| next()).collect();
        let cross = |a: [f64; 3], k: usize| -> [f64; 3] {
            let w = [jw[k], jw[q + k], jw[2 * q + k]];
            // -[a]_x w = w x a
            [w[1] * a[2] - w[2] * a[1], w[2] * a[0] - w[0] * a[2], w[0] * a[1] - w[1] * a[0]]
        };
        let mut j = vec![0.0; t * q];
        for k in 0..q {
            let (cx, cy) = (cross(x, k), cross(y, k));
            for i in 0..3 {
                j[i * q + k] = jp[i * q + k];
                j[(3 + i) * q + k] = cx[i];
                j[(6 + i) * q + k] = cy[i];
            }
        }
        // u: random, projected onto the null space of A = blkdiag(n^T) J by Gram-Schmidt
        let a: Vec<Vec<f64>> = (0..3)
            .map(|b| (0..q).map(|k| (0..3).map(|i| nv[i] * j[(3 * b + i) * q + k]).sum()).collect())
            .collect();
        let mut basis: Vec<Vec<f64>> = Vec::new();
        for row in a {
            let mut r = row;
            for b in &basis {
                let d: f64 = r.iter().zip(b).map(|(x, y)| x * y).sum();
                r.iter_mut().zip(b).for_each(|(x, y)| *x -= d * y);
            }
            let nr = r.iter().map(|x| x * x).sum::<f64>().sqrt();
            r.iter_mut().for_each(|x| *x /= nr);
            basis.push(r);
        }
        let mut u: Vec<f64> = (0..q).map(|_| next()).collect();
        for b in &basis {
            let d: f64 = u.iter().zip(b).map(|(x, y)| x * y).sum();
            u.iter_mut().zip(b).for_each(|(x, y)| *x -= d * y);
        }
        jac.extend_from_slice(&j);
        us.extend_from_slice(&u);
    }
    (jac, us)
}

fn benches(c: &mut Criterion) {
    let n = 15_000;
    let (jac, u) = data(n);
    let mut g = c.benchmark_group("constraints");
    g.sample_size(20);
    g.bench_function(BenchmarkId::new("build_m", n), |b| {
        b.iter(|| Problem::from_row_major(9, 7, &jac, &u, false).map(|p| p.len()))
    });
    let problem = Problem::from_row_major(9, 7, &jac, &u, true).unwrap_or_else(|e| panic!("{e}"));
    for method in ConstraintMethod::ALL {
        let params = ConstraintParams { method, rows: Some(3), seed: 1, ..Default::default() };
        g.bench_function(BenchmarkId::new(method.name(), n), |b| {
            b.iter(|| params.fit(&problem).map(|f| f.report.rows))
        });
    }
    g.finish();
    peer(&jac, &u);
}

/// Times `benches/build_m_peer.py` (numpy) and ours on the same arrays, best of 20 each,
/// and prints both, the ratio and how far the two M and G are apart.
fn peer(jac: &[f64], u: &[f64]) {
    const REPEATS: usize = 20;
    let dir = std::env::temp_dir().join(format!("nullspace-build-m-bench-{}", std::process::id()));
    let raw = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let (jfile, ufile) = (dir.join("jacobians.f64"), dir.join("u.f64"));
    let written = std::fs::create_dir_all(&dir).is_ok()
        && std::fs::write(&jfile, raw(jac)).is_ok()
        && std::fs::write(&ufile, raw(u)).is_ok();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/build_m_peer.py");
    let out = written
        .then(|| {
            std::process::Command::new("python3")
                .arg(script)
                .arg(&jfile)
                .arg(&ufile)
                .args(["9", "7", &REPEATS.to_string()])
                .output()
                .ok()
        })
        .flatten();
    let _ = std::fs::remove_dir_all(&dir);
    let mut ours = f64::INFINITY;
    let mut problem = None;
    for _ in 0..REPEATS {
        let start = std::time::Instant::now();
        let p = Problem::from_row_major(9, 7, jac, u, false);
        ours = ours.min(start.elapsed().as_secs_f64());
        problem = p.ok();
    }
    let Some(problem) = problem else { return println!("build_m failed") };
    // The floor of any one-pass accumulation: reading the same arrays once and adding
    // every entry (eight independent sums), best of as many runs.
    let mut read = f64::INFINITY;
    let mut total = 0.0;
    for _ in 0..REPEATS {
        let start = std::time::Instant::now();
        let mut acc = [0.0f64; 8];
        for chunk in std::hint::black_box(jac).chunks_exact(8).chain(u.chunks_exact(8)) {
            for (a, x) in acc.iter_mut().zip(chunk) {
                *a += x;
            }
        }
        total += acc.iter().sum::<f64>();
        read = read.min(start.elapsed().as_secs_f64());
    }
    std::hint::black_box(total);
    println!(
        "build_m read floor (one pass summing J and u, {:.1} MB, best of {REPEATS}): {:.3} ms ({:.1} GB/s); ours: {:.3} ms, {:.2}x the floor",
        8.0 * (jac.len() + u.len()) as f64 / 1e6,
        read * 1e3,
        8.0 * (jac.len() + u.len()) as f64 / read / 1e9,
        ours * 1e3,
        ours / read
    );
    match out {
        Some(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let mut lines = text.lines();
            let secs: f64 = lines.next().and_then(|l| l.trim().parse().ok()).unwrap_or(f64::NAN);
            let mut gap = |want: faer::Mat<f64>| -> f64 {
                let theirs: Vec<f64> = lines
                    .next()
                    .map(|l| l.split_whitespace().filter_map(|x| x.parse().ok()).collect())
                    .unwrap_or_default();
                if theirs.len() != 81 {
                    return f64::NAN;
                }
                let worst =
                    (0..81).map(|k| (want[(k / 9, k % 9)] - theirs[k]).abs()).fold(0.0, f64::max);
                worst / want.norm_max()
            };
            let (dm, dg) = (gap(problem.m()), gap(problem.reach()));
            println!(
                "build_m peer (numpy einsum + matmul, best of {REPEATS}): {:.3} ms; ours: {:.3} ms; ratio {:.2}x; max |ours - numpy| / max |.|: M {dm:.1e}, G {dg:.1e}",
                secs * 1e3,
                ours * 1e3,
                secs / ours
            );
        }
        Some(o) => println!("build_m peer failed: {}", String::from_utf8_lossy(&o.stderr)),
        None => println!("build_m peer not run (python3 with numpy needed)"),
    }
}

/// `CONSTRAINTS_PROFILE=<build_m|al-newton|eigen> [CONSTRAINTS_PROFILE_ITERS=k]`: run one
/// target k times without criterion, for instruction counts under
/// `valgrind --tool=callgrind` (independent of the machine's load).
fn profile(which: &str) {
    let iters: usize =
        std::env::var("CONSTRAINTS_PROFILE_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(10);
    let n = 15_000;
    let (jac, u) = data(n);
    let problem = Problem::from_row_major(9, 7, &jac, &u, false).unwrap_or_else(|e| panic!("{e}"));
    let mut acc = 0usize;
    for _ in 0..iters {
        if which == "build_m" {
            let p =
                Problem::from_row_major(9, 7, &jac, &u, false).unwrap_or_else(|e| panic!("{e}"));
            acc += p.len();
        } else {
            let method = ConstraintMethod::ALL
                .into_iter()
                .find(|m| m.name() == which)
                .unwrap_or_else(|| panic!("unknown target {which}"));
            let params = ConstraintParams { method, rows: Some(3), seed: 1, ..Default::default() };
            let f = params.fit(&problem).unwrap_or_else(|e| panic!("{e}"));
            if acc == 0 {
                let r = &f.report;
                println!(
                    "{which}: {} outer, {} inner iterations, {} restarts",
                    r.outer_iterations, r.inner_iterations, r.restarts
                );
            }
            acc += f.report.rows;
        }
    }
    println!("{which}: {iters} iterations ({acc})");
}

criterion_group!(group, benches);

fn main() {
    if let Ok(which) = std::env::var("CONSTRAINTS_PROFILE") {
        profile(&which);
        return;
    }
    group();
    Criterion::default().configure_from_args().final_summary();
}
