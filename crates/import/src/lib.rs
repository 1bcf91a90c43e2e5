//! Real joint recordings to the arrays of a data set: ROS 2 bags (MCAP storage,
//! `sensor_msgs/msg/JointState` in CDR) and CSV files (`t,q1,...,qn`).
//!
//! A [`Recording`] holds the time stamps `t` (N,), the joint positions `x` (N x n) and
//! velocities `u` (N x n) the learners take as states and actions (Armesto et al., ICRA 2017,
//! eq. 1: `u = N(x) pi(x)` observed at states `x`). Joints are matched by name to a
//! [`JointOrder`] (a robot's movable joints base to tip, or a given list); messages may come in
//! any order (they are sorted by header stamp), hold extra joints, list joints in any order,
//! or leave `velocity` empty, in which case the velocities are differentiated from the
//! positions at their uneven stamps ([`differentiate`]).
//!
//! Everything a file can get wrong is an [`Error`] naming the message, line, joint or stamp:
//! a truncated or corrupt file, a missing topic (the error lists the topics there), another
//! message type, missing joints, repeated or decreasing stamps, gaps, an empty recording.
//! Nothing panics on bad input.
//!
//! # Example
//! ```
//! use nullspace_import::{read_csv, ImportParams, JointOrder, VelocityOrigin};
//!
//! # fn main() -> Result<(), nullspace_import::Error> {
//! let csv = "t,elbow,shoulder\n0.0,0.0,1.0\n0.1,0.2,1.0\n0.25,0.5,1.0\n";
//! let params = ImportParams {
//!     joints: JointOrder::Names(vec!["shoulder".into(), "elbow".into()]),
//!     ..ImportParams::default()
//! };
//! let rec = read_csv(csv.as_bytes(), &params)?;
//! assert_eq!(rec.joint_names, ["shoulder", "elbow"]);
//! assert_eq!(rec.positions, [1.0, 0.0, 1.0, 0.2, 1.0, 0.5]); // N x n, row-major
//! // The elbow moves at 2 rad/s: the differentiated velocity is exact for a line.
//! assert!((rec.velocities[3] - 2.0).abs() < 1e-12);
//! assert!(matches!(rec.velocity_source, VelocityOrigin::Differentiated(_)));
//!
//! // A decreasing time names its line.
//! let bad = "t,shoulder,elbow\n0.0,1,0\n0.1,1,0\n0.05,1,0\n";
//! let err = read_csv(bad.as_bytes(), &params).unwrap_err();
//! assert_eq!(err.to_string(), "line 4: t = 0.05 is not after t = 0.1 on the line before");
//! # Ok(())
//! # }
//! ```
//!
//! MCAP files are read the same way with [`read_mcap`] (give it a `BufReader<File>`).
#![warn(missing_docs)]

mod bag;
mod cdr;
mod csv;
mod error;
mod params;
mod recording;

// The tests' CDR and MCAP writer, shared with the integration tests and the benchmark.
#[cfg(test)]
#[path = "../tests/it/writer.rs"]
mod writer;

pub use bag::{read_mcap, JOINT_STATE_SCHEMA};
pub use csv::read_csv;
// One differencing routine for the workspace, in the lowest crate both the importer and the
// simulator use.
pub use error::{CdrProblem, Error};
pub use nullspace_data::{differentiate, Smoothing};
pub use params::{ImportParams, JointOrder, VelocitySource};
pub use recording::{Gap, Recording, VelocityOrigin};
