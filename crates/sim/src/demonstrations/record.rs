//! One person-like demonstration: draw the person's drifts, integrate the motion finely,
//! sample the joints with encoder noise, difference them.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::signal::SmoothSignal;
use super::{DemonstrationConfig, DemonstrationStats};
use crate::episode::{draw_start, kinematics, settle, Context, Workspace};
use nullspace_data::{differentiate, Smoothing};

use crate::frame::EeFrame;
use crate::linalg::{dot, norm3, null_project, pinv_apply, sub3, surface_basis, DOF};
use crate::policy::STATE_DIM;
use crate::surface::{Surface, TASK_ROWS};
use crate::{Error, Rejection};

/// What one person does in one demonstration: base radius and rate, the drift signals,
/// the residual's direction signals, and the length.
#[derive(Debug, Clone, Copy)]
struct Person {
    duration: f64,
    radius0: f64,
    rate0: f64,
    radius_drift: f64,
    rate_drift: f64,
    centre_drift: f64,
    radius: SmoothSignal,
    rate: SmoothSignal,
    centre: [SmoothSignal; 2],
    residual: [SmoothSignal; 3],
    /// Centre at `t = 0` and the surface axes it drifts along.
    centre0: [f64; 3],
    axes: ([f64; 3], [f64; 3]),
}

impl Person {
    fn draw(config: &DemonstrationConfig, normal: [f64; 3], rng: &mut ChaCha8Rng) -> Self {
        let uniform = |rng: &mut ChaCha8Rng, r: [f64; 2]| {
            if r[1] > r[0] {
                rng.random_range(r[0]..r[1])
            } else {
                r[0]
            }
        };
        let duration = uniform(rng, config.duration);
        let radius0 = uniform(rng, config.radius);
        let rate0 = uniform(rng, config.angular_rate);
        let band = config.drift_band;
        let radius = SmoothSignal::draw(rng, band);
        let rate = SmoothSignal::draw(rng, band);
        let centre = [SmoothSignal::draw(rng, band), SmoothSignal::draw(rng, band)];
        let rb = config.residual_band;
        let residual =
            [SmoothSignal::draw(rng, rb), SmoothSignal::draw(rng, rb), SmoothSignal::draw(rng, rb)];
        Self {
            duration,
            radius0,
            rate0,
            radius_drift: config.radius_drift,
            rate_drift: config.rate_drift,
            centre_drift: config.centre_drift,
            radius,
            rate,
            centre,
            residual,
            centre0: [0.0; 3],
            axes: surface_basis(normal),
        }
    }

    /// `r(t) = r0 exp(radius_drift (s(t) - s(0)))`: `r0` at the start.
    fn radius_at(&self, t: f64) -> f64 {
        self.radius0 * (self.radius_drift * (self.radius.value(t) - self.radius.value(0.0))).exp()
    }

    /// `w(t) = w0 exp(rate_drift (s(t) - s(0)))`.
    fn rate_at(&self, t: f64) -> f64 {
        self.rate0 * (self.rate_drift * (self.rate.value(t) - self.rate.value(0.0))).exp()
    }

    /// `c(t) = c0 + centre_drift sum_i (s_i(t) - s_i(0)) e_i`, on the surface.
    fn centre_at(&self, t: f64) -> [f64; 3] {
        let d = self.centre.map(|s| self.centre_drift * (s.value(t) - s.value(0.0)));
        let (e1, e2) = self.axes;
        [0, 1, 2].map(|k| self.centre0[k] + d[0] * e1[k] + d[1] * e2[k])
    }

    /// Direction of `b_res(t)` in the task space of the three constraint rows.
    fn residual_direction(&self, t: f64) -> [f64; 3] {
        self.residual.map(|s| s.value(t))
    }
}

/// The velocity the person's hand commands at `(q, t)`, and its parts.
#[derive(Debug, Clone, Copy)]
struct Command {
    frame: EeFrame,
    p_ts: [f64; 2],
    task_error: [f64; 3],
    pi: [f64; DOF],
    /// `N pi`.
    null_space: [f64; DOF],
    /// `A^+ b_res`.
    residual: [f64; DOF],
    /// `A^+ (b + b_res)`, `b = -K te`.
    task: [f64; DOF],
}

impl Command {
    fn velocity(&self) -> [f64; DOF] {
        let mut v = self.task;
        v.iter_mut().zip(&self.null_space).for_each(|(v, n)| *v += n);
        v
    }
}

