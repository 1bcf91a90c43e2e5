//! `learn_policy` and `Policy` (Section IV): locally weighted CPL and CCL.

use std::path::PathBuf;

use nullspace_policy::{CclWeighting, FieldParams, PolicyModel, Projection, SelectionParams};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyType;

use crate::constraint::ConstraintModel;
use crate::convert::{groups, matrix, owned_mat_out, stack, OrValueError};

/// A learned unconstrained policy `pi_hat(x) = sum_m w_m(x) (W_m [x; 1]) / sum_m w_m(x)`,
/// local linear models under Gaussian receptive fields (eq. 19); the `.bin` file of
/// `nullspace learn-policy`.
#[pyclass(module = "nullspace", frozen)]
#[derive(Debug)]
pub struct Policy {
    pub(crate) inner: nullspace_policy::Policy,
}

#[pymethods]
impl Policy {
    /// `pi_hat(x_n)` for every row of `x` (N, n): an (N, q) array.
    fn predict<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        let x = matrix(x, "x")?;
        // `Policy::predict` refuses non-finite states, naming the row and column.
        let x = x.unchecked_rows();
        let view = x.view();
        let pred = py.detach(|| self.inner.predict(view)).or_value_error("predicting")?;
        Ok(owned_mat_out(py, &pred))
    }

    /// Writes the policy file (the CLI's `.bin`), atomically.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| self.inner.save(&path)).or_value_error(&format!("writing {}", path.display()))
    }

    /// Reads a policy file written by `save` or `nullspace learn-policy`.
    #[classmethod]
    fn load(_cls: &Bound<'_, PyType>, py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = py
            .detach(|| nullspace_policy::Policy::load(&path))
            .or_value_error(&format!("reading {}", path.display()))?;
        Ok(Policy { inner })
    }

    /// State dimension n.
    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }

    /// Action dimension q.
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }

    /// Number of local models K.
    #[getter]
    fn models(&self) -> usize {
        self.inner.models()
    }

    /// The fit report (a dict): method, ridge, per-model samples, effective samples and
    /// condition estimates.
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(self.inner.report()).or_value_error("report")?;
        py.import("json")?.call_method1("loads", (text,))
    }

    fn __repr__(&self) -> String {
        format!(
            "Policy(method={:?}, models={}, state_dim={}, action_dim={})",
            self.inner.report().method,
            self.inner.models(),
            self.inner.state_dim(),
            self.inner.action_dim()
        )
    }
}

/// Which projection the policy is learned under, with the projectors CPL needs.
enum Learner {
    Cpl(nullspace_data::Stack),
    Ccl,
}

/// The policy fit of `nullspace learn-policy`, in one place so it follows the CLI's
/// defaults: receptive fields by k-means and the coverage rule (or `models` fixed), and the
/// ridge, width and model family chosen by cross-validation (over `group` when it has
/// several groups) unless fixed by `ridge`, `width` and `model`.
#[allow(clippy::too_many_arguments)]
fn fit_policy(
    x: faer::MatRef<'_, f64>,
    u: faer::MatRef<'_, f64>,
    learner: &Learner,
    group: Option<&[i64]>,
    models: Option<usize>,
    choices: (Option<f64>, Option<f64>, Option<PolicyModel>),
    ccl_weighting: CclWeighting,
    seed: u64,
) -> Result<nullspace_policy::Policy, nullspace_policy::Error> {
    let field_params =
        FieldParams::with_models(models, nullspace_policy::fields::DEFAULT_SAMPLES_PER_MODEL, seed);
    let projection = match learner {
        Learner::Cpl(p) => Projection::Cpl(p.view()),
        Learner::Ccl => Projection::Ccl,
    };
    let (ridge, width, model) = choices;
    let selection = SelectionParams {
        seed,
        parallel: true,
        ccl_weighting,
        ..SelectionParams::fixing(ridge, width, model)
    };
    Ok(selection.fit(x, u, projection, group, &field_params)?.policy)
}

