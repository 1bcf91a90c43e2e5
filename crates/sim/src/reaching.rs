//! Reaching with a redundant arm, as in Towell, Howard and Vijayakumar (IROS 2010): the hand
//! reaches a target, which is the task, while the arm's redundancy follows one null-space
//! policy shared by every demonstration (SPEC section 9).
//!
//! - Task: a task-space attractor on the tip position, `b = K (target - p(q))`, with
//!   `A(q) = J_pos(q)` the position rows of the frame Jacobian (`Lambda = [I_3 0]`, 3 x 9).
//!   Each demonstration draws its own target, so `b` differs between demonstrations and is
//!   of the size of the motion itself (nothing like the paper's "negligible" task part).
//! - Null space: [`reaching_policy`], an attractor to a rest posture with a state-dependent
//!   gain, `pi_i(q) = -alpha (e_i + 0.5 sin(2 e_i))`, `e = q - q_rest`. The attractor is the
//!   Towell et al. / CCL toolbox choice (`ccl_data_genlwr`'s `linear` policy): it keeps the
//!   arm in a comfortable posture, away from its limits and singularities, over long random
//!   reaches. The sine makes the gain stiffer near rest than far from it, so the policy is
//!   not affine and a locally linear learner (LWCPL) has something to learn; the same
//!   family as the planar-arm benchmark's [`planar_policy`](crate::planar_policy).
//! - `u = J_pos^+ b + N pi`, `N = I - J_pos^+ J_pos`, Euler steps `q += dt u`; the recorded
//!   `u` gets optional Gaussian observation noise (the toolbox's `s2y`), the integrated one
//!   does not.

use nullspace_data::{Dataset, Matrix, Metadata, Stack};
use nullspace_kinematics::{Chain, Jacobians};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::episode::JointLimits;
use crate::frame::EeFrame;
use crate::linalg::{dot, null_project, pinv_apply, DOF};
use crate::rng::{stream, Domain};
use crate::surface::TASK_ROWS;
use crate::Error;

/// Rows of the reaching constraint `A = J_pos`.
pub const REACHING_ROWS: usize = 3;

/// Settings of [`generate_reaching`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReachingConfig {
    /// Demonstrations, each from its own start to its own target. Default 40.
    pub demonstrations: usize,
    /// Samples per demonstration. Default 100.
    pub points: usize,
    /// Time step (s) of the Euler integration and of the samples. Default 0.02 (50 Hz):
    /// 2 s a demonstration.
    pub dt: f64,
    /// Task gain `K` (1/s) of `b = K (target - p)`. Default 2: the tip covers 98% of the
    /// way in 2 s.
    pub task_gain: f64,
    /// Gain `alpha` (1/s) of the null-space policy. Default 1, the toolbox's `alpha`.
    pub policy_gain: f64,
    /// Rest posture of the policy (rad). Default the wiping start posture
    /// `(0, 0.6, 0, -1.45, 0, 1.1, 0)`: the flange pointing down in front of the robot.
    pub rest: [f64; DOF],
    /// Half-width (rad) of the uniform start distribution around the rest posture, per
    /// joint. Default `(0.5, 0.3, 0.5, 0.3, 0.5, 0.3, 0.5)`.
    pub start_spread: [f64; DOF],
    /// Half-side (m) of the cube, centred on the tip at the rest posture, in which the
    /// targets are drawn uniformly. Default 0.15.
    pub target_spread: f64,
    /// Standard deviation (rad/s) of the Gaussian noise on each recorded component of
    /// `u`. Default 0.
    pub noise: f64,
    /// A demonstration is redrawn when `sigma_min(J_pos)` falls below this (m/rad).
    /// Default 0.05, the wiping simulator's bound.
    pub min_singular_value: f64,
    /// Draws per demonstration before giving up. Default 100.
    pub max_attempts: usize,
}

impl Default for ReachingConfig {
    fn default() -> Self {
        Self {
            demonstrations: 40,
            points: 100,
            dt: 0.02,
            task_gain: 2.0,
            policy_gain: 1.0,
            rest: [0.0, 0.6, 0.0, -1.45, 0.0, 1.1, 0.0],
            start_spread: [0.5, 0.3, 0.5, 0.3, 0.5, 0.3, 0.5],
            target_spread: 0.15,
            noise: 0.0,
            min_singular_value: 0.05,
            max_attempts: 100,
        }
    }
}

