//! Learning the constraint matrix `Lambda` of `A(x) = Lambda J(x)` (eq. 9) from null-space
//! observations, after Section III of Armesto et al., *Efficient Learning of Constraints
//! and Generic Null Space Policies* (ICRA 2017).
//!
//! Each sample gives `v_n = J(x_n) u_n`; a correct `Lambda` annihilates every `v_n`
//! (`A ns_u = 0`). The objective `E(Lambda) = 1/2 sum_n ||Lambda v_n||^2 = 1/2 lam^T D lam`
//! (eq. 11-12) only needs `M = sum_n v_n v_n^T`, because `D = I_s (x) M`; [`Problem`]
//! accumulates `M` in one streaming pass. Rows of `Lambda` are orthonormal (eq. 10, 14-15).
//!
//! Three learners ([`ConstraintMethod`]):
//! - [`ConstraintMethod::AlNewton`] (default): the paper's quadratically constrained quadratic
//!   program solved by an augmented-Lagrangian Newton method that uses the block
//!   structure of `D` (the derivation is on [`ConstraintMethod::AlNewton`] and in
//!   `docs/constraints.md`).
//! - [`ConstraintMethod::Eigen`]: the closed form, the `s` eigenvectors of `M` with the smallest
//!   eigenvalues (Ky Fan), used to verify AL-Newton and as the fast path.
//! - [`ConstraintMethod::SphericalLm`]: the literature baseline \[18\] as the CCL toolbox implements
//!   it (rows in spherical coordinates, Levenberg-Marquardt).
//!
//! Every fit returns a [`ConstraintReport`] (iterations, constraint violation, KKT residual,
//! spectrum of `M`, identifiability) beside the [`ConstraintModel`], which gives `A(x)` and
//! `N̂(x) = I - A^+ A` (eq. 2) for new Jacobians without allocating.
//!
//! # Example
//! A point robot (`J = I`) that may not move along `z`: `Lambda = [0 0 1]`.
//! ```
//! use faer::MatRef;
//! use nullspace_constraints::{ConstraintMethod, ConstraintParams, Problem, ProjectorWorkspace};
//!
//! let jac = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
//! let mut problem = Problem::new(3)?;
//! for k in 0..10 {
//!     let a = k as f64;
//!     problem.push(MatRef::from_row_major_slice(&jac, 3, 3), &[a.cos(), a.sin(), 0.0])?;
//! }
//! for method in [ConstraintMethod::AlNewton, ConstraintMethod::Eigen] {
//!     let params = ConstraintParams { method, rows: Some(1), ..Default::default() };
//!     let fitted = params.fit(&problem)?; // checks the parameters, then fits
//!     assert!((fitted.model.lambda()[(0, 2)].abs() - 1.0).abs() < 1e-12);
//!     assert!(fitted.report.max_constraint_violation < 1e-13);
//!     // N̂ v removes the z component
//!     let mut out = [0.0; 3];
//!     let j = MatRef::from_row_major_slice(&jac, 3, 3);
//!     fitted.model.project_into(j, &[1.0, 2.0, 3.0], &mut out, &mut ProjectorWorkspace::new())?;
//!     assert!((out[0] - 1.0).abs() < 1e-12 && (out[1] - 2.0).abs() < 1e-12 && out[2].abs() < 1e-12);
//! }
//! # Ok::<(), nullspace_constraints::Error>(())
//! ```
#![warn(missing_docs)]
// Dense small-matrix kernels index several arrays with the same loop variables, as the
// formulas they implement do; iterator chains would obscure them.
#![allow(clippy::needless_range_loop)]

mod al_newton;
mod error;
mod fit;
mod groups;
mod linalg;
mod model;
mod params;
mod problem;
mod spherical;
mod stream;

pub use error::{Error, Result};
pub use fit::{ConstraintFit, ConstraintReport, Identifiability};
pub use groups::{
    ConstraintScores, ConstraintTruth, GroupConstraint, GroupedConstraints, CONSTRAINT_FILE_VERSION,
};
pub use model::{ConstraintModel, ProjectorWorkspace, ORTHONORMAL_TOLERANCE, RANK_TOLERANCE};
pub use params::{ConstraintMethod, ConstraintParams, SphericalLmParams, ValidConstraintParams};
pub use problem::Problem;
pub use stream::{GroupedLearner, GroupedScorer};
