//! Person-like demonstrations: the constraint, the residual's size, the differenced
//! velocities, contact, determinism and parameter errors, recomputed from the arrays and
//! the forward kinematics.

use std::sync::OnceLock;

use nullspace_kinematics::{Chain, Jacobians};
use nullspace_sim::{generate_demonstrations, DemonstrationConfig, Demonstrations, Error, DOF};

fn config(residual: f64) -> DemonstrationConfig {
    DemonstrationConfig {
        orientations: 2,
        repeats: 3,
        duration: [1.5, 2.5],
        residual,
        ..DemonstrationConfig::default()
    }
}

fn demos(residual: f64) -> &'static Demonstrations {
    static CELLS: [OnceLock<Demonstrations>; 3] =
        [OnceLock::new(), OnceLock::new(), OnceLock::new()];
    let i = [0.0, 0.03, 0.1].iter().position(|r| *r == residual).unwrap();
    CELLS[i].get_or_init(|| {
        generate_demonstrations(&config(residual), &Chain::lwr4(), 3, &|| {}).unwrap()
    })
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `A v = Lambda J v` from the file's arrays.
fn constrained(d: &nullspace_data::Dataset, n: usize, v: &[f64]) -> [f64; 3] {
    let l = d.lambda.as_ref().unwrap().matrix(d.group.as_ref().unwrap()[n] as usize);
    let j = d.jacobian.as_ref().unwrap().matrix(n);
    let jv: Vec<f64> = (0..9).map(|t| dot(&j[t * DOF..(t + 1) * DOF], v)).collect();
    [0, 1, 2].map(|s| dot(&l[s * 9..(s + 1) * 9], &jv))
}

#[test]
fn shapes_groups_times_and_lengths() {
    let demos = demos(0.03);
    let d = &demos.dataset;
    let n = d.len();
    assert_eq!(demos.demonstrations.len(), 6);
    assert_eq!([d.x.cols(), d.u.cols(), d.pi.as_ref().unwrap().cols()], [9, 7, 7]);
    assert_eq!(d.jacobian.as_ref().unwrap().shape(), [n, 9, 7]);
    assert_eq!(d.lambda.as_ref().unwrap().shape(), [2, 3, 9]);
    assert!(d.u_obs.is_none() && d.ts_u.is_some() && d.ns_u.is_some());
    let t = d.t.as_ref().unwrap();
    let group = d.group.as_ref().unwrap();
    let mut lengths = Vec::new();
    for demo in &demos.demonstrations {
        let rows = demo.first_sample..demo.first_sample + demo.samples;
        assert!(group[rows.clone()].iter().all(|g| *g as usize == demo.orientation));
        // Time stamps from 0 at the sampling rate, as long as the drawn duration.
        for (k, i) in rows.enumerate() {
            assert!((t[i] - k as f64 / 100.0).abs() < 1e-12);
        }
        assert!(((demo.samples - 1) as f64 / 100.0 - demo.duration).abs() <= 0.01);
        assert!((1.5..=2.5).contains(&demo.duration));
        lengths.push(demo.samples);
        // The orientation's surface is shared; the places on it differ.
        assert_eq!(demo.surface.normal, demos.normals[demo.orientation]);
    }
    lengths.dedup();
    assert!(lengths.len() > 3, "lengths should differ: {lengths:?}");
    let starts: Vec<[f64; 3]> = demos.demonstrations.iter().map(|d| d.tip_path[0]).collect();
    for a in 0..starts.len() {
        for b in a + 1..starts.len() {
            let gap: f64 =
                (0..3).map(|k| (starts[a][k] - starts[b][k]).powi(2)).sum::<f64>().sqrt();
            assert!(gap > 0.01, "demonstrations {a} and {b} start {gap} m apart");
        }
    }
    let meta: DemonstrationConfig =
        serde_json::from_str(d.meta.config.as_deref().unwrap()).unwrap();
    assert_eq!(meta, config(0.03));
}

