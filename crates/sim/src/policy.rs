//! The unconstrained wiping policy `pi(x)` (paper eq. 20-23).

use nullspace_kinematics::{Chain, Jacobians};

use crate::config::{JointTerms, WipingConfig};
use crate::frame::EeFrame;
use crate::linalg::{null_project, pinv_apply, DOF};
use crate::Error;

/// Dimension of the state `x = [q; p_ts]`.
pub const STATE_DIM: usize = DOF + 2;

/// The unconstrained wiping policy of eq. 20 with the joint-limit terms of eq. 21-23:
///
/// `pi(x) = J_xy(q)^+ R(theta_ts) (r/dt) [1 - cos(w dt) - K_r (1 - |p_ts|/r); sin(w dt)]`
/// `       + (joint terms: qdot7 -= K7 q7, qdot1 -= K3 (q1 - q3), qdot3 -= K1 (q3 - q1))`.
///
/// It depends on the state `x = [q; p_ts]` only (no time, no episode data): the
/// centre's position in the end-effector x-y plane `p_ts` carries everything the policy
/// needs to circle it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WipingPolicy {
    radius: f64,
    angular_rate: f64,
    dt: f64,
    radius_gain: f64,
    k1: f64,
    k3: f64,
    k7: f64,
    joint_terms: JointTerms,
}

