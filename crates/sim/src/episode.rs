//! One episode: draw a start, settle it onto the surface, record `P` samples, and accept
//! or reject the trajectory.

use nullspace_kinematics::{Chain, Jacobians, JointKind};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::config::WipingConfig;
use crate::frame::EeFrame;
use crate::linalg::{cross, damped_pinv_apply, dot, norm3, sub3, surface_basis, Conditioning, DOF};
use crate::policy::{WipingPolicy, STATE_DIM};
use crate::rng::{stream, Domain};
use crate::surface::{Surface, TASK_ROWS};
use crate::Error;

/// Why a drawn start (and its trajectory) was rejected and redrawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Rejection {
    /// The settling controller did not bring the tool onto the surface.
    SettleFailed,
    /// The settled start lies within half the margin of a joint limit.
    StartNearLimits,
    /// A recorded configuration left the joint position limits.
    JointLimit,
    /// A recorded joint velocity exceeded its limit.
    VelocityLimit,
    /// `sigma_min([A; J_xy])` fell below the configured bound.
    NearSingularity,
    /// A task-error component exceeded its bound.
    TaskError,
    /// The tip left the band `r (1 +- radius_tolerance)` around the centre.
    OffCircle,
    /// The tip swept too small an angle around the centre.
    NotSweeping,
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Rejection::SettleFailed => "settling onto the surface failed",
            Rejection::StartNearLimits => "settled start too close to a joint limit",
            Rejection::JointLimit => "joint position limit left",
            Rejection::VelocityLimit => "joint velocity limit exceeded",
            Rejection::NearSingularity => "near a singularity",
            Rejection::TaskError => "task error too large",
            Rejection::OffCircle => "tip left the circle",
            Rejection::NotSweeping => "tip did not sweep around the centre",
        })
    }
}

/// Measured quality of one accepted trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Largest `|n^T (p_ee - p_s)|` over the samples (m).
    pub max_surface_distance: f64,
    /// Largest tilt `max(|n^T x_ee|, |n^T y_ee|)` over the samples.
    pub max_tilt: f64,
    /// Largest `| |p_ee - c| - r | / r` over the samples.
    pub max_radius_error: f64,
    /// Smallest `sigma_min([A; J_xy])` over the samples.
    pub min_singular_value: f64,
    /// Unwrapped angle (rad) the tip swept around the centre.
    pub swept_angle: f64,
    /// Smallest distance (rad) of any recorded joint to its position limit.
    pub min_limit_distance: f64,
}

/// One accepted episode: where it ran and what it did.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Constraint set (surface orientation) index.
    pub group: usize,
    /// Start-configuration index within the set.
    pub configuration: usize,
    /// Starts drawn until one was accepted (1 = first draw accepted).
    pub attempts: usize,
    /// The surface; its point `p_s` is the tip of the drawn start before settling.
    pub surface: Surface,
    /// The wiping centre `c` (base frame), fixed on the surface.
    pub centre: [f64; 3],
    /// Index of the episode's first sample in the data set.
    pub first_sample: usize,
    /// Tip positions `p_ee` (base frame) of the recorded samples.
    pub tip_path: Vec<[f64; 3]>,
    /// Quality of the trajectory.
    pub stats: EpisodeStats,
    /// Why each rejected attempt was rejected, in order.
    pub rejections: Vec<Rejection>,
}

/// The per-sample arrays of one episode, row-major, `P` rows each.
#[derive(Debug, Clone, Default)]
pub(crate) struct Samples {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub jacobian: Vec<f64>,
    pub pi: Vec<f64>,
    pub ns_u: Vec<f64>,
    pub u_obs: Vec<f64>,
    pub ts_u: Vec<f64>,
    pub tip: Vec<[f64; 3]>,
}

impl Samples {
    fn with_capacity(p: usize) -> Self {
        Self {
            x: Vec::with_capacity(p * STATE_DIM),
            u: Vec::with_capacity(p * DOF),
            jacobian: Vec::with_capacity(p * TASK_ROWS * DOF),
            pi: Vec::with_capacity(p * DOF),
            ns_u: Vec::with_capacity(p * DOF),
            u_obs: Vec::with_capacity(p * DOF),
            ts_u: Vec::with_capacity(p * DOF),
            tip: Vec::with_capacity(p),
        }
    }

