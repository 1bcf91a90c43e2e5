//! The constants of the person-like demonstrations, with their defaults and reasons
//! (`docs/simulator.md`, "Demonstrations like a person's").

use serde::{Deserialize, Serialize};

use crate::config::{JointTerms, WipingConfig};
use crate::Error;

/// Constants of the person-like demonstrations (paper Section V-C, SPEC section 8).
///
/// A person wipes `repeats` times at different places on each of `orientations` planar
/// surfaces. Each demonstration has its own length, base radius and rate; radius, rate
/// and centre drift within it along smooth random signals; a residual task-space
/// velocity of relative size [`residual`](Self::residual) is added; the joints are
/// sampled at [`rate`](Self::rate) with encoder noise and `u` is differenced from them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemonstrationConfig {
    /// Surface orientations (constraint sets). Default 12, the paper's.
    pub orientations: usize,
    /// Demonstrations per orientation, each at its own place on the surface. Default 15,
    /// the paper's.
    pub repeats: usize,
    /// Sampling rate of the joint positions (Hz), in [100, 1000] as a robot's
    /// recording. Default 100.
    pub rate: f64,
    /// Standard deviation of the encoder noise on each sampled joint position (rad).
    /// Default 1e-4.
    pub encoder_noise: f64,
    /// Span `2 k h` (s) of the local quadratic fits that give `u` from the sampled
    /// positions ([`nullspace_data::differentiate`] with
    /// `Smoothing::LocalQuadratic { half_width: k }`, `k = max(1, round(span rate / 2))`).
    /// Default 0.1: `k = 5` at 100 Hz, 50 at 1 kHz. Encoder noise `sigma` becomes
    /// `sigma / (h sqrt(k (k + 1) (2k + 1) / 3))` on `u` in the interior (the slope of a
    /// least-squares quadratic over `2k + 1` samples), about `sigma / (10.5 h)` at the
    /// defaults; the truncation error grows as `(k h)^2`.
    pub difference_span: f64,
    /// Largest integration step (s) of the underlying motion (classical Runge-Kutta,
    /// a whole number of steps per sample period). Default 5e-3: two steps per period at
    /// 100 Hz; the fastest rate in the model, the radius feedback `K_r / policy_dt` =
    /// 30 1/s, is then 0.15 per step. On the default set the sampled positions differ
    /// from those with 2.5 ms steps by at most 1.1e-5 rad, a tenth of the encoder noise.
    pub max_integration_step: f64,
    /// Relative size `F` of the residual task part: `|A^+ b_res| = F |A^+ b_res + N pi|`
    /// at every instant. Default 0.03: the paper calls the task part of its person's
    /// demonstrations "virtually zero" but sees its effect.
    pub residual: f64,
    /// Frequency band (Hz) of the residual's direction signals. Default [0.3, 1.5]: a
    /// hand's slow wobble, faster than the contact term (`task_gain / 2 pi` = 0.8 Hz)
    /// can cancel, so most of it shows in the recorded velocity.
    pub residual_band: [f64; 2],
    /// Range (s) of the demonstrations' durations, drawn uniformly. Default [3, 7].
    pub duration: [f64; 2],
    /// Range (m) of each demonstration's base radius, drawn uniformly. Default
    /// [0.03, 0.05], a peer generator's radius range.
    pub radius: [f64; 2],
    /// Range (rad/s) of each demonstration's base angular rate, drawn uniformly. Default
    /// `[2 pi / 3.5, 2 pi / 2]` (one revolution in 2 to 3.5 s).
    pub angular_rate: [f64; 2],
    /// Log-scale drift of the radius within a demonstration:
    /// `r(t) = r0 exp(radius_drift s(t))`, `s` a smooth unit signal. Default 0.15.
    pub radius_drift: f64,
    /// Log-scale drift of the angular rate (and so of the speed):
    /// `w(t) = w0 exp(rate_drift s(t))`. Default 0.2.
    pub rate_drift: f64,
    /// Drift (m, per surface axis) of the wiping centre on the surface. Default 0.01, a
    /// quarter of the middle radius.
    pub centre_drift: f64,
    /// Frequency band (Hz) of the radius, rate and centre drift signals. Default
    /// [0.05, 0.4]: slow next to the revolution.
    pub drift_band: [f64; 2],
    /// Task gain `K` of the contact term `b = -K te` (1/s). Default 5, as the wiping
    /// simulator.
    pub task_gain: f64,
    /// Radius gain `K_r` of eq. 20. Default 1, as the wiping simulator.
    pub radius_gain: f64,
    /// Step `dt` of eq. 20 (s): the policy's own horizon, not the sampling period.
    /// Default 1/30, as the wiping simulator.
    pub policy_dt: f64,
    /// Gain `K1` of eq. 23 (1/s). Default 0.1.
    pub k1: f64,
    /// Gain `K3` of eq. 22 (1/s). Default 0.1.
    pub k3: f64,
    /// Gain `K7` of eq. 21 (1/s). Default 0.1.
    pub k7: f64,
    /// How the joint-limit terms enter the policy. Default added, as in the paper.
    pub joint_terms: JointTerms,
    /// Nominal outward surface normal (base frame). Default +z, a table.
    pub nominal_normal: [f64; 3],
    /// Half-angle (rad) of the cone of orientations around the nominal normal. Default
    /// 0.5, as the wiping simulator.
    pub cone_half_angle: f64,
    /// Centre of the start distribution (rad). Each orientation's surface passes through
    /// the tip at this posture. Default `(0, -0.6, 0, 1.45, 0, -1.1, 0)`: on the LWR 4
    /// the flange points down 0.57 m in front of the base, 0.38 m up (the iiwa 7's DH
    /// alphas have the opposite signs: on it the same posture reaches behind the base).
    pub start_nominal: [f64; 7],
    /// Half-width (rad) of the uniform start distribution, per joint. Default
    /// `(0.5, 0.3, 0.5, 0.3, 0.5, 0.3, 1.0)`, as the wiping simulator: the places on
    /// the surface spread over about 0.3 m.
    pub start_spread: [f64; 7],
    /// Margin (rad) from the joint limits for a start, and half of it for the settled
    /// start. Default 10 deg.
    pub limit_margin: f64,
    /// Iterations of the controller that brings a start onto the surface. Default 200.
    pub settle_iterations: usize,
    /// Attempts per demonstration before giving up. Default 100.
    pub max_attempts: usize,
    /// Rejection bound on `sigma_min([A; J_xy])`. Default 0.05, as the wiping simulator.
    pub min_singular_value: f64,
    /// Rejection bound on each task-error component (m, and the tilts): a person in
    /// contact does not lift the tool off by more. Default 0.02.
    pub max_task_error: f64,
    /// Rejection bound on `| |p_ee - c(t)| - r(t) | / r(t)`. Default 0.3.
    pub radius_tolerance: f64,
    /// Rejection bound: the tip must sweep at least this fraction of the nominal angle
    /// `int w(t) dt` about the centre. Default 0.25, as the wiping simulator.
    pub min_sweep_fraction: f64,
}

