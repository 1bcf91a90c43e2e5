//! Fitting parameters, validated once ([`FitParams::check`]).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which learner to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The paper's quadratic program (eq. 12-15) solved by our augmented-Lagrangian
    /// Newton method (`al-newton`).
    #[default]
    AlNewton,
    /// Closed form: the `s` eigenvectors of `M` with the smallest eigenvalues (`eigen`).
    Eigen,
    /// The literature baseline \[18\]: rows one at a time in spherical coordinates,
    /// Levenberg-Marquardt (`spherical-lm`).
    SphericalLm,
}

impl Method {
    /// The name used on the command line and in JSON files.
    pub fn name(self) -> &'static str {
        match self {
            Method::AlNewton => "al-newton",
            Method::Eigen => "eigen",
            Method::SphericalLm => "spherical-lm",
        }
    }

    /// All methods, in Table I order.
    pub const ALL: [Method; 3] = [Method::AlNewton, Method::Eigen, Method::SphericalLm];
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "al-newton" => Ok(Method::AlNewton),
            "eigen" => Ok(Method::Eigen),
            "spherical-lm" => Ok(Method::SphericalLm),
            _ => Err(Error::InvalidParameter {
                name: "method",
                reason: "expected al-newton, eigen or spherical-lm",
            }),
        }
    }
}

/// Options of the spherical LM baseline, defaults as in the CCL toolbox
/// (`TolFun = TolX = 1e-6`, at most 10000 LM iterations per row).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SphericalLmParams {
    /// Stop when every residual `|lambda_k . v_n|` is below this.
    pub tol_fun: f64,
    /// Stop when every component of the LM step is below this.
    pub tol_x: f64,
    /// LM iterations per row and start.
    pub max_iterations: usize,
    /// Random starts per row (the best is kept); later starts run only while the
    /// normalised error of the row is above `restart_above`.
    pub starts: usize,
    /// See `starts` (the toolbox uses 1e-5).
    pub restart_above: f64,
}

impl Default for SphericalLmParams {
    fn default() -> Self {
        Self { tol_fun: 1e-6, tol_x: 1e-6, max_iterations: 10_000, starts: 5, restart_above: 1e-5 }
    }
}

/// Parameters of [`crate::fit`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitParams {
    /// The learner.
    pub method: Method,
    /// Constraint rows `s`; `None` chooses `s` from the spectrum of `M` (see
    /// [`crate::FitReport::rows_choice`]).
    pub rows: Option<usize>,
    /// Seed of the random initial point(s).
    pub seed: u64,
    /// AL-Newton: multiplier updates at most.
    pub max_outer_iterations: usize,
    /// AL-Newton: Newton steps per multiplier update at most.
    pub max_inner_iterations: usize,
    /// AL-Newton: stop when `max |Lambda Lambda^T - I|` is below this ...
    pub constraint_tolerance: f64,
    /// ... and the Lagrangian's gradient (relative to `max |M|`) is below this.
    pub stationarity_tolerance: f64,
    /// AL-Newton: initial penalty `rho`, relative to `max |M|`.
    pub penalty: f64,
    /// AL-Newton: random restarts when a run ends at a KKT point that is not the global
    /// minimum (a saddle; detected with the Ky Fan bound on the spectrum of `M`).
    pub max_restarts: usize,
    /// AL-Newton: finish with a symmetric re-orthonormalisation of the rows (documented
    /// polish; the report shows the KKT residuals after it).
    pub polish: bool,
    /// An eigenvalue of `M` (or `G`) below this fraction of the largest counts as zero.
    pub null_tolerance: f64,
    /// Automatic `s`: largest `s` whose normalised error `sum_{k<=s} e_k / sum_k e_k` is
    /// below this.
    pub rows_tolerance: f64,
    /// Restrict the problem to the range of `G = sum J_n J_n^T` (directions some `J_n`
    /// reaches). Recommended; without it extra null directions of `M` that no `J_n`
    /// reaches can make `Lambda J_n` rank-deficient.
    pub restrict_to_reach: bool,
    /// With `restrict_to_reach`: scale the reached space by `G^{-1/2}` (the generalised
    /// eigenproblem `M x = e G x`), so that directions the Jacobians barely reach (e.g. tool
    /// axes tilted by 1e-3 off the surface normal) are not taken for constraint rows. The
    /// solved problem keeps orthonormal rows in the scaled coordinates; the returned
    /// `Lambda` is re-orthonormalised in the task space (same row space).
    pub whiten_by_reach: bool,
    /// Options of [`Method::SphericalLm`].
    pub spherical: SphericalLmParams,
}

