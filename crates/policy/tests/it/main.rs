//! Integration tests: exact recovery, CPL against CCL, files, bad input.
#![allow(clippy::unwrap_used)]

use faer::Mat;
use nullspace_data::StackRef;
use nullspace_policy::{
    Allocation, Error, FieldParams, Policy, PolicyParams, Projection, ReceptiveFields, WidthRule,
};

/// CPL through the row-major `r x c` projectors stacked in `p`.
fn cpl(p: &[f64], r: usize, c: usize) -> Projection<'_> {
    Projection::Cpl(StackRef::new(p, p.len() / (r * c), r, c).unwrap())
}
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Random orthogonal projector onto the complement of `s` random directions in R^q.
fn random_projector(q: usize, s: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    // Gram-Schmidt on s Gaussian vectors gives an orthonormal basis of the constraint rows.
    let mut rows: Vec<Vec<f64>> = Vec::new();
    while rows.len() < s {
        let mut v: Vec<f64> = (0..q).map(|_| StandardNormal.sample(rng)).collect();
        for r in &rows {
            let dot: f64 = v.iter().zip(r).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(r).for_each(|(a, b)| *a -= dot * b);
        }
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if norm > 1e-6 {
            rows.push(v.iter().map(|a| a / norm).collect());
        }
    }
    let mut n = vec![0.0; q * q];
    for a in 0..q {
        for b in 0..q {
            n[a * q + b] =
                f64::from(u8::from(a == b)) - rows.iter().map(|r| r[a] * r[b]).sum::<f64>();
        }
    }
    n
}

struct Problem {
    x: Mat<f64>,
    pi: Mat<f64>,
    ns_u: Mat<f64>,
    projectors: Vec<f64>,
}

/// `pi(x) = W x + c` observed through a random rank-(q-s) projector per sample.
fn linear_problem(n: usize, d: usize, q: usize, s: usize, seed: u64) -> Problem {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let w: Vec<f64> = (0..q * d).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect();
    let c: Vec<f64> = (0..q).map(|_| rng.random::<f64>()).collect();
    let x = Mat::from_fn(n, d, |_, _| rng.random::<f64>() * 2.0 - 1.0);
    let pi =
        Mat::from_fn(n, q, |i, a| c[a] + (0..d).map(|j| w[a * d + j] * x[(i, j)]).sum::<f64>());
    let mut projectors = Vec::with_capacity(n * q * q);
    let mut ns_u = Mat::zeros(n, q);
    for i in 0..n {
        let p = random_projector(q, s, &mut rng);
        for a in 0..q {
            ns_u[(i, a)] = (0..q).map(|b| p[a * q + b] * pi[(i, b)]).sum();
        }
        projectors.extend_from_slice(&p);
    }
    Problem { x, pi, ns_u, projectors }
}

fn max_abs_diff(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    let mut m = 0.0f64;
    for i in 0..a.nrows() {
        for j in 0..a.ncols() {
            m = m.max((a[(i, j)] - b[(i, j)]).abs());
        }
    }
    m
}

#[test]
fn cpl_recovers_a_noise_free_linear_policy_exactly() {
    // q = 7, s = 3 as in the wiping task; every local model sees many different N_n.
    let pb = linear_problem(1500, 3, 7, 3, 11);
    let fields = ReceptiveFields::allocate(
        pb.x.as_ref(),
        &FieldParams {
            allocation: Allocation::Fixed { models: 6 },
            width: WidthRule::Spread(0.6),
            ..Default::default()
        },
    )
    .unwrap();
    let policy = PolicyParams { ridge: 1e-13, ..Default::default() }
        .fit(pb.x.as_ref(), pb.ns_u.as_ref(), cpl(&pb.projectors, 7, 7), &fields)
        .map(|f| f.policy)
        .unwrap();
    let pred = policy.predict(pb.x.as_ref()).unwrap();
    let err = max_abs_diff(&pred, &pb.pi);
    assert!(err < 1e-7, "max error {err}");
    // Fresh states too (a linear policy is linear everywhere).
    let fresh = linear_problem(50, 3, 7, 3, 11);
    let err = max_abs_diff(&policy.predict(fresh.x.as_ref()).unwrap(), &fresh.pi);
    assert!(err < 1e-6, "max error on fresh states {err}");
    // The report: every model saw samples, and conditioning is finite.
    for m in &policy.report().models {
        assert!(m.samples > 100 && m.effective_samples > 10.0 && m.condition_estimate.is_finite());
    }
}

