//! The CCL toolbox's benchmark problems, written from their description (Howard et al.;
//! the toolbox's `demo_toy_example_2D`), so that our learners can be compared with the
//! field's library on the field's own problems:
//!
//! - [`generate_toy`]: the 2-D toys. `x ~ U[-1, 1]^2`, a linear or a limit-cycle policy,
//!   and every sample observed under its own random 1-D constraint `A_n = a_nᵀ`,
//!   `a_n = v / |v|`, `v ~ U[0, 1]^2`.
//! - [`generate_planar_arm`]: a 3-link planar arm (unit links) whose joint-space policy is
//!   an attractor to a rest posture with a nonlinear term, observed in trajectories under
//!   a 1-D task-space constraint `A = lambda_g J(q)`, one random `lambda_g` per trajectory.
//!
//! Both return a [`Dataset`] in the layout of the wiping files: `u` is the observed
//! null-space component `N_n pi(x_n)` plus Gaussian noise, `ns_u` and `pi` the noise-free
//! truth, `jacobian`, `lambda` and `group` give `A_n = Lambda_g J_n`.

use rand::Rng;
use rand_distr::{Distribution, Normal};

use nullspace_data::{Dataset, Matrix, Metadata, Stack};

use crate::error::Error;
use crate::rng::{stream, Domain};

/// The policy of a 2-D toy (the toolbox's `linear` and `limit_cycle`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToyPolicy {
    /// `pi(x) = Wᵀ [x; 1]`, `W = [[1, 2], [3, 4], [-1, 0]]`.
    Linear,
    /// A limit cycle of radius² 0.75 at unit angular rate:
    /// `pi(x) = -[(r - |x|²) x1 - x2; (r - |x|²) x2 + x1]`, `r = 0.75`.
    LimitCycle,
}

impl ToyPolicy {
    /// `pi(x)` for a 2-D state.
    pub fn eval(self, x: [f64; 2]) -> [f64; 2] {
        match self {
            ToyPolicy::Linear => [x[0] + 3.0 * x[1] - 1.0, 2.0 * x[0] + 4.0 * x[1]],
            ToyPolicy::LimitCycle => {
                let s = 0.75 - x[0] * x[0] - x[1] * x[1];
                [-(s * x[0] - x[1]), -(s * x[1] + x[0])]
            }
        }
    }

    fn name(self) -> &'static str {
        match self {
            ToyPolicy::Linear => "linear",
            ToyPolicy::LimitCycle => "limit-cycle",
        }
    }
}

/// How [`generate_toy`] makes its observations noisy.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ToyNoise {
    /// `u = N pi + noise z`: the same level for every sample (the CCL toolbox's toys).
    #[default]
    Additive,
    /// `u = N (pi + noise |pi| z)`, componentwise: noise proportional to the policy and then
    /// constrained, as the wiping simulator draws it.
    Proportional,
}

/// Settings of [`generate_toy`].
#[derive(Debug, Clone, PartialEq)]
pub struct ToyConfig {
    /// The policy.
    pub policy: ToyPolicy,
    /// Samples (the toolbox uses 500 for training and 500 for testing).
    pub samples: usize,
    /// Standard deviation of the Gaussian noise (see [`ToyConfig::noise_model`]).
    pub noise: f64,
    /// Where the noise enters.
    pub noise_model: ToyNoise,
}

impl Default for ToyConfig {
    fn default() -> Self {
        Self {
            policy: ToyPolicy::Linear,
            samples: 500,
            noise: 0.01,
            noise_model: ToyNoise::Additive,
        }
    }
}

fn check_common(samples: usize, noise: f64) -> Result<(), Error> {
    if samples == 0 {
        return Err(Error::InvalidRequest {
            what: "samples",
            value: samples.to_string(),
            reason: "must be >= 1",
        });
    }
    if !(noise >= 0.0 && noise.is_finite()) {
        return Err(Error::InvalidRequest {
            what: "noise",
            value: noise.to_string(),
            reason: "must be a finite value >= 0",
        });
    }
    Ok(())
}