impl Default for FitParams {
    fn default() -> Self {
        Self {
            method: Method::AlNewton,
            rows: None,
            seed: 0,
            max_outer_iterations: 30,
            max_inner_iterations: 100,
            constraint_tolerance: 1e-14,
            stationarity_tolerance: 1e-15,
            penalty: 1.0,
            max_restarts: 5,
            polish: true,
            null_tolerance: 1e-9,
            rows_tolerance: 1e-6,
            restrict_to_reach: true,
            whiten_by_reach: true,
            spherical: SphericalLmParams::default(),
        }
    }
}

/// Parameters that passed [`FitParams::check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidParams(pub(crate) FitParams);

impl ValidParams {
    /// The checked parameters.
    pub fn get(&self) -> &FitParams {
        &self.0
    }
}

fn positive(name: &'static str, x: f64) -> Result<()> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter { name, reason: "must be finite and positive" })
    }
}

fn fraction(name: &'static str, x: f64) -> Result<()> {
    if x.is_finite() && x > 0.0 && x < 1.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter { name, reason: "must be in (0, 1)" })
    }
}

impl FitParams {
    /// Validates every field once.
    pub fn check(&self) -> Result<ValidParams> {
        if self.rows == Some(0) {
            return Err(Error::InvalidParameter { name: "rows", reason: "must be at least 1" });
        }
        if self.max_outer_iterations == 0 {
            return Err(Error::InvalidParameter {
                name: "max_outer_iterations",
                reason: "must be at least 1",
            });
        }
        if self.max_inner_iterations == 0 {
            return Err(Error::InvalidParameter {
                name: "max_inner_iterations",
                reason: "must be at least 1",
            });
        }
        positive("constraint_tolerance", self.constraint_tolerance)?;
        positive("stationarity_tolerance", self.stationarity_tolerance)?;
        positive("penalty", self.penalty)?;
        fraction("null_tolerance", self.null_tolerance)?;
        fraction("rows_tolerance", self.rows_tolerance)?;
        let lm = &self.spherical;
        positive("spherical.tol_fun", lm.tol_fun)?;
        positive("spherical.tol_x", lm.tol_x)?;
        positive("spherical.restart_above", lm.restart_above)?;
        if lm.max_iterations == 0 {
            return Err(Error::InvalidParameter {
                name: "spherical.max_iterations",
                reason: "must be at least 1",
            });
        }
        if lm.starts == 0 {
            return Err(Error::InvalidParameter {
                name: "spherical.starts",
                reason: "must be at least 1",
            });
        }
        Ok(ValidParams(*self))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_rejected() {
        assert!(FitParams::default().check().is_ok());
        let bad = FitParams { penalty: -1.0, ..Default::default() };
        assert!(matches!(bad.check(), Err(Error::InvalidParameter { name: "penalty", .. })));
        let bad = FitParams { rows: Some(0), ..Default::default() };
        assert!(matches!(bad.check(), Err(Error::InvalidParameter { name: "rows", .. })));
        let bad = FitParams { null_tolerance: 2.0, ..Default::default() };
        assert!(matches!(bad.check(), Err(Error::InvalidParameter { name: "null_tolerance", .. })));
    }

    #[test]
    fn method_names_round_trip() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
            assert_eq!(serde_json::to_string(&m).unwrap(), format!("\"{}\"", m.name()));
        }
        assert!("newton".parse::<Method>().is_err());
    }
}