/// Shared read-only inputs of every demonstration.
#[derive(Debug)]
pub(super) struct DemoContext<'a> {
    pub config: &'a DemonstrationConfig,
    pub wiping: Context<'a>,
}

/// One demonstration's arrays, row-major.
#[derive(Debug, Clone, Default)]
pub(super) struct Recording {
    pub t: Vec<f64>,
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub jacobian: Vec<f64>,
    pub pi: Vec<f64>,
    pub ns_u: Vec<f64>,
    pub ts_u: Vec<f64>,
    pub residual: Vec<f64>,
    pub tip: Vec<[f64; 3]>,
    pub centre: Vec<[f64; 3]>,
    pub radius: Vec<f64>,
}

/// What an accepted attempt yields.
pub(super) struct Accepted {
    pub surface: Surface,
    pub duration: f64,
    pub recording: Recording,
    pub stats: DemonstrationStats,
}

/// The hand's command at `(q, t)`: `pi` with the momentary radius and rate, `N pi`,
/// the contact term `A^+ (-K te)` and the residual `A^+ b_res`; `None` where `A` or
/// `J_xy` is singular.
fn command(
    ctx: &DemoContext<'_>,
    person: &Person,
    surface: &Surface,
    q: &[f64; DOF],
    t: f64,
    ws: &mut Workspace,
) -> Result<Option<Command>, Error> {
    let frame = kinematics(&ctx.wiping, q, ws)?;
    let p_ts = frame.centre_in_plane(&person.centre_at(t));
    let policy = ctx.wiping.policy.with_circle(person.radius_at(t), person.rate_at(t));
    let Ok(pi) = policy.evaluate_at(q, p_ts, &frame) else { return Ok(None) };
    let a = surface.constraint_matrix(&frame);
    let task_error = surface.task_error(&frame);
    let k = ctx.config.task_gain;
    let contact = [-k * task_error[0], -k * task_error[1], -k * task_error[2]];
    let (Ok(null_space), Ok(mut task)) =
        (null_project(&a, &pi, "A"), pinv_apply(&a, &contact, "A"))
    else {
        return Ok(None);
    };
    let mut residual = [0.0; DOF];
    let f = ctx.config.residual;
    if f > 0.0 {
        let Ok(v) = pinv_apply(&a, &person.residual_direction(t), "A") else { return Ok(None) };
        let size = norm7(&v);
        // |A^+ b_res| = F / sqrt(1 - F^2) |N pi|, so that (the two being orthogonal)
        // |A^+ b_res| = F |A^+ b_res + N pi|. A direction signal at (numerically) zero
        // leaves no direction: no residual at that instant.
        if size > 1e-12 {
            let scale = f / (1.0 - f * f).sqrt() * norm7(&null_space) / size;
            residual = v.map(|v| scale * v);
        }
    }
    task.iter_mut().zip(&residual).for_each(|(t, r)| *t += r);
    Ok(Some(Command { frame, p_ts, task_error, pi, null_space, residual, task }))
}

fn norm7(v: &[f64; DOF]) -> f64 {
    dot(v, v).sqrt()
}

/// Runs one attempt: settle the start, integrate and check, then sample and difference.
pub(super) fn attempt(
    ctx: &DemoContext<'_>,
    surface: Surface,
    rng: &mut ChaCha8Rng,
    ws: &mut Workspace,
) -> Result<Result<Accepted, Rejection>, Error> {
    let lim = &ctx.wiping.limits;
    let (mut q, phi) = draw_start(&ctx.wiping, rng);
    let mut person = Person::draw(ctx.config, surface.normal, rng);
    if !settle(&ctx.wiping, &mut q, &surface, ws)? {
        return Ok(Err(Rejection::SettleFailed));
    }
    let half = 0.5 * ctx.config.limit_margin;
    if (0..DOF).any(|i| q[i] < lim.lower[i] + half || q[i] > lim.upper[i] - half) {
        return Ok(Err(Rejection::StartNearLimits));
    }
    let f0 = kinematics(&ctx.wiping, &q, ws)?;
    let (s, c) = phi.sin_cos();
    person.centre0 = [0, 1, 2]
        .map(|k| f0.position[k] + person.radius0 * (c * f0.axes[0][k] + s * f0.axes[1][k]));
    let path = match integrate(ctx, &person, &surface, q, ws)? {
        Ok(path) => path,
        Err(why) => return Ok(Err(why)),
    };
    record(ctx, &person, surface, path, rng, ws)
}

