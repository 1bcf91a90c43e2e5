//! Integration tests of the `nullspace` command.
#![allow(clippy::unwrap_used)]

mod fk;
mod policy;
mod simulate;
