//! Criterion benchmarks of policy learning on one Table II-sized problem: the wiping task
//! (state dim 9, action dim 7), 25 start configurations under Nc = 12 orientations at 10%
//! noise, the last orientation held out (41,250 training and 3,750 test samples).
//!
//! Steps: k-means with the default field settings, `ReceptiveFields::allocate` (k-means +
//! coverage), the weight table, `fit_with_weights` for CPL and CCL (one shared table, as
//! Table II does), Table II's three fits by `fit_shared` against the same three fits one by
//! one, `Policy::predict` on the test states and `predict_into` for one state.
//!
//! Peers in the same run, written here from the public API only and checked against the
//! library in the setup before anything is timed:
//! * brute-force weights: every sample against every centre (`fields.centre(m)`,
//!   `fields.widths()`), same counts and values to 1e-12;
//! * naive normal equations of one local model: the dense `q(n+1)`-square matrix as the
//!   Kronecker sum `w R_nᵀR_n ⊗ phi_n phi_nᵀ` per sample; solved with the same ridge it
//!   reproduces the library's coefficients of that model. Both sides report throughput
//!   in (sample, model) pairs, so the library's whole fit (all models, solves included)
//!   and the naive assembly of one model are compared per pair;
//! * brute-force prediction: eq. 19 over every model.
//!
//! CPL uses projectors from the *true* `Lambda` of each training orientation (Table II
//! learns them with AL-Newton; the cost of the policy steps does not depend on which).
//!
//! `selection`: the cross-validated choice on the CCL toolbox's limit-cycle toy (500
//! samples) with the default race, beside the full cross-validation (`race: None`, the
//! same survivors' scores) and one plain fit with the chosen parameters (the unit of the
//! issue's "at most 5x one fit"); the setup checks that both selections choose the same.

// Index loops mirror the subscripts of the equations, as in the library.
#![allow(clippy::needless_range_loop)]

use std::hint::black_box;
use std::time::Duration;

use criterion::measurement::WallTime;
use criterion::{
    criterion_group, criterion_main, BenchmarkGroup, BenchmarkId, Criterion, SamplingMode,
    Throughput,
};
use faer::prelude::Solve;
use faer::{Mat, MatRef, Side};
use nullspace_constraints::GroupedConstraints;
use nullspace_data::{Split, StackRef};
use nullspace_policy::policy::{DEFAULT_RIDGE_CCL, DEFAULT_RIDGE_CPL};
use nullspace_policy::{
    fit_shared, kmeans, Allocation, FieldParams, KMeansParams, Policy, PolicyFit, PolicyModel,
    PolicyParams, Projection, ReceptiveFields, SelectionParams, SharedFit,
};
use nullspace_sim::{generate, generate_toy, ToyConfig, ToyPolicy, WipingConfig};

const CONFIGS: usize = 25;
const ORIENTATIONS: usize = 12;
const SEED: u64 = 2017;

/// One trial's data, row-major.
struct Problem {
    /// Training samples `N`, state dim `n`, action dim `q`.
    n: usize,
    d: usize,
    q: usize,
    x: Vec<f64>,
    u: Vec<f64>,
    /// `N̂_n` of every training sample, `q x q` row-major blocks.
    projectors: Vec<f64>,
    x_test: Vec<f64>,
}

impl Problem {
    fn x(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.x, self.n, self.d)
    }
    fn u(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.u, self.n, self.q)
    }
    fn x_test(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.x_test, self.x_test.len() / self.d, self.d)
    }
    fn cpl(&self) -> Projection<'_> {
        let projectors = StackRef::new(&self.projectors, self.n, self.q, self.q);
        Projection::Cpl(projectors.expect("one q x q projector per training sample"))
    }
}

/// The data of `xtask/src/table2.rs::run_trial` at noise 0.1, Nc = 12, with the true
/// projectors of the training samples.
fn problem() -> Problem {
    let cfg = WipingConfig { noise: 0.1, ..Default::default() };
    let data =
        generate(&cfg, CONFIGS, ORIENTATIONS, SEED).expect("simulating the wiping task").dataset;
    let held_out = ((ORIENTATIONS as f64 / 10.0).round() as usize).max(1);
    let Split { train, test } = data.hold_out_groups(held_out).expect("held-out orientations");
    let jacobians = train.jacobian().expect("simulated data have Jacobians").view();
    let lambda = train.lambda.as_ref().expect("simulated data carry the true Lambda");
    let truth = GroupedConstraints::from_lambdas(lambda.view()).expect("the true models");
    let projectors = truth.projectors(jacobians, train.group.as_deref()).expect("projectors");
    Problem {
        n: train.len(),
        d: train.state_dim(),
        q: train.action_dim(),
        x: train.x.as_slice().to_vec(),
        u: train.u.as_slice().to_vec(),
        projectors: projectors.into_vec(),
        x_test: test.x.as_slice().to_vec(),
    }
}

