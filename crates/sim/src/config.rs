//! The simulator's constants: every gain, rate and tolerance of the wiping task, with
//! the defaults documented in `docs/simulator.md`.

use serde::{Deserialize, Serialize};

use crate::Error;

/// How the joint-limit terms of eq. 21-23 enter the unconstrained policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum JointTerms {
    /// Added to the joint velocities as written in eq. 21-23, `pi = J_xy^+ v + qdot_jl`
    /// (the default, faithful to the paper).
    #[default]
    Added,
    /// Projected into the null space of `J_xy` before being added,
    /// `pi = J_xy^+ v + (I - J_xy^+ J_xy) qdot_jl`, so that before the constraint's
    /// projection they do not move the tip.
    WipingNullSpace,
}

/// Constants of the wiping simulator (paper Section V-A, eq. 20-29).
///
/// The paper does not state its constants; the defaults below make every accepted
/// trajectory a circle of radius [`radius`](Self::radius) on the surface (see
/// `docs/simulator.md` for the reasoning and the measured tolerances).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WipingConfig {
    /// Task gain `K` of `b = -K te` (1/s). Default 5, as a peer generator uses; at 30 Hz
    /// it removes 1/6 of the task error per step.
    pub task_gain: f64,
    /// Radius gain `K_r` of eq. 20 (dimensionless, per step). Default 1: before the
    /// constraint's projection the commanded step removes the whole radius error (dead
    /// beat); the projection `N` shrinks it, so the effective per-step gain stays in
    /// (0, 1] and never overshoots (stable for `0 < K_r < 2`).
    pub radius_gain: f64,
    /// Gain `K1` of eq. 23, `qdot3 -= K1 (q3 - q1)` (1/s). Default 0.1.
    pub k1: f64,
    /// Gain `K3` of eq. 22, `qdot1 -= K3 (q1 - q3)` (1/s). Default 0.1.
    pub k3: f64,
    /// Gain `K7` of eq. 21, `qdot7 -= K7 q7` (1/s). Default 0.1.
    pub k7: f64,
    /// How the joint-limit terms are combined with the wiping term.
    pub joint_terms: JointTerms,
    /// Wiping radius `r` (m). Default 0.04, the middle of a peer generator's
    /// [0.03, 0.05] m. It is fixed for a data set: a per-episode radius would make the
    /// policy depend on something outside the state `x = [q; p_ts]`.
    pub radius: f64,
    /// Angular rate `w` of the circle (rad/s). Default `2 pi / 2.5`: one revolution in
    /// 2.5 s, two revolutions per 150-sample episode, tip speed `r w` = 0.1 m/s.
    pub angular_rate: f64,
    /// Time step `dt` (s): sampling time of eq. 20 and the Euler step `q += dt u`.
    /// Default 1/30 (30 Hz).
    pub dt: f64,
    /// Samples recorded per episode `P`. Default 150 (the paper's trajectories).
    pub points: usize,
    /// Nominal outward surface normal in the robot base frame (normalised on use).
    /// Default `[0, 0, 1]`: a table.
    pub nominal_normal: [f64; 3],
    /// Half-angle (rad) of the cone around [`nominal_normal`](Self::nominal_normal) in
    /// which each constraint set's normal is drawn uniformly (on the spherical cap).
    /// Default 0.5 rad (28.6 deg).
    pub cone_half_angle: f64,
    /// Noise fraction: each policy component gets additive Gaussian noise of standard
    /// deviation `noise |pi_i|`. Default 0 (noise-free); the paper uses 0.02 to 0.2.
    pub noise: f64,
    /// Centre of the start-configuration distribution (rad): a posture with the flange
    /// pointing down 0.6 m in front of the robot. Default `(0, 0.6, 0, -1.45, 0, 1.1, 0)`.
    pub start_nominal: [f64; 7],
    /// Half-width (rad) of the uniform start distribution around
    /// [`start_nominal`](Self::start_nominal), per joint. Default
    /// `(0.5, 0.3, 0.5, 0.3, 0.5, 0.3, 1.0)`.
    pub start_spread: [f64; 7],
    /// Margin (rad) kept from each joint's position limits when drawing a start, and the
    /// margin a settled start must still keep. Default 10 deg.
    pub limit_margin: f64,
    /// Maximum iterations of the controller that brings a start onto the surface.
    /// Default 200.
    pub settle_iterations: usize,
    /// Maximum attempts (start draws) per episode before giving up. Default 100.
    pub max_attempts: usize,
    /// A trajectory is rejected when the smallest singular value of the stacked 5 x 7
    /// matrix `[A; J_xy]` (constraint and wiping Jacobian) falls below this. Default 0.05
    /// (m/rad and 1/rad mixed; near a singularity it tends to 0).
    pub min_singular_value: f64,
    /// A trajectory is rejected when the tip's distance to the wiping centre leaves
    /// `r (1 +- radius_tolerance)`. Default 0.1.
    pub radius_tolerance: f64,
    /// A trajectory is rejected when a task-error component (m for the distance to the
    /// surface, and the tilt components `n^T x_ee`, `n^T y_ee`) exceeds this. Default
    /// 1e-3, ten times the largest value measured on the Table I set at the defaults
    /// (distance 6.9e-5 m, tilt 1.4e-4; `docs/simulator.md`).
    pub max_task_error: f64,
    /// A trajectory is rejected when the tip sweeps less than this fraction of the
    /// nominal angle `w (P - 1) dt` around the centre. Default 0.25 (half a revolution at
    /// the defaults: the constraint's projection slows the tip, so a full sweep of the
    /// nominal angle is rare).
    pub min_sweep_fraction: f64,
    /// Use the same start configuration `c` (and centre direction) for every constraint
    /// set, as in "100 random configurations, each under 4 constraints". A start that
    /// fails under one surface is redrawn for that episode only. Default true.
    pub share_configurations: bool,
}

