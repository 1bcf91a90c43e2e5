//! Every generated trajectory obeys the constraint, stays on the surface and within the
//! joint limits, and wipes a circle of the configured radius.

use std::sync::OnceLock;

use nullspace_kinematics::{Chain, Jacobians};
use nullspace_sim::{generate, lambda, Error, Simulation, WipingConfig, WipingPolicy, DOF};

/// Documented bounds (docs/simulator.md): distance of the tip to the plane (m) and tilt.
const SURFACE_BOUND: f64 = 1e-3;
/// Documented circle tolerance: `| |p - c| - r | <= 0.1 r`.
const RADIUS_TOLERANCE: f64 = 0.1;

fn config(noise: f64) -> WipingConfig {
    WipingConfig { points: 60, noise, ..WipingConfig::default() }
}

fn small(noise: f64) -> &'static Simulation {
    static CLEAN: OnceLock<Simulation> = OnceLock::new();
    static NOISY: OnceLock<Simulation> = OnceLock::new();
    let cell = if noise == 0.0 { &CLEAN } else { &NOISY };
    cell.get_or_init(|| generate(&config(noise), 3, 2, 11).unwrap())
}

fn matvec_a(lambda: &[f64], j: &[f64], v: &[f64]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (s, o) in out.iter_mut().enumerate() {
        for t in 0..9 {
            let jv: f64 = (0..DOF).map(|k| j[t * DOF + k] * v[k]).sum();
            *o += lambda[s * 9 + t] * jv;
        }
    }
    out
}

#[test]
fn shapes_and_groups() {
    let sim = small(0.0);
    let d = &sim.dataset;
    assert_eq!(d.len(), 3 * 2 * 60);
    assert_eq!([d.x.rows(), d.x.cols()], [360, 9]);
    assert_eq!([d.u.rows(), d.u.cols()], [360, 7]);
    assert_eq!(
        [
            d.jacobian.as_ref().unwrap().len(),
            d.jacobian.as_ref().unwrap().rows(),
            d.jacobian.as_ref().unwrap().cols()
        ],
        [360, 9, 7]
    );
    let l = d.lambda.as_ref().unwrap();
    assert_eq!([l.len(), l.rows(), l.cols()], [2, 3, 9]);
    assert_eq!(d.groups(), vec![0, 1]);
    assert_eq!(d.indices_of_group(1).len(), 180);
    for (g, n) in sim.normals.iter().enumerate() {
        let expected: Vec<f64> = lambda(*n).iter().flatten().copied().collect();
        assert_eq!(l.matrix(g), expected.as_slice());
        // Within the cone around the nominal normal.
        assert!(n[2] >= WipingConfig::default().cone_half_angle.cos() - 1e-12);
    }
    assert_eq!(sim.report.episodes, 6);
    assert!(sim.report.acceptance_rate > 0.0 && sim.report.acceptance_rate <= 1.0);
    let meta: WipingConfig = serde_json::from_str(d.meta.config.as_deref().unwrap()).unwrap();
    assert_eq!(meta, config(0.0));
    assert_eq!(d.meta.seed, Some(11));
}

#[test]
fn observed_null_space_action_satisfies_the_constraint() {
    for noise in [0.0, 0.2] {
        let d = &small(noise).dataset;
        let (l, group) = (d.lambda.as_ref().unwrap(), d.group.as_ref().unwrap());
        let (ns_u, u_obs, ts_u) =
            (d.ns_u.as_ref().unwrap(), d.u_obs.as_ref().unwrap(), d.ts_u.as_ref().unwrap());
        for n in 0..d.len() {
            let (lam, j) = (l.matrix(group[n] as usize), d.jacobian.as_ref().unwrap().matrix(n));
            let scale = 1.0 + ns_u.row(n).iter().map(|v| v.abs()).sum::<f64>();
            for v in [ns_u.row(n), d.u.row(n)] {
                let a = matvec_a(lam, j, v);
                assert!(a.iter().all(|e| e.abs() < 1e-12 * scale), "A u = {a:?} at {n}");
            }
            for k in 0..DOF {
                assert_eq!(u_obs.row(n)[k], ts_u.row(n)[k] + d.u.row(n)[k]);
            }
        }
    }
}

#[test]
fn noise_is_relative_and_only_in_the_noisy_set() {
    let clean = &small(0.0).dataset;
    assert_eq!(clean.u, *clean.ns_u.as_ref().unwrap());
    let noisy = &small(0.2).dataset;
    let ns = noisy.ns_u.as_ref().unwrap();
    let diff: f64 = (0..noisy.len())
        .map(|n| (0..DOF).map(|k| (noisy.u.row(n)[k] - ns.row(n)[k]).powi(2)).sum::<f64>())
        .sum();
    let size: f64 = ns.as_slice().iter().map(|v| v * v).sum();
    // 20% relative noise, projected: clearly present, far from dominating.
    let ratio = (diff / size).sqrt();
    assert!(ratio > 0.02 && ratio < 0.4, "relative noise {ratio}");
}