#[test]
fn parallel_fit_is_bit_identical() {
    let pb = linear_problem(600, 2, 3, 1, 5);
    let fields = ReceptiveFields::allocate(pb.x.as_ref(), &FieldParams::default()).unwrap();
    let seq = PolicyParams::default()
        .fit(pb.x.as_ref(), pb.ns_u.as_ref(), Projection::Ccl, &fields)
        .map(|f| f.policy)
        .unwrap();
    for threads in [1, 2, 4] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let par = pool
            .install(|| {
                PolicyParams { parallel: true, ..Default::default() }
                    .fit(pb.x.as_ref(), pb.ns_u.as_ref(), Projection::Ccl, &fields)
                    .map(|f| f.policy)
            })
            .unwrap();
        for m in 0..seq.models() {
            assert_eq!(seq.coefficients(m), par.coefficients(m));
        }
    }
}

#[test]
fn ccl_is_consistent_with_the_true_policy() {
    // P_n pi_n = ns_u_n when ns_u_n = N_n pi_n (û·pi = ||ns_u||), so the true policy is a
    // zero-residual CCL solution; with diverse projections it is the only one.
    let pb = linear_problem(800, 2, 3, 1, 7);
    let fields = ReceptiveFields::allocate(
        pb.x.as_ref(),
        &FieldParams { allocation: Allocation::Fixed { models: 8 }, ..Default::default() },
    )
    .unwrap();
    let ccl = PolicyParams { ridge: 1e-13, ..Default::default() }
        .fit(pb.x.as_ref(), pb.ns_u.as_ref(), Projection::Ccl, &fields)
        .map(|f| f.policy)
        .unwrap();
    let e_ccl = max_abs_diff(&ccl.predict(pb.x.as_ref()).unwrap(), &pb.pi);
    assert!(e_ccl < 1e-6, "ccl {e_ccl}");
    // Fitting the observations as if unconstrained (identity projectors) is biased.
    let eye: Vec<f64> =
        (0..800).flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).collect();
    let naive = PolicyParams::default()
        .fit(pb.x.as_ref(), pb.ns_u.as_ref(), cpl(&eye, 3, 3), &fields)
        .map(|f| f.policy)
        .unwrap();
    let e_naive = max_abs_diff(&naive.predict(pb.x.as_ref()).unwrap(), &pb.pi);
    assert!(e_naive > 1e3 * e_ccl.max(1e-9), "naive {e_naive}");
}

fn small_policy() -> Policy {
    let pb = linear_problem(200, 2, 2, 1, 3);
    let fields = ReceptiveFields::allocate(
        pb.x.as_ref(),
        &FieldParams { allocation: Allocation::Fixed { models: 5 }, ..Default::default() },
    )
    .unwrap();
    PolicyParams::default()
        .fit(pb.x.as_ref(), pb.ns_u.as_ref(), Projection::Ccl, &fields)
        .map(|f| f.policy)
        .unwrap()
}

/// Eq. 19 evaluated directly: every model whose weight exceeds the cutoff, in the
/// standardised regressor `phi_m = [(z - c_m) / h; 1]`.
#[test]
fn prediction_equals_eq19_over_the_models_above_the_cutoff() {
    let pb = linear_problem(3000, 3, 2, 1, 8);
    let fields = ReceptiveFields::allocate(
        pb.x.as_ref(),
        &FieldParams {
            allocation: Allocation::Fixed { models: 600 },
            width: WidthRule::Spread(0.3),
            ..Default::default()
        },
    )
    .unwrap();
    let p = PolicyParams::default()
        .fit(pb.x.as_ref(), pb.ns_u.as_ref(), Projection::Ccl, &fields)
        .map(|f| f.policy)
        .unwrap();
    let (d, q) = (3, 2);
    let spread = fields.widths();
    let mut out = [0.0; 2];
    for i in (0..3000).step_by(101) {
        let x: Vec<f64> = (0..d).map(|j| pb.x[(i, j)]).collect();
        p.predict_into(&x, &mut out).unwrap();
        let (mut num, mut den) = ([0.0; 2], 0.0);
        for m in 0..fields.len() {
            let w = fields.weight(m, &x);
            if w <= 1e-2 {
                continue;
            }
            let c = fields.centre(m);
            // (x - c) / sqrt(D) = (z - c_z) / h in standardised units.
            let phi: Vec<f64> = (0..d)
                .map(|j| (x[j] - c[j]) / spread[j].sqrt())
                .chain(std::iter::once(1.0))
                .collect();
            let b = p.coefficients(m);
            for a in 0..q {
                num[a] += w * (0..=d).map(|j| b[a * (d + 1) + j] * phi[j]).sum::<f64>();
            }
            den += w;
        }
        assert!(den > 0.0);
        for a in 0..q {
            let want = num[a] / den;
            assert!((out[a] - want).abs() <= 1e-9 * (1.0 + want.abs()), "{} vs {want}", out[a]);
        }
    }
}

