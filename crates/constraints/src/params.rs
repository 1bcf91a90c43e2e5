//! Fitting parameters, validated once ([`ConstraintParams::check`]).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which learner to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ConstraintMethod {
    /// The paper's quadratic program (eq. 12-15) solved by our augmented-Lagrangian
    /// Newton method (`al-newton`).
    ///
    /// # Method
    /// The paper's learner (Section III, eq. 12-15): minimise `1/2 lam^T D lam` subject to
    /// `lambda_i^T lambda_j = delta_ij`, with `D = I_s (x) M`, by an augmented Lagrangian
    /// whose subproblems are solved by a globalised Newton method with the exact Hessian.
    ///
    /// With `Y_ij = mu_ij + rho c_ij` (`c = Lambda Lambda^T - I`, one entry per pair `i <= j`)
    /// and `Z` equal to `Y` with its diagonal doubled, the augmented Lagrangian
    /// `L = 1/2 tr(Lambda M Lambda^T) + sum mu c + rho/2 sum c^2` has
    /// - gradient `Lambda M + Z Lambda` (row `i` is the block of `lambda_i`),
    /// - Hessian blocks `H_ii = M + Z_ii I + rho (4 l_i l_i^T + sum_{j != i} l_j l_j^T)` and
    ///   `H_ij = Z_ij I + rho l_j l_i^T` (`i != j`), i.e. `D + sum_k Y_k H_k + rho sum_k g_k g_k^T`
    ///   with `D`'s part taken block by block from `M` (never an `st x st` `D`).
    ///
    /// The objective and the constraints are invariant under `Lambda -> Q Lambda` (`Q`
    /// orthogonal), so every minimiser lies on an `s(s-1)/2`-dimensional manifold and the
    /// Hessian is singular along the rotations `delta lambda_i = lambda_j`,
    /// `delta lambda_j = -lambda_i` (`i < j`). Left alone, Newton drifts along that flat
    /// manifold each time the multipliers change. The Newton matrix therefore gets the gauge
    /// term `gamma T T^T` over the orthonormalised rotation directions `T = [t_1 ...]`, the
    /// step is `d = -P (H + gamma T T^T)^-1 P g` with `P = I - T T^T` (no motion along the
    /// rotations), and the inner iterations stop on the gradient with its rotation part
    /// projected out (that part is `O(|Z| |c|)` and vanishes with `c`). At a minimiser the
    /// rotations are flat directions of a stationary point, so `H T = 0` there; near it this
    /// step differs from Newton's step restricted to the complement of `T` (the solution with
    /// `P H P + gamma T T^T`) by `O(|H T|)`, which keeps the quadratic convergence for a
    /// quarter of the cost (a rank-`k` update instead of `W = H T` and a rank-`2k` update).
    /// A shift `tau I` is added only when the matrix is indefinite (far from the solution),
    /// and an Armijo backtracking line search on `L` globalises the step. Multipliers are updated with `mu += rho c`; `rho` grows tenfold
    /// when `max |c|` fails to shrink fourfold.
    ///
    /// # Reference
    /// L. Armesto, J. Bosga, V. Ivan, S. Vijayakumar, *Efficient Learning of Constraints
    /// and Generic Null Space Policies*, ICRA 2017, Section III; the derivation in full is
    /// in `docs/constraints.md`.
    #[default]
    AlNewton,
    /// Closed form: the `s` eigenvectors of `M` with the smallest eigenvalues (`eigen`).
    Eigen,
    /// The literature baseline \[18\]: rows one at a time in spherical coordinates,
    /// Levenberg-Marquardt (`spherical-lm`).
    SphericalLm,
}

impl ConstraintMethod {
    /// The name used on the command line and in JSON files.
    pub fn name(self) -> &'static str {
        match self {
            ConstraintMethod::AlNewton => "al-newton",
            ConstraintMethod::Eigen => "eigen",
            ConstraintMethod::SphericalLm => "spherical-lm",
        }
    }

    /// All methods, in Table I order.
    pub const ALL: [ConstraintMethod; 3] =
        [ConstraintMethod::AlNewton, ConstraintMethod::Eigen, ConstraintMethod::SphericalLm];
}

impl std::fmt::Display for ConstraintMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ConstraintMethod {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "al-newton" => Ok(ConstraintMethod::AlNewton),
            "eigen" => Ok(ConstraintMethod::Eigen),
            "spherical-lm" => Ok(ConstraintMethod::SphericalLm),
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

/// Parameters of [`ConstraintParams::fit`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConstraintParams {
    /// The learner.
    pub method: ConstraintMethod,
    /// Constraint rows `s`; `None` chooses `s` from the spectrum of `M` (see
    /// [`crate::ConstraintReport::rows_choice`]).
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
    /// polish; the report shows the KKT residuals after it). Without it, a run that stops
    /// with rows further than [`crate::ORTHONORMAL_TOLERANCE`] from orthonormal is
    /// [`Error::NotOrthonormal`]: a model always has orthonormal rows.
    pub polish: bool,
    /// An eigenvalue of `M` (relative to `G` when whitening) below this fraction of the
    /// largest counts as zero. Directions of `G` below it are dropped only when keeping them
    /// (down to round-off, see `whiten_by_reach`) leaves the answer non-unique, and always for
    /// spherical LM or without whitening.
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
    /// `Lambda` is re-orthonormalised in the task space (same row space). AL-Newton and the
    /// closed form then keep weakly reached directions down to round-off and refine the
    /// solution with residuals in task coordinates, so their information is not lost
    /// ([`crate::ConstraintReport::refinement_steps`]).
    pub whiten_by_reach: bool,
    /// Options of [`ConstraintMethod::SphericalLm`].
    pub spherical: SphericalLmParams,
}

impl Default for ConstraintParams {
    fn default() -> Self {
        Self {
            method: ConstraintMethod::AlNewton,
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

/// Parameters that passed [`ConstraintParams::check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidConstraintParams(pub(crate) ConstraintParams);

impl ValidConstraintParams {
    /// The checked parameters.
    pub fn get(&self) -> &ConstraintParams {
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

impl ConstraintParams {
    /// Validates every field once.
    pub fn check(&self) -> Result<ValidConstraintParams> {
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
        Ok(ValidConstraintParams(*self))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_rejected() {
        assert!(ConstraintParams::default().check().is_ok());
        let bad = ConstraintParams { penalty: -1.0, ..Default::default() };
        assert!(matches!(bad.check(), Err(Error::InvalidParameter { name: "penalty", .. })));
        let bad = ConstraintParams { rows: Some(0), ..Default::default() };
        assert!(matches!(bad.check(), Err(Error::InvalidParameter { name: "rows", .. })));
        let bad = ConstraintParams { null_tolerance: 2.0, ..Default::default() };
        assert!(matches!(bad.check(), Err(Error::InvalidParameter { name: "null_tolerance", .. })));
    }

    #[test]
    fn method_names_round_trip() {
        for m in ConstraintMethod::ALL {
            assert_eq!(m.name().parse::<ConstraintMethod>().unwrap(), m);
            assert_eq!(serde_json::to_string(&m).unwrap(), format!("\"{}\"", m.name()));
        }
        assert!("newton".parse::<ConstraintMethod>().is_err());
    }
}