#[test]
fn trajectories_stay_on_the_surface_within_limits_and_wipe_circles() {
    let chain = Chain::iiwa7();
    let limits: Vec<_> = chain.joints().iter().map(|j| j.limits.unwrap()).collect();
    let cfg = WipingConfig::default();
    for noise in [0.0, 0.2] {
        let sim = small(noise);
        let d = &sim.dataset;
        for e in &sim.episodes {
            let n = e.surface.normal;
            let mut swept = 0.0;
            let mut last: Option<f64> = None;
            let (e1, e2) = nullspace_sim::surface_basis(n);
            for k in 0..cfg.points.min(60) {
                let row = d.x.row(e.first_sample + k);
                for (i, lim) in limits.iter().enumerate() {
                    assert!(lim.contains(row[i]), "joint {i} = {} outside limits", row[i]);
                }
                let pose = chain.forward(&row[..DOF]).unwrap();
                let axis = |j: usize| [0, 1, 2].map(|i| pose.rotation[i][j]);
                let rel = [0, 1, 2].map(|i| pose.position[i] - e.surface.point[i]);
                let dist: f64 = (0..3).map(|i| n[i] * rel[i]).sum();
                assert!(dist.abs() < SURFACE_BOUND, "tip {dist} m off the surface");
                for j in 0..2 {
                    let tilt: f64 = (0..3).map(|i| n[i] * axis(j)[i]).sum();
                    assert!(tilt.abs() < SURFACE_BOUND, "tilt {tilt}");
                }
                // The tool faces the surface: z_ee = -n.
                let zn: f64 = (0..3).map(|i| n[i] * axis(2)[i]).sum();
                assert!(zn < -0.999_999);
                let c = [0, 1, 2].map(|i| pose.position[i] - e.centre[i]);
                let radius = c.iter().map(|v| v * v).sum::<f64>().sqrt();
                assert!(
                    (radius - cfg.radius).abs() <= RADIUS_TOLERANCE * cfg.radius,
                    "radius {radius} at sample {k}"
                );
                // The state's p_ts is the centre in the tool's x-y plane.
                let pts = [0, 1].map(|j| -(0..3).map(|i| axis(j)[i] * c[i]).sum::<f64>());
                assert!((pts[0] - row[7]).abs() < 1e-12 && (pts[1] - row[8]).abs() < 1e-12);
                let angle = (0..3)
                    .map(|i| e2[i] * c[i])
                    .sum::<f64>()
                    .atan2((0..3).map(|i| e1[i] * c[i]).sum::<f64>());
                if let Some(p) = last {
                    let mut step: f64 = angle - p;
                    step -= std::f64::consts::TAU * (step / std::f64::consts::TAU).round();
                    swept += step;
                }
                last = Some(angle);
            }
            // 60 samples at the default rate and the projection's slow-down: well over a
            // quarter turn, all in one direction.
            assert!(swept.abs() > 0.5, "swept only {swept} rad");
        }
    }
}

#[test]
fn policy_is_a_function_of_the_state_only() {
    let chain = Chain::iiwa7();
    let mut jac = Jacobians::new(DOF);
    let policy = WipingPolicy::new(&config(0.2)).unwrap();
    let d = &small(0.2).dataset;
    let pi = d.pi.as_ref().unwrap();
    for n in (0..d.len()).step_by(7) {
        let again = policy.evaluate(&chain, d.x.row(n), &mut jac).unwrap();
        assert_eq!(again.as_slice(), pi.row(n));
    }
}

#[test]
fn bad_requests_are_errors() {
    let cfg = config(0.0);
    assert!(matches!(generate(&cfg, 0, 2, 1), Err(Error::InvalidRequest { what: "configs", .. })));
    assert!(matches!(
        generate(&cfg, 2, 0, 1),
        Err(Error::InvalidRequest { what: "constraints", .. })
    ));
    // A sample count that overflows is a bad request, not an arithmetic panic.
    assert!(matches!(
        generate(&cfg, usize::MAX, 2, 1),
        Err(Error::InvalidRequest { what: "configs", .. })
    ));
    let bad = WipingConfig { radius: -1.0, ..cfg.clone() };
    assert!(matches!(generate(&bad, 1, 1, 1), Err(Error::InvalidConfig { field: "radius", .. })));
    let outside = WipingConfig { start_nominal: [9.0; 7], ..cfg.clone() };
    assert!(matches!(
        generate(&outside, 1, 1, 1),
        Err(Error::InvalidConfig { field: "start_nominal", .. })
    ));
    // Impossible acceptance bounds exhaust the attempts with a reason.
    let strict = WipingConfig { radius_tolerance: 1e-9, max_attempts: 2, ..cfg };
    assert!(matches!(generate(&strict, 1, 1, 1), Err(Error::EpisodeFailed { attempts: 2, .. })));
}