#[test]
fn observed_null_space_part_satisfies_the_constraint() {
    for residual in [0.0, 0.1] {
        let d = &demos(residual).dataset;
        let (ns_u, ts_u) = (d.ns_u.as_ref().unwrap(), d.ts_u.as_ref().unwrap());
        for n in 0..d.len() {
            let scale = 1.0 + ns_u.row(n).iter().map(|v| v.abs()).sum::<f64>();
            let a = constrained(d, n, ns_u.row(n));
            assert!(a.iter().all(|e| e.abs() < 1e-12 * scale), "A ns_u = {a:?} at {n}");
            // The task part lies in the row space: orthogonal to the null-space part.
            assert!(dot(ts_u.row(n), ns_u.row(n)).abs() < 1e-12 * scale * scale);
        }
    }
}

#[test]
fn residual_has_the_asked_size() {
    for residual in [0.03, 0.1] {
        let demos = demos(residual);
        let d = &demos.dataset;
        let ns_u = d.ns_u.as_ref().unwrap();
        let (mut num, mut den) = (0.0, 0.0);
        for n in 0..d.len() {
            let r = demos.residual.row(n);
            let total: Vec<f64> = r.iter().zip(ns_u.row(n)).map(|(a, b)| a + b).collect();
            num += dot(r, r);
            den += dot(&total, &total);
            // The residual is a task part: A moves it, unlike ns_u.
            let a = constrained(d, n, r);
            assert!(a.iter().map(|v| v * v).sum::<f64>() > 0.0);
        }
        let measured = (num / den).sqrt();
        assert!((measured - residual).abs() < 1e-9 * residual, "{measured} vs {residual}");
        assert!((demos.report.residual_fraction - residual).abs() < 1e-9);
        // What a user sees in the recorded task part (residual plus the contact term
        // that partly cancels it) is of the same size.
        let ts = d.ts_u.as_ref().unwrap().as_slice();
        let seen = (dot(ts, ts) / dot(d.u.as_slice(), d.u.as_slice())).sqrt();
        assert!((0.5 * residual..1.2 * residual).contains(&seen), "seen {seen} at {residual}");
    }
    assert!(demos(0.0).residual.as_slice().iter().all(|v| *v == 0.0));
}

#[test]
fn differenced_velocity_is_second_order_at_noise_zero() {
    // Span below one period: plain 3-point differences, k = 1 at both rates.
    let worst = |rate: f64| {
        let cfg = DemonstrationConfig {
            orientations: 1,
            repeats: 2,
            duration: [1.0, 1.5],
            rate,
            encoder_noise: 0.0,
            difference_span: 1e-3,
            ..DemonstrationConfig::default()
        };
        let demos = generate_demonstrations(&cfg, &Chain::lwr4(), 8, &|| {}).unwrap();
        let d = &demos.dataset;
        let (ns_u, ts_u) = (d.ns_u.as_ref().unwrap(), d.ts_u.as_ref().unwrap());
        let (mut err, mut size) = (0.0f64, 0.0f64);
        for n in 0..d.len() {
            for k in 0..DOF {
                let truth = ns_u.get(n, k) + ts_u.get(n, k);
                err = err.max((d.u.get(n, k) - truth).abs());
                size = size.max(truth.abs());
            }
        }
        err / size
    };
    let (coarse, fine) = (worst(100.0), worst(200.0));
    assert!(coarse < 1e-2, "relative error {coarse} at 100 Hz");
    let ratio = coarse / fine;
    assert!((3.0..5.0).contains(&ratio), "error ratio 100 Hz / 200 Hz = {ratio}");
}

