//! Separating a data set, constraint set by constraint set.

use std::time::Instant;

use faer::MatRef;
use nullspace_constraints::{ConstraintModel, ProjectorWorkspace};
use nullspace_data::{Dataset, Matrix};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::attractor::fit_group_attractor;
use crate::error::{Error, Result};
use crate::ncl::fit_ncl;
use crate::params::{SeparationMethod, SeparationParams, ValidSeparationParams};
use crate::task::fit_group;

/// The separation of one constraint set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupReport {
    /// The constraint set (`group`).
    pub group: i64,
    /// Its samples.
    pub samples: usize,
    /// The method's objective: `E(W) / sum |u|^2` for [`Ncl`](SeparationMethod::Ncl),
    /// `E(Lambda) / sum |ṽ|^2` for [`TaskVelocity`](SeparationMethod::TaskVelocity).
    pub objective: f64,
    /// Levenberg-Marquardt iterations ([`Ncl`](SeparationMethod::Ncl)), 1 otherwise.
    pub iterations: usize,
    /// [`Ncl`](SeparationMethod::Ncl): `E(W)` at the start and after each accepted step.
    pub objective_history: Vec<f64>,
    /// [`TaskVelocity`](SeparationMethod::TaskVelocity): the learned `Lambda` (`s x t`,
    /// row-major), empty for [`Ncl`](SeparationMethod::Ncl).
    pub lambda: Vec<f64>,
    /// [`TaskVelocity`](SeparationMethod::TaskVelocity): its rows `s`.
    pub rows: usize,
    /// [`TaskVelocity`](SeparationMethod::TaskVelocity): the normalised spectrum of the
    /// detrended `M̃` (ascending); [`TaskAttractor`](SeparationMethod::TaskAttractor): of
    /// `M(K)` at the chosen gain.
    pub spectrum: Vec<f64>,
    /// [`TaskAttractor`](SeparationMethod::TaskAttractor): the chosen task gain `K` (in
    /// the units of `1 / t`), `None` otherwise.
    #[serde(default)]
    pub task_gain: Option<f64>,
}

/// Summary of a separation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeparationReport {
    /// The method.
    pub method: SeparationMethod,
    /// `sum over groups of the objective x samples / all samples`.
    pub objective: f64,
    /// Largest iteration count of a group.
    pub iterations: usize,
    /// Wall-clock time of [`ValidSeparationParams::fit`].
    pub seconds: f64,
    /// `rms |ŵ| / rms |u|`: the share of the observed action kept as null-space motion.
    pub kept_fraction: f64,
    /// One entry per constraint set, ascending.
    pub groups: Vec<GroupReport>,
}

/// The estimate and its report.
#[derive(Debug, Clone, PartialEq)]
pub struct Separation {
    /// `ŵ_n`, the estimated null-space component of each sample (`N x q`): what
    /// constraint and policy learning take as `u`.
    pub null_space: Matrix,
    /// `u_n - ŵ_n`, the estimated task part.
    pub task: Matrix,
    /// How it went.
    pub report: SeparationReport,
}

impl SeparationParams {
    /// [`check`](Self::check) then [`ValidSeparationParams::fit`].
    ///
    /// # Errors
    /// As both.
    pub fn fit(&self, data: &Dataset) -> Result<Separation> {
        self.check()?.fit(data)
    }
}

struct GroupOut {
    report: GroupReport,
    /// `(sample, ŵ)` rows of this group.
    rows: Vec<(usize, Vec<f64>)>,
}