impl WipingPolicy {
    /// The policy with the constants of `config`.
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] if `config.check()` fails.
    pub fn new(config: &WipingConfig) -> Result<Self, Error> {
        config.check()?;
        Ok(Self {
            radius: config.radius,
            angular_rate: config.angular_rate,
            dt: config.dt,
            radius_gain: config.radius_gain,
            k1: config.k1,
            k3: config.k3,
            k7: config.k7,
            joint_terms: config.joint_terms,
        })
    }

    /// The same policy circling at radius `radius` and rate `angular_rate`: a person's
    /// momentary intent when both drift (the demonstrations' ground truth).
    pub(crate) fn with_circle(&self, radius: f64, angular_rate: f64) -> Self {
        Self { radius, angular_rate, ..*self }
    }

    /// The end-effector-frame tip velocity of eq. 20 (the terms right of `J_xy^+`).
    ///
    /// With `e = p_ts / |p_ts|` (towards the centre) and `e_perp` its left normal, this is
    /// `(r/dt) [(1 - cos(w dt) - K_r (1 - |p_ts|/r)) e + sin(w dt) e_perp]`: on the circle
    /// (`|p_ts| = r`) one step `dt` moves the tip along a chord of angle `w dt`, and off the
    /// circle the `K_r` term removes a fraction `K_r` of the radius error per step.
    pub fn tip_velocity(&self, p_ts: [f64; 2]) -> [f64; 2] {
        let dist = p_ts[0].hypot(p_ts[1]);
        let theta = p_ts[1].atan2(p_ts[0]);
        let wdt = self.angular_rate * self.dt;
        let scale = self.radius / self.dt;
        let radial = scale * (1.0 - wdt.cos() - self.radius_gain * (1.0 - dist / self.radius));
        let tangential = scale * wdt.sin();
        let (s, c) = theta.sin_cos();
        [c * radial - s * tangential, s * radial + c * tangential]
    }

    /// The joint-limit velocities of eq. 21-23 at `q`.
    pub fn joint_limit_velocity(&self, q: &[f64; DOF]) -> [f64; DOF] {
        let mut v = [0.0; DOF];
        v[0] = -self.k3 * (q[0] - q[2]);
        v[2] = -self.k1 * (q[2] - q[0]);
        v[6] = -self.k7 * q[6];
        v
    }

    /// `pi(x)` from the state and the end-effector frame already computed at `q`.
    ///
    /// # Errors
    /// [`Error::Singular`] when `J_xy` loses rank.
    pub fn evaluate_at(
        &self,
        q: &[f64; DOF],
        p_ts: [f64; 2],
        frame: &EeFrame,
    ) -> Result<[f64; DOF], Error> {
        let jxy = frame.wiping_jacobian();
        let mut pi = pinv_apply(&jxy, &self.tip_velocity(p_ts), "J_xy")?;
        let mut jl = self.joint_limit_velocity(q);
        if self.joint_terms == JointTerms::WipingNullSpace {
            jl = null_project(&jxy, &jl, "J_xy")?;
        }
        for (p, j) in pi.iter_mut().zip(jl) {
            *p += j;
        }
        Ok(pi)
    }

    /// `pi(x)` for a state `x = [q; p_ts]` (length 9), computing the kinematics with
    /// `chain` into the caller's buffer `jac` (no allocation).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] for a wrong state length, [`Error::Kinematics`] if the
    /// chain rejects `q`, [`Error::Singular`] when `J_xy` loses rank.
    pub fn evaluate(
        &self,
        chain: &Chain,
        x: &[f64],
        jac: &mut Jacobians,
    ) -> Result<[f64; DOF], Error> {
        if x.len() != STATE_DIM {
            return Err(Error::DimensionMismatch {
                what: "state x",
                expected: STATE_DIM,
                found: x.len(),
            });
        }
        let mut q = [0.0; DOF];
        q.copy_from_slice(&x[..DOF]);
        chain.jacobians_into(&q, jac)?;
        let frame = EeFrame::from_jacobians(jac)?;
        self.evaluate_at(&q, [x[DOF], x[DOF + 1]], &frame)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn policy() -> WipingPolicy {
        WipingPolicy::new(&WipingConfig::default()).unwrap()
    }

    proptest! {
        #[test]
        fn on_the_circle_one_step_stays_on_it(theta in -3.2f64..3.2) {
            let p = policy();
            let r = WipingConfig::default().radius;
            let dt = WipingConfig::default().dt;
            let pts = [r * theta.cos(), r * theta.sin()];
            let v = p.tip_velocity(pts);
            // The centre as seen from the tip after one step (frame not rotating).
            let next = [pts[0] - dt * v[0], pts[1] - dt * v[1]];
            prop_assert!((next[0].hypot(next[1]) - r).abs() < 1e-15);
            // The chord turns by exactly w dt around the centre.
            let turned = (pts[0] * next[1] - pts[1] * next[0]).atan2(pts[0] * next[0] + pts[1] * next[1]);
            let wdt = WipingConfig::default().angular_rate * dt;
            prop_assert!((turned + wdt).abs() < 1e-12, "turned {turned}, w dt {wdt}");
            // Mostly tangential: radial share is tan(w dt / 2).
            let radial = (v[0] * pts[0] + v[1] * pts[1]) / r;
            let tangential = (-v[0] * pts[1] + v[1] * pts[0]) / r;
            prop_assert!(tangential > 0.0);
            prop_assert!((radial / tangential - (wdt / 2.0).tan()).abs() < 1e-12);
        }

        #[test]
        fn radius_error_shrinks_by_the_gain(theta in -3.2f64..3.2, scale in 0.5f64..1.5) {
            let cfg = WipingConfig::default();
            let p = policy();
            let d = cfg.radius * scale;
            let pts = [d * theta.cos(), d * theta.sin()];
            let v = p.tip_velocity(pts);
            let next = [pts[0] - cfg.dt * v[0], pts[1] - cfg.dt * v[1]];
            let before = (d - cfg.radius).abs();
            let after = (next[0].hypot(next[1]) - cfg.radius).abs();
            prop_assert!(after <= (1.0 - cfg.radius_gain) * before + 1e-3 * cfg.radius);
        }
    }

    #[test]
    fn wiping_term_realises_the_tip_velocity() {
        let chain = Chain::iiwa7();
        let mut jac = Jacobians::new(DOF);
        let q = [0.3, 0.7, -0.2, -1.3, 0.4, 1.0, 0.8];
        chain.jacobians_into(&q, &mut jac).unwrap();
        let frame = EeFrame::from_jacobians(&jac).unwrap();
        let jxy = frame.wiping_jacobian();
        let pts = [0.03, -0.02];
        for terms in [JointTerms::Added, JointTerms::WipingNullSpace] {
            let cfg = WipingConfig { joint_terms: terms, ..WipingConfig::default() };
            let p = WipingPolicy::new(&cfg).unwrap();
            let pi = p.evaluate_at(&q, pts, &frame).unwrap();
            let v = p.tip_velocity(pts);
            let jl = p.joint_limit_velocity(&q);
            for (r, row) in jxy.iter().enumerate() {
                let tip = crate::linalg::dot(row, &pi);
                let extra = match terms {
                    JointTerms::Added => crate::linalg::dot(row, &jl),
                    JointTerms::WipingNullSpace => 0.0,
                };
                assert!((tip - v[r] - extra).abs() < 1e-12, "{terms:?} row {r}");
            }
            // Same answer through the state-only entry point.
            let x = [q.as_slice(), &pts].concat();
            assert_eq!(p.evaluate(&chain, &x, &mut jac).unwrap(), pi);
            assert!(matches!(
                p.evaluate(&chain, &x[..8], &mut jac),
                Err(Error::DimensionMismatch { what: "state x", .. })
            ));
        }
    }

    #[test]
    fn joint_terms_follow_eq_21_to_23() {
        let cfg = WipingConfig { k1: 0.1, k3: 0.3, k7: 0.7, ..WipingConfig::default() };
        let p = WipingPolicy::new(&cfg).unwrap();
        let v = p.joint_limit_velocity(&[0.5, 9.0, -0.5, 9.0, 9.0, 9.0, 2.0]);
        assert_eq!(v, [-0.3, 0.0, -0.1 * -1.0, 0.0, 0.0, 0.0, -1.4]);
    }

    #[test]
    fn invalid_config_is_rejected() {
        let cfg = WipingConfig { dt: -1.0, ..WipingConfig::default() };
        assert!(matches!(WipingPolicy::new(&cfg), Err(Error::InvalidConfig { field: "dt", .. })));
    }
}
