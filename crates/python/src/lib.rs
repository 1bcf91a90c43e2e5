//! Python bindings of the nullspace crates: the `nullspace` package of SPEC section 11,
//! built by maturin (`pip install ./crates/python`).
//!
//! Every function wraps one library call of the crates (`docs/library.md`), so results
//! equal the CLI's to the bit on the same data and seed. Arrays come in as numpy arrays
//! of any memory order (float32 and integers converted to float64) and go out as numpy
//! arrays; every Rust error is a `ValueError` carrying the Rust message. Fits release
//! the GIL and check for Ctrl-C between their stages.
//!
//! The Python-facing documentation (with the paper's equations) is in the docstrings and
//! in `python/nullspace/__init__.pyi`; the walk-through is `docs/python.md`.

mod constraint;
mod convert;
mod data;
mod kinematics;
mod metrics;
mod policy;
mod timing;

use pyo3::prelude::*;

/// The native module `nullspace._native`; the package `nullspace` re-exports it.
#[pymodule]
#[pyo3(name = "_native")]
fn native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(kinematics::fk, m)?)?;
    m.add_function(wrap_pyfunction!(kinematics::jacobians, m)?)?;
    m.add_function(wrap_pyfunction!(data::read, m)?)?;
    m.add_function(wrap_pyfunction!(data::write, m)?)?;
    m.add_function(wrap_pyfunction!(data::simulate_wiping, m)?)?;
    m.add_function(wrap_pyfunction!(data::import_, m)?)?;
    m.add_class::<constraint::ConstraintModel>()?;
    m.add_function(wrap_pyfunction!(constraint::learn_constraint, m)?)?;
    m.add_class::<policy::Policy>()?;
    m.add_function(wrap_pyfunction!(policy::learn_policy, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::nupe, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::ncpe, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::ncce, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::nppe, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::npoe, m)?)?;
    m.add_function(wrap_pyfunction!(timing::_rust_seconds_learn_constraint, m)?)?;
    m.add_function(wrap_pyfunction!(timing::_rust_seconds_predict, m)?)?;
    Ok(())
}