/// The states standardised as `ReceptiveFields::allocate` does before its k-means (mean
/// and sample standard deviation per dimension), so the k-means bench clusters the same
/// points.
fn standardised(x: &[f64], d: usize) -> Vec<f64> {
    let n = (x.len() / d) as f64;
    let mut mean = vec![0.0; d];
    for row in x.chunks_exact(d) {
        mean.iter_mut().zip(row).for_each(|(m, v)| *m += v);
    }
    mean.iter_mut().for_each(|m| *m /= n);
    let mut var = vec![0.0; d];
    for row in x.chunks_exact(d) {
        var.iter_mut().zip(row).zip(&mean).for_each(|((s, v), m)| *s += (v - m) * (v - m));
    }
    let sd: Vec<f64> = var.iter().map(|s| (s / (n - 1.0)).sqrt()).collect();
    x.chunks_exact(d).flat_map(|row| (0..d).map(|j| (row[j] - mean[j]) / sd[j])).collect()
}

/// Reference weights: every sample against every centre in the original coordinates,
/// `w = exp(-1/2 sum_j (x_j - c_j)^2 / D_jj)`; per model the samples (increasing) and
/// weights at or above `cutoff`, the layout of `WeightTable::model`.
fn brute_force_weights(
    fields: &ReceptiveFields,
    x: &[f64],
    cutoff: f64,
) -> Vec<(Vec<u32>, Vec<f64>)> {
    let d = fields.dim();
    let inv: Vec<f64> = fields.widths().iter().map(|v| 1.0 / v).collect();
    (0..fields.len())
        .map(|m| {
            let c = fields.centre(m);
            let (mut idx, mut w) = (Vec::new(), Vec::new());
            for (i, xi) in x.chunks_exact(d).enumerate() {
                let d2: f64 = (0..d).map(|j| (xi[j] - c[j]) * (xi[j] - c[j]) * inv[j]).sum();
                let wi = (-0.5 * d2).exp();
                if wi >= cutoff {
                    idx.push(i as u32);
                    w.push(wi);
                }
            }
            (idx, w)
        })
        .collect()
}

/// Reference normal equations of local model `m`: the dense row-major `q(n+1)`-square
/// `sum_s w_s (R_sᵀR_s ⊗ phi_s phi_sᵀ)` and `sum_s w_s vec(R_sᵀ u_s phi_sᵀ)` with
/// `phi = [(x - c_m) / sqrt(D); 1]` (the library's regressor in original coordinates).
#[allow(clippy::too_many_arguments)]
fn naive_normal_equations(
    fields: &ReceptiveFields,
    m: usize,
    idx: &[u32],
    w: &[f64],
    x: &[f64],
    u: &[f64],
    projectors: &[f64],
    q: usize,
) -> (Vec<f64>, Vec<f64>) {
    let d = fields.dim();
    let p = d + 1;
    let dim = q * p;
    let c = fields.centre(m);
    let sd: Vec<f64> = fields.widths().iter().map(|v| v.sqrt()).collect();
    let (mut a, mut b) = (vec![0.0; dim * dim], vec![0.0; dim]);
    let (mut phi, mut g, mut h) = (vec![1.0; p], vec![0.0; q * q], vec![0.0; q]);
    for (&s, &ws) in idx.iter().zip(w) {
        let s = s as usize;
        for j in 0..d {
            phi[j] = (x[s * d + j] - c[j]) / sd[j];
        }
        let r = &projectors[s * q * q..(s + 1) * q * q];
        let us = &u[s * q..(s + 1) * q];
        for ra in 0..q {
            for rb in 0..q {
                g[ra * q + rb] = (0..q).map(|k| r[k * q + ra] * r[k * q + rb]).sum();
            }
            h[ra] = (0..q).map(|k| r[k * q + ra] * us[k]).sum();
        }
        for ra in 0..q {
            for i in 0..p {
                let row = &mut a[(ra * p + i) * dim..(ra * p + i + 1) * dim];
                for rb in 0..q {
                    let gi = ws * g[ra * q + rb] * phi[i];
                    for j in 0..p {
                        row[rb * p + j] += gi * phi[j];
                    }
                }
                b[ra * p + i] += ws * h[ra] * phi[i];
            }
        }
    }
    (a, b)
}

