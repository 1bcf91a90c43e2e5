//! Closed-loop rollouts of a learned policy under the true surface constraint (paper
//! Section V-C, Fig. 9; SPEC section 8).
//!
//! # Model
//! From a start `q0` on the surface, integrate
//!
//! `qdot = A^+ b + N̂(q) pî(x)`, `b = -K te`, `x = [q; p_ts]`,
//!
//! with `A = Lambda(n) J(q)` and `te` of the TRUE surface (eq. 24-29), `pî` the learned
//! policy and `N̂` the learned projector, both supplied by the caller through
//! [`Controller`] (this crate does not depend on the learners). The wiping centre `c`
//! stays where the start's state puts it, and `p_ts` is re-read from the tip frame at
//! every evaluation, as the simulator does. Integration is classical Runge-Kutta with a
//! fixed step.
//!
//! A rollout is judged by [`PathMetrics`]: how far the tip leaves the surface, the angle
//! it sweeps about the centre and its mean radius; [`Demonstration::metrics`] gives the
//! same three for a demonstration.
//!
//! # Reference
//! Armesto et al., ICRA 2017, Section V-C and Fig. 9.

use faer::MatRef;
use nullspace_kinematics::{Chain, Jacobians};
use serde::{Deserialize, Serialize};

use crate::episode::JointLimits;
use crate::frame::EeFrame;
use crate::linalg::{dot, norm3, pinv_apply, sub3, surface_basis, DOF};
use crate::policy::STATE_DIM;
use crate::surface::{Surface, TASK_ROWS};
use crate::{Demonstration, Error, Rejection};

/// The error a [`Controller`] may return; the rollout wraps it in [`Error::Controller`].
pub type ControllerError = Box<dyn std::error::Error + Send + Sync>;

/// What a rollout runs: the learned policy `pî(x)` and the learned projector `N̂(x)`.
///
/// Wrap the learners' in-place calls in [`LearnedController`] (the CLI and the xtask do),
/// two closures in [`FnController`], or implement it.
pub trait Controller {
    /// `pî(x)` at the state `x = [q; p_ts]` (length 9).
    ///
    /// # Errors
    /// Whatever the policy reports; the rollout stops with [`Error::Controller`].
    fn policy(&self, x: &[f64]) -> Result<[f64; DOF], ControllerError>;

    /// `N̂(x) v` at the state `x`, given the frame Jacobian `J(q)` there (9 x 7,
    /// row-major, the data files' `jacobian`).
    ///
    /// # Errors
    /// Whatever the projector reports; the rollout stops with [`Error::Controller`].
    fn project(
        &self,
        x: &[f64],
        jacobian: &[f64],
        v: &[f64; DOF],
    ) -> Result<[f64; DOF], ControllerError>;
}

/// A [`Controller`] from two closures: `policy(x)` and `projector(x, jacobian, v)`.
#[derive(Debug, Clone, Copy)]
pub struct FnController<P, N> {
    /// `pî(x)`.
    pub policy: P,
    /// `N̂(x) v` from the state, the frame Jacobian and `v`.
    pub projector: N,
}

impl<P, N> Controller for FnController<P, N>
where
    P: Fn(&[f64]) -> Result<[f64; DOF], ControllerError>,
    N: Fn(&[f64], &[f64], &[f64; DOF]) -> Result<[f64; DOF], ControllerError>,
{
    fn policy(&self, x: &[f64]) -> Result<[f64; DOF], ControllerError> {
        (self.policy)(x)
    }

    fn project(
        &self,
        x: &[f64],
        jacobian: &[f64],
        v: &[f64; DOF],
    ) -> Result<[f64; DOF], ControllerError> {
        (self.projector)(x, jacobian, v)
    }
}

/// A [`Controller`] from the learners' in-place calls: `policy(x, out)` as
/// `nullspace_policy::Policy::predict_into` takes it, and `projector(J, v, out)` as
/// `nullspace_constraints`' `project_into` does, with `J` the `9 x 7` frame Jacobian.
/// Their errors become [`ControllerError`]s.
#[derive(Debug, Clone, Copy)]
pub struct LearnedController<P, N> {
    /// Writes `pî(x)` into `out`.
    pub policy: P,
    /// Writes `N̂ v` at the frame Jacobian `J` into `out`.
    pub projector: N,
}

