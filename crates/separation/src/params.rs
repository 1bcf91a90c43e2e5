//! The options of a separation, validated once.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How the null-space component `w = N pi` is estimated from `u = v + w`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum SeparationMethod {
    /// Towell et al. (2010), the CCL toolbox's `ccl_learnv_ncl`: `ŵ(x) = W beta(x)` with
    /// normalised RBF features, fitted by Levenberg-Marquardt on
    /// `E(W) = sum_n ||P̂_n u_n - ŵ_n||^2`. Needs `x` and `u` only.
    Ncl,
    /// With `J` known: `Lambda J_n u_n = b_n`, and `b_n` modelled as a polynomial in time
    /// over short windows of each demonstration. Eliminating the polynomial leaves a
    /// quadratic form in `Lambda` whose minimisers are an eigenspace; `ŵ_n = N̂_n u_n`.
    /// Needs `jacobian` (and uses `t` and `group` to find the demonstrations).
    TaskVelocity,
    /// With `J` known: `Lambda J_n u_n = b_n` with `b` a linear attractor in the
    /// constrained task coordinates, `b_n = c_d - K Lambda r_n`, one gain `K` per constraint
    /// set and one target `c_d` per demonstration (reaching, the surface task), `r_n`
    /// integrated along the recorded joint positions. Eliminating `c_d` leaves an
    /// eigenproblem for each `K`; `K` by a one-dimensional search; `ŵ_n = N̂_n u_n`. Needs
    /// `jacobian` and the joint positions as the first columns of `x` (and uses `t` and
    /// `group` to find the demonstrations).
    TaskAttractor,
}

impl SeparationMethod {
    /// The name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            SeparationMethod::Ncl => "ncl",
            SeparationMethod::TaskVelocity => "task-velocity",
            SeparationMethod::TaskAttractor => "task-attractor",
        }
    }
}

/// Options of [`fit`](crate::ValidSeparationParams::fit). Build with
/// `SeparationParams { .., ..Default::default() }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SeparationParams {
    /// The estimator.
    pub method: SeparationMethod,
    /// [`Ncl`](SeparationMethod::Ncl): RBF centres (k-means) per constraint set.
    pub models: usize,
    /// [`Ncl`](SeparationMethod::Ncl): RBF width as a multiple of the mean distance of a
    /// centre to its nearest neighbour.
    pub width: f64,
    /// [`Ncl`](SeparationMethod::Ncl): Levenberg-Marquardt iterations at most.
    pub max_iterations: usize,
    /// [`Ncl`](SeparationMethod::Ncl): stop when an accepted step lowers `E` by less than
    /// this fraction.
    pub tolerance: f64,
    /// [`TaskVelocity`](SeparationMethod::TaskVelocity) and
    /// [`TaskAttractor`](SeparationMethod::TaskAttractor): constraint rows `s`, at least:
    /// the rows are taken up to the largest gap of the spectrum at or after `s` (`None`:
    /// after 1), since extra null directions of the detrended `M̃` do not change `ŵ`.
    pub rows: Option<usize>,
    /// [`TaskVelocity`](SeparationMethod::TaskVelocity): degree of the polynomial in time
    /// that models `b` within a window.
    pub degree: usize,
    /// [`TaskVelocity`](SeparationMethod::TaskVelocity): samples per window.
    pub window: usize,
    /// Seed of the k-means restarts.
    pub seed: u64,
    /// Separate the constraint sets on the current rayon pool (the result does not change).
    pub parallel: bool,
}

impl Default for SeparationParams {
    fn default() -> Self {
        Self {
            method: SeparationMethod::TaskVelocity,
            models: 20,
            width: 1.0,
            max_iterations: 200,
            tolerance: 1e-9,
            rows: None,
            degree: 3,
            window: 20,
            seed: 0,
            parallel: false,
        }
    }
}

/// [`SeparationParams`] that passed [`SeparationParams::check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidSeparationParams(pub(crate) SeparationParams);

impl ValidSeparationParams {
    /// The checked parameters.
    pub fn params(&self) -> &SeparationParams {
        &self.0
    }
}

fn bad(name: &'static str, value: impl std::fmt::Debug, reason: &'static str) -> Error {
    Error::InvalidParameter { name, value: format!("{value:?}"), reason }
}

impl SeparationParams {
    /// Validates the parameters.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first field out of range.
    pub fn check(&self) -> Result<ValidSeparationParams> {
        if self.models == 0 {
            return Err(bad("models", self.models, "must be at least 1"));
        }
        if !(self.width.is_finite() && self.width > 0.0) {
            return Err(bad("width", self.width, "must be finite and positive"));
        }
        if self.max_iterations == 0 {
            return Err(bad("max_iterations", self.max_iterations, "must be at least 1"));
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(bad("tolerance", self.tolerance, "must be finite and non-negative"));
        }
        if self.rows == Some(0) {
            return Err(bad("rows", self.rows, "must be at least 1 when given"));
        }
        if self.window < self.degree + 2 {
            return Err(bad("window", self.window, "must exceed degree + 1"));
        }
        Ok(ValidSeparationParams(*self))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_and_each_bad_field_is_named() {
        assert!(SeparationParams::default().check().is_ok());
        let cases: [(SeparationParams, &str); 6] = [
            (SeparationParams { models: 0, ..Default::default() }, "models"),
            (SeparationParams { width: f64::NAN, ..Default::default() }, "width"),
            (SeparationParams { max_iterations: 0, ..Default::default() }, "max_iterations"),
            (SeparationParams { tolerance: -1.0, ..Default::default() }, "tolerance"),
            (SeparationParams { rows: Some(0), ..Default::default() }, "rows"),
            (SeparationParams { window: 4, degree: 3, ..Default::default() }, "window"),
        ];
        for (p, field) in cases {
            assert!(
                matches!(p.check(), Err(Error::InvalidParameter { name, .. }) if name == field),
                "{field}"
            );
        }
    }
}