impl ValidSeparationParams {
    /// Separates `data.u` into `ŵ` and `u - ŵ`, one fit per constraint set (`group`;
    /// absent: one set), with the method of the parameters.
    ///
    /// # Requirements
    /// `x` and `u` for [`Ncl`](SeparationMethod::Ncl); `jacobian` as well for
    /// [`TaskVelocity`](SeparationMethod::TaskVelocity), which finds the demonstrations
    /// from `t` (a new one where `t` does not increase) or, without `t`, takes each
    /// contiguous run of a group as one and the sample index as time.
    ///
    /// # Errors
    /// [`Error::MissingArray`], [`Error::NonFinite`], [`Error::TooFewSamples`],
    /// [`Error::TooManyRows`], [`Error::KMeans`], [`Error::Factorisation`].
    pub fn fit(&self, data: &Dataset) -> Result<Separation> {
        let start = Instant::now();
        let p = self.0;
        check_finite("u", data.u.as_slice(), data.u.cols())?;
        check_finite("x", data.x.as_slice(), data.x.cols())?;
        if p.method != SeparationMethod::Ncl && data.jacobian.is_none() {
            return Err(Error::MissingArray { method: p.method.name(), array: "jacobian" });
        }
        let groups: Vec<(i64, Vec<usize>)> =
            data.groups().into_iter().map(|g| (g, data.indices_of_group(g))).collect();
        let one = |(g, idx): &(i64, Vec<usize>)| separate_group(data, &p, *g, idx);
        // Every group's result first, then the first error in group order: rayon's
        // collect into a `Result` stops at whichever error a thread meets first, and the
        // message would name a different group from run to run.
        let outs: Vec<GroupOut> = if p.parallel {
            groups
                .par_iter()
                .map(one)
                .collect::<Vec<Result<_>>>()
                .into_iter()
                .collect::<Result<_>>()?
        } else {
            groups.iter().map(one).collect::<Result<_>>()?
        };
        let (n, q) = (data.len(), data.action_dim());
        let mut w = vec![0.0; n * q];
        let mut reports = Vec::with_capacity(outs.len());
        for out in outs {
            for (i, row) in out.rows {
                w[i * q..(i + 1) * q].copy_from_slice(&row);
            }
            reports.push(out.report);
        }
        let u = data.u.as_slice();
        let task: Vec<f64> = u.iter().zip(&w).map(|(a, b)| a - b).collect();
        let norm2 = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>();
        let kept = if norm2(u) > 0.0 { (norm2(&w) / norm2(u)).sqrt() } else { 0.0 };
        let objective =
            reports.iter().map(|r| r.objective * r.samples as f64).sum::<f64>() / n.max(1) as f64;
        let iterations = reports.iter().map(|r| r.iterations).max().unwrap_or(0);
        // Shapes are those of `u`, so these constructions cannot fail; map anyway.
        let to_matrix = |v: Vec<f64>| {
            Matrix::new(n, q, v).map_err(|_| Error::DimensionMismatch {
                what: "estimate (rows x columns of u)",
                expected: n * q,
                found: 0,
            })
        };
        Ok(Separation {
            null_space: to_matrix(w)?,
            task: to_matrix(task)?,
            report: SeparationReport {
                method: p.method,
                objective,
                iterations,
                seconds: start.elapsed().as_secs_f64(),
                kept_fraction: kept,
                groups: reports,
            },
        })
    }
}

fn check_finite(what: &'static str, v: &[f64], cols: usize) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(k) => Err(Error::NonFinite { what, row: k / cols.max(1), col: k % cols.max(1) }),
        None => Ok(()),
    }
}

fn separate_group(
    data: &Dataset,
    p: &SeparationParams,
    group: i64,
    idx: &[usize],
) -> Result<GroupOut> {
    let (q, nx) = (data.action_dim(), data.state_dim());
    let u_all = data.u.view();
    let sub = |m: MatRef<'_, f64>, cols: usize| {
        faer::Mat::from_fn(idx.len(), cols, |k, c| m[(idx[k], c)])
    };
    match p.method {
        SeparationMethod::Ncl => {
            let (x, u) = (sub(data.x.view(), nx), sub(u_all, q));
            let (model, lm) = fit_ncl(x.as_ref(), u.as_ref(), p, group)?;
            let w = model.predict(x.as_ref())?;
            let total: f64 = u.as_ref().squared_norm_l2();
            let e = lm.objective_history.last().copied().unwrap_or(0.0);
            Ok(GroupOut {
                rows: idx
                    .iter()
                    .enumerate()
                    .map(|(k, &i)| (i, (0..q).map(|c| w[(k, c)]).collect()))
                    .collect(),
                report: GroupReport {
                    group,
                    samples: idx.len(),
                    objective: if total > 0.0 { e / total } else { 0.0 },
                    iterations: lm.iterations,
                    objective_history: lm.objective_history,
                    lambda: Vec::new(),
                    rows: 0,
                    spectrum: Vec::new(),
                    task_gain: None,
                },
            })
        }
        SeparationMethod::TaskVelocity | SeparationMethod::TaskAttractor => {
            let jac = data
                .jacobian
                .as_ref()
                .ok_or(Error::MissingArray { method: p.method.name(), array: "jacobian" })?;
            let (fit, task_gain) = if p.method == SeparationMethod::TaskVelocity {
                (fit_group(jac, u_all, data.t.as_deref(), idx, p, group)?, None)
            } else {
                let (fit, k) = fit_group_attractor(
                    jac,
                    data.x.view(),
                    u_all,
                    data.t.as_deref(),
                    idx,
                    p,
                    group,
                )?;
                (fit, Some(k))
            };
            let lambda = faer::Mat::from_fn(fit.rows, fit.t, |i, j| fit.lambda[i * fit.t + j]);
            let model = ConstraintModel::new(lambda)?;
            let mut ws = ProjectorWorkspace::new();
            let jv = jac.view();
            let mut rows = Vec::with_capacity(idx.len());
            for &i in idx {
                let mut out = vec![0.0; q];
                model.project_into(jv.matrix(i), data.u.row(i), &mut out, &mut ws)?;
                rows.push((i, out));
            }
            Ok(GroupOut {
                rows,
                report: GroupReport {
                    group,
                    samples: idx.len(),
                    objective: fit.objective,
                    iterations: 1,
                    objective_history: Vec::new(),
                    lambda: fit.lambda,
                    rows: fit.rows,
                    spectrum: fit.spectrum,
                    task_gain,
                },
            })
        }
    }
}
