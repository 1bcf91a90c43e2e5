//! Integration tests of the separation estimators.
#![allow(clippy::unwrap_used)]

mod ncl;
mod reaching;
mod task_velocity;
