//! Integration tests of `nullspace-data`: round trips, corrupt files, numpy compatibility,
//! atomic writes.
#![allow(clippy::unwrap_used)]

mod common;
mod files;
mod mangled;
mod npz_compat;
mod roundtrip;
mod stream;