/// Reference eq. 19 over every model (weights at or above `cutoff`; far from every
/// centre, weights relative to the nearest model, as the library does).
fn brute_force_predict_into(policy: &Policy, cutoff: f64, x: &[f64], out: &mut [f64]) {
    let f = policy.fields();
    let (d, k) = (f.dim(), f.len());
    let p = d + 1;
    let sd: Vec<f64> = f.widths().iter().map(|v| v.sqrt()).collect();
    let mut phi = vec![1.0; p];
    let mut d2 = vec![0.0; k];
    for (m, v) in d2.iter_mut().enumerate() {
        let c = f.centre(m);
        *v = (0..d).map(|j| ((x[j] - c[j]) / sd[j]).powi(2)).sum();
    }
    let far = !d2.iter().any(|v| (-0.5 * v).exp() >= cutoff);
    let lift = if far { d2.iter().copied().fold(f64::INFINITY, f64::min) } else { 0.0 };
    out.iter_mut().for_each(|o| *o = 0.0);
    let mut wsum = 0.0;
    for m in 0..k {
        let wm = (-0.5 * (d2[m] - lift)).exp();
        if (!far && wm < cutoff) || wm < 1e-300 {
            continue;
        }
        let c = f.centre(m);
        for j in 0..d {
            phi[j] = (x[j] - c[j]) / sd[j];
        }
        let bm = policy.coefficients(m);
        for (a, o) in out.iter_mut().enumerate() {
            *o += wm * (0..p).map(|i| bm[a * p + i] * phi[i]).sum::<f64>();
        }
        wsum += wm;
    }
    out.iter_mut().for_each(|o| *o /= wsum);
}

fn max_rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let scale = a.iter().fold(1.0f64, |s, v| s.max(v.abs()));
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / scale
}

/// A group for steps of 0.01-3 s: 10 samples of one or a few iterations each (criterion's
/// default linear sampling would run 55 iterations at least).
fn slow<'a>(c: &'a mut Criterion, name: &str) -> BenchmarkGroup<'a, WallTime> {
    let mut g = c.benchmark_group(name);
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    g
}