#[test]
fn u_is_the_differences_of_the_readings_and_carries_their_noise() {
    // The data set's u is the differences of its own x, with the configured width.
    let demos = demos(0.03);
    let d = &demos.dataset;
    let k = 5; // round(0.1 s x 100 Hz / 2)
    for demo in &demos.demonstrations {
        let rows = demo.first_sample..demo.first_sample + demo.samples;
        let t = &d.t.as_ref().unwrap()[rows.clone()];
        let q: Vec<f64> = rows.clone().flat_map(|i| d.x.row(i)[..DOF].to_vec()).collect();
        let smoothing = nullspace_data::Smoothing::LocalQuadratic { half_width: k };
        let u = nullspace_data::differentiate(t, &q, DOF, smoothing).unwrap();
        assert_eq!(u.as_slice(), &d.u.as_slice()[rows.start * DOF..rows.end * DOF]);
    }
    // Same trajectories with and without encoder noise: the difference of the two u is
    // the differenced noise: the slope of a least-squares quadratic over 2k + 1 samples,
    // sigma / (h sqrt(sum_j j^2)), sum_j j^2 = k (k + 1) (2k + 1) / 3, in the interior.
    let run = |noise: f64| {
        let cfg = DemonstrationConfig { encoder_noise: noise, ..config(0.03) };
        generate_demonstrations(&cfg, &Chain::lwr4(), 3, &|| {}).unwrap()
    };
    let (clean, noisy) = (run(0.0), run(1e-4));
    let paths = |d: &Demonstrations| {
        d.demonstrations.iter().map(|d| d.tip_path.clone()).collect::<Vec<_>>()
    };
    assert!(paths(&clean) == paths(&noisy), "the noise changed the trajectories");
    let (mut sum, mut count) = (0.0, 0.0);
    for demo in &clean.demonstrations {
        for i in demo.first_sample + k..demo.first_sample + demo.samples - k {
            for j in 0..DOF {
                sum += (noisy.dataset.u.get(i, j) - clean.dataset.u.get(i, j)).powi(2);
                count += 1.0;
            }
        }
    }
    let sum_j2 = (k * (k + 1) * (2 * k + 1)) as f64 / 3.0;
    let (measured, expected) = ((sum / count).sqrt(), 1e-4 / (0.01 * sum_j2.sqrt()));
    assert!((0.9 * expected..1.1 * expected).contains(&measured), "{measured} vs {expected}");
}

#[test]
fn state_is_joints_and_centre_in_the_tool_plane() {
    let demos = demos(0.03);
    let d = &demos.dataset;
    let chain = Chain::lwr4();
    let mut jac = Jacobians::new(DOF);
    for demo in &demos.demonstrations {
        for (k, c) in demo.centre_path.iter().enumerate() {
            let x = d.x.row(demo.first_sample + k);
            chain.jacobians_into(&x[..DOF], &mut jac).unwrap();
            let pose = jac.pose();
            let rel: Vec<f64> = (0..3).map(|i| c[i] - pose.position[i]).collect();
            for axis in 0..2 {
                let along: f64 = (0..3).map(|i| pose.rotation[i][axis] * rel[i]).sum();
                assert!((along - x[DOF + axis]).abs() < 1e-12);
            }
            assert_eq!(jac.frame(), d.jacobian.as_ref().unwrap().matrix(demo.first_sample + k));
        }
    }
}

/// Distance to the surface recomputed from the recorded joints (noise included).
fn surface_distances(demos: &Demonstrations) -> Vec<f64> {
    let chain = Chain::lwr4();
    demos
        .demonstrations
        .iter()
        .map(|demo| {
            let (n, p) = (demo.surface.normal, demo.surface.point);
            (0..demo.samples)
                .map(|k| {
                    let q = &demos.dataset.x.row(demo.first_sample + k)[..DOF];
                    let tip = chain.forward(q).unwrap().position;
                    (0..3).map(|i| n[i] * (tip[i] - p[i])).sum::<f64>().abs()
                })
                .fold(0.0, f64::max)
        })
        .collect()
}