/// The true motion at the sample times, and its quality.
struct Path {
    q: Vec<[f64; DOF]>,
    tip: Vec<[f64; 3]>,
    centre: Vec<[f64; 3]>,
    radius: Vec<f64>,
    stats: DemonstrationStats,
}

/// Integrates the hand's command from the settled start `q` over the person's duration,
/// checking every sample (limits, conditioning, contact, circle, sweep).
fn integrate(
    ctx: &DemoContext<'_>,
    person: &Person,
    surface: &Surface,
    mut q: [f64; DOF],
    ws: &mut Workspace,
) -> Result<Result<Path, Rejection>, Error> {
    let cfg = ctx.config;
    let lim = &ctx.wiping.limits;
    let samples = (person.duration * cfg.rate).floor() as usize + 1;
    let period = 1.0 / cfg.rate;
    let (e1, e2) = person.axes;
    let mut path = Path {
        q: Vec::with_capacity(samples),
        tip: Vec::with_capacity(samples),
        centre: Vec::with_capacity(samples),
        radius: Vec::with_capacity(samples),
        stats: DemonstrationStats::empty(),
    };
    let stats = &mut path.stats;
    let mut last_angle: Option<f64> = None;
    let mut nominal_sweep = 0.0;
    for k in 0..samples {
        let t = k as f64 * period;
        let Some(cmd) = command(ctx, person, surface, &q, t, ws)? else {
            return Ok(Err(Rejection::NearSingularity));
        };
        for ((qi, lo), hi) in q.iter().zip(&lim.lower).zip(&lim.upper) {
            stats.min_limit_distance = stats.min_limit_distance.min((qi - lo).min(hi - qi));
        }
        if stats.min_limit_distance < 0.0 {
            return Ok(Err(Rejection::JointLimit));
        }
        let a = surface.constraint_matrix(&cmd.frame);
        let jxy = cmd.frame.wiping_jacobian();
        let sigma = ws.cond.min_singular_value(&[a[0], a[1], a[2], jxy[0], jxy[1]]);
        stats.min_singular_value = stats.min_singular_value.min(sigma);
        if sigma < cfg.min_singular_value {
            return Ok(Err(Rejection::NearSingularity));
        }
        let te = cmd.task_error;
        stats.max_surface_distance = stats.max_surface_distance.max(te[0].abs());
        stats.max_tilt = stats.max_tilt.max(te[1].abs()).max(te[2].abs());
        if te.iter().any(|e| e.abs() > cfg.max_task_error) {
            return Ok(Err(Rejection::TaskError));
        }
        let centre = person.centre_at(t);
        let r = person.radius_at(t);
        let rel_pos = sub3(cmd.frame.position, centre);
        let dist = norm3(rel_pos);
        let rel = (dist - r).abs() / r;
        stats.max_radius_error = stats.max_radius_error.max(rel);
        if rel > cfg.radius_tolerance {
            return Ok(Err(Rejection::OffCircle));
        }
        stats.mean_radius += dist / samples as f64;
        let angle = dot(&e2, &rel_pos).atan2(dot(&e1, &rel_pos));
        if let Some(prev) = last_angle {
            let mut d = angle - prev;
            d -= std::f64::consts::TAU * (d / std::f64::consts::TAU).round();
            stats.swept_angle += d;
            nominal_sweep += 0.5 * (person.rate_at(t - period) + person.rate_at(t)) * period;
        }
        last_angle = Some(angle);
        let v = cmd.velocity();
        if v.iter().zip(&lim.velocity).any(|(v, l)| v.is_nan() || v.abs() > *l) {
            return Ok(Err(Rejection::VelocityLimit));
        }
        path.q.push(q);
        path.tip.push(cmd.frame.position);
        path.centre.push(centre);
        path.radius.push(r);
        if k + 1 < samples && !advance(ctx, person, surface, &mut q, t, v, ws)? {
            return Ok(Err(Rejection::NearSingularity));
        }
    }
    if stats.swept_angle.abs() < cfg.min_sweep_fraction * nominal_sweep {
        return Ok(Err(Rejection::NotSweeping));
    }
    Ok(Ok(path))
}