    fn clear(&mut self) {
        self.x.clear();
        self.u.clear();
        self.jacobian.clear();
        self.pi.clear();
        self.ns_u.clear();
        self.u_obs.clear();
        self.ts_u.clear();
        self.tip.clear();
    }
}

/// Joint limits of a 7-joint chain.
#[derive(Debug, Clone, Copy)]
pub(crate) struct JointLimits {
    pub lower: [f64; DOF],
    pub upper: [f64; DOF],
    pub velocity: [f64; DOF],
}

impl JointLimits {
    pub(crate) fn of(chain: &Chain) -> Result<Self, Error> {
        if chain.dof() != DOF {
            return Err(Error::UnsuitableRobot {
                reason: format!("{} joints, the wiping task needs {DOF}", chain.dof()),
            });
        }
        let mut l = Self { lower: [0.0; DOF], upper: [0.0; DOF], velocity: [f64::INFINITY; DOF] };
        for (i, joint) in chain.joints().iter().enumerate() {
            // Margins, spreads and start postures are angles: a prismatic joint would be
            // silently mis-scaled.
            if joint.kind != JointKind::Revolute {
                return Err(Error::UnsuitableRobot {
                    reason: format!(
                        "joint `{}` is {}, the wiping task needs revolute joints",
                        joint.name, joint.kind
                    ),
                });
            }
            let Some(lim) = joint.limits else {
                return Err(Error::UnsuitableRobot {
                    reason: format!("joint `{}` has no limits", joint.name),
                });
            };
            if !(lim.lower.is_finite() && lim.upper.is_finite() && lim.lower < lim.upper) {
                return Err(Error::UnsuitableRobot {
                    reason: format!("joint `{}` has no finite position range", joint.name),
                });
            }
            l.lower[i] = lim.lower;
            l.upper[i] = lim.upper;
            if lim.velocity.is_finite() && lim.velocity > 0.0 {
                l.velocity[i] = lim.velocity;
            }
        }
        Ok(l)
    }

    /// The start interval of joint `i`: the spread around the nominal, inside the margin.
    pub(crate) fn start_interval(&self, config: &WipingConfig, i: usize) -> (f64, f64) {
        let lo = (self.lower[i] + config.limit_margin)
            .max(config.start_nominal[i] - config.start_spread[i]);
        let hi = (self.upper[i] - config.limit_margin)
            .min(config.start_nominal[i] + config.start_spread[i]);
        (lo, hi)
    }
}

/// Everything an episode needs; shared read-only by all worker threads.
#[derive(Debug)]
pub(crate) struct Context<'a> {
    pub config: &'a WipingConfig,
    pub policy: WipingPolicy,
    pub chain: &'a Chain,
    pub limits: JointLimits,
    pub seed: u64,
}

/// A start draw: a configuration and the direction of the centre in the tool's x-y plane.
pub(crate) fn draw_start(ctx: &Context<'_>, rng: &mut ChaCha8Rng) -> ([f64; DOF], f64) {
    let mut q = [0.0; DOF];
    for (i, qi) in q.iter_mut().enumerate() {
        let (lo, hi) = ctx.limits.start_interval(ctx.config, i);
        *qi = if hi > lo { rng.random_range(lo..hi) } else { lo };
    }
    let phi = rng.random_range(0.0..std::f64::consts::TAU);
    (q, phi)
}

/// Per-thread buffers.
#[derive(Debug)]
pub(crate) struct Workspace {
    pub(crate) jac: Jacobians,
    pub(crate) cond: Conditioning,
    samples: Samples,
}

impl Workspace {
    pub(crate) fn new(points: usize) -> Self {
        Self {
            jac: Jacobians::new(DOF),
            cond: Conditioning::new(),
            samples: Samples::with_capacity(points),
        }
    }
}