fn bench(c: &mut Criterion) {
    let pb = problem();
    let (n, d, q) = (pb.n, pb.d, pb.q);
    let fp = FieldParams::default();
    let Allocation::Coverage { samples_per_model, .. } = fp.allocation else {
        unreachable!("the default allocation is the coverage rule")
    };
    let k0 = ((n as f64 / samples_per_model).ceil() as usize).clamp(1, n);
    let km_params = KMeansParams { clusters: k0, ..fp.kmeans.clone() };
    let z = standardised(&pb.x, d);
    let z = MatRef::from_row_major_slice(&z, n, d);

    // Setup and honesty checks, outside every timed closure.
    let fields = ReceptiveFields::allocate(pb.x(), &fp).expect("allocating the fields");
    let km = kmeans(z, &km_params).expect("k-means");
    let inertia = fields.report().kmeans_inertia;
    assert!(
        (km.inertia - inertia).abs() <= 1e-9 * inertia,
        "the bench's k-means input differs from allocate's: inertia {} vs {inertia}",
        km.inertia
    );
    let table = fields.weights(pb.x()).expect("weight table");
    let brute = brute_force_weights(&fields, &pb.x, fp.cutoff);
    for (m, (bi, bw)) in brute.iter().enumerate() {
        let (ti, tw) = table.model(m);
        assert_eq!(bi.as_slice(), ti, "brute-force and table samples of model {m}");
        assert!(max_rel_diff(tw, bw) <= 1e-12, "brute-force and table weights of model {m}");
    }
    let cpl_params = PolicyParams { ridge: DEFAULT_RIDGE_CPL, ..Default::default() };
    let ccl_params = PolicyParams { ridge: DEFAULT_RIDGE_CCL, ..Default::default() };
    let cpl_fit = cpl_params.fit_with_weights(pb.x(), pb.u(), pb.cpl(), &fields, &table);
    let cpl_fit = cpl_fit.expect("CPL fit");
    let cpl = &cpl_fit.policy;
    // The naive peer assembles the model with the median number of samples.
    let mut by_size: Vec<usize> = (0..fields.len()).collect();
    by_size.sort_by_key(|&m| table.model(m).0.len());
    let m_med = by_size[by_size.len() / 2];
    let (idx, w) = table.model(m_med);
    let (a, b) = naive_normal_equations(&fields, m_med, idx, w, &pb.x, &pb.u, &pb.projectors, q);
    let dim = q * (d + 1);
    let lambda = cpl_params.ridge * (0..dim).map(|i| a[i * dim + i]).sum::<f64>() / dim as f64;
    let a = Mat::from_fn(dim, dim, |i, j| a[i * dim + j] + if i == j { lambda } else { 0.0 });
    let sol = a
        .llt(Side::Lower)
        .expect("naive normal matrix is positive definite")
        .solve(MatRef::from_column_major_slice(&b, dim, 1));
    let sol: Vec<f64> = (0..dim).map(|i| sol[(i, 0)]).collect();
    let err = max_rel_diff(cpl.coefficients(m_med), &sol);
    assert!(err <= 1e-8, "naive and library coefficients of model {m_med} differ by {err:e}");
    let pred = cpl.predict(pb.x_test()).expect("prediction");
    let n_test = pred.nrows();
    let mut out = vec![0.0; q];
    for i in 0..n_test {
        brute_force_predict_into(cpl, fp.cutoff, &pb.x_test[i * d..(i + 1) * d], &mut out);
        let lib: Vec<f64> = (0..q).map(|a| pred[(i, a)]).collect();
        let err = max_rel_diff(&lib, &out);
        assert!(err <= 1e-10, "brute-force and library prediction of test state {i}: {err:e}");
    }
    let (k, pairs) = (fields.len(), table.pairs());
    eprintln!(
        "setup: N = {n}, test = {n_test}, k-means K = {k0}, models K = {k}, pairs = {pairs} \
         ({:.1} per sample), naive model {m_med} with {} samples; CPL report: normal \
         equations {:.3} s, solves {:.3} s",
        pairs as f64 / n as f64,
        idx.len(),
        cpl_fit.timing.normal_equations,
        cpl_fit.timing.solves,
    );

    let mut g = slow(c, "kmeans");
    g.bench_function(BenchmarkId::new("library", format!("N={n},K={k0}")), |bch| {
        bch.iter(|| kmeans(black_box(z), &km_params).expect("k-means"))
    });
    g.finish();

    let mut g = slow(c, "allocate");
    g.bench_function(BenchmarkId::new("coverage", format!("N={n},K={k}")), |bch| {
        bch.iter(|| ReceptiveFields::allocate(black_box(pb.x()), &fp).expect("allocate"))
    });
    g.finish();

    let mut g = slow(c, "weights");
    let id = format!("N={n},K={k}");
    g.bench_function(BenchmarkId::new("library", &id), |bch| {
        bch.iter(|| fields.weights(black_box(pb.x())).expect("weights"))
    });
    g.bench_function(BenchmarkId::new("brute_force", &id), |bch| {
        bch.iter(|| brute_force_weights(&fields, black_box(&pb.x), fp.cutoff))
    });
    g.finish();

    let mut g = slow(c, "fit_with_weights");
    g.throughput(Throughput::Elements(pairs as u64));
    g.bench_function(BenchmarkId::new("cpl", format!("K={k},pairs={pairs}")), |bch| {
        bch.iter(|| {
            cpl_params
                .fit_with_weights(pb.x(), pb.u(), pb.cpl(), &fields, &table)
                .map(|f| f.policy)
                .expect("CPL")
        })
    });
    g.bench_function(BenchmarkId::new("ccl", format!("K={k},pairs={pairs}")), |bch| {
        bch.iter(|| {
            ccl_params
                .fit_with_weights(pb.x(), pb.u(), Projection::Ccl, &fields, &table)
                .map(|f| f.policy)
                .expect("CCL")
        })
    });
    // Table II's three fits (LWCPL, LWCCL, LWCCL with the paper's ridge) on one pass over
    // the fields, against the same three fits one by one.
    let shared = [
        SharedFit { projection: pb.cpl(), params: cpl_params.clone() },
        SharedFit { projection: Projection::Ccl, params: ccl_params.clone() },
        SharedFit {
            projection: Projection::Ccl,
            params: PolicyParams { ridge: 1e-6, ..Default::default() },
        },
    ];
    let three = format!("K={k},pairs={pairs},fits=3");
    g.bench_function(BenchmarkId::new("shared_three_fits", &three), |bch| {
        bch.iter(|| fit_shared(pb.x(), pb.u(), black_box(&shared), &fields, &table).expect("fits"))
    });
    g.bench_function(BenchmarkId::new("separate_three_fits", &three), |bch| {
        bch.iter(|| {
            black_box(&shared)
                .iter()
                .map(|f| {
                    f.params
                        .fit_with_weights(pb.x(), pb.u(), f.projection, &fields, &table)
                        .expect("fit")
                })
                .collect::<Vec<_>>()
        })
    });
    g.throughput(Throughput::Elements(idx.len() as u64));
    g.bench_function(
        BenchmarkId::new("naive_normal_equations_one_model", format!("pairs={}", idx.len())),
        |bch| {
            bch.iter(|| {
                naive_normal_equations(
                    &fields,
                    m_med,
                    black_box(idx),
                    w,
                    &pb.x,
                    &pb.u,
                    &pb.projectors,
                    q,
                )
            })
        },
    );
    g.finish();

    let mut g = slow(c, "predict");
    g.bench_function(BenchmarkId::new("library", format!("states={n_test}")), |bch| {
        bch.iter(|| cpl.predict(black_box(pb.x_test())).expect("predict"))
    });
    g.bench_function(BenchmarkId::new("brute_force", format!("states={n_test}")), |bch| {
        bch.iter(|| {
            for xi in pb.x_test.chunks_exact(d) {
                brute_force_predict_into(cpl, fp.cutoff, black_box(xi), &mut out);
            }
        })
    });
    g.finish();

    let x0 = &pb.x_test[..d];
    let mut g = c.benchmark_group("predict_into");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    g.bench_function(BenchmarkId::new("library", "test_state_0"), |bch| {
        bch.iter(|| cpl.predict_into(black_box(x0), &mut out).expect("predict_into"))
    });
    g.bench_function(BenchmarkId::new("brute_force", "test_state_0"), |bch| {
        bch.iter(|| brute_force_predict_into(cpl, fp.cutoff, black_box(x0), &mut out))
    });
    g.finish();
}

