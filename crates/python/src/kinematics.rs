//! `fk` and `jacobians`: the kinematics of `nullspace fk` and `nullspace jacobians`.

use nullspace_kinematics::{models, Chain, JacobianRows, Jacobians};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{blocks_out, matrix, rows_out, vec_out, Input, OrValueError};

/// The chain named by `robot` (`"iiwa7"`, `"lwr4"` or a URDF path) between `base` and
/// `tip`, as the CLI's `--robot/--base/--tip` load it.
pub(crate) fn load_robot(robot: &str, base: Option<&str>, tip: Option<&str>) -> PyResult<Chain> {
    let context = || format!("robot {robot}");
    match (robot, base, tip) {
        ("iiwa7", None, None) => Ok(Chain::iiwa7()),
        ("lwr4", None, None) => Ok(Chain::lwr4()),
        ("iiwa7", ..) => {
            Chain::from_urdf_str_between(models::IIWA7_URDF, base, tip).or_value_error(&context())
        }
        ("lwr4", ..) => {
            Chain::from_urdf_str_between(models::LWR4_URDF, base, tip).or_value_error(&context())
        }
        (path, ..) => Chain::from_urdf_file_between(path, base, tip)
            .or_value_error(&format!("loading robot from {path}")),
    }
}

/// Forward kinematics and both Jacobians of `robot` at the joint values `q` (base to tip).
///
/// Returns a dict: `position` (3,), `rotation` (3, 3) whose columns are the tip frame's
/// axes in the base frame, `geometric_jacobian` (6, n) (linear velocity of the tip origin,
/// then angular velocity) and `frame_jacobian` (9, n) = d/dq [p; x_axis; y_axis].
#[pyfunction]
#[pyo3(signature = (robot, q, base=None, tip=None))]
pub(crate) fn fk<'py>(
    py: Python<'py>,
    robot: &str,
    q: &Bound<'py, PyAny>,
    base: Option<&str>,
    tip: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let chain = load_robot(robot, base, tip)?;
    let q = Input::new(q, "q", 1)?;
    let q = q.values()?;
    let n = chain.dof();
    let mut jac = Jacobians::new(n);
    chain.jacobians_into(&q, &mut jac).or_value_error(&format!("`q` for {robot} ({n} joints)"))?;
    let out = PyDict::new(py);
    out.set_item("position", vec_out(py, jac.pose().position.to_vec()))?;
    let rotation: Vec<f64> = jac.pose().rotation.iter().flatten().copied().collect();
    out.set_item("rotation", rows_out(py, rotation, 3, 3)?)?;
    out.set_item("geometric_jacobian", rows_out(py, jac.geometric().to_vec(), 6, n)?)?;
    out.set_item("frame_jacobian", rows_out(py, jac.frame().to_vec(), 9, n)?)?;
    Ok(out)
}

fn parse_rows(rows: &str) -> PyResult<JacobianRows> {
    match rows {
        "frame" => Ok(JacobianRows::Frame),
        "geometric" => Ok(JacobianRows::Geometric),
        "position" => Ok(JacobianRows::Position),
        other => Err(PyValueError::new_err(format!(
            "rows={other:?}: expected \"frame\", \"geometric\" or \"position\""
        ))),
    }
}

/// The Jacobian of `robot` at every row of `x`, whose first n columns are the joint
/// positions: a `(N, rows, n)` array, the `jacobian` of a data file (`nullspace
/// jacobians`). `rows` is `"frame"` (9: d/dq [p; x_axis; y_axis]), `"geometric"` (6) or
/// `"position"` (3).
#[pyfunction]
#[pyo3(signature = (robot, x, rows="frame", base=None, tip=None))]
pub(crate) fn jacobians<'py>(
    py: Python<'py>,
    robot: &str,
    x: &Bound<'py, PyAny>,
    rows: &str,
    base: Option<&str>,
    tip: Option<&str>,
) -> PyResult<Bound<'py, numpy::PyArray3<f64>>> {
    let chain = load_robot(robot, base, tip)?;
    let kind = parse_rows(rows)?;
    let x = matrix(x, "x")?;
    let x = x.rows()?;
    let n = chain.dof();
    if n == 0 {
        return Err(PyValueError::new_err(format!(
            "robot {robot}: no moving joint between {} and {}, so there is no Jacobian",
            chain.base_link(),
            chain.tip_link()
        )));
    }
    if x.cols < n {
        return Err(PyValueError::new_err(format!(
            "`x` has {} columns but robot {robot} has {n} joints; the first {n} columns of `x` \
             must be the joint positions",
            x.cols
        )));
    }
    let samples = x.rows;
    let mut out = vec![0.0; samples * kind.rows() * n];
    let result = py.detach(|| {
        if x.cols == n {
            chain.jacobians_batch(&x.values, kind, &mut out)
        } else {
            let q: Vec<f64> =
                x.values.chunks_exact(x.cols).flat_map(|row| &row[..n]).copied().collect();
            chain.jacobians_batch(&q, kind, &mut out)
        }
    });
    result.or_value_error("`x`")?;
    blocks_out(py, out, [samples, kind.rows(), n])
}