/// Runs episode `(group, configuration)` under the surface normal `normal` (unit),
/// redrawing rejected starts from the episode's own stream.
pub(crate) fn run_episode(
    ctx: &Context<'_>,
    group: usize,
    configuration: usize,
    normal: [f64; 3],
    ws: &mut Workspace,
) -> Result<(Episode, Samples), Error> {
    let mut own = stream(ctx.seed, Domain::Episode, group as u64, configuration as u64);
    let mut rejections = Vec::new();
    for attempt in 0..ctx.config.max_attempts {
        let (q0, phi) = if attempt == 0 && ctx.config.share_configurations {
            let mut shared = stream(ctx.seed, Domain::Configuration, configuration as u64, 0);
            draw_start(ctx, &mut shared)
        } else {
            draw_start(ctx, &mut own)
        };
        match attempt_episode(ctx, q0, phi, normal, &mut own, ws)? {
            Ok((surface, centre, stats)) => {
                let samples = std::mem::take(&mut ws.samples);
                ws.samples = Samples::with_capacity(ctx.config.points);
                let episode = Episode {
                    group,
                    configuration,
                    attempts: attempt + 1,
                    surface,
                    centre,
                    first_sample: 0,
                    tip_path: samples.tip.clone(),
                    stats,
                    rejections,
                };
                return Ok((episode, samples));
            }
            Err(why) => rejections.push(why),
        }
    }
    Err(Error::EpisodeFailed {
        group,
        configuration,
        attempts: ctx.config.max_attempts,
        last: rejections.last().copied().unwrap_or(Rejection::SettleFailed),
    })
}

type Attempt = Result<(Surface, [f64; 3], EpisodeStats), Rejection>;

pub(crate) fn kinematics(
    ctx: &Context<'_>,
    q: &[f64; DOF],
    ws: &mut Workspace,
) -> Result<EeFrame, Error> {
    ctx.chain.jacobians_into(q, &mut ws.jac)?;
    EeFrame::from_jacobians(&ws.jac)
}

/// Drives the tool onto the plane through the start's tip with `z_ee = -n`, by damped
/// Gauss-Newton steps on `[n^T (p - p_s); e1^T w; e2^T w]` (`w` the rotation taking
/// `z_ee` to `-n`, `e1`, `e2` spanning the plane: the spin about `n` is left free).
pub(crate) fn settle(
    ctx: &Context<'_>,
    q: &mut [f64; DOF],
    surface: &Surface,
    ws: &mut Workspace,
) -> Result<bool, Error> {
    let n = surface.normal;
    let target = [-n[0], -n[1], -n[2]];
    let (e1, e2) = surface_basis(n);
    for _ in 0..ctx.config.settle_iterations {
        let f = kinematics(ctx, q, ws)?;
        let z = f.axes[2];
        let axis = cross(z, target);
        let s = norm3(axis);
        let c = dot(&z, &target);
        let angle = s.atan2(c);
        let w = if s > 1e-300 {
            [axis[0] * angle / s, axis[1] * angle / s, axis[2] * angle / s]
        } else if c > 0.0 {
            [0.0; 3]
        } else {
            // Exactly upside down: any axis in the plane will do.
            [e1[0] * angle, e1[1] * angle, e1[2] * angle]
        };
        let dist = dot(&n, &sub3(f.position, surface.point));
        if dist.abs() < 1e-13 && angle < 1e-13 {
            return Ok(true);
        }
        let rot = &f.angular_jacobian;
        let row = |v: &[f64; 3]| -> [f64; DOF] {
            let mut out = [0.0; DOF];
            for (k, o) in out.iter_mut().enumerate() {
                *o = v[0] * rot[0][k] + v[1] * rot[1][k] + v[2] * rot[2][k];
            }
            out
        };
        let t = [f.project_block(&n, 0), row(&e1), row(&e2)];
        let delta = [-dist, dot(&e1, &w), dot(&e2, &w)];
        // Damping only matters far from the solution; near it the step is Gauss-Newton.
        let Ok(mut step) = damped_pinv_apply(&t, &delta, 1e-3, "settling task") else {
            return Ok(false);
        };
        let largest = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if largest > 0.2 {
            step.iter_mut().for_each(|v| *v *= 0.2 / largest);
        }
        for (qi, si) in q.iter_mut().zip(step) {
            *qi += si;
        }
    }
    let f = kinematics(ctx, q, ws)?;
    let te = surface.task_error(&f);
    Ok(te.iter().all(|e| e.abs() < 1e-9) && dot(&f.axes[2], &target) > 0.0)
}