#[test]
fn save_and_load_round_trip() {
    let policy = small_policy();
    let dir = tempfile_dir();
    let path = dir.join("policy.bin");
    policy.save(&path).unwrap();
    // Saving again replaces the file and leaves no temporary file behind.
    policy.save(&path).unwrap();
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, vec![std::ffi::OsString::from("policy.bin")]);
    // Not the temporary file's private 0600: what File::create would give.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let plain = dir.join("plain");
        std::fs::File::create(&plain).unwrap();
        let mode = |p: &std::path::Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&path), mode(&plain));
        std::fs::remove_file(&plain).unwrap();
    }
    assert!(matches!(policy.save(&dir.join("no-such-folder/p.bin")), Err(Error::File(_))));
    let back = Policy::load(&path).unwrap();
    assert_eq!(policy, back);
    let mut a = [0.0; 2];
    let mut b = [0.0; 2];
    policy.predict_into(&[0.1, 0.2], &mut a).unwrap();
    back.predict_into(&[0.1, 0.2], &mut b).unwrap();
    assert_eq!(a, b);
    assert!(matches!(Policy::load(&dir.join("missing.bin")), Err(Error::Io { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}

fn tempfile_dir() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("nullspace-policy-it-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn header_errors_are_typed() {
    use nullspace_data::Error as File;
    let bytes = small_policy().to_bytes().unwrap();
    let file_error = |b: &[u8]| match Policy::from_bytes(b) {
        Err(Error::File(e)) => e,
        other => panic!("expected a file error, got {other:?}"),
    };
    assert!(matches!(file_error(&bytes[..5]), File::Truncated { .. }));
    assert!(matches!(file_error(&bytes[..bytes.len() - 1]), File::Truncated { .. }));
    let e = file_error(b"GARBAGE!xxxxxxxxxxxxxxxxxxxxxxxxxxxx");
    assert!(matches!(e, File::BadMagic { kind: "nullspace policy", .. }), "{e}");
    assert!(e.to_string().starts_with("not a nullspace policy file"), "{e}");
    // a data file is not a policy file
    let data = nullspace_data::Dataset::new(
        nullspace_data::Matrix::zeros(2, 1),
        nullspace_data::Matrix::zeros(2, 1),
        nullspace_data::Stack::zeros(2, 1, 1),
    )
    .unwrap();
    let bin = nullspace_data::to_bin_bytes(&data).unwrap();
    assert!(matches!(file_error(&bin), File::BadMagic { .. }));
    let mut v = bytes.clone();
    v[8] = 99;
    assert!(matches!(file_error(&v), File::UnsupportedVersion { found: 99, .. }));
    let mut v = bytes.clone();
    let last = v.len() - 1;
    v[last] ^= 1;
    assert!(matches!(file_error(&v), File::Checksum { .. }));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
    /// Any single-byte corruption or truncation is an error, never a panic or a silently
    /// different policy.
    #[test]
    fn mangled_files_are_rejected(pos in 0usize..10_000, xor in 1u8..=255, cut in 0usize..10_000) {
        let policy = small_policy();
        let bytes = policy.to_bytes().unwrap();
        let mut v = bytes.clone();
        let i = pos % v.len();
        v[i] ^= xor;
        prop_assert!(Policy::from_bytes(&v).is_err());
        let c = cut % bytes.len();
        prop_assert!(Policy::from_bytes(&bytes[..c]).is_err());
    }

    /// Predictions are convex combinations of the local models' outputs: with every
    /// `B_m` giving the same constant, the policy returns that constant anywhere.
    #[test]
    fn constant_targets_give_constant_policy(seed in 0u64..1000, c0 in -5.0f64..5.0, c1 in -5.0f64..5.0) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x = Mat::from_fn(120, 2, |_, _| rng.random::<f64>());
        // Full-rank projectors (identity): plain locally weighted regression.
        let eye: Vec<f64> = (0..120).flat_map(|_| [1.0, 0.0, 0.0, 1.0]).collect();
        let u = Mat::from_fn(120, 2, |_, j| if j == 0 { c0 } else { c1 });
        let fields = ReceptiveFields::allocate(x.as_ref(), &FieldParams { allocation: Allocation::Fixed { models: 6 }, ..Default::default() }).unwrap();
        let p = PolicyParams { ridge: 1e-10, ..Default::default() }.fit(x.as_ref(), u.as_ref(), cpl(&eye, 2, 2), &fields).map(|f| f.policy).unwrap();
        let mut out = [0.0; 2];
        p.predict_into(&[rng.random::<f64>() * 3.0 - 1.0, 0.5], &mut out).unwrap();
        prop_assert!((out[0] - c0).abs() < 1e-6 && (out[1] - c1).abs() < 1e-6);
    }
}

#[test]
fn bad_input_is_typed() {
    let pb = linear_problem(50, 2, 3, 1, 1);
    let fields = ReceptiveFields::allocate(
        pb.x.as_ref(),
        &FieldParams { allocation: Allocation::Fixed { models: 3 }, ..Default::default() },
    )
    .unwrap();
    let fp = PolicyParams::default();
    // Rows disagree.
    let short = Mat::<f64>::zeros(49, 3);
    assert!(matches!(
        fp.fit(pb.x.as_ref(), short.as_ref(), Projection::Ccl, &fields).map(|f| f.policy),
        Err(Error::DimensionMismatch { what: "ns_u rows", expected: 50, found: 49 })
    ));
    // State dimension disagrees with the fields.
    let wide = Mat::<f64>::zeros(50, 3);
    assert!(matches!(
        fp.fit(wide.as_ref(), pb.ns_u.as_ref(), Projection::Ccl, &fields).map(|f| f.policy),
        Err(Error::DimensionMismatch { expected: 2, found: 3, .. })
    ));
    // Projector of the wrong shape, and the wrong count.
    assert!(matches!(
        fp.fit(pb.x.as_ref(), pb.ns_u.as_ref(), cpl(&pb.projectors, 2, 3), &fields)
            .map(|f| f.policy),
        Err(Error::ProjectorShape { expected: 3, rows: 2, cols: 3, .. })
    ));
    assert!(matches!(
        fp.fit(pb.x.as_ref(), pb.ns_u.as_ref(), cpl(&pb.projectors[9..], 3, 3), &fields)
            .map(|f| f.policy),
        Err(Error::DimensionMismatch { .. })
    ));
    // NaN in the targets names its position.
    let mut bad = pb.ns_u.clone();
    bad[(7, 2)] = f64::NAN;
    assert!(matches!(
        fp.fit(pb.x.as_ref(), bad.as_ref(), Projection::Ccl, &fields).map(|f| f.policy),
        Err(Error::NonFinite { what: "ns_u", row: 7, col: 2 })
    ));
    let mut badp = pb.projectors.clone();
    badp[9 * 4 + 1] = f64::INFINITY;
    assert!(matches!(
        fp.fit(pb.x.as_ref(), pb.ns_u.as_ref(), cpl(&badp, 3, 3), &fields).map(|f| f.policy),
        Err(Error::NonFinite { what: "projectors", row: 4, .. })
    ));
    // Empty data, more models than samples, negative ridge.
    let empty = Mat::<f64>::zeros(0, 2);
    assert!(matches!(
        ReceptiveFields::allocate(empty.as_ref(), &FieldParams::default()),
        Err(Error::EmptyData { .. })
    ));
    assert!(matches!(
        ReceptiveFields::allocate(
            pb.x.as_ref(),
            &FieldParams { allocation: Allocation::Fixed { models: 51 }, ..Default::default() }
        ),
        Err(Error::TooManyModels { models: 51, samples: 50 })
    ));
    assert!(matches!(
        PolicyParams { ridge: -1.0, ..fp.clone() }
            .fit(pb.x.as_ref(), pb.ns_u.as_ref(), Projection::Ccl, &fields)
            .map(|f| f.policy),
        Err(Error::InvalidParameter { name: "ridge", .. })
    ));
    // Prediction with the wrong lengths or a NaN state.
    let p = fp
        .fit(pb.x.as_ref(), pb.ns_u.as_ref(), Projection::Ccl, &fields)
        .map(|f| f.policy)
        .unwrap();
    let mut out = [0.0; 3];
    assert!(matches!(p.predict_into(&[0.0], &mut out), Err(Error::DimensionMismatch { .. })));
    assert!(matches!(p.predict_into(&[0.0, f64::NAN], &mut out), Err(Error::NonFinite { .. })));
    let mut out2 = [0.0; 2];
    assert!(matches!(p.predict_into(&[0.0, 0.0], &mut out2), Err(Error::DimensionMismatch { .. })));
}

#[test]
fn far_queries_fall_back_to_the_nearest_models() {
    let p = small_policy();
    let mut out = [0.0; 2];
    p.predict_into(&[1e3, -1e3], &mut out).unwrap();
    assert!(out.iter().all(|v| v.is_finite()));
}

mod select;