/// A 2-D toy data set: states, the observed null-space actions, the truth, and each
/// sample's constraint as its own group with `Lambda_n = a_nᵀ` (`1 x 2`) and `J_n = I`.
///
/// # Errors
/// [`Error::InvalidConfig`] for zero samples or a negative or non-finite noise level.
pub fn generate_toy(config: &ToyConfig, seed: u64) -> Result<Dataset, Error> {
    check_common(config.samples, config.noise)?;
    let n = config.samples;
    let mut rng = stream(seed, Domain::Toy, 0, 0);
    let noise = gaussian(config.noise)?;
    let (mut x, mut u, mut pi, mut ns_u, mut lambdas) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        let s = [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)];
        let a = random_direction(&mut rng);
        let p = config.policy.eval(s);
        // N = I - a aᵀ for a unit row a (eq. 2: A^+ A = a aᵀ).
        let project = |v: [f64; 2]| {
            let av = a[0] * v[0] + a[1] * v[1];
            [v[0] - a[0] * av, v[1] - a[1] * av]
        };
        let ns = project(p);
        x.extend_from_slice(&s);
        pi.extend_from_slice(&p);
        ns_u.extend_from_slice(&ns);
        let mut draw = || if config.noise > 0.0 { noise.sample(&mut rng) } else { 0.0 };
        match config.noise_model {
            ToyNoise::Additive => u.extend(ns.map(|v| v + draw())),
            ToyNoise::Proportional => {
                // `draw` has the standard deviation `noise` already
                u.extend(project(p.map(|v| v + v.abs() * draw())))
            }
        }
        lambdas.extend_from_slice(&a);
    }
    // J = I for every sample, so that A_n = Lambda_n J_n = a_nᵀ fits the files' model.
    let identity = [1.0, 0.0, 0.0, 1.0].repeat(n);
    let mut data =
        Dataset::new(Matrix::new(n, 2, x)?, Matrix::new(n, 2, u)?, Stack::new(n, 2, 2, identity)?)?;
    data.pi = Some(Matrix::new(n, 2, pi)?);
    data.ns_u = Some(Matrix::new(n, 2, ns_u)?);
    data.lambda = Some(Stack::new(n, 1, 2, lambdas)?);
    data.group = Some((0..n as i64).collect());
    data.meta = Metadata::new(format!(
        "nullspace-sim toy {} (samples {n}, noise {}{}, seed {seed})",
        config.policy.name(),
        config.noise,
        if config.noise_model == ToyNoise::Proportional { " proportional" } else { "" }
    ));
    Ok(data)
}

fn gaussian(std: f64) -> Result<Normal<f64>, Error> {
    // A zero level is never sampled (see the callers); MIN_POSITIVE keeps `Normal` valid.
    Normal::new(0.0, std.max(f64::MIN_POSITIVE)).map_err(|_| Error::InvalidRequest {
        what: "noise",
        value: std.to_string(),
        reason: "must be a finite value >= 0",
    })
}

/// A unit vector `v / |v|` with `v ~ U[0, 1]^2` (redrawn in the measure-zero case of a
/// vanishing `v`).
fn random_direction(rng: &mut impl Rng) -> [f64; 2] {
    loop {
        let v: [f64; 2] = [rng.random(), rng.random()];
        let norm = v[0].hypot(v[1]);
        if norm > 1e-9 {
            return [v[0] / norm, v[1] / norm];
        }
    }
}

/// Settings of [`generate_planar_arm`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarArmConfig {
    /// Trajectories, each under its own task-space constraint direction (one group each).
    pub trajectories: usize,
    /// Samples per trajectory.
    pub points: usize,
    /// Integration step of `q̇ = N(q) pi(q)` (seconds).
    pub dt: f64,
    /// Standard deviation of the Gaussian noise added to each component of `u`.
    pub noise: f64,
}

impl Default for PlanarArmConfig {
    fn default() -> Self {
        Self { trajectories: 20, points: 40, dt: 0.05, noise: 0.01 }
    }
}