#[test]
fn the_tool_stays_in_contact() {
    // Without a residual the contact term holds the tool on the plane (the readings'
    // noise moves the tip by ~1e-4 m); with 3% every demonstration stays within 5 mm.
    assert!(surface_distances(demos(0.0)).iter().all(|d| *d < 1e-3));
    let with = surface_distances(demos(0.03));
    assert!(with.iter().all(|d| *d < 5e-3), "{with:?}");
    // A larger residual lifts and tilts the tool further.
    let more = surface_distances(demos(0.1));
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    assert!(max(&more) > max(&with), "{more:?} vs {with:?}");
    // The tip circles the moving centre, on the drifting radius.
    for demo in &demos(0.03).demonstrations {
        // About the accepted quarter of the nominal angle (base rate >= 1.8 rad/s, >= 1.5 s).
        assert!(demo.stats.swept_angle.abs() > 0.25 * 1.79 * 1.5, "{}", demo.stats.swept_angle);
        assert!(demo.stats.max_radius_error < 0.3);
        let drift = demo.radius_path.iter().copied().fold(f64::INFINITY, f64::min)
            < demo.radius_path.iter().copied().fold(0.0, f64::max) * 0.99;
        assert!(drift, "radius does not drift");
    }
}

#[test]
fn any_seven_joint_chain_and_thread_counts() {
    let run = |threads: usize, chain: &Chain| {
        let cfg = DemonstrationConfig {
            orientations: 2,
            repeats: 2,
            duration: [1.0, 1.5],
            ..DemonstrationConfig::default()
        };
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| generate_demonstrations(&cfg, chain, 5, &|| {}))
            .unwrap()
    };
    let (a, b) = (run(1, &Chain::lwr4()), run(2, &Chain::lwr4()));
    assert_eq!(a.dataset, b.dataset);
    assert_eq!(a.report, b.report);
    assert_eq!(a.demonstrations, b.demonstrations);
    let dir = tempfile::tempdir().unwrap();
    let (pa, pb) = (dir.path().join("a.npz"), dir.path().join("b.npz"));
    nullspace_data::write(&pa, &a.dataset).unwrap();
    nullspace_data::write(&pb, &b.dataset).unwrap();
    assert_eq!(std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap());
    assert_eq!(nullspace_data::read(&pa).unwrap(), a.dataset);
    let iiwa = run(2, &Chain::iiwa7());
    assert_eq!(iiwa.demonstrations.len(), 4);
    assert_ne!(iiwa.dataset.x, a.dataset.x);
}

#[test]
fn parameter_errors_name_the_input() {
    let lwr = Chain::lwr4();
    let bad = DemonstrationConfig { rate: 50.0, ..config(0.0) };
    assert!(matches!(
        generate_demonstrations(&bad, &lwr, 1, &|| {}),
        Err(Error::InvalidDemonstrationConfig { field: "rate", .. })
    ));
    let outside =
        DemonstrationConfig { start_nominal: [0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0], ..config(0.0) };
    assert!(matches!(
        generate_demonstrations(&outside, &lwr, 1, &|| {}),
        Err(Error::InvalidDemonstrationConfig { field: "start_nominal", .. })
    ));
    let huge = DemonstrationConfig { orientations: usize::MAX, repeats: 2, ..config(0.0) };
    assert!(matches!(
        generate_demonstrations(&huge, &lwr, 1, &|| {}),
        Err(Error::InvalidRequest { what: "repeats", .. })
    ));
    // A sweep no demonstration can make: every attempt is rejected.
    let strict = DemonstrationConfig {
        min_sweep_fraction: 1.0,
        max_attempts: 2,
        repeats: 1,
        orientations: 1,
        ..config(0.0)
    };
    assert!(matches!(
        generate_demonstrations(&strict, &lwr, 1, &|| {}),
        Err(Error::DemonstrationFailed { attempts: 2, orientation: 0, repeat: 0, .. })
    ));
    let six = Chain::from_urdf_str_between(
        nullspace_kinematics::models::LWR4_URDF,
        None,
        Some("lwr4_link_6"),
    )
    .unwrap();
    assert_eq!(six.dof(), 6);
    assert!(matches!(
        generate_demonstrations(&config(0.0), &six, 1, &|| {}),
        Err(Error::UnsuitableRobot { .. })
    ));
}