impl ReachingConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`Error::InvalidRequest`] naming the first bad field.
    pub fn check(&self) -> Result<(), Error> {
        let bad = |what: &'static str, value: String, reason: &'static str| {
            Err(Error::InvalidRequest { what, value, reason })
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if self.demonstrations == 0 {
            return bad("demonstrations", self.demonstrations.to_string(), "must be >= 1");
        }
        if self.points < 2 {
            return bad("points", self.points.to_string(), "must be >= 2");
        }
        if self.demonstrations.checked_mul(self.points).is_none_or(|n| n > 10_000_000) {
            return bad("points", self.points.to_string(), "demonstrations x points > 1e7");
        }
        if !positive(self.dt) {
            return bad("dt", self.dt.to_string(), "must be a finite value > 0");
        }
        if !positive(self.task_gain) || self.task_gain * self.dt >= 1.0 {
            return bad("task_gain", self.task_gain.to_string(), "must be in (0, 1 / dt)");
        }
        if !positive(self.policy_gain) || self.policy_gain * self.dt >= 1.0 {
            return bad("policy_gain", self.policy_gain.to_string(), "must be in (0, 1 / dt)");
        }
        if self.rest.iter().any(|v| !v.is_finite()) {
            return bad("rest", format!("{:?}", self.rest), "must be finite");
        }
        if self.start_spread.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return bad("start_spread", format!("{:?}", self.start_spread), "must be finite, >= 0");
        }
        if !(self.target_spread.is_finite() && self.target_spread >= 0.0) {
            return bad("target_spread", self.target_spread.to_string(), "must be finite, >= 0");
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return bad("noise", self.noise.to_string(), "must be a finite value >= 0");
        }
        if !(self.min_singular_value.is_finite() && self.min_singular_value >= 0.0) {
            let v = self.min_singular_value.to_string();
            return bad("min_singular_value", v, "must be a finite value >= 0");
        }
        if self.max_attempts == 0 {
            return bad("max_attempts", self.max_attempts.to_string(), "must be >= 1");
        }
        Ok(())
    }
}

/// The null-space policy of the reaching data: `pi_i(q) = -alpha (e_i + 0.5 sin(2 e_i))`,
/// `e = q - rest`, an attractor to the rest posture whose gain falls from `2 alpha` at rest
/// to `alpha` a quarter turn away.
pub fn reaching_policy(q: &[f64; DOF], rest: &[f64; DOF], alpha: f64) -> [f64; DOF] {
    std::array::from_fn(|i| {
        let e = q[i] - rest[i];
        -alpha * (e + 0.5 * (2.0 * e).sin())
    })
}

/// One accepted demonstration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reach {
    /// Its target (base frame, m).
    pub target: [f64; 3],
    /// Its start posture (rad).
    pub start: [f64; DOF],
    /// `|target - p|` at the first sample (m).
    pub initial_distance: f64,
    /// `|target - p|` after the last step (m).
    pub final_distance: f64,
    /// Draws until accepted (1: the first).
    pub attempts: usize,
}

/// The data set and its demonstrations.
#[derive(Debug, Clone, PartialEq)]
pub struct Reaching {
    /// `t`, `x = q`, `u` (observed: `ts_u + ns_u` plus noise), `jacobian` (frame, 9 x 7),
    /// `group` (all 0: one constraint), `lambda` (`[I_3 0]`, 3 x 9), `pi`, `ns_u = N pi`,
    /// `ts_u = J_pos^+ b`.
    pub dataset: Dataset,
    /// One entry per demonstration, in sample order (`points` samples each).
    pub reaches: Vec<Reach>,
}

/// Samples of one demonstration, row-major.
#[derive(Debug, Default)]
struct Recording {
    x: Vec<f64>,
    u: Vec<f64>,
    jacobian: Vec<f64>,
    pi: Vec<f64>,
    ns_u: Vec<f64>,
    ts_u: Vec<f64>,
}

fn frame_at(chain: &Chain, q: &[f64; DOF], jac: &mut Jacobians) -> Result<EeFrame, Error> {
    chain.jacobians_into(q, jac)?;
    EeFrame::from_jacobians(jac)
}