/// Rest posture of the planar arm's policy (radians).
pub const PLANAR_REST: [f64; 3] = [0.0, std::f64::consts::FRAC_PI_4, std::f64::consts::FRAC_PI_4];

/// The planar arm's joint-space policy: `pi_i(q) = -(q_i - r_i) - 0.5 sin(2 (q_i - r_i))`
/// towards [`PLANAR_REST`], plus a coupling `0.3 sin(q_1 + q_2 + q_3)` on the first joint,
/// so that no single affine model fits it.
pub fn planar_policy(q: [f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for i in 0..3 {
        let e = q[i] - PLANAR_REST[i];
        out[i] = -e - 0.5 * (2.0 * e).sin();
    }
    out[0] += 0.3 * (q[0] + q[1] + q[2]).sin();
    out
}

/// The position Jacobian (2 x 3, row-major) of a planar arm with unit links.
pub fn planar_jacobian(q: [f64; 3]) -> [f64; 6] {
    let a = [q[0], q[0] + q[1], q[0] + q[1] + q[2]];
    let (s, c) = (a.map(f64::sin), a.map(f64::cos));
    [-(s[0] + s[1] + s[2]), -(s[1] + s[2]), -s[2], c[0] + c[1] + c[2], c[1] + c[2], c[2]]
}

/// Planar-arm trajectories: from a random start near the rest posture (each joint within
/// ±1 rad), `q̇ = N(q) pi(q)` by Euler steps under `A(q) = lambda_g J(q)` with
/// `lambda_g = [cos t, sin t]`, `t ~ U[0, pi)`. `jacobian` holds `J(q_n)` (2 x 3),
/// `lambda` one `1 x 2` row per trajectory, `group` the trajectory.
///
/// # Errors
/// [`Error::InvalidConfig`] for zero trajectories or points, a non-positive step, or a
/// negative noise level.
pub fn generate_planar_arm(config: &PlanarArmConfig, seed: u64) -> Result<Dataset, Error> {
    check_common(config.trajectories * config.points, config.noise)?;
    if !(config.dt > 0.0 && config.dt.is_finite()) {
        return Err(Error::InvalidRequest {
            what: "dt",
            value: config.dt.to_string(),
            reason: "must be a finite value > 0",
        });
    }
    let noise = gaussian(config.noise)?;
    let n = config.trajectories * config.points;
    let (mut x, mut u, mut pi, mut ns_u, mut jac, mut lambdas, mut group) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for g in 0..config.trajectories {
        let mut rng = stream(seed, Domain::Planar, g as u64, 0);
        let t: f64 = rng.random_range(0.0..std::f64::consts::PI);
        let lambda = [t.cos(), t.sin()];
        lambdas.extend_from_slice(&lambda);
        let mut q = PLANAR_REST.map(|r| r + rng.random_range(-1.0..=1.0));
        for _ in 0..config.points {
            let j = planar_jacobian(q);
            // a = lambda J (1 x 3); N = I - a aᵀ / |a|^2.
            let a: [f64; 3] = std::array::from_fn(|k| lambda[0] * j[k] + lambda[1] * j[3 + k]);
            let a2: f64 = a.iter().map(|v| v * v).sum();
            let p = planar_policy(q);
            let ap: f64 = a.iter().zip(&p).map(|(a, p)| a * p).sum();
            let ns: [f64; 3] = std::array::from_fn(|k| p[k] - a[k] * ap / a2);
            x.extend_from_slice(&q);
            pi.extend_from_slice(&p);
            ns_u.extend_from_slice(&ns);
            for v in ns {
                u.push(v + if config.noise > 0.0 { noise.sample(&mut rng) } else { 0.0 });
            }
            jac.extend_from_slice(&j);
            group.push(g as i64);
            for k in 0..3 {
                q[k] += config.dt * ns[k];
            }
        }
    }
    let mut data =
        Dataset::new(Matrix::new(n, 3, x)?, Matrix::new(n, 3, u)?, Stack::new(n, 2, 3, jac)?)?;
    data.pi = Some(Matrix::new(n, 3, pi)?);
    data.ns_u = Some(Matrix::new(n, 3, ns_u)?);
    data.lambda = Some(Stack::new(config.trajectories, 1, 2, lambdas)?);
    data.group = Some(group);
    data.meta = Metadata::new(format!(
        "nullspace-sim planar arm (trajectories {}, points {}, dt {}, noise {}, seed {seed})",
        config.trajectories, config.points, config.dt, config.noise
    ));
    Ok(data)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// `A_n ns_u_n = 0` for every sample: the observations lie in the constraint's null
    /// space (eq. 2), and the truth is the projection of `pi`.
    fn assert_null_space(d: &Dataset) {
        let jac = d.jacobian.as_ref().unwrap();
        let lambda = d.lambda.as_ref().unwrap();
        let ns = d.ns_u.as_ref().unwrap();
        let (t, q) = (jac.rows(), jac.cols());
        for i in 0..d.len() {
            let g = d.group_of(i) as usize;
            let l = lambda.matrix(g);
            let j = jac.matrix(i);
            let a: Vec<f64> = (0..q).map(|k| (0..t).map(|r| l[r] * j[r * q + k]).sum()).collect();
            let an: f64 = a.iter().zip(ns.row(i)).map(|(a, v)| a * v).sum();
            assert!(an.abs() < 1e-12, "sample {i}: A ns_u = {an}");
        }
    }

    #[test]
    fn toys_lie_in_the_null_space_and_follow_their_policy() {
        for policy in [ToyPolicy::Linear, ToyPolicy::LimitCycle] {
            let d = generate_toy(
                &ToyConfig { policy, samples: 200, noise: 0.0, ..Default::default() },
                3,
            )
            .unwrap();
            assert_null_space(&d);
            let (x, pi) = (&d.x, d.pi.as_ref().unwrap());
            for i in 0..d.len() {
                let s = [x.row(i)[0], x.row(i)[1]];
                assert!(s.iter().all(|v| (-1.0..=1.0).contains(v)));
                assert_eq!(pi.row(i), policy.eval(s));
            }
            // Noise-free: u is the null-space component itself.
            assert_eq!(d.u, *d.ns_u.as_ref().unwrap());
        }
    }

    #[test]
    fn the_limit_cycle_turns_about_the_origin() {
        // On the circle |x|^2 = 0.75 the radial term vanishes: pi is the tangent (-x2, x1)
        // rotated by the sign of the toolbox's definition.
        let r = 0.75f64.sqrt();
        let p = ToyPolicy::LimitCycle.eval([r, 0.0]);
        assert!(p[0].abs() < 1e-15 && (p[1] + r).abs() < 1e-15);
    }

    #[test]
    fn noise_has_the_asked_size() {
        let cfg = ToyConfig { samples: 4000, noise: 0.05, ..Default::default() };
        let d = generate_toy(&cfg, 1).unwrap();
        let ns = d.ns_u.as_ref().unwrap();
        let n = (d.len() * 2) as f64;
        let var: f64 =
            d.u.as_slice().iter().zip(ns.as_slice()).map(|(u, t)| (u - t).powi(2)).sum::<f64>() / n;
        assert!((var.sqrt() - 0.05).abs() < 0.003, "noise std {}", var.sqrt());
    }

    /// Proportional noise is drawn before the constraint: the noisy `u` stays in the null
    /// space (additive noise leaves it), its error grows with `|pi|`, and without noise the
    /// two models give the same file.
    #[test]
    fn proportional_noise_is_constrained_and_scales_with_the_policy() {
        let cfg = |noise, noise_model| ToyConfig {
            samples: 4000,
            noise,
            noise_model,
            ..Default::default()
        };
        let prop = generate_toy(&cfg(0.1, ToyNoise::Proportional), 1).unwrap();
        let add = generate_toy(&cfg(0.1, ToyNoise::Additive), 1).unwrap();
        let a = prop.lambda.as_ref().unwrap();
        let au = |d: &Dataset, i: usize| {
            let (l, u) = (a.matrix(i), d.u.row(i));
            l[0] * u[0] + l[1] * u[1]
        };
        assert!((0..prop.len()).all(|i| au(&prop, i).abs() < 1e-12));
        assert!((0..add.len()).filter(|&i| au(&add, i).abs() > 1e-3).count() > add.len() / 2);
        // relative error: the same order for slow and fast samples
        let (pi, ns) = (prop.pi.as_ref().unwrap(), prop.ns_u.as_ref().unwrap());
        let (mut slow, mut fast) = (Vec::new(), Vec::new());
        for i in 0..prop.len() {
            let e: f64 =
                (0..2).map(|k| (prop.u.row(i)[k] - ns.row(i)[k]).powi(2)).sum::<f64>().sqrt();
            let p: f64 = pi.row(i).iter().map(|v| v * v).sum::<f64>().sqrt();
            if p < 1.5 {
                slow.push(e)
            } else if p > 3.0 {
                fast.push(e)
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        assert!(mean(&fast) > 2.0 * mean(&slow), "fast {} slow {}", mean(&fast), mean(&slow));
        // its size: E |N e|^2 = noise^2 sum_i pi_i^2 N_ii for e_i = noise |pi_i| z_i
        let (mut err, mut expected) = (0.0, 0.0);
        for i in 0..prop.len() {
            for (k, l) in a.matrix(i).iter().enumerate() {
                err += (prop.u.row(i)[k] - ns.row(i)[k]).powi(2);
                expected += 0.01 * pi.row(i)[k].powi(2) * (1.0 - l * l);
            }
        }
        assert!((err / expected - 1.0).abs() < 0.1, "noise power {} of the asked", err / expected);
        let quiet = |m| generate_toy(&cfg(0.0, m), 1).unwrap().u;
        assert_eq!(quiet(ToyNoise::Proportional), quiet(ToyNoise::Additive));
    }

    #[test]
    fn planar_arm_trajectories_respect_their_constraint() {
        let cfg = PlanarArmConfig { trajectories: 5, points: 30, noise: 0.0, ..Default::default() };
        let d = generate_planar_arm(&cfg, 9).unwrap();
        assert_eq!(d.len(), 150);
        assert_eq!(d.groups(), (0..5).collect::<Vec<i64>>());
        assert_null_space(&d);
    }

    #[test]
    fn planar_jacobian_matches_finite_differences() {
        let fk = |q: [f64; 3]| {
            let a = [q[0], q[0] + q[1], q[0] + q[1] + q[2]];
            [a.iter().map(|v| v.cos()).sum::<f64>(), a.iter().map(|v| v.sin()).sum::<f64>()]
        };
        let q = [0.3, -0.7, 1.1];
        let j = planar_jacobian(q);
        let h = 1e-6;
        for k in 0..3 {
            let (mut qp, mut qm) = (q, q);
            qp[k] += h;
            qm[k] -= h;
            let (p, m) = (fk(qp), fk(qm));
            for r in 0..2 {
                let fd = (p[r] - m[r]) / (2.0 * h);
                assert!((fd - j[r * 3 + k]).abs() < 1e-8, "J[{r},{k}]");
            }
        }
    }

    #[test]
    fn same_seed_same_data_and_bad_settings_are_named() {
        let a = generate_toy(&ToyConfig::default(), 5).unwrap();
        assert_eq!(a, generate_toy(&ToyConfig::default(), 5).unwrap());
        assert_ne!(a.x, generate_toy(&ToyConfig::default(), 6).unwrap().x);
        let e = generate_toy(&ToyConfig { samples: 0, ..Default::default() }, 0).unwrap_err();
        assert!(e.to_string().contains("samples"), "{e}");
        let e = generate_toy(&ToyConfig { noise: f64::NAN, ..Default::default() }, 0).unwrap_err();
        assert!(e.to_string().contains("noise"), "{e}");
        let cfg = PlanarArmConfig { dt: 0.0, ..Default::default() };
        assert!(generate_planar_arm(&cfg, 0).unwrap_err().to_string().contains("dt"));
    }
}