impl Default for WipingConfig {
    fn default() -> Self {
        Self {
            task_gain: 5.0,
            radius_gain: 1.0,
            k1: 0.1,
            k3: 0.1,
            k7: 0.1,
            joint_terms: JointTerms::Added,
            radius: 0.04,
            angular_rate: 2.0 * std::f64::consts::PI / 2.5,
            dt: 1.0 / 30.0,
            points: 150,
            nominal_normal: [0.0, 0.0, 1.0],
            cone_half_angle: 0.5,
            noise: 0.0,
            start_nominal: [0.0, 0.6, 0.0, -1.45, 0.0, 1.1, 0.0],
            start_spread: [0.5, 0.3, 0.5, 0.3, 0.5, 0.3, 1.0],
            limit_margin: 10f64.to_radians(),
            settle_iterations: 200,
            max_attempts: 100,
            min_singular_value: 0.05,
            radius_tolerance: 0.1,
            max_task_error: 1e-3,
            min_sweep_fraction: 0.25,
            share_configurations: true,
        }
    }
}

fn bad(field: &'static str, value: impl std::fmt::Debug, reason: &'static str) -> Error {
    Error::InvalidConfig { field, value: format!("{value:?}"), reason }
}

fn positive(field: &'static str, v: f64) -> Result<(), Error> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, v, "must be finite and > 0"))
    }
}

fn non_negative(field: &'static str, v: f64) -> Result<(), Error> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, v, "must be finite and >= 0"))
    }
}