/// Smallest singular value of the 3 x 7 `J_pos`, from the eigenvalues of `J J^T`.
fn min_singular_value(j: &[[f64; DOF]; 3]) -> f64 {
    let g = faer::Mat::from_fn(3, 3, |a, b| dot(&j[a], &j[b]));
    match g.as_ref().self_adjoint_eigenvalues(faer::Side::Lower) {
        Ok(s) => s.iter().copied().fold(f64::INFINITY, f64::min).max(0.0).sqrt(),
        Err(_) => 0.0,
    }
}

/// One draw: `Ok(None)` when it must be redrawn (a limit, a singularity).
fn attempt(
    config: &ReachingConfig,
    chain: &Chain,
    limits: &JointLimits,
    home: [f64; 3],
    rng: &mut impl Rng,
    noise: &Normal<f64>,
    jac: &mut Jacobians,
) -> Result<Option<(Reach, Recording)>, Error> {
    let start: [f64; DOF] = std::array::from_fn(|i| {
        let s = config.start_spread[i];
        config.rest[i] + if s > 0.0 { rng.random_range(-s..=s) } else { 0.0 }
    });
    let target: [f64; 3] = std::array::from_fn(|i| {
        let s = config.target_spread;
        home[i] + if s > 0.0 { rng.random_range(-s..=s) } else { 0.0 }
    });
    let inside =
        |q: &[f64; DOF]| (0..DOF).all(|i| q[i] > limits.lower[i] && q[i] < limits.upper[i]);
    let mut q = start;
    let mut rec = Recording::default();
    let mut initial_distance = 0.0;
    for k in 0..config.points {
        if !inside(&q) {
            return Ok(None);
        }
        let f = frame_at(chain, &q, jac)?;
        let jpos: [[f64; DOF]; 3] = [f.frame_jacobian[0], f.frame_jacobian[1], f.frame_jacobian[2]];
        if min_singular_value(&jpos) < config.min_singular_value {
            return Ok(None);
        }
        let b: [f64; 3] = std::array::from_fn(|i| config.task_gain * (target[i] - f.position[i]));
        if k == 0 {
            initial_distance = dot(&b, &b).sqrt() / config.task_gain;
        }
        let pi = reaching_policy(&q, &config.rest, config.policy_gain);
        let ts = pinv_apply(&jpos, &b, "J_pos")?;
        let ns = null_project(&jpos, &pi, "J_pos")?;
        let u: [f64; DOF] = std::array::from_fn(|i| ts[i] + ns[i]);
        if (0..DOF).any(|i| u[i].abs() > limits.velocity[i]) {
            return Ok(None);
        }
        rec.x.extend_from_slice(&q);
        for ui in u {
            let e = if config.noise > 0.0 { noise.sample(rng) } else { 0.0 };
            rec.u.push(ui + e);
        }
        for row in &f.frame_jacobian {
            rec.jacobian.extend_from_slice(row);
        }
        rec.pi.extend_from_slice(&pi);
        rec.ns_u.extend_from_slice(&ns);
        rec.ts_u.extend_from_slice(&ts);
        for i in 0..DOF {
            q[i] += config.dt * u[i];
        }
    }
    let end = frame_at(chain, &q, jac)?.position;
    let d: [f64; 3] = std::array::from_fn(|i| target[i] - end[i]);
    let reach =
        Reach { target, start, initial_distance, final_distance: dot(&d, &d).sqrt(), attempts: 0 };
    Ok(Some((reach, rec)))
}