impl<P, N, E, F> Controller for LearnedController<P, N>
where
    P: Fn(&[f64], &mut [f64]) -> Result<(), E>,
    N: Fn(MatRef<'_, f64>, &[f64], &mut [f64]) -> Result<(), F>,
    E: Into<ControllerError>,
    F: Into<ControllerError>,
{
    fn policy(&self, x: &[f64]) -> Result<[f64; DOF], ControllerError> {
        let mut out = [0.0; DOF];
        (self.policy)(x, &mut out).map_err(Into::into)?;
        Ok(out)
    }

    fn project(
        &self,
        _x: &[f64],
        jacobian: &[f64],
        v: &[f64; DOF],
    ) -> Result<[f64; DOF], ControllerError> {
        let mut out = [0.0; DOF];
        let j = MatRef::from_row_major_slice(jacobian, TASK_ROWS, DOF);
        (self.projector)(j, v, &mut out).map_err(Into::into)?;
        Ok(out)
    }
}

/// Constants of a rollout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RolloutConfig {
    /// Length (s). Default 8: longer than the longest default demonstration (7 s), so a
    /// policy that wipes at a person's rate sweeps more than two revolutions.
    pub duration: f64,
    /// Runge-Kutta step (s); also the spacing of the returned path. Default 0.01, the
    /// demonstrations' sampling period.
    pub step: f64,
    /// Task gain `K` of the contact term `b = -K te` (1/s). Default 5, as the
    /// demonstrations.
    pub task_gain: f64,
    /// Stop when a joint leaves its position limits (a real robot would). Default true.
    pub stop_at_joint_limits: bool,
}

impl Default for RolloutConfig {
    fn default() -> Self {
        Self { duration: 8.0, step: 0.01, task_gain: 5.0, stop_at_joint_limits: true }
    }
}

impl RolloutConfig {
    /// Checks every field; [`rollout`] calls it first.
    ///
    /// # Errors
    /// [`Error::InvalidRolloutConfig`] naming the first bad field.
    pub fn check(&self) -> Result<(), Error> {
        let bad = |field: &'static str, value: f64, reason: &'static str| {
            Err(Error::InvalidRolloutConfig { field, value: format!("{value:?}"), reason })
        };
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 3600.0) {
            return bad("duration", self.duration, "must be in (0, 3600] s");
        }
        if !(self.step.is_finite() && self.step > 0.0 && self.step <= self.duration) {
            return bad("step", self.step, "must be finite, > 0 and at most the duration");
        }
        if self.duration / self.step > 1e7 {
            return bad("step", self.step, "more than 1e7 steps");
        }
        if !(self.task_gain.is_finite() && self.task_gain >= 0.0) {
            return bad("task_gain", self.task_gain, "must be finite and >= 0");
        }
        Ok(())
    }
}

/// Where a rollout starts: the state and the true surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutStart {
    /// Start configuration `q0`.
    pub q: [f64; DOF],
    /// The wiping centre `c` (base frame), fixed for the whole rollout.
    pub centre: [f64; 3],
    /// The true surface (unit normal and a point).
    pub surface: Surface,
}

impl RolloutStart {
    /// The start of a recorded state `x = [q; p_ts]` (length 9): the centre is where
    /// `p_ts` puts it, `c = p_ee + p_ts[0] x_ee + p_ts[1] y_ee`. The surface has the given
    /// unit `normal` and passes through the start's tip unless `point` is given.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] for a state that is not 9 long,
    /// [`Error::InvalidRequest`] for a non-finite state or a normal that is not unit,
    /// [`Error::Kinematics`] if the chain rejects `q`.
    pub fn from_state(
        chain: &Chain,
        x: &[f64],
        normal: [f64; 3],
        point: Option<[f64; 3]>,
    ) -> Result<Self, Error> {
        if x.len() != STATE_DIM {
            return Err(Error::DimensionMismatch {
                what: "start state x",
                expected: STATE_DIM,
                found: x.len(),
            });
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(Error::InvalidRequest {
                what: "start state x",
                value: format!("x[{i}] = {}", x[i]),
                reason: "must be finite",
            });
        }
        check_normal(normal)?;
        let mut q = [0.0; DOF];
        q.copy_from_slice(&x[..DOF]);
        let mut jac = Jacobians::new(DOF);
        chain.jacobians_into(&q, &mut jac)?;
        let frame = EeFrame::from_jacobians(&jac)?;
        let (a, b) = (x[DOF], x[DOF + 1]);
        let centre =
            [0, 1, 2].map(|k| frame.position[k] + a * frame.axes[0][k] + b * frame.axes[1][k]);
        Ok(Self { q, centre, surface: Surface { normal, point: point.unwrap_or(frame.position) } })
    }
}