/// The selection, raced and in full, and one fit of its choice (module docs).
fn selection(c: &mut Criterion) {
    let config = ToyConfig { policy: ToyPolicy::LimitCycle, ..Default::default() };
    let train = generate_toy(&config, SEED).expect("toy data");
    let (x, u, groups) = (train.x.view(), train.u.view(), train.group.as_deref());
    let fp = FieldParams::default();
    let raced = SelectionParams::default();
    let full = SelectionParams { race: None, ..Default::default() };
    let fit = |p: &SelectionParams| p.fit(x, u, Projection::Ccl, groups, &fp).expect("selection");
    let (a, b) = (fit(&raced), fit(&full));
    let best =
        |f: &PolicyFit| *f.policy.report().selection.as_ref().expect("a selection report").best();
    let chosen = best(&a);
    assert_eq!(chosen, best(&b), "the race must keep the full cross-validation's winner here");
    let is = |m| if chosen.model == m { vec![chosen.width] } else { vec![] };
    let single = SelectionParams {
        ridges: vec![chosen.ridge],
        local_widths: is(PolicyModel::LocalLinear),
        global_widths: is(PolicyModel::GlobalRbf),
        ..Default::default()
    };
    let mut g = slow(c, "selection");
    g.bench_function(BenchmarkId::new("raced", "limit_cycle_500"), |bch| {
        bch.iter(|| fit(black_box(&raced)))
    });
    g.bench_function(BenchmarkId::new("full_cv", "limit_cycle_500"), |bch| {
        bch.iter(|| fit(black_box(&full)))
    });
    g.bench_function(BenchmarkId::new("one_fit", "limit_cycle_500"), |bch| {
        bch.iter(|| fit(black_box(&single)))
    });
    g.finish();
}

criterion_group!(benches, bench, selection);
criterion_main!(benches);
