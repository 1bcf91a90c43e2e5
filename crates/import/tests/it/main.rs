//! Integration tests of `nullspace-import`: the fixtures written by the ROS 2 Python writer
//! (`tests/fixtures/make_fixtures.py`), bags written with the mcap crate, CSV files.
#![allow(clippy::unwrap_used)]

mod csv;
mod fixtures;
mod mcap;
mod writer;