/// Generates `config.demonstrations` reaches with `chain` (7 revolute joints with limits,
/// e.g. [`Chain::iiwa7`]): demonstration `d` draws its start (rest posture plus a uniform
/// spread) and its target (a uniform cube around the tip at rest) from its own seed stream,
/// and is redrawn when it leaves the joint position or velocity limits or comes near a
/// singularity of `J_pos`. Demonstrations run in parallel on the current rayon pool; the
/// result does not depend on the thread count.
///
/// # Errors
/// [`Error::InvalidRequest`] for a bad `config` or a rest posture outside the limits,
/// [`Error::UnsuitableRobot`], [`Error::ReachingFailed`] when a demonstration finds no
/// acceptable draw in `config.max_attempts`.
///
/// # Example
/// ```
/// use nullspace_sim::{generate_reaching, ReachingConfig};
///
/// let config = ReachingConfig { demonstrations: 3, points: 50, ..ReachingConfig::default() };
/// let reaching = generate_reaching(&config, &nullspace_kinematics::Chain::iiwa7(), 1)?;
/// let data = &reaching.dataset;
/// assert_eq!((data.len(), data.x.cols()), (150, 7));
/// // u = ts_u + ns_u, and the task part is not small.
/// let (ts, ns) = (data.ts_u.as_ref().unwrap(), data.ns_u.as_ref().unwrap());
/// let size = |m: &nullspace_data::Matrix| m.as_slice().iter().map(|v| v * v).sum::<f64>();
/// assert!(size(ts) > 0.1 * size(ns));
/// # Ok::<(), nullspace_sim::Error>(())
/// ```
pub fn generate_reaching(
    config: &ReachingConfig,
    chain: &Chain,
    seed: u64,
) -> Result<Reaching, Error> {
    config.check()?;
    let limits = JointLimits::of(chain)?;
    if (0..DOF).any(|i| !(config.rest[i] > limits.lower[i] && config.rest[i] < limits.upper[i])) {
        return Err(Error::InvalidRequest {
            what: "rest",
            value: format!("{:?}", config.rest),
            reason: "must lie inside the joint limits",
        });
    }
    let mut jac = Jacobians::new(DOF);
    let home = frame_at(chain, &config.rest, &mut jac)?.position;
    let noise = Normal::new(0.0, config.noise.max(f64::MIN_POSITIVE)).map_err(|_| {
        Error::InvalidRequest {
            what: "noise",
            value: config.noise.to_string(),
            reason: "must be a finite value >= 0",
        }
    })?;
    let runs: Vec<Result<(Reach, Recording), Error>> = (0..config.demonstrations)
        .into_par_iter()
        .map_init(
            || Jacobians::new(DOF),
            |jac, d| {
                let mut rng = stream(seed, Domain::Reaching, d as u64, 0);
                for n in 0..config.max_attempts {
                    if let Some((mut reach, rec)) =
                        attempt(config, chain, &limits, home, &mut rng, &noise, jac)?
                    {
                        reach.attempts = n + 1;
                        return Ok((reach, rec));
                    }
                }
                Err(Error::ReachingFailed { demonstration: d, attempts: config.max_attempts })
            },
        )
        .collect();
    let mut reaches = Vec::with_capacity(config.demonstrations);
    let mut all = Recording::default();
    for r in runs {
        let (reach, rec) = r?;
        reaches.push(reach);
        all.x.extend(rec.x);
        all.u.extend(rec.u);
        all.jacobian.extend(rec.jacobian);
        all.pi.extend(rec.pi);
        all.ns_u.extend(rec.ns_u);
        all.ts_u.extend(rec.ts_u);
    }
    let n = config.demonstrations * config.points;
    let mut data = Dataset::new(
        Matrix::new(n, DOF, all.x)?,
        Matrix::new(n, DOF, all.u)?,
        Stack::new(n, TASK_ROWS, DOF, all.jacobian)?,
    )?;
    data.pi = Some(Matrix::new(n, DOF, all.pi)?);
    data.ns_u = Some(Matrix::new(n, DOF, all.ns_u)?);
    data.ts_u = Some(Matrix::new(n, DOF, all.ts_u)?);
    data.t = Some((0..n).map(|i| (i % config.points) as f64 * config.dt).collect());
    data.group = Some(vec![0; n]);
    let lambda: Vec<f64> = (0..REACHING_ROWS)
        .flat_map(|r| (0..TASK_ROWS).map(move |c| if r == c { 1.0 } else { 0.0 }))
        .collect();
    data.lambda = Some(Stack::new(1, REACHING_ROWS, TASK_ROWS, lambda)?);
    let mut meta = Metadata::new(format!("nullspace-sim {} reaching", env!("CARGO_PKG_VERSION")));
    meta.seed = Some(seed);
    meta.config = Some(serde_json::to_string(config)?);
    data.meta = meta;
    Ok(Reaching { dataset: data, reaches })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn small(noise: f64) -> Reaching {
        let config = ReachingConfig { demonstrations: 6, noise, ..ReachingConfig::default() };
        generate_reaching(&config, &Chain::iiwa7(), 3).unwrap()
    }

    fn dot7(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    #[test]
    fn the_parts_are_a_null_space_and_a_row_space_split_of_u() {
        let r = small(0.0);
        let d = &r.dataset;
        let (jac, ns, ts) =
            (d.jacobian.as_ref().unwrap(), d.ns_u.as_ref().unwrap(), d.ts_u.as_ref().unwrap());
        let mut task = 0.0;
        for i in 0..d.len() {
            let j = jac.matrix(i);
            let (w, v, u) = (ns.row(i), ts.row(i), d.u.row(i));
            let scale = dot7(u, u).sqrt().max(1e-12);
            // A ns_u = 0 (A = J_pos, the first three rows of the frame Jacobian).
            for row in j.chunks(DOF).take(REACHING_ROWS) {
                assert!(dot7(row, w).abs() < 1e-12 * scale, "sample {i}");
            }
            // ns_u + ts_u = u, and the two are orthogonal.
            for c in 0..DOF {
                assert!((w[c] + v[c] - u[c]).abs() < 1e-14 * (1.0 + scale));
            }
            assert!(dot7(w, v).abs() < 1e-12 * scale * scale, "sample {i}");
            task += dot7(v, v);
        }
        // The task part is far from negligible next to the null-space part.
        let null: f64 = ns.as_slice().iter().map(|v| v * v).sum();
        assert!(task > 0.25 * null, "task {task} null {null}");
    }

    #[test]
    fn the_hand_converges_to_its_target() {
        let r = small(0.0);
        let chain = Chain::iiwa7();
        for (d, reach) in r.reaches.iter().enumerate() {
            assert!(reach.initial_distance > 0.02, "demonstration {d} starts on its target");
            // Recomputed from the forward kinematics at the last recorded sample.
            let i = (d + 1) * 100 - 1;
            let q: Vec<f64> = r.dataset.x.row(i).to_vec();
            let p = chain.forward(&q).unwrap().position;
            let dist = (0..3).map(|k| (p[k] - reach.target[k]).powi(2)).sum::<f64>().sqrt();
            // exp(-K T) = exp(-4) = 1.8% of the way is left after 2 s.
            assert!(dist < 0.03 * reach.initial_distance, "demonstration {d}: {dist}");
            assert!(reach.final_distance < dist);
        }
    }

    #[test]
    fn deterministic_for_a_seed_and_noise_only_in_u() {
        let a = small(0.0);
        assert_eq!(a, small(0.0));
        let config = ReachingConfig { demonstrations: 6, ..ReachingConfig::default() };
        let other = generate_reaching(&config, &Chain::iiwa7(), 4).unwrap();
        assert_ne!(a.dataset.x, other.dataset.x);
        let noisy = small(0.01);
        assert_eq!(noisy.dataset.x, a.dataset.x);
        assert_eq!(noisy.dataset.ns_u, a.dataset.ns_u);
        let d = &noisy.dataset;
        let truth = a.dataset.u.as_slice();
        let var = d.u.as_slice().iter().zip(truth).map(|(u, t)| (u - t).powi(2)).sum::<f64>()
            / truth.len() as f64;
        assert!((var.sqrt() - 0.01).abs() < 0.001, "noise std {}", var.sqrt());
    }

    #[test]
    fn the_policy_attracts_to_rest_and_bad_settings_are_named() {
        let rest = ReachingConfig::default().rest;
        assert_eq!(reaching_policy(&rest, &rest, 1.0), [0.0; DOF]);
        let mut q = rest;
        q[2] += 0.3;
        let p = reaching_policy(&q, &rest, 1.0);
        assert!(p[2] < 0.0 && p.iter().enumerate().all(|(i, v)| i == 2 || *v == 0.0));
        let cases: [(ReachingConfig, &str); 4] = [
            (ReachingConfig { demonstrations: 0, ..Default::default() }, "demonstrations"),
            (ReachingConfig { dt: -1.0, ..Default::default() }, "dt"),
            (ReachingConfig { noise: f64::NAN, ..Default::default() }, "noise"),
            (ReachingConfig { task_gain: 100.0, ..Default::default() }, "task_gain"),
        ];
        for (c, field) in cases {
            let e = generate_reaching(&c, &Chain::iiwa7(), 0).unwrap_err();
            assert!(e.to_string().contains(field), "{e}");
        }
        let c = ReachingConfig { rest: [0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0], ..Default::default() };
        assert!(generate_reaching(&c, &Chain::iiwa7(), 0)
            .unwrap_err()
            .to_string()
            .contains("rest"));
    }
}
