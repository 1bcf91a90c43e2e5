//! Separating an observed action `u = v + w` into its task part `v = A^+ b` and its
//! null-space part `w = N pi` (SPEC section 9), so that constraint learning (Armesto et al.,
//! ICRA 2017, Section III) and policy learning (Section IV) see the null-space component
//! the paper assumes, even when the demonstrator leaves a residual task part.
//!
//! Two estimators, one per [`SeparationMethod`]:
//! - [`Ncl`](SeparationMethod::Ncl), Towell et al. (2010), the CCL toolbox's
//!   `ccl_learnv_ncl` ([`ncl`]): `ŵ(x) = W beta(x)` on normalised RBF features, minimising
//!   `E(W) = sum_n ||P̂_n u_n - ŵ_n||^2`, `P̂_n = ŵ_n ŵ_n^T / |ŵ_n|^2`, by
//!   Levenberg-Marquardt. It needs states and actions only, and assumes one `w(x)` per
//!   constraint set across demonstrations whose task differs.
//! - [`TaskVelocity`](SeparationMethod::TaskVelocity) ([`task`]): with `J` known,
//!   `Lambda J u = b`; `b` modelled as a low-degree polynomial in time over short windows
//!   of each demonstration is eliminated in closed form, `Lambda` is an eigenspace of the
//!   detrended `M̃` (eq. 11-12 on detrended data), and `ŵ_n = N̂_n u_n`.
//! - [`TaskAttractor`](SeparationMethod::TaskAttractor): with `J` known, `b` a linear
//!   attractor in the constrained task coordinates (`b = K (target - Lambda r)`: reaching,
//!   the surface task), one gain per constraint set and one target per demonstration;
//!   `r` integrated along the recorded joint positions, the targets eliminated in closed
//!   form, `Lambda` an eigenspace for each `K`, `K` by a one-dimensional search.
//!
//! [`SeparationParams::check`] validates the options once; [`ValidSeparationParams::fit`]
//! separates a [`nullspace_data::Dataset`] constraint set by constraint set and returns a
//! [`Separation`]: `ŵ`, `u - ŵ` and a [`SeparationReport`] (objective, iterations, seconds).
//!
//! # Example
//! ```
//! use nullspace_data::{Dataset, Matrix, Stack};
//! use nullspace_separation::{SeparationMethod, SeparationParams};
//!
//! // A = [1 0 0] (J = I, Lambda = e1): w moves in (y, z), the task pushes along x with a
//! // velocity that drifts linearly in time.
//! let n = 60;
//! let mut x = Vec::new();
//! let mut u = Vec::new();
//! for k in 0..n {
//!     let s = k as f64 * 0.1;
//!     x.extend([s.cos(), s.sin()]);
//!     u.extend([0.3 + 0.05 * s, -s.sin(), s.cos()]);
//! }
//! let jacobian = Stack::new(n, 3, 3, (0..n).flat_map(|_| [1., 0., 0., 0., 1., 0., 0., 0., 1.]).collect())?;
//! let mut data = Dataset::new(Matrix::new(n, 2, x)?, Matrix::new(n, 3, u)?, jacobian)?;
//! data.t = Some((0..n).map(|k| k as f64 * 0.1).collect());
//!
//! let params = SeparationParams { method: SeparationMethod::TaskVelocity, rows: Some(1), ..Default::default() };
//! let separated = params.check()?.fit(&data)?;
//! // The x column (the task) is gone, the null-space motion is kept.
//! for k in 0..n {
//!     let w = separated.null_space.row(k);
//!     assert!(w[0].abs() < 1e-12);
//!     assert!((w[1] + (k as f64 * 0.1).sin()).abs() < 1e-12);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Reference
//! M. Towell, M. Howard, S. Vijayakumar, *Learning nullspace policies*, IROS 2010.
//! H.-C. Lin, M. Howard, *Learning null space projections in operational space
//! formulation*, 2016. L. Armesto et al., ICRA 2017, eq. 1-2, 9, 11-12.
#![warn(missing_docs)]

mod attractor;
mod error;
mod fit;
pub mod ncl;
mod params;
pub mod task;

pub use error::{Error, Result};
pub use fit::{GroupReport, Separation, SeparationReport};
pub use params::{SeparationMethod, SeparationParams, ValidSeparationParams};