fn check_normal(normal: [f64; 3]) -> Result<(), Error> {
    let len = norm3(normal);
    if !(len.is_finite() && (len - 1.0).abs() < 1e-6) {
        return Err(Error::InvalidRequest {
            what: "surface normal",
            value: format!("{normal:?}"),
            reason: "must be a finite unit vector",
        });
    }
    Ok(())
}

/// Distance to the surface, swept angle and radius of a tip path (SPEC section 8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PathMetrics {
    /// Largest `|n^T (p_ee - p_s)|` over the path (m).
    pub surface_distance: f64,
    /// Unwrapped angle (rad) the tip swept about the centre, measured in the surface
    /// plane (signed: positive counter-clockwise about `n`).
    pub swept_angle: f64,
    /// Mean distance (m) of the tip from the centre.
    pub radius: f64,
}

impl PathMetrics {
    /// Whole revolutions swept, `|swept_angle| / 2 pi`.
    pub fn revolutions(&self) -> f64 {
        self.swept_angle.abs() / std::f64::consts::TAU
    }
}

/// [`PathMetrics`] of tip positions `tip` (base frame) about `centre`: one centre for the
/// whole path, or one per tip position (a person's drifting centre).
///
/// # Errors
/// [`Error::InvalidRequest`] for an empty path, non-finite positions or a normal that is
/// not unit; [`Error::DimensionMismatch`] when `centre` has neither 1 nor `tip.len()`
/// entries.
pub fn path_metrics(
    tip: &[[f64; 3]],
    centre: &[[f64; 3]],
    surface: &Surface,
) -> Result<PathMetrics, Error> {
    if tip.is_empty() {
        return Err(Error::InvalidRequest {
            what: "tip path",
            value: "0 positions".into(),
            reason: "needs at least one position",
        });
    }
    if centre.len() != 1 && centre.len() != tip.len() {
        return Err(Error::DimensionMismatch {
            what: "centre path",
            expected: tip.len(),
            found: centre.len(),
        });
    }
    check_normal(surface.normal)?;
    let finite = |p: &[[f64; 3]]| p.iter().flatten().all(|v| v.is_finite());
    if !finite(tip) || !finite(centre) || !surface.point.iter().all(|v| v.is_finite()) {
        return Err(Error::InvalidRequest {
            what: "tip path",
            value: "non-finite position".into(),
            reason: "positions, centres and the surface point must be finite",
        });
    }
    let (e1, e2) = surface_basis(surface.normal);
    let mut m = PathMetrics { surface_distance: 0.0, swept_angle: 0.0, radius: 0.0 };
    let mut last: Option<f64> = None;
    for (i, p) in tip.iter().enumerate() {
        let c = centre[if centre.len() == 1 { 0 } else { i }];
        m.surface_distance =
            m.surface_distance.max(dot(&surface.normal, &sub3(*p, surface.point)).abs());
        let rel = sub3(*p, c);
        m.radius += norm3(rel) / tip.len() as f64;
        let angle = dot(&e2, &rel).atan2(dot(&e1, &rel));
        if let Some(prev) = last {
            let mut d = angle - prev;
            d -= std::f64::consts::TAU * (d / std::f64::consts::TAU).round();
            m.swept_angle += d;
        }
        last = Some(angle);
    }
    Ok(m)
}