/// Classical Runge-Kutta over one sample period from `(q, t)`, `v` the command there;
/// false when the command is undefined on the way (a singular `A` or `J_xy`). The
/// recorded motion is smooth, as a hand's is, so the differences see the motion and not
/// the integrator.
fn advance(
    ctx: &DemoContext<'_>,
    person: &Person,
    surface: &Surface,
    q: &mut [f64; DOF],
    t: f64,
    v: [f64; DOF],
    ws: &mut Workspace,
) -> Result<bool, Error> {
    let period = 1.0 / ctx.config.rate;
    let substeps = (period / ctx.config.max_integration_step).ceil().max(1.0) as usize;
    let h = period / substeps as f64;
    let f = |q: &[f64; DOF], t: f64, ws: &mut Workspace| -> Result<Option<[f64; DOF]>, Error> {
        Ok(command(ctx, person, surface, q, t, ws)?.map(|c| c.velocity()))
    };
    let stage = |d: &[f64; DOF], s: f64, q: &[f64; DOF]| -> [f64; DOF] {
        let mut out = *q;
        out.iter_mut().zip(d).for_each(|(o, d)| *o += s * d);
        out
    };
    for j in 0..substeps {
        let t0 = t + j as f64 * h;
        let k1 = if j == 0 { Some(v) } else { f(q, t0, ws)? };
        let Some(k1) = k1 else { return Ok(false) };
        let Some(k2) = f(&stage(&k1, 0.5 * h, q), t0 + 0.5 * h, ws)? else { return Ok(false) };
        let Some(k3) = f(&stage(&k2, 0.5 * h, q), t0 + 0.5 * h, ws)? else { return Ok(false) };
        let Some(k4) = f(&stage(&k3, h, q), t0 + h, ws)? else { return Ok(false) };
        for i in 0..DOF {
            q[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        if q.iter().any(|v| !v.is_finite()) {
            return Ok(false);
        }
    }
    Ok(true)
}

/// The recording of an accepted path: encoder readings, `u` differenced from them, and
/// the ground truth at the recorded state (the Jacobian a user computes from the file is
/// at the readings, so `N` must be too).
fn record(
    ctx: &DemoContext<'_>,
    person: &Person,
    surface: Surface,
    path: Path,
    rng: &mut ChaCha8Rng,
    ws: &mut Workspace,
) -> Result<Result<Accepted, Rejection>, Error> {
    let cfg = ctx.config;
    let samples = path.q.len();
    let mut rec = Recording {
        tip: path.tip,
        centre: path.centre,
        radius: path.radius,
        ..Recording::default()
    };
    let mut readings = Vec::with_capacity(samples * DOF);
    for (k, q_true) in path.q.iter().enumerate() {
        let mut qm = *q_true;
        if cfg.encoder_noise > 0.0 {
            for v in qm.iter_mut() {
                let z: f64 = rng.sample(StandardNormal);
                *v += cfg.encoder_noise * z;
            }
        }
        // The same stamps as the integration: `k * (1 / rate)`, not `k / rate`.
        let t = k as f64 * (1.0 / cfg.rate);
        let Some(cmd) = command(ctx, person, &surface, &qm, t, ws)? else {
            return Ok(Err(Rejection::NearSingularity));
        };
        rec.t.push(t);
        rec.x.extend_from_slice(&qm);
        rec.x.extend_from_slice(&cmd.p_ts);
        rec.jacobian.extend_from_slice(ws.jac.frame());
        rec.pi.extend_from_slice(&cmd.pi);
        rec.ns_u.extend_from_slice(&cmd.null_space);
        rec.ts_u.extend_from_slice(&cmd.task);
        rec.residual.extend_from_slice(&cmd.residual);
        readings.extend_from_slice(&qm);
    }
    // The importer's routine, so simulated and imported recordings are differenced alike.
    let smoothing = Smoothing::LocalQuadratic { half_width: cfg.difference_half_width() };
    rec.u = differentiate(&rec.t, &readings, DOF, smoothing)?;
    debug_assert_eq!(rec.x.len(), samples * STATE_DIM);
    debug_assert_eq!(rec.jacobian.len(), samples * TASK_ROWS * DOF);
    let mut stats = path.stats;
    stats.residual_fraction = rms_ratio(&rec.residual, &rec.ns_u);
    Ok(Ok(Accepted { surface, duration: person.duration, recording: rec, stats }))
}

/// `sqrt(sum |r_n|^2 / sum |r_n + w_n|^2)` over rows of 7: the measured relative size of
/// a row-space part `r` beside a null-space part `w`.
pub(super) fn rms_ratio(r: &[f64], w: &[f64]) -> f64 {
    let num: f64 = r.iter().map(|v| v * v).sum();
    let den: f64 = r.iter().zip(w).map(|(a, b)| (a + b) * (a + b)).sum();
    if den > 0.0 {
        (num / den).sqrt()
    } else {
        0.0
    }
}
