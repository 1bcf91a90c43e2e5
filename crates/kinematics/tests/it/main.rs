//! Integration tests of `nullspace-kinematics`.
#![allow(clippy::unwrap_used)]
// Index loops mirror the matrix formulas they check.
#![allow(clippy::needless_range_loop)]

mod batch;
mod chains;
mod errors;
mod models;
mod peer;
mod properties;
mod support;
