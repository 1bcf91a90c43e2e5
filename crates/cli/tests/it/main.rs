//! Integration tests of the `nullspace` command.
#![allow(clippy::unwrap_used)]

mod fk;
mod learn_constraint;
mod policy;
mod simulate;