impl Demonstration {
    /// [`PathMetrics`] of the demonstration's true tip path about the person's drifting
    /// centre (what a rollout is compared with).
    ///
    /// # Errors
    /// As [`path_metrics`] (an empty demonstration).
    pub fn metrics(&self) -> Result<PathMetrics, Error> {
        path_metrics(&self.tip_path, &self.centre_path, &self.surface)
    }
}

/// One closed-loop rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// Time (s) of each path entry, from 0 in steps of [`RolloutConfig::step`].
    pub t: Vec<f64>,
    /// Configuration at each time.
    pub q: Vec<[f64; DOF]>,
    /// Tip position (base frame) at each time.
    pub tip_path: Vec<[f64; 3]>,
    /// The judged quantities of the path (about the fixed centre).
    pub metrics: PathMetrics,
    /// Why the rollout stopped before [`RolloutConfig::duration`], if it did:
    /// [`Rejection::JointLimit`], or [`Rejection::NearSingularity`] when the true `A`
    /// loses rank or the state stops being finite.
    pub stopped: Option<Rejection>,
}

/// Runs `controller` in closed loop from `start` under the true surface of `start`, with
/// `chain` (7 revolute joints with limits, as the demonstrations).
///
/// # Errors
/// [`Error::InvalidRolloutConfig`], [`Error::UnsuitableRobot`], [`Error::InvalidRequest`]
/// for a non-finite start or a normal that is not unit, [`Error::Controller`] when the
/// policy or the projector fails or returns a non-finite velocity (naming which and the
/// step), [`Error::Kinematics`].
///
/// # Example
/// ```
/// use nullspace_kinematics::Chain;
/// use nullspace_sim::{rollout, Controller, FnController, RolloutConfig, RolloutStart, Surface};
///
/// let chain = Chain::lwr4();
/// let q = [0.0, -0.6, 0.0, 1.45, 0.0, -1.1, 0.0];
/// // A policy that does nothing, and no contact term: the tool stays where it is.
/// let still = FnController {
///     policy: |_x: &[f64]| Ok([0.0; 7]),
///     projector: |_x: &[f64], _j: &[f64], v: &[f64; 7]| Ok(*v),
/// };
/// let x = [q.as_slice(), &[0.04, 0.0]].concat();
/// let start = RolloutStart::from_state(&chain, &x, [0.0, 0.0, 1.0], None)?;
/// let config = RolloutConfig { duration: 0.5, task_gain: 0.0, ..RolloutConfig::default() };
/// let r = rollout(&chain, &start, &still, &config)?;
/// assert_eq!(r.t.len(), 51);
/// assert!(r.metrics.swept_angle.abs() < 1e-9 && r.metrics.surface_distance < 1e-12);
/// assert!((r.metrics.radius - 0.04).abs() < 1e-9);
/// assert_eq!(r.stopped, None);
/// # Ok::<(), nullspace_sim::Error>(())
/// ```
pub fn rollout(
    chain: &Chain,
    start: &RolloutStart,
    controller: &dyn Controller,
    config: &RolloutConfig,
) -> Result<Rollout, Error> {
    config.check()?;
    let limits = JointLimits::of(chain)?;
    check_normal(start.surface.normal)?;
    let all_finite = start.q.iter().chain(&start.centre).chain(&start.surface.point);
    if let Some(v) = all_finite.into_iter().find(|v| !v.is_finite()) {
        return Err(Error::InvalidRequest {
            what: "rollout start",
            value: v.to_string(),
            reason: "configuration, centre and surface point must be finite",
        });
    }
    let steps = (config.duration / config.step).round() as usize;
    let mut sys =
        System { chain, start, controller, task_gain: config.task_gain, jac: Jacobians::new(DOF) };
    let mut out = Rollout {
        t: Vec::with_capacity(steps + 1),
        q: Vec::with_capacity(steps + 1),
        tip_path: Vec::with_capacity(steps + 1),
        metrics: PathMetrics { surface_distance: 0.0, swept_angle: 0.0, radius: 0.0 },
        stopped: None,
    };
    let mut q = start.q;
    let h = config.step;
    for k in 0..=steps {
        let outside = (0..DOF).any(|i| q[i] < limits.lower[i] || q[i] > limits.upper[i]);
        if config.stop_at_joint_limits && outside {
            out.stopped = Some(Rejection::JointLimit);
            break;
        }
        let Some((v1, tip)) = sys.velocity(&q, k)? else {
            out.stopped = Some(Rejection::NearSingularity);
            break;
        };
        out.t.push(k as f64 * h);
        out.q.push(q);
        out.tip_path.push(tip);
        if k == steps {
            break;
        }
        let stage = |d: &[f64; DOF], s: f64| -> [f64; DOF] {
            let mut o = q;
            o.iter_mut().zip(d).for_each(|(o, d)| *o += s * d);
            o
        };
        let Some((v2, _)) = sys.velocity(&stage(&v1, 0.5 * h), k)? else {
            out.stopped = Some(Rejection::NearSingularity);
            break;
        };
        let Some((v3, _)) = sys.velocity(&stage(&v2, 0.5 * h), k)? else {
            out.stopped = Some(Rejection::NearSingularity);
            break;
        };
        let Some((v4, _)) = sys.velocity(&stage(&v3, h), k)? else {
            out.stopped = Some(Rejection::NearSingularity);
            break;
        };
        for i in 0..DOF {
            q[i] += h / 6.0 * (v1[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]);
        }
        if q.iter().any(|v| !v.is_finite()) {
            out.stopped = Some(Rejection::NearSingularity);
            break;
        }
    }
    // The start itself is always evaluated: an empty path means the start was unusable.
    if out.tip_path.is_empty() {
        return Err(Error::InvalidRequest {
            what: "rollout start",
            value: format!("{:?}", start.q),
            reason: match out.stopped {
                Some(Rejection::JointLimit) => "outside the joint limits",
                _ => "the surface constraint A is singular there",
            },
        });
    }
    out.metrics = path_metrics(&out.tip_path, &[start.centre], &start.surface)?;
    Ok(out)
}

