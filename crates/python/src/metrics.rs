//! The five metrics of SPEC section 2 (eq. 4-8): mean squared errors over a total
//! variance (sum of per-dimension sample variances, N-1 denominator).

use pyo3::prelude::*;

use crate::convert::{matrix, stack, OrValueError};

/// `N_n v_n` for every row of `v`, from (N, q, q) projectors.
fn project(
    projectors: &Bound<'_, PyAny>,
    name: &'static str,
    v: faer::MatRef<'_, f64>,
) -> PyResult<faer::Mat<f64>> {
    let p = stack(projectors, name)?;
    let p = p.blocks()?;
    nullspace_eval::project(p.view()?, v).or_value_error(&format!("`{name}`"))
}

/// nUPE (eq. 4): `mean_n ||pi_n - pi_hat_n||^2 / var(pi)`.
#[pyfunction]
pub(crate) fn nupe(pi: &Bound<'_, PyAny>, pi_hat: &Bound<'_, PyAny>) -> PyResult<f64> {
    let (pi, pi_hat) = (matrix(pi, "pi")?, matrix(pi_hat, "pi_hat")?);
    let (pi, pi_hat) = (pi.rows()?, pi_hat.rows()?);
    nullspace_eval::nupe(pi.view(), pi_hat.view()).or_value_error("nUPE")
}

/// nCPE (eq. 5): `mean_n ||ns_u_n - N_n pi_hat_n||^2 / var(pi)` with the true projectors
/// `N_n` (N, q, q); `pi` (the true policy) gives the normaliser.
#[pyfunction]
pub(crate) fn ncpe(
    ns_u: &Bound<'_, PyAny>,
    pi_hat: &Bound<'_, PyAny>,
    projectors: &Bound<'_, PyAny>,
    pi: &Bound<'_, PyAny>,
) -> PyResult<f64> {
    let (ns_u, pi_hat, pi) = (matrix(ns_u, "ns_u")?, matrix(pi_hat, "pi_hat")?, matrix(pi, "pi")?);
    let (ns_u, pi_hat, pi) = (ns_u.rows()?, pi_hat.rows()?, pi.rows()?);
    let projected = project(projectors, "projectors", pi_hat.view())?;
    nullspace_eval::ncpe(ns_u.view(), projected.as_ref(), pi.view()).or_value_error("nCPE")
}

/// nCCE (eq. 6): `mean_n ||ns_u_n - P_n pi_hat_n||^2 / var(pi)` with
/// `P_n = û_n û_n^T`, `û_n = ns_u_n / ||ns_u_n||`; `pi` gives the normaliser.
#[pyfunction]
pub(crate) fn ncce(
    ns_u: &Bound<'_, PyAny>,
    pi_hat: &Bound<'_, PyAny>,
    pi: &Bound<'_, PyAny>,
) -> PyResult<f64> {
    let (ns_u, pi_hat, pi) = (matrix(ns_u, "ns_u")?, matrix(pi_hat, "pi_hat")?, matrix(pi, "pi")?);
    let (ns_u, pi_hat, pi) = (ns_u.rows()?, pi_hat.rows()?, pi.rows()?);
    let truth = nullspace_eval::PolicyTruth { pi: pi.view(), ns_u: ns_u.view(), projectors: None };
    let scores = nullspace_eval::policy_scores(&truth, pi_hat.view()).or_value_error("nCCE")?;
    Ok(scores.ncce)
}

/// nPPE (eq. 7): `mean_n ||N_n pi_n - N̂_n pi_n||^2 / var(u)` with the true policy `pi`,
/// the true projectors `N_n` and the learned `N̂_n` (both (N, q, q)).
#[pyfunction]
pub(crate) fn nppe(
    pi: &Bound<'_, PyAny>,
    projectors_true: &Bound<'_, PyAny>,
    projectors_hat: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
) -> PyResult<f64> {
    let (pi, u) = (matrix(pi, "pi")?, matrix(u, "u")?);
    let (pi, u) = (pi.rows()?, u.rows()?);
    let truth = project(projectors_true, "projectors_true", pi.view())?;
    let learned = project(projectors_hat, "projectors_hat", pi.view())?;
    nullspace_eval::nppe(truth.as_ref(), learned.as_ref(), u.view()).or_value_error("nPPE")
}

/// nPOE (eq. 8): `mean_n ||ns_u_n - N̂_n ns_u_n||^2 / var(u)` with the learned `N̂_n`.
#[pyfunction]
pub(crate) fn npoe(
    ns_u: &Bound<'_, PyAny>,
    projectors_hat: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
) -> PyResult<f64> {
    let (ns_u, u) = (matrix(ns_u, "ns_u")?, matrix(u, "u")?);
    let (ns_u, u) = (ns_u.rows()?, u.rows()?);
    let learned = project(projectors_hat, "projectors_hat", ns_u.view())?;
    nullspace_eval::npoe(ns_u.view(), learned.as_ref(), u.view()).or_value_error("nPOE")
}