impl WipingConfig {
    /// Checks every field; [`generate`](crate::generate) calls it first.
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] naming the first bad field.
    pub fn check(&self) -> Result<(), Error> {
        positive("task_gain", self.task_gain)?;
        positive("dt", self.dt)?;
        if self.task_gain * self.dt >= 1.0 {
            return Err(bad(
                "task_gain",
                self.task_gain,
                "K dt must be < 1 for a stable Euler step",
            ));
        }
        if !(self.radius_gain.is_finite() && self.radius_gain > 0.0 && self.radius_gain < 2.0) {
            return Err(bad("radius_gain", self.radius_gain, "must be in (0, 2)"));
        }
        non_negative("k1", self.k1)?;
        non_negative("k3", self.k3)?;
        non_negative("k7", self.k7)?;
        if !(self.radius.is_finite() && self.radius >= 1e-3 && self.radius <= 0.3) {
            return Err(bad("radius", self.radius, "must be in [0.001, 0.3] m"));
        }
        positive("angular_rate", self.angular_rate)?;
        if self.angular_rate * self.dt >= std::f64::consts::FRAC_PI_2 {
            return Err(bad("angular_rate", self.angular_rate, "w dt must be < pi/2"));
        }
        if self.points < 2 {
            return Err(bad("points", self.points, "must be at least 2"));
        }
        let norm = self.nominal_normal.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm.is_finite() && norm > 1e-9) {
            return Err(bad(
                "nominal_normal",
                self.nominal_normal,
                "must be a finite non-zero vector",
            ));
        }
        if !(self.cone_half_angle.is_finite()
            && (0.0..=std::f64::consts::FRAC_PI_2).contains(&self.cone_half_angle))
        {
            return Err(bad("cone_half_angle", self.cone_half_angle, "must be in [0, pi/2] rad"));
        }
        if !(self.noise.is_finite() && (0.0..=1.0).contains(&self.noise)) {
            return Err(bad("noise", self.noise, "must be in [0, 1]"));
        }
        if self.start_nominal.iter().any(|v| !v.is_finite()) {
            return Err(bad("start_nominal", self.start_nominal, "must be finite"));
        }
        if self.start_spread.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(bad("start_spread", self.start_spread, "must be finite and >= 0"));
        }
        non_negative("limit_margin", self.limit_margin)?;
        if self.settle_iterations == 0 {
            return Err(bad("settle_iterations", self.settle_iterations, "must be at least 1"));
        }
        if self.max_attempts == 0 {
            return Err(bad("max_attempts", self.max_attempts, "must be at least 1"));
        }
        positive("min_singular_value", self.min_singular_value)?;
        positive("radius_tolerance", self.radius_tolerance)?;
        positive("max_task_error", self.max_task_error)?;
        if !(self.min_sweep_fraction.is_finite() && (0.0..=1.0).contains(&self.min_sweep_fraction))
        {
            return Err(bad("min_sweep_fraction", self.min_sweep_fraction, "must be in [0, 1]"));
        }
        Ok(())
    }

    /// The nominal normal, normalised.
    pub(crate) fn unit_nominal_normal(&self) -> [f64; 3] {
        crate::linalg::normalized(self.nominal_normal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid() {
        assert!(WipingConfig::default().check().is_ok());
    }

    #[test]
    fn bad_values_name_their_field() {
        type Mutation = Box<dyn Fn(&mut WipingConfig)>;
        let cases: Vec<(&str, Mutation)> = vec![
            ("dt", Box::new(|c| c.dt = 0.0)),
            ("dt", Box::new(|c| c.dt = f64::NAN)),
            ("task_gain", Box::new(|c| c.task_gain = 40.0)),
            ("radius_gain", Box::new(|c| c.radius_gain = 2.5)),
            ("k7", Box::new(|c| c.k7 = -1.0)),
            ("radius", Box::new(|c| c.radius = 0.0)),
            ("angular_rate", Box::new(|c| c.angular_rate = 100.0)),
            ("points", Box::new(|c| c.points = 1)),
            ("nominal_normal", Box::new(|c| c.nominal_normal = [0.0; 3])),
            ("cone_half_angle", Box::new(|c| c.cone_half_angle = 2.0)),
            ("noise", Box::new(|c| c.noise = -0.1)),
            ("start_spread", Box::new(|c| c.start_spread[3] = f64::INFINITY)),
            ("max_attempts", Box::new(|c| c.max_attempts = 0)),
            ("min_sweep_fraction", Box::new(|c| c.min_sweep_fraction = 1.5)),
        ];
        for (name, mutate) in cases {
            let mut c = WipingConfig::default();
            mutate(&mut c);
            match c.check() {
                Err(Error::InvalidConfig { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: expected InvalidConfig, got {other:?}"),
            }
        }
    }

    #[test]
    fn json_round_trip_and_unknown_fields() {
        let c = WipingConfig { noise: 0.2, ..WipingConfig::default() };
        let text = serde_json::to_string(&c).unwrap_or_default();
        let back: WipingConfig = serde_json::from_str(&text).unwrap_or_default();
        assert_eq!(back, c);
        assert!(serde_json::from_str::<WipingConfig>(r#"{"radus": 0.1}"#).is_err());
        let partial: Result<WipingConfig, _> = serde_json::from_str(r#"{"radius": 0.05}"#);
        assert!(matches!(partial, Ok(p) if p.radius == 0.05 && p.dt == 1.0 / 30.0));
    }
}
