//! `learn_constraint` and the learned model (Section III).

use std::path::PathBuf;

use nullspace_constraints::{ConstraintMethod, ConstraintParams, GroupedConstraints};
use pyo3::prelude::*;
use pyo3::types::{PyList, PyType};

use crate::convert::{blocks_out, groups, matrix, rows_out, stack, OrValueError};

/// The learned constraints `Lambda_g` (s x t, orthonormal rows), one per constraint set
/// (group), and their fit reports: the learned-constraint file of `nullspace
/// learn-constraint`.
#[pyclass(module = "nullspace", frozen)]
#[derive(Debug, Clone)]
pub struct ConstraintModel {
    pub(crate) inner: GroupedConstraints,
}

/// A learned-constraint file (JSON), every `Lambda` checked.
pub(crate) fn read_model(path: &std::path::Path) -> PyResult<GroupedConstraints> {
    let text =
        std::fs::read_to_string(path).or_value_error(&format!("reading {}", path.display()))?;
    GroupedConstraints::from_json(&text).or_value_error(&path.display().to_string())
}

/// JSON text as Python objects (dicts, lists, floats).
fn json_to_python<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

#[pymethods]
impl ConstraintModel {
    /// `Lambda_g` of each group, in group order: a list of (s, t) arrays.
    #[getter]
    fn lambdas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let arrays = self
            .inner
            .groups()
            .iter()
            .map(|g| {
                let l = g.model.lambda();
                let values = (0..l.nrows()).flat_map(|i| (0..l.ncols()).map(move |j| l[(i, j)]));
                rows_out(py, values.collect(), l.nrows(), l.ncols())
            })
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, arrays)
    }

    /// The group ids, ascending (the order of `lambdas` and `reports`).
    #[getter]
    fn groups(&self) -> Vec<i64> {
        self.inner.groups().iter().map(|g| g.group).collect()
    }

    /// The fit report of each group (dicts, as in the JSON file): rows and how they were
    /// chosen, iterations, max |Lambda Lambda^T - I|, KKT residual, the spectrum of
    /// M = sum_n v_n v_n^T (v_n = J_n u_n) and the identifiability note. `None` for a
    /// group given rather than learned.
    #[getter]
    fn reports<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let reports = self
            .inner
            .groups()
            .iter()
            .map(|g| match &g.report {
                Some(r) => {
                    let text = serde_json::to_string(r).or_value_error("report")?;
                    json_to_python(py, &text)
                }
                None => Ok(py.None().into_bound(py)),
            })
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, reports)
    }

    /// The learner (`"al-newton"`, `"eigen"`, `"spherical-lm"`), `None` for given models.
    #[getter]
    fn method(&self) -> Option<String> {
        self.inner.method().map(|m| m.to_string())
    }

    /// `N̂_n = I - A_n^+ A_n` with `A_n = Lambda_g J_n` for each sample `n` of group `g`
    /// (eq. 17's projector): an (N, q, q) array.
    #[pyo3(signature = (jacobian, group=None))]
    fn projectors<'py>(
        &self,
        py: Python<'py>,
        jacobian: &Bound<'py, PyAny>,
        group: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, numpy::PyArray3<f64>>> {
        let jac = stack(jacobian, "jacobian")?;
        let jac = jac.blocks()?;
        let group = groups(group)?;
        let jac_view = jac.view()?;
        let p = py
            .detach(|| self.inner.projectors(jac_view, group.as_deref()))
            .or_value_error("projectors")?;
        let shape = p.shape();
        blocks_out(py, p.into_vec(), shape)
    }

    /// The learned-constraint file (JSON text), as `nullspace learn-constraint` writes it.
    fn to_json(&self) -> PyResult<String> {
        self.inner.to_json().or_value_error("")
    }

    /// Writes the learned-constraint file (JSON), atomically.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let text = self.to_json()?;
        py.detach(|| nullspace_data::write_bytes_atomic(&path, text.as_bytes()))
            .or_value_error(&format!("writing {}", path.display()))
    }

    /// Reads a learned-constraint file, checking every `Lambda`.
    #[classmethod]
    fn load(_cls: &Bound<'_, PyType>, path: PathBuf) -> PyResult<Self> {
        Ok(ConstraintModel { inner: read_model(&path)? })
    }

    /// Given constraints: `lambdas[g]` (a (G, s, t) array or a list of (s, t) arrays) is
    /// `Lambda` of group `g` (the `lambda` array of a data file, ground truth).
    #[classmethod]
    fn from_lambdas(_cls: &Bound<'_, PyType>, lambdas: &Bound<'_, PyAny>) -> PyResult<Self> {
        let l = stack(lambdas, "lambdas")?;
        let l = l.blocks()?;
        let inner = GroupedConstraints::from_lambdas(l.view()?).or_value_error("`lambdas`")?;
        Ok(ConstraintModel { inner })
    }

    fn __repr__(&self) -> String {
        let g = self.inner.groups();
        let shape = g.first().map_or((0, 0), |g| (g.model.lambda().nrows(), g.model.t()));
        format!(
            "ConstraintModel(groups={}, s x t = {} x {}, method={:?})",
            g.len(),
            shape.0,
            shape.1,
            self.method()
        )
    }
}

/// Learns `Lambda` of each constraint set (Section III): minimises
/// `E(Lambda) = 1/2 sum_n ||Lambda J_n u_n||^2` subject to `Lambda Lambda^T = I` (eq. 11-15)
/// over the samples of each group, as `nullspace learn-constraint` does.
///
/// `jacobian` is (N, t, q), `u` (N, q) the observed null-space actions, `group` (N,) the
/// constraint set of each sample (`None`: one set). `rows` is s (`None`: chosen from the
/// spectrum of M); `method` `"al-newton"` (the paper's augmented Lagrangian with Newton
/// steps), `"eigen"` (closed form: the s eigenvectors of M with the smallest eigenvalues)
/// or `"spherical-lm"` (the literature baseline); `seed` the random initial point.
#[pyfunction]
#[pyo3(signature = (jacobian, u, group=None, rows=None, method="al-newton", seed=0))]
pub(crate) fn learn_constraint(
    py: Python<'_>,
    jacobian: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
    group: Option<&Bound<'_, PyAny>>,
    rows: Option<usize>,
    method: &str,
    seed: u64,
) -> PyResult<ConstraintModel> {
    let method: ConstraintMethod = method.parse().or_value_error(&format!("method={method:?}"))?;
    let params = ConstraintParams { method, rows, seed, ..Default::default() };
    params.check().or_value_error("parameters")?;
    let jac = stack(jacobian, "jacobian")?;
    let u = matrix(u, "u")?;
    let group = groups(group)?;
    // `Problem` refuses non-finite `jacobian` and `u` entries, naming array and sample.
    let (jac, u) = (jac.unchecked_blocks(), u.unchecked_rows());
    let (jac_view, u_view) = (jac.view()?, u.view());
    py.check_signals()?;
    let inner = py
        .detach(|| GroupedConstraints::learn(jac_view, u_view, group.as_deref(), &params))
        .or_value_error("")?;
    py.check_signals()?;
    Ok(ConstraintModel { inner })
}
