//! The Rust side of `bench/overhead.py`: the library calls behind `learn_constraint` and
//! `Policy.predict`, timed inside Rust on arrays already converted, so the script can
//! compare them with the same calls made from Python in the same process and run.

use std::time::Instant;

use nullspace_constraints::{ConstraintParams, GroupedConstraints};
use pyo3::prelude::*;

use crate::convert::{matrix, stack, OrValueError};
use crate::policy::Policy;

/// Seconds of each of `repeats` calls of `GroupedConstraints::learn` (one group).
#[pyfunction]
#[pyo3(signature = (jacobian, u, rows=None, method="al-newton", seed=0, repeats=1))]
pub(crate) fn _rust_seconds_learn_constraint(
    py: Python<'_>,
    jacobian: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
    rows: Option<usize>,
    method: &str,
    seed: u64,
    repeats: usize,
) -> PyResult<Vec<f64>> {
    let method = method.parse().or_value_error("method")?;
    let params = ConstraintParams { method, rows, seed, ..Default::default() };
    let (jac, u) = (stack(jacobian, "jacobian")?, matrix(u, "u")?);
    let (jac, u) = (jac.unchecked_blocks(), u.unchecked_rows());
    let (jv, uv) = (jac.view()?, u.view());
    py.detach(|| {
        (0..repeats)
            .map(|_| {
                let start = Instant::now();
                let learned = GroupedConstraints::learn(jv, uv, None, &params)?;
                let seconds = start.elapsed().as_secs_f64();
                drop(std::hint::black_box(learned));
                Ok(seconds)
            })
            .collect::<Result<Vec<f64>, nullspace_constraints::Error>>()
    })
    .or_value_error("")
}

/// Seconds of each of `repeats` calls of `Policy::predict` on `x`.
#[pyfunction]
#[pyo3(signature = (policy, x, repeats=1))]
pub(crate) fn _rust_seconds_predict(
    py: Python<'_>,
    policy: &Policy,
    x: &Bound<'_, PyAny>,
    repeats: usize,
) -> PyResult<Vec<f64>> {
    let x = matrix(x, "x")?;
    let x = x.unchecked_rows();
    let xv = x.view();
    py.detach(|| {
        (0..repeats)
            .map(|_| {
                let start = Instant::now();
                let pred = policy.inner.predict(xv)?;
                let seconds = start.elapsed().as_secs_f64();
                drop(std::hint::black_box(pred));
                Ok(seconds)
            })
            .collect::<Result<Vec<f64>, nullspace_policy::Error>>()
    })
    .or_value_error("")
}