impl Default for DemonstrationConfig {
    fn default() -> Self {
        Self {
            orientations: 12,
            repeats: 15,
            rate: 100.0,
            encoder_noise: 1e-4,
            difference_span: 0.1,
            max_integration_step: 5e-3,
            residual: 0.03,
            residual_band: [0.3, 1.5],
            duration: [3.0, 7.0],
            radius: [0.03, 0.05],
            angular_rate: [std::f64::consts::TAU / 3.5, std::f64::consts::TAU / 2.0],
            radius_drift: 0.15,
            rate_drift: 0.2,
            centre_drift: 0.01,
            drift_band: [0.05, 0.4],
            task_gain: 5.0,
            radius_gain: 1.0,
            policy_dt: 1.0 / 30.0,
            k1: 0.1,
            k3: 0.1,
            k7: 0.1,
            joint_terms: JointTerms::Added,
            nominal_normal: [0.0, 0.0, 1.0],
            cone_half_angle: 0.5,
            start_nominal: [0.0, -0.6, 0.0, 1.45, 0.0, -1.1, 0.0],
            start_spread: [0.5, 0.3, 0.5, 0.3, 0.5, 0.3, 1.0],
            limit_margin: 10f64.to_radians(),
            settle_iterations: 200,
            max_attempts: 100,
            min_singular_value: 0.05,
            max_task_error: 0.02,
            radius_tolerance: 0.3,
            min_sweep_fraction: 0.25,
        }
    }
}

