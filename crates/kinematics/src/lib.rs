//! URDF forward kinematics and Jacobians for serial robots.
//!
//! Load a robot from URDF (a file, a string, or an [`urdf_rs::Robot`]), pick the serial
//! chain between a base and a tip link, and evaluate at a joint configuration `q`:
//!
//! - the tip pose ([`Chain::forward`]) and every joint frame ([`Chain::joint_frames`]);
//! - the 6 x n geometric Jacobian (tip linear velocity, then angular velocity, base frame);
//! - the 9 x n frame Jacobian `J(x) = d/dq [p_ee; x_ee; y_ee]` that the paper's surface
//!   constraint `A(x) = Lambda(n) J(x)` is built on (Armesto et al. 2017, eq. 24-29), with
//!   rows `J_pos`, `-[x_ee]_x J_rot`, `-[y_ee]_x J_rot`.
//!
//! [`Chain::jacobians_into`] fills caller-owned [`Jacobians`] buffers and allocates
//! nothing; [`Chain::jacobian_into`] writes one Jacobian ([`JacobianRows`]: frame,
//! geometric or position), and [`Chain::jacobians_batch`] does so for many
//! configurations per call. Fixed transforms are multiplied out when the chain is built, so
//! each moving joint costs one constant transform and one elementary rotation.
//!
//! Two models ship with the crate, written from the Denavit-Hartenberg tables in `docs/kinematics.md`
//! section 7 with the flange as tip: [`Chain::iiwa7`] (KUKA LBR iiwa 7 R800) and
//! [`Chain::lwr4`] (KUKA LWR 4). See `docs/kinematics.md` for the conventions and the
//! derivation.
//!
//! # Example
//! ```
//! use nullspace_kinematics::{Chain, JacobianRows, Jacobians};
//!
//! let robot = Chain::iiwa7();
//! let q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
//! let mut out = Jacobians::new(robot.dof());
//! robot.jacobians_into(&q, &mut out)?;
//!
//! let pose = out.pose();
//! assert_eq!(pose, &robot.forward(&q)?);
//! // The first three rows of both Jacobians are the position Jacobian J_pos.
//! assert_eq!(out.geometric()[..3 * 7], out.frame()[..3 * 7]);
//! // Bad input is an error, not a panic.
//! assert!(robot.forward(&[0.0; 6]).is_err());
//!
//! // Three configurations, (3, 7) row-major, to three 9 x 7 frame Jacobians.
//! let batch: Vec<f64> = q.iter().chain(&[0.0; 7]).chain(&q).copied().collect();
//! let mut frames = vec![0.0; 3 * 9 * 7];
//! robot.jacobians_batch(&batch, JacobianRows::Frame, &mut frames)?;
//! assert_eq!(frames[..63], frames[2 * 63..]);
//! assert_eq!(&frames[..63], out.frame());
//! # Ok::<(), nullspace_kinematics::Error>(())
//! ```

#![warn(missing_docs)]

mod batch;
mod chain;
mod error;
mod forward;
mod math;
pub mod models;

pub use batch::JacobianRows;
pub use chain::{Chain, Joint, JointKind, Limits};
pub use error::Error;
pub use forward::{Jacobians, Pose};
pub use models::{dh_forward, DhRow};
/// The URDF parser this crate reads with, for [`Chain::from_robot`].
pub use urdf_rs;
