//! Integration tests: the checks of issue 3 on small generated data sets, recomputed
//! independently from the forward kinematics.
#![allow(clippy::unwrap_used)]

mod determinism;
mod generated;
