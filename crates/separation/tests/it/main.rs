//! Integration tests of the separation estimators.
#![allow(clippy::unwrap_used)]

mod ncl;
mod task_velocity;