/// Learns the unconstrained policy `pi(x)` from null-space observations `u_n = N_n pi(x_n)`
/// (Section IV), as `nullspace learn-policy` does.
///
/// `method="cpl"` (constrained policy learning, eq. 17: minimises
/// `sum_n ||u_n - N̂_n pi_hat(x_n)||^2` with the learned projectors `N̂_n` of
/// `constraints`, a `ConstraintModel` or the path of its JSON file, at `jacobian` (N, t, q)
/// and `group`) or `"ccl"` (constraint-consistent learning, Howard et al. 2009: minimises
/// `sum_n w_n ||u_n - P_n pi_hat(x_n)||^2`, `P_n = u_n u_n^T / ||u_n||^2`, with
/// `ccl_weights` `"squared-norm"` (`w_n = ||u_n||^2`, for noise of a fixed level) or
/// `"uniform"` (`w_n = 1`, the paper's objective, for noise that grows with the motion),
/// as `--ccl-weights` of `nullspace learn-policy`). Local models:
/// `models` k-means centres (`None`: the coverage rule of Section V-B), receptive-field
/// width `width` standard deviations of each state dimension, ridge `ridge` relative to
/// each normal matrix, `model` `"local-linear"` (eq. 18-19) or `"global-rbf"` (normalised
/// RBF features, as the CCL toolbox's `ccl_learnp_pi`); each left `None` is chosen by
/// 5-fold cross-validation of the held-out residual (over the groups when there are
/// several), and `policy.report["selection"]` says what was chosen. k-means seed `seed`.
#[pyfunction]
#[pyo3(signature = (x, u, method="cpl", constraints=None, jacobian=None, group=None, models=None, width=None, ridge=None, seed=0, model=None, ccl_weights="squared-norm"))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn learn_policy(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
    method: &str,
    constraints: Option<&Bound<'_, PyAny>>,
    jacobian: Option<&Bound<'_, PyAny>>,
    group: Option<&Bound<'_, PyAny>>,
    models: Option<usize>,
    width: Option<f64>,
    ridge: Option<f64>,
    seed: u64,
    model: Option<&str>,
    ccl_weights: &str,
) -> PyResult<Policy> {
    // Outside this range h^2 or 1/h^2 of the weights (eq. 19) under- or overflows.
    if let Some(width) = width.filter(|w| !(1e-150..=1e150).contains(w)) {
        return Err(PyValueError::new_err(format!(
            "width={width}: must be between 1e-150 and 1e150 standard deviations (or None, \
             to choose it by cross-validation)"
        )));
    }
    let model = match model {
        None => None,
        Some("local-linear") => Some(PolicyModel::LocalLinear),
        Some("global-rbf") => Some(PolicyModel::GlobalRbf),
        Some(other) => {
            return Err(PyValueError::new_err(format!(
                "model={other:?}: expected \"local-linear\", \"global-rbf\" or None"
            )))
        }
    };
    let ccl_weighting = match ccl_weights {
        "squared-norm" => CclWeighting::SquaredNorm,
        "uniform" => CclWeighting::Uniform,
        other => {
            return Err(PyValueError::new_err(format!(
                "ccl_weights={other:?}: expected \"squared-norm\" or \"uniform\""
            )))
        }
    };
    let group = groups(group)?;
    let x = matrix(x, "x")?;
    let u = matrix(u, "u")?;
    let (x, u) = (x.rows()?, u.rows()?);
    let learner = match method {
        "cpl" => {
            let model = match constraints {
                Some(c) if c.is_instance_of::<ConstraintModel>() => {
                    c.cast::<ConstraintModel>()?.get().inner.clone()
                }
                Some(c) if !c.is_none() => {
                    let path: PathBuf = c.extract().map_err(|_| {
                        PyValueError::new_err(
                            "constraints: expected a ConstraintModel or the path of its JSON file",
                        )
                    })?;
                    crate::constraint::read_model(&path)?
                }
                _ => return Err(PyValueError::new_err(
                    "method=\"cpl\" needs constraints= (a ConstraintModel from learn_constraint) \
                         and jacobian=",
                )),
            };
            let Some(jacobian) = jacobian.filter(|j| !j.is_none()) else {
                return Err(PyValueError::new_err(
                    "method=\"cpl\" needs jacobian= (N, t, q) for the projectors",
                ));
            };
            let jac = stack(jacobian, "jacobian")?;
            let jac = jac.blocks()?;
            let view = jac.view()?;
            let p = py
                .detach(|| model.projectors(view, group.as_deref()))
                .or_value_error("projectors from constraints")?;
            Learner::Cpl(p)
        }
        "ccl" => Learner::Ccl,
        other => {
            return Err(PyValueError::new_err(format!(
                "method={other:?}: expected \"cpl\" or \"ccl\""
            )))
        }
    };
    py.check_signals()?;
    let (xv, uv) = (x.view(), u.view());
    let inner = py
        .detach(|| {
            let choices = (ridge, width, model);
            fit_policy(xv, uv, &learner, group.as_deref(), models, choices, ccl_weighting, seed)
        })
        .or_value_error("fitting the policy")?;
    py.check_signals()?;
    let report = &inner.report().models;
    if report.iter().all(|m| m.samples == 0) {
        return Err(PyValueError::new_err(format!(
            "width={}: no training sample lies in any of the {} receptive fields, so \
             every local model is untrained and the policy would predict zero everywhere; \
             use a larger width (or width=None)",
            inner.fields().width(),
            report.len()
        )));
    }
    Ok(Policy { inner })
}
