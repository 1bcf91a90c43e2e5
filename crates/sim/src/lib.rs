//! Kinematic simulation of a KUKA LBR iiwa 7 R800 wiping planar surfaces, the data
//! generator of Armesto et al., *Efficient Learning of Constraints and Generic Null Space
//! Policies* (ICRA 2017), Section V-A.
//!
//! - The unconstrained policy [`WipingPolicy`] is eq. 20 (a circle of radius `r` at rate
//!   `w` around the wiping centre, expressed in the end-effector x-y plane) plus the
//!   joint-limit terms of eq. 21-23. It is a function of the state `x = [q; p_ts]` only.
//! - The surface constraint [`Surface`] is eq. 24-29: `A(x) = Lambda(n) J(x)`,
//!   `Lambda(n) = blkdiag(n^T, n^T, n^T)`, `b = -K te`.
//! - [`generate`] runs episodes (start, settle onto the surface, `P` Euler steps of
//!   `u = A^+ b + N pi_noisy`) in parallel and returns a [`nullspace_data::Dataset`] with
//!   `u = N(x) pi_noisy(x)` (the observed null-space component), `ns_u = N(x) pi(x)`
//!   (noise-free), `pi`, `u_obs = A^+ b + u`, `ts_u = A^+ b`, the frame Jacobian
//!   `J(x)` (9 x 7) as `jacobian`, one `Lambda(n_g)` per constraint set and the groups.
//! - [`generate_demonstrations`] imitates the paper's real-robot data (Section V-C): a
//!   person wiping with a KUKA LWR 4 (or any 7-joint chain), radius, rate and centre
//!   drifting, a residual task part of chosen size, joints sampled with encoder noise and
//!   `u` differenced from them ([`nullspace_data::differentiate`], the importer's routine).
//! - [`rollout`] runs a learned policy and projector in closed loop under the true
//!   surface (Section V-C, Fig. 9) and judges the path by [`PathMetrics`]: distance to
//!   the surface, swept angle and radius, the same three as [`Demonstration::metrics`].
//!
//! The constants and their reasons are in [`WipingConfig`], [`DemonstrationConfig`] and
//! `docs/simulator.md`.
//!
//! # Reference
//! L. Armesto, J. Bosga, V. Ivan, S. Vijayakumar, *Efficient Learning of Constraints and
//! Generic Null Space Policies*, ICRA 2017, Section V-A (eq. 20-29) and V-B.
//!
//! # Example
//! ```
//! use nullspace_sim::{generate, WipingConfig};
//!
//! let config = WipingConfig { points: 30, ..WipingConfig::default() };
//! // 2 start configurations under each of 2 surface orientations.
//! let sim = generate(&config, 2, 2, 7)?;
//! assert_eq!(sim.dataset.len(), 2 * 2 * 30);
//! assert_eq!(sim.dataset.x.cols(), 9);
//! assert!(sim.report.acceptance_rate > 0.0);
//! // The observed action lies in the null space of A(x) = Lambda(n) J(x) (eq. 27).
//! let lambda = sim.dataset.lambda.as_ref().map(|l| l.matrix(0).to_vec()).unwrap_or_default();
//! assert_eq!(lambda.len(), 3 * 9); // Lambda(n) is 3 x 9 (eq. 28)
//! let (j, u) = (sim.dataset.jacobian()?.matrix(0), sim.dataset.u.row(0));
//! for row in lambda.chunks(9) {
//!     let au: f64 = (0..7).map(|k| (0..9).map(|t| row[t] * j[t * 7 + k]).sum::<f64>() * u[k]).sum();
//!     assert!(au.abs() < 1e-12);
//! }
//! # Ok::<(), nullspace_sim::Error>(())
//! ```
#![warn(missing_docs)]

mod config;
mod demonstrations;
mod episode;
mod error;
mod frame;
mod generate;
mod linalg;
mod policy;
mod reaching;
mod residual;
mod rng;
mod rollout;
mod surface;
mod toys;

pub use config::{JointTerms, WipingConfig};
pub use demonstrations::{
    generate_demonstrations, Demonstration, DemonstrationConfig, DemonstrationReport,
    DemonstrationStats, Demonstrations,
};
pub use episode::{Episode, EpisodeStats, Rejection};
pub use error::Error;
pub use frame::EeFrame;
pub use generate::{generate, generate_with, surface_normals, RejectionCounts, Report, Simulation};
pub use linalg::{surface_basis, DOF};
pub use policy::{WipingPolicy, STATE_DIM};
pub use reaching::{
    generate_reaching, reaching_policy, Reach, Reaching, ReachingConfig, REACHING_ROWS,
};
pub use residual::{add_residual, ResidualConfig};
pub use rollout::{
    path_metrics, rollout, Controller, ControllerError, FnController, LearnedController,
    PathMetrics, Rollout, RolloutConfig, RolloutStart,
};
pub use surface::{lambda, Decomposition, Surface, CONSTRAINT_ROWS, TASK_ROWS};
pub use toys::{
    generate_planar_arm, generate_toy, planar_jacobian, planar_policy, PlanarArmConfig, ToyConfig,
    ToyNoise, ToyPolicy, PLANAR_REST,
};
