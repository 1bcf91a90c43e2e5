//! Integration tests of `nullspace-kinematics`.
#![allow(clippy::unwrap_used)]

mod chains;
mod errors;
mod models;
mod properties;
mod support;