fn attempt_episode(
    ctx: &Context<'_>,
    q0: [f64; DOF],
    phi: f64,
    normal: [f64; 3],
    rng: &mut ChaCha8Rng,
    ws: &mut Workspace,
) -> Result<Attempt, Error> {
    let cfg = ctx.config;
    let lim = &ctx.limits;
    let mut q = q0;
    let start_tip = kinematics(ctx, &q, ws)?.position;
    let surface = Surface { normal, point: start_tip };
    if !settle(ctx, &mut q, &surface, ws)? {
        return Ok(Err(Rejection::SettleFailed));
    }
    let half = 0.5 * cfg.limit_margin;
    if (0..DOF).any(|i| q[i] < lim.lower[i] + half || q[i] > lim.upper[i] - half) {
        return Ok(Err(Rejection::StartNearLimits));
    }
    let f0 = kinematics(ctx, &q, ws)?;
    let (cphi, sphi) = (phi.cos(), phi.sin());
    let mut centre = f0.position;
    for (k, c) in centre.iter_mut().enumerate() {
        *c += cfg.radius * (cphi * f0.axes[0][k] + sphi * f0.axes[1][k]);
    }
    let (e1, e2) = surface_basis(normal);
    let mut stats = EpisodeStats {
        max_surface_distance: 0.0,
        max_tilt: 0.0,
        max_radius_error: 0.0,
        min_singular_value: f64::INFINITY,
        swept_angle: 0.0,
        min_limit_distance: f64::INFINITY,
    };
    let mut last_angle: Option<f64> = None;
    let s = &mut ws.samples;
    s.clear();
    for _ in 0..cfg.points {
        ctx.chain.jacobians_into(&q, &mut ws.jac)?;
        let f = EeFrame::from_jacobians(&ws.jac)?;
        for ((qi, lo), hi) in q.iter().zip(&lim.lower).zip(&lim.upper) {
            stats.min_limit_distance = stats.min_limit_distance.min((qi - lo).min(hi - qi));
        }
        if stats.min_limit_distance < 0.0 {
            return Ok(Err(Rejection::JointLimit));
        }
        let p_ts = f.centre_in_plane(&centre);
        let Ok(pi) = ctx.policy.evaluate_at(&q, p_ts, &f) else {
            return Ok(Err(Rejection::NearSingularity));
        };
        let a = surface.constraint_matrix(&f);
        let jxy = f.wiping_jacobian();
        let stacked = [a[0], a[1], a[2], jxy[0], jxy[1]];
        // Only a step that may lower the running minimum needs the value: the others
        // change neither the statistic nor the outcome (the minimum so far passed the
        // threshold).
        if !Conditioning::exceeds(&stacked, stats.min_singular_value) {
            let sigma = ws.cond.min_singular_value(&stacked);
            stats.min_singular_value = stats.min_singular_value.min(sigma);
            if sigma < cfg.min_singular_value {
                return Ok(Err(Rejection::NearSingularity));
            }
        }
        let Ok(parts) = surface.decompose(&f, cfg.task_gain, &pi) else {
            return Ok(Err(Rejection::NearSingularity));
        };
        let te = parts.task_error;
        stats.max_surface_distance = stats.max_surface_distance.max(te[0].abs());
        stats.max_tilt = stats.max_tilt.max(te[1].abs()).max(te[2].abs());
        if te.iter().any(|e| e.abs() > cfg.max_task_error) {
            return Ok(Err(Rejection::TaskError));
        }
        let rel = (norm3(sub3(f.position, centre)) - cfg.radius).abs() / cfg.radius;
        stats.max_radius_error = stats.max_radius_error.max(rel);
        if rel > cfg.radius_tolerance {
            return Ok(Err(Rejection::OffCircle));
        }
        let rel_pos = sub3(f.position, centre);
        let angle = dot(&e2, &rel_pos).atan2(dot(&e1, &rel_pos));
        if let Some(prev) = last_angle {
            let mut d = angle - prev;
            d -= std::f64::consts::TAU * (d / std::f64::consts::TAU).round();
            stats.swept_angle += d;
        }
        last_angle = Some(angle);
        // Observed null-space action: the policy with additive Gaussian noise of
        // standard deviation `noise |pi_i|`, projected by the true N(x).
        let mut noisy = pi;
        if cfg.noise > 0.0 {
            for v in noisy.iter_mut() {
                let z: f64 = rng.sample(StandardNormal);
                *v += cfg.noise * v.abs() * z;
            }
        }
        let u = if cfg.noise > 0.0 {
            match surface.project(&f, &noisy) {
                Ok(u) => u,
                Err(_) => return Ok(Err(Rejection::NearSingularity)),
            }
        } else {
            parts.null_space
        };
        let mut u_obs = [0.0; DOF];
        for k in 0..DOF {
            u_obs[k] = parts.task[k] + u[k];
            // Written so that a NaN is rejected too (it would otherwise reach the
            // kinematics as a non-finite configuration and abort the whole run).
            if u_obs[k].is_nan() || u_obs[k].abs() > lim.velocity[k] {
                return Ok(Err(Rejection::VelocityLimit));
            }
        }
        s.x.extend_from_slice(&q);
        s.x.extend_from_slice(&p_ts);
        s.u.extend_from_slice(&u);
        s.jacobian.extend_from_slice(ws.jac.frame());
        s.pi.extend_from_slice(&pi);
        s.ns_u.extend_from_slice(&parts.null_space);
        s.u_obs.extend_from_slice(&u_obs);
        s.ts_u.extend_from_slice(&parts.task);
        s.tip.push(f.position);
        for k in 0..DOF {
            q[k] += cfg.dt * u_obs[k];
        }
    }
    let nominal = cfg.angular_rate * cfg.dt * (cfg.points - 1) as f64;
    if stats.swept_angle.abs() < cfg.min_sweep_fraction * nominal {
        return Ok(Err(Rejection::NotSweeping));
    }
    Ok(Ok((surface, centre, stats)))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A 7-joint serial chain with joint `kinds`, limits +-3, unit offsets along z.
    fn chain(kinds: [&str; DOF]) -> Chain {
        let mut s = String::from("<robot name=\"r\"><link name=\"l0\"/>");
        for (i, kind) in kinds.iter().enumerate() {
            let axis = if i % 2 == 0 { "0 0 1" } else { "0 1 0" };
            let limit = if *kind == "continuous" {
                ""
            } else {
                "<limit lower=\"-3\" upper=\"3\" velocity=\"1\" effort=\"1\"/>"
            };
            s += &format!(
                "<link name=\"l{n}\"/><joint name=\"j{n}\" type=\"{kind}\">\
                 <parent link=\"l{i}\"/><child link=\"l{n}\"/>\
                 <origin xyz=\"0 0 0.1\" rpy=\"0 0 0\"/><axis xyz=\"{axis}\"/>{limit}</joint>",
                n = i + 1,
            );
        }
        Chain::from_urdf_str(&(s + "</robot>")).unwrap()
    }

    #[test]
    fn only_seven_limited_revolute_joints_are_accepted() {
        let l = JointLimits::of(&chain(["revolute"; DOF])).unwrap();
        assert_eq!((l.lower, l.upper, l.velocity), ([-3.0; DOF], [3.0; DOF], [1.0; DOF]));
        let mut kinds = ["revolute"; DOF];
        kinds[3] = "prismatic";
        let e = JointLimits::of(&chain(kinds)).unwrap_err();
        assert!(matches!(&e, Error::UnsuitableRobot { reason } if reason.contains("j4")), "{e}");
        kinds[3] = "continuous";
        assert!(matches!(JointLimits::of(&chain(kinds)), Err(Error::UnsuitableRobot { .. })));
        assert!(JointLimits::of(&Chain::lwr4()).is_ok());
    }
}