fn bad(field: &'static str, value: impl std::fmt::Debug, reason: &'static str) -> Error {
    Error::InvalidDemonstrationConfig { field, value: format!("{value:?}"), reason }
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

fn range(
    field: &'static str,
    r: [f64; 2],
    lo: f64,
    hi: f64,
    reason: &'static str,
) -> Result<(), Error> {
    if r.iter().all(|v| v.is_finite()) && lo <= r[0] && r[0] <= r[1] && r[1] <= hi {
        Ok(())
    } else {
        Err(bad(field, r, reason))
    }
}

impl DemonstrationConfig {
    /// Checks every field; [`generate_demonstrations`](crate::generate_demonstrations)
    /// calls it first.
    ///
    /// # Errors
    /// [`Error::InvalidDemonstrationConfig`] naming the first bad field.
    pub fn check(&self) -> Result<(), Error> {
        if self.orientations == 0 {
            return Err(bad("orientations", self.orientations, "must be at least 1"));
        }
        if self.repeats == 0 {
            return Err(bad("repeats", self.repeats, "must be at least 1"));
        }
        if !(self.rate.is_finite() && (100.0..=1000.0).contains(&self.rate)) {
            return Err(bad("rate", self.rate, "must be in [100, 1000] Hz"));
        }
        non_negative("encoder_noise", self.encoder_noise)?;
        positive("difference_span", self.difference_span)?;
        if !(self.max_integration_step.is_finite()
            && self.max_integration_step > 0.0
            && self.max_integration_step <= 0.01)
        {
            return Err(bad(
                "max_integration_step",
                self.max_integration_step,
                "must be in (0, 0.01] s",
            ));
        }
        if !(self.residual.is_finite() && (0.0..=0.9).contains(&self.residual)) {
            return Err(bad("residual", self.residual, "must be in [0, 0.9]"));
        }
        range(
            "residual_band",
            self.residual_band,
            1e-3,
            20.0,
            "must be [lo, hi] with 1e-3 <= lo <= hi <= 20 Hz",
        )?;
        range(
            "duration",
            self.duration,
            0.1,
            600.0,
            "must be [lo, hi] with 0.1 <= lo <= hi <= 600 s",
        )?;
        range("radius", self.radius, 1e-3, 0.3, "must be [lo, hi] within [0.001, 0.3] m")?;
        range(
            "angular_rate",
            self.angular_rate,
            1e-3,
            20.0,
            "must be [lo, hi] within [0.001, 20] rad/s",
        )?;
        if !(self.radius_drift.is_finite() && (0.0..=1.0).contains(&self.radius_drift)) {
            return Err(bad("radius_drift", self.radius_drift, "must be in [0, 1]"));
        }
        if !(self.rate_drift.is_finite() && (0.0..=1.0).contains(&self.rate_drift)) {
            return Err(bad("rate_drift", self.rate_drift, "must be in [0, 1]"));
        }
        if !(self.centre_drift.is_finite() && (0.0..=0.1).contains(&self.centre_drift)) {
            return Err(bad("centre_drift", self.centre_drift, "must be in [0, 0.1] m"));
        }
        // The policy's chord `w dt` (eq. 20) must stay below pi/2 at the fastest drifted
        // rate; the drift factor is at most exp(2 sqrt(6) rate_drift).
        let fastest = self.angular_rate[1] * (2.0 * 6f64.sqrt() * self.rate_drift).exp();
        if fastest * self.policy_dt >= std::f64::consts::FRAC_PI_2 {
            return Err(bad(
                "angular_rate",
                self.angular_rate,
                "the fastest drifted rate times policy_dt must be < pi/2",
            ));
        }
        range(
            "drift_band",
            self.drift_band,
            1e-3,
            20.0,
            "must be [lo, hi] with 1e-3 <= lo <= hi <= 20 Hz",
        )?;
        positive("max_task_error", self.max_task_error)?;
        positive("radius_tolerance", self.radius_tolerance)?;
        if !(self.min_sweep_fraction.is_finite() && (0.0..=1.0).contains(&self.min_sweep_fraction))
        {
            return Err(bad("min_sweep_fraction", self.min_sweep_fraction, "must be in [0, 1]"));
        }
        // The policy, contact and start constants have the wiping simulator's ranges;
        // its check names the field, which has the same name here.
        self.wiping().check().map_err(|e| match e {
            Error::InvalidConfig { field, value, reason } => {
                Error::InvalidDemonstrationConfig { field: rename(field), value, reason }
            }
            other => other,
        })?;
        Ok(())
    }

    /// The wiping simulator's configuration with this one's policy, contact and start
    /// constants (what the shared settling and policy code reads).
    pub(crate) fn wiping(&self) -> WipingConfig {
        WipingConfig {
            task_gain: self.task_gain,
            radius_gain: self.radius_gain,
            k1: self.k1,
            k3: self.k3,
            k7: self.k7,
            joint_terms: self.joint_terms,
            radius: 0.5 * (self.radius[0] + self.radius[1]),
            angular_rate: 0.5 * (self.angular_rate[0] + self.angular_rate[1]),
            dt: self.policy_dt,
            nominal_normal: self.nominal_normal,
            cone_half_angle: self.cone_half_angle,
            start_nominal: self.start_nominal,
            start_spread: self.start_spread,
            limit_margin: self.limit_margin,
            settle_iterations: self.settle_iterations,
            max_attempts: self.max_attempts,
            min_singular_value: self.min_singular_value,
            ..WipingConfig::default()
        }
    }

    /// Half-width `k` of the differences at this rate.
    pub(crate) fn difference_half_width(&self) -> usize {
        ((0.5 * self.difference_span * self.rate).round() as usize).max(1)
    }
}

/// The field of this configuration behind a field of the wiping configuration.
fn rename(field: &'static str) -> &'static str {
    match field {
        "dt" => "policy_dt",
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid() {
        assert!(DemonstrationConfig::default().check().is_ok());
        assert_eq!(DemonstrationConfig::default().difference_half_width(), 5);
        let fast = DemonstrationConfig { rate: 1000.0, ..DemonstrationConfig::default() };
        assert_eq!(fast.difference_half_width(), 50);
        let short = DemonstrationConfig { difference_span: 1e-3, ..DemonstrationConfig::default() };
        assert_eq!(short.difference_half_width(), 1);
    }

    #[test]
    fn bad_values_name_their_field() {
        type Mutation = Box<dyn Fn(&mut DemonstrationConfig)>;
        let cases: Vec<(&str, Mutation)> = vec![
            ("orientations", Box::new(|c| c.orientations = 0)),
            ("repeats", Box::new(|c| c.repeats = 0)),
            ("rate", Box::new(|c| c.rate = 30.0)),
            ("rate", Box::new(|c| c.rate = f64::NAN)),
            ("encoder_noise", Box::new(|c| c.encoder_noise = -1e-4)),
            ("difference_span", Box::new(|c| c.difference_span = 0.0)),
            ("max_integration_step", Box::new(|c| c.max_integration_step = 0.1)),
            ("residual", Box::new(|c| c.residual = 1.0)),
            ("residual_band", Box::new(|c| c.residual_band = [2.0, 1.0])),
            ("duration", Box::new(|c| c.duration = [0.0, 1.0])),
            ("radius", Box::new(|c| c.radius = [0.03, f64::INFINITY])),
            ("angular_rate", Box::new(|c| c.angular_rate = [-1.0, 1.0])),
            ("angular_rate", Box::new(|c| c.angular_rate = [1.0, 18.0])),
            ("radius_drift", Box::new(|c| c.radius_drift = 2.0)),
            ("rate_drift", Box::new(|c| c.rate_drift = -0.1)),
            ("centre_drift", Box::new(|c| c.centre_drift = 1.0)),
            ("drift_band", Box::new(|c| c.drift_band = [0.0, 0.1])),
            ("max_task_error", Box::new(|c| c.max_task_error = 0.0)),
            ("radius_tolerance", Box::new(|c| c.radius_tolerance = f64::NAN)),
            ("min_sweep_fraction", Box::new(|c| c.min_sweep_fraction = 2.0)),
            ("task_gain", Box::new(|c| c.task_gain = 40.0)),
            ("policy_dt", Box::new(|c| c.policy_dt = 0.0)),
            ("k7", Box::new(|c| c.k7 = -1.0)),
            ("nominal_normal", Box::new(|c| c.nominal_normal = [0.0; 3])),
            ("start_spread", Box::new(|c| c.start_spread[1] = -1.0)),
            ("max_attempts", Box::new(|c| c.max_attempts = 0)),
        ];
        for (name, mutate) in cases {
            let mut c = DemonstrationConfig::default();
            mutate(&mut c);
            match c.check() {
                Err(Error::InvalidDemonstrationConfig { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: expected InvalidDemonstrationConfig, got {other:?}"),
            }
        }
    }

    #[test]
    fn json_round_trip_and_unknown_fields() {
        let c =
            DemonstrationConfig { residual: 0.1, rate: 500.0, ..DemonstrationConfig::default() };
        let text = serde_json::to_string(&c).unwrap_or_default();
        let back: Result<DemonstrationConfig, _> = serde_json::from_str(&text);
        assert!(matches!(back, Ok(b) if b == c));
        assert!(serde_json::from_str::<DemonstrationConfig>(r#"{"rsidual": 0.1}"#).is_err());
    }
}