/// `qdot` at a configuration and the tip position there.
type Evaluation = ([f64; DOF], [f64; 3]);

/// The closed-loop vector field and its buffers.
struct System<'a> {
    chain: &'a Chain,
    start: &'a RolloutStart,
    controller: &'a dyn Controller,
    task_gain: f64,
    jac: Jacobians,
}

impl System<'_> {
    /// `qdot = A^+ (-K te) + N̂ pî` at `q` and the tip there; `None` where the true `A` is
    /// singular.
    fn velocity(&mut self, q: &[f64; DOF], step: usize) -> Result<Option<Evaluation>, Error> {
        self.chain.jacobians_into(q, &mut self.jac)?;
        let frame = EeFrame::from_jacobians(&self.jac)?;
        let p_ts = frame.centre_in_plane(&self.start.centre);
        let mut x = [0.0; STATE_DIM];
        x[..DOF].copy_from_slice(q);
        x[DOF..].copy_from_slice(&p_ts);
        let wrap = |what: &'static str| {
            move |source: ControllerError| Error::Controller { what, step, source }
        };
        let pi_hat = self.controller.policy(&x).map_err(wrap("policy"))?;
        let jacobian = self.jac.frame();
        debug_assert_eq!(jacobian.len(), TASK_ROWS * DOF);
        let projected =
            self.controller.project(&x, jacobian, &pi_hat).map_err(wrap("projector"))?;
        for (what, v) in [("policy", &pi_hat), ("projector", &projected)] {
            if v.iter().any(|v| !v.is_finite()) {
                return Err(Error::Controller { what, step, source: "non-finite velocity".into() });
            }
        }
        let surface = &self.start.surface;
        let a = surface.constraint_matrix(&frame);
        let te = surface.task_error(&frame);
        let k = self.task_gain;
        let Ok(mut v) = pinv_apply(&a, &[-k * te[0], -k * te[1], -k * te[2]], "A") else {
            return Ok(None);
        };
        v.iter_mut().zip(&projected).for_each(|(v, p)| *v += p);
        Ok(Some((v, frame.position)))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::{generate_demonstrations, DemonstrationConfig, WipingConfig, WipingPolicy};

    /// The demonstrations' ground truth as a controller: the person's policy at a fixed
    /// radius and rate, projected by the true surface.
    struct Truth<'a> {
        chain: &'a Chain,
        policy: WipingPolicy,
        surface: Surface,
    }

    impl Controller for Truth<'_> {
        fn policy(&self, x: &[f64]) -> Result<[f64; DOF], ControllerError> {
            let mut jac = Jacobians::new(DOF);
            Ok(self.policy.evaluate(self.chain, x, &mut jac)?)
        }
        fn project(
            &self,
            x: &[f64],
            _jacobian: &[f64],
            v: &[f64; DOF],
        ) -> Result<[f64; DOF], ControllerError> {
            let mut jac = Jacobians::new(DOF);
            let mut q = [0.0; DOF];
            q.copy_from_slice(&x[..DOF]);
            self.chain.jacobians_into(&q, &mut jac)?;
            Ok(self.surface.project(&EeFrame::from_jacobians(&jac)?, v)?)
        }
    }

    /// Demonstrations without drift, residual or encoder noise at one radius and rate, so
    /// that the true policy at that radius and rate is the person's.
    fn steady() -> (DemonstrationConfig, crate::Demonstrations) {
        let rate = std::f64::consts::TAU / 2.5;
        let config = DemonstrationConfig {
            orientations: 2,
            repeats: 2,
            duration: [3.0, 4.0],
            radius: [0.04, 0.04],
            angular_rate: [rate, rate],
            radius_drift: 0.0,
            rate_drift: 0.0,
            centre_drift: 0.0,
            residual: 0.0,
            encoder_noise: 0.0,
            ..DemonstrationConfig::default()
        };
        let demos = generate_demonstrations(&config, &Chain::lwr4(), 5, &|| {}).unwrap();
        (config, demos)
    }

    #[test]
    fn true_policy_and_projector_reproduce_the_demonstrations() {
        let chain = Chain::lwr4();
        let (config, demos) = steady();
        let wiping = WipingConfig {
            radius: config.radius[0],
            angular_rate: config.angular_rate[0],
            ..config.wiping()
        };
        let policy = WipingPolicy::new(&wiping).unwrap();
        for d in &demos.demonstrations {
            let x = demos.dataset.x.row(d.first_sample);
            let start =
                RolloutStart::from_state(&chain, x, d.surface.normal, Some(d.surface.point))
                    .unwrap();
            // The start's centre is the person's.
            assert!(norm3(sub3(start.centre, d.centre_path[0])) < 1e-9);
            let truth = Truth { chain: &chain, policy, surface: d.surface };
            let rc = RolloutConfig {
                duration: (d.samples - 1) as f64 / config.rate,
                step: 1.0 / config.rate,
                ..RolloutConfig::default()
            };
            let r = rollout(&chain, &start, &truth, &rc).unwrap();
            assert_eq!(r.stopped, None);
            assert_eq!(r.tip_path.len(), d.samples);
            let m = d.metrics().unwrap();
            let got = r.metrics;
            assert!(
                (got.swept_angle - m.swept_angle).abs() < 0.01 * m.swept_angle.abs(),
                "swept {} vs {}",
                got.swept_angle,
                m.swept_angle
            );
            assert!((got.radius - m.radius).abs() < 0.01 * m.radius, "{got:?} vs {m:?}");
            // Contact is kept: within a tenth of a millimetre.
            assert!(got.surface_distance < 1e-4, "{got:?}");
            // And the demonstration does wipe: the tilt rows of `A` take part of the
            // policy's motion away, so it sweeps less than `w T`, but more than the
            // simulator's acceptance bound.
            let nominal = config.angular_rate[0] * rc.duration;
            assert!(m.swept_angle.abs() > config.min_sweep_fraction * nominal, "{m:?}");
        }
    }

    #[test]
    fn a_projector_that_leaks_into_the_constraint_leaves_the_surface() {
        // With N̂ = I the policy's normal component pushes the tool off the plane and the
        // contact term only partly pulls it back: the distance metric must see it.
        let chain = Chain::lwr4();
        let (config, demos) = steady();
        let wiping =
            WipingConfig { radius: 0.04, angular_rate: config.angular_rate[0], ..config.wiping() };
        let policy = WipingPolicy::new(&wiping).unwrap();
        let d = &demos.demonstrations[0];
        let start = RolloutStart::from_state(
            &chain,
            demos.dataset.x.row(d.first_sample),
            d.surface.normal,
            None,
        )
        .unwrap();
        let truth = Truth { chain: &chain, policy, surface: d.surface };
        let leaky = FnController {
            policy: |x: &[f64]| truth.policy(x),
            projector: |_x: &[f64], _j: &[f64], v: &[f64; DOF]| Ok(*v),
        };
        let rc = RolloutConfig { duration: 3.0, ..RolloutConfig::default() };
        let good = rollout(&chain, &start, &truth, &rc).unwrap();
        let bad = rollout(&chain, &start, &leaky, &rc).unwrap();
        assert!(
            bad.metrics.surface_distance > 10.0 * good.metrics.surface_distance.max(1e-6),
            "{:?} {:?}",
            bad.metrics,
            good.metrics
        );
    }

    #[test]
    fn metrics_of_a_circle() {
        let surface = Surface { normal: [0.0, 0.0, 1.0], point: [0.0, 0.0, 0.1] };
        let tip: Vec<[f64; 3]> = (0..=200)
            .map(|k| {
                let a = -3.0 * std::f64::consts::PI * k as f64 / 200.0;
                [1.0 + 0.05 * a.cos(), 0.05 * a.sin(), 0.1 + 0.002 * (k % 2) as f64]
            })
            .collect();
        let m = path_metrics(&tip, &[[1.0, 0.0, 0.1]], &surface).unwrap();
        assert!((m.swept_angle + 3.0 * std::f64::consts::PI).abs() < 1e-9, "{m:?}");
        assert!((m.revolutions() - 1.5).abs() < 1e-9);
        assert!((m.surface_distance - 0.002).abs() < 1e-12);
        assert!(
            (m.radius - (0.05f64 * 0.05 + 0.5 * 0.002 * 0.002 * 200.0 / 201.0).sqrt()).abs() < 1e-4
        );
    }

    #[test]
    fn a_learned_controller_is_its_closures_on_the_row_major_jacobian() {
        let chain = Chain::lwr4();
        let q = [0.0, -0.6, 0.0, 1.45, 0.0, -1.1, 0.0];
        let x = [q.as_slice(), &[0.04, 0.0]].concat();
        let start = RolloutStart::from_state(&chain, &x, [0.0, 0.0, 1.0], None).unwrap();
        // The same arithmetic in both: the same rollout, step by step.
        let drift = |x: &[f64]| [0, 1, 2, 3, 4, 5, 6].map(|k| 0.05 * (x[k] + k as f64).sin());
        let off_first_row = |j: &[f64], v: &[f64], out: &mut [f64]| {
            let row = &j[..DOF];
            let inner = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
            let along = inner(row, v) / inner(row, row);
            for (o, (v, r)) in out.iter_mut().zip(v.iter().zip(row)) {
                *o = v - along * r;
            }
        };
        let closures = FnController {
            policy: |x: &[f64]| Ok(drift(x)),
            projector: |_x: &[f64], j: &[f64], v: &[f64; DOF]| {
                let mut out = [0.0; DOF];
                off_first_row(j, v, &mut out);
                Ok(out)
            },
        };
        let learned = LearnedController {
            policy: |x: &[f64], out: &mut [f64]| {
                out.copy_from_slice(&drift(x));
                Ok::<(), std::io::Error>(())
            },
            projector: |j: MatRef<'_, f64>, v: &[f64], out: &mut [f64]| {
                let row_major: Vec<f64> =
                    (0..j.nrows()).flat_map(|r| (0..j.ncols()).map(move |c| j[(r, c)])).collect();
                off_first_row(&row_major, v, out);
                Ok::<(), std::io::Error>(())
            },
        };
        let short = RolloutConfig { duration: 0.2, ..RolloutConfig::default() };
        let a = rollout(&chain, &start, &closures, &short).unwrap();
        let b = rollout(&chain, &start, &learned, &short).unwrap();
        assert!(a.q.len() > 10 && a.q == b.q, "{} steps against {}", a.q.len(), b.q.len());
    }

    #[test]
    fn bad_inputs_are_named() {
        let chain = Chain::lwr4();
        let q = [0.0, -0.6, 0.0, 1.45, 0.0, -1.1, 0.0];
        let x = [q.as_slice(), &[0.04, 0.0]].concat();
        let up = [0.0, 0.0, 1.0];
        assert!(matches!(
            RolloutStart::from_state(&chain, &x[..8], up, None),
            Err(Error::DimensionMismatch { what: "start state x", expected: 9, found: 8 })
        ));
        let mut nan = x.clone();
        nan[8] = f64::NAN;
        assert!(matches!(
            RolloutStart::from_state(&chain, &nan, up, None),
            Err(Error::InvalidRequest { what: "start state x", .. })
        ));
        assert!(matches!(
            RolloutStart::from_state(&chain, &x, [0.0, 0.0, 2.0], None),
            Err(Error::InvalidRequest { what: "surface normal", .. })
        ));
        let start = RolloutStart::from_state(&chain, &x, up, None).unwrap();
        let still = FnController {
            policy: |_x: &[f64]| Ok([0.0; DOF]),
            projector: |_x: &[f64], _j: &[f64], v: &[f64; DOF]| Ok(*v),
        };
        for (field, config) in [
            ("duration", RolloutConfig { duration: 0.0, ..RolloutConfig::default() }),
            ("duration", RolloutConfig { duration: f64::NAN, ..RolloutConfig::default() }),
            ("step", RolloutConfig { step: -0.1, ..RolloutConfig::default() }),
            ("step", RolloutConfig { step: 20.0, ..RolloutConfig::default() }),
            ("task_gain", RolloutConfig { task_gain: -1.0, ..RolloutConfig::default() }),
        ] {
            let e = rollout(&chain, &start, &still, &config).unwrap_err();
            assert!(matches!(e, Error::InvalidRolloutConfig { field: f, .. } if f == field), "{e}");
        }
        let failing = FnController {
            policy: |_x: &[f64]| Err("no model here".into()),
            projector: |_x: &[f64], _j: &[f64], v: &[f64; DOF]| Ok(*v),
        };
        let e = rollout(&chain, &start, &failing, &RolloutConfig::default()).unwrap_err();
        assert!(matches!(e, Error::Controller { what: "policy", step: 0, .. }), "{e}");
        assert!(e.to_string().contains("no model here"), "{e}");
        // A learner's error reaches the rollout's.
        let failing_learner = LearnedController {
            policy: |_x: &[f64], _out: &mut [f64]| Err(std::io::Error::other("no model here")),
            projector: |_j: MatRef<'_, f64>, _v: &[f64], _out: &mut [f64]| {
                Ok::<(), std::io::Error>(())
            },
        };
        let e = rollout(&chain, &start, &failing_learner, &RolloutConfig::default()).unwrap_err();
        assert!(matches!(e, Error::Controller { what: "policy", step: 0, .. }), "{e}");
        assert!(e.to_string().contains("no model here"), "{e}");
        let nan_projector = FnController {
            policy: |_x: &[f64]| Ok([0.0; DOF]),
            projector: |_x: &[f64], _j: &[f64], _v: &[f64; DOF]| Ok([f64::NAN; DOF]),
        };
        let e = rollout(&chain, &start, &nan_projector, &RolloutConfig::default()).unwrap_err();
        assert!(matches!(e, Error::Controller { what: "projector", .. }), "{e}");
        let mut far = start;
        far.q[1] = 10.0;
        assert!(matches!(
            rollout(&chain, &far, &still, &RolloutConfig::default()),
            Err(Error::InvalidRequest { what: "rollout start", .. })
        ));
        let mut bad_normal = start;
        bad_normal.surface.normal = [0.0; 3];
        assert!(matches!(
            rollout(&chain, &bad_normal, &still, &RolloutConfig::default()),
            Err(Error::InvalidRequest { what: "surface normal", .. })
        ));
        assert!(matches!(
            path_metrics(&[[0.0; 3]; 3], &[[0.0; 3]; 2], &start.surface),
            Err(Error::DimensionMismatch { what: "centre path", expected: 3, found: 2 })
        ));
        assert!(matches!(
            path_metrics(&[], &[[0.0; 3]], &start.surface),
            Err(Error::InvalidRequest { what: "tip path", .. })
        ));
    }
}
