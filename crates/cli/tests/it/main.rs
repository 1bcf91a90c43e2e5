//! Integration tests of the `nullspace` command.
#![allow(clippy::unwrap_used)]

mod common;
mod fk;
mod import;
mod jacobians;
mod learn_constraint;
mod overflow;
mod policy;
mod rollout;
mod separate;
mod simulate;
