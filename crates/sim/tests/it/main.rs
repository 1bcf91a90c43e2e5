//! Integration tests: the checks of issue 3 on small generated data sets, recomputed
//! independently from the forward kinematics.
#![allow(clippy::unwrap_used)]
// Sample loops index several parallel arrays at once.
#![allow(clippy::needless_range_loop)]

mod demonstrations;
mod determinism;
mod generated;
