//! Integration tests of the constraint learners.
#![allow(clippy::unwrap_used)]

mod common;
mod groups;
mod learners;
mod properties;
mod stream;