#[test]
fn trajectory_is_the_euler_integral_of_the_observed_action() {
    let sim = small(0.2);
    let d = &sim.dataset;
    let (u_obs, ts_u) = (d.u_obs.as_ref().unwrap(), d.ts_u.as_ref().unwrap());
    let dt = WipingConfig::default().dt;
    for e in &sim.episodes {
        for k in e.first_sample..e.first_sample + 59 {
            for j in 0..DOF {
                let next = d.x.row(k)[j] + dt * u_obs.row(k)[j];
                assert!((d.x.row(k + 1)[j] - next).abs() < 1e-15, "sample {k} joint {j}");
            }
        }
    }
    // The robot starts on the surface, so the task part stays negligible (paper V-B).
    let task = ts_u.as_slice().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let null = d.u.as_slice().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(task < 1e-2 * null, "task part {task} vs null-space part {null}");
}

#[test]
fn report_agrees_with_the_data_and_the_documented_quality() {
    for noise in [0.0, 0.2] {
        let sim = small(noise);
        let r = &sim.report;
        let d = &sim.dataset;
        assert_eq!(r.samples, d.len());
        assert_eq!(r.episodes, sim.episodes.len());
        let attempts: usize = sim.episodes.iter().map(|e| e.attempts).sum();
        assert_eq!(r.attempts, attempts);
        assert_eq!(r.acceptance_rate, r.episodes as f64 / attempts as f64);
        let rejected: usize = sim.episodes.iter().map(|e| e.rejections.len()).sum();
        let c = r.rejections;
        let counted = c.settle_failed
            + c.start_near_limits
            + c.joint_limit
            + c.velocity_limit
            + c.near_singularity
            + c.task_error
            + c.off_circle
            + c.not_sweeping;
        assert_eq!(counted, rejected);
        assert_eq!(attempts, sim.episodes.len() + rejected);
        // docs/simulator.md: on the Table I set the tip stays within 7e-5 m of the plane,
        // the tilt below 1.5e-4 and the task part A^+ b is of order 1e-3 rad/s; allow a
        // factor of 3 on this small set.
        let task = d.ts_u.as_ref().unwrap().as_slice().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(r.max_surface_distance < 2e-4, "{}", r.max_surface_distance);
        assert!(r.max_tilt < 5e-4, "{}", r.max_tilt);
        assert!(r.max_radius_error <= WipingConfig::default().radius_tolerance);
        assert!(r.min_singular_value >= WipingConfig::default().min_singular_value);
        assert!(task < 3e-3, "task part {task}");
    }
}

/// On the surface the tool's z axis points into it (`z_ee = -n`), so `A = Lambda(n) J(q)`
/// equals `-Lambda(z_ee(q)) J(q)` up to the tilt: the constraint is a function of the
/// configuration alone, the same for every orientation (docs/policy.md: why nUPE has a
/// floor). Rows: `z_eeᵀ J_pos`, and the tool's rotation rates about its y and x axes.
#[test]
fn constraint_is_a_function_of_the_configuration_alone() {
    let chain = Chain::iiwa7();
    let d = &small(0.0).dataset;
    let lam = d.lambda.as_ref().unwrap();
    let mut worst: f64 = 0.0;
    for n in (0..d.len()).step_by(5) {
        let q = &d.x.row(n)[..DOF];
        let r = chain.forward(q).unwrap().rotation;
        let z = [r[0][2], r[1][2], r[2][2]];
        let j = d.jacobian.as_ref().unwrap().matrix(n);
        let l = lam.matrix(usize::try_from(d.group_of(n)).unwrap());
        let l_tool = lambda([-z[0], -z[1], -z[2]]);
        let scale = j.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for k in 0..DOF {
            let e: Vec<f64> = (0..DOF).map(|i| f64::from(u8::from(i == k))).collect();
            let a = matvec_a(l, j, &e);
            let b = matvec_a(&l_tool.concat(), j, &e);
            for s in 0..3 {
                worst = worst.max((a[s] - b[s]).abs() / scale);
            }
        }
    }
    // |n - z_ee| <= sqrt(2) x tilt (<= SURFACE_BOUND), and |Lambda| rows are unit.
    assert!(worst <= 3.0 * SURFACE_BOUND, "worst relative difference {worst}");
    assert!(worst > 0.0);
}
