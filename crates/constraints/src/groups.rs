//! One constraint model per constraint set (group) of a data set: learning them, the
//! projectors `N̂_n` of every sample, nPPE / nPOE, and the learned-constraint file.

use faer::{Mat, MatMut, MatRef};
use nullspace_data::{Stack, StackRef};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::fit::ConstraintReport;
use crate::linalg::row_major;
use crate::model::{ConstraintModel, ProjectorWorkspace};
use crate::params::{ConstraintMethod, ConstraintParams};
use crate::stream::GroupedLearner;

/// Version of the learned-constraint file written by [`GroupedConstraints::to_json`].
/// Files without the field are the version-1 files written before it existed.
pub const CONSTRAINT_FILE_VERSION: u32 = 1;

/// The constraint of one group and how it was learned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupConstraint {
    /// The group id (the data set's `group` value).
    pub group: i64,
    /// `Lambda` of the group, stored in files as its rows.
    #[serde(rename = "lambda")]
    pub model: ConstraintModel,
    /// The fit report; `None` for a model given rather than learned (ground truth). A
    /// report another tool wrote in another shape is read as `None`: the model does not
    /// depend on it.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "lenient_report")]
    pub report: Option<ConstraintReport>,
    /// nPPE and nPOE on the group's samples, when they were scored.
    #[serde(default, skip_serializing_if = "Option::is_none", flatten)]
    pub scores: Option<ConstraintScores>,
}

fn lenient_report<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<Option<ConstraintReport>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Stored {
        Report(Box<ConstraintReport>),
        Other(serde::de::IgnoredAny),
    }
    Ok(match Stored::deserialize(d)? {
        Stored::Report(r) => Some(*r),
        Stored::Other(_) => None,
    })
}

/// nPPE (eq. 7) and nPOE (eq. 8) of a learned constraint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConstraintScores {
    /// `mean ||N_n pi_n - N̂_n pi_n||^2 / var(u)`.
    pub nppe: f64,
    /// `mean ||ns_u_n - N̂_n ns_u_n||^2 / var(u)`.
    pub npoe: f64,
}

/// The ground truth nPPE and nPOE are computed from, one row per sample.
#[derive(Debug, Clone, Copy)]
pub struct ConstraintTruth<'a> {
    /// `(N, q)` unconstrained policy `pi(x_n)`.
    pub pi: MatRef<'a, f64>,
    /// `(N, q)` noise-free null-space component `N_n pi(x_n)`.
    pub ns_u: MatRef<'a, f64>,
    /// `(N, q)` actions the constraint was learned from (the normaliser of eq. 7-8).
    pub u: MatRef<'a, f64>,
}

/// One [`ConstraintModel`] per group, in ascending group order; the learned-constraint
/// file of `nullspace learn-constraint` (JSON).
///
/// # Example
/// Two constraint sets of a point robot (`J = I`): one blocks `z`, the other `x`.
/// ```
/// use faer::Mat;
/// use nullspace_constraints::{ConstraintParams, GroupedConstraints};
/// use nullspace_data::StackRef;
///
/// let n = 40;
/// let jacobians: Vec<f64> = (0..n).flat_map(|_| [1.0, 0., 0., 0., 1., 0., 0., 0., 1.]).collect();
/// let groups: Vec<i64> = (0..n).map(|i| (i % 2) as i64).collect();
/// let u = Mat::from_fn(n, 3, |i, j| {
///     let a = i as f64;
///     match (i % 2, j) { (0, 2) | (1, 0) => 0.0, (_, 1) => a.cos(), _ => a.sin() }
/// });
/// let jac = StackRef::new(&jacobians, n, 3, 3)?;
/// let params = ConstraintParams { rows: Some(1), ..Default::default() };
/// let learned = GroupedConstraints::learn(jac, u.as_ref(), Some(&groups), &params)?;
/// assert!((learned.model_of(0)?.lambda()[(0, 2)].abs() - 1.0).abs() < 1e-12);
/// assert!((learned.model_of(1)?.lambda()[(0, 0)].abs() - 1.0).abs() < 1e-12);
/// let projectors = learned.projectors(jac, Some(&groups))?; // N̂_n, 3 x 3 each
/// assert_eq!(projectors.shape(), [n, 3, 3]);
/// let back = GroupedConstraints::from_json(&learned.to_json()?)?;
/// assert_eq!(back, learned);
/// # Ok::<(), nullspace_constraints::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "StoredConstraints")]
pub struct GroupedConstraints {
    format_version: u32,
    /// The learner; `None` for ground truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    method: Option<ConstraintMethod>,
    groups: Vec<GroupConstraint>,
}

/// The file form, checked on the way in.
#[derive(Deserialize)]
struct StoredConstraints {
    #[serde(default = "first_version")]
    format_version: u32,
    #[serde(default)]
    method: Option<ConstraintMethod>,
    groups: Vec<GroupConstraint>,
}

fn first_version() -> u32 {
    1
}

impl TryFrom<StoredConstraints> for GroupedConstraints {
    type Error = Error;
    fn try_from(s: StoredConstraints) -> Result<Self> {
        if s.format_version != CONSTRAINT_FILE_VERSION {
            return Err(Error::BadFile {
                reason: format!(
                    "format version {} (this build reads {CONSTRAINT_FILE_VERSION})",
                    s.format_version
                ),
            });
        }
        GroupedConstraints::new(s.method, s.groups)
    }
}

impl GroupedConstraints {
    /// Groups given as they are; ids must be distinct and the models of one `t`.
    ///
    /// # Errors
    /// [`Error::BadFile`] for no groups, a repeated id or models of different `t`.
    pub fn new(method: Option<ConstraintMethod>, mut groups: Vec<GroupConstraint>) -> Result<Self> {
        groups.sort_by_key(|g| g.group);
        if groups.is_empty() {
            return Err(Error::BadFile { reason: "no groups".into() });
        }
        if let Some(w) = groups.windows(2).find(|w| w[0].group == w[1].group) {
            return Err(Error::BadFile { reason: format!("group {} appears twice", w[0].group) });
        }
        let t = groups[0].model.t();
        if let Some(g) = groups.iter().find(|g| g.model.t() != t) {
            return Err(Error::BadFile {
                reason: format!(
                    "group {} has t = {}, group {} has t = {t}",
                    g.group,
                    g.model.t(),
                    groups[0].group
                ),
            });
        }
        Ok(Self { format_version: CONSTRAINT_FILE_VERSION, method, groups })
    }

    /// Learns one `Lambda` per group (Section III) from each group's samples.
    ///
    /// `jacobians` holds `J(x_n)` (`t x q`) and `u` the observed null-space actions, one per
    /// sample; `groups` the group of each sample (`None`: all in group 0). Group `g` starts
    /// from its own random stream, `derive_seed(params.seed, 1 + g)`, so its model does not
    /// depend on which other groups are in the data.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] naming the argument whose length or width disagrees,
    /// [`Error::NonFinite`], or the fit error of a group.
    pub fn learn(
        jacobians: StackRef<'_>,
        u: MatRef<'_, f64>,
        groups: Option<&[i64]>,
        params: &ConstraintParams,
    ) -> Result<Self> {
        params.check()?;
        check_lengths(jacobians.len(), u.nrows(), groups)?;
        if jacobians.cols() != u.ncols() {
            return Err(Error::DimensionMismatch {
                what: "columns of each jacobian (q, the columns of u)",
                expected: u.ncols(),
                found: jacobians.cols(),
            });
        }
        // One code path with the streamed learner: the same chunks, the same bits.
        let mut learner = GroupedLearner::new(jacobians.rows(), u.ncols(), params.method);
        learner.push(jacobians, &row_major(u), groups)?;
        learner.learn(params)
    }

    /// The ground-truth models `lambdas[g]` of groups `g = 0, 1, ...` (the `lambda` array
    /// of a data file).
    ///
    /// # Errors
    /// As [`ConstraintModel::new`] for each matrix.
    pub fn from_lambdas(lambdas: StackRef<'_>) -> Result<Self> {
        let groups = (0..lambdas.len())
            .map(|g| {
                Ok(GroupConstraint {
                    group: g as i64,
                    model: ConstraintModel::new(lambdas.matrix(g).to_owned())?,
                    report: None,
                    scores: None,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Self::new(None, groups)
    }

    /// The learner, `None` for ground truth.
    pub fn method(&self) -> Option<ConstraintMethod> {
        self.method
    }

    /// The groups, ascending by id.
    pub fn groups(&self) -> &[GroupConstraint] {
        &self.groups
    }

    /// The model of group `group`.
    ///
    /// # Errors
    /// [`Error::UnknownGroup`] (with sample 0) when there is none.
    pub fn model_of(&self, group: i64) -> Result<&ConstraintModel> {
        self.find(group).ok_or(Error::UnknownGroup { group, sample: 0 })
    }

    fn find(&self, group: i64) -> Option<&ConstraintModel> {
        self.groups.binary_search_by_key(&group, |g| g.group).ok().map(|k| &self.groups[k].model)
    }

    /// `N̂_n = I - A_n^+ A_n`, `A_n = Lambda_g J(x_n)` with `g` the group of sample `n`: a
    /// `q x q` matrix per sample, the input of constrained policy learning (eq. 17).
    ///
    /// # Errors
    /// [`Error::UnknownGroup`] naming the first sample of a group without a model,
    /// [`Error::DimensionMismatch`] for Jacobians of another `t` or a `groups` of another
    /// length.
    pub fn projectors(&self, jacobians: StackRef<'_>, groups: Option<&[i64]>) -> Result<Stack> {
        let (n, t, q) = (jacobians.len(), jacobians.rows(), jacobians.cols());
        check_groups(n, groups)?;
        let mut out = Stack::zeros(n, q, q);
        let mut ws = ProjectorWorkspace::new();
        for (i, block) in out.as_mut_slice().chunks_exact_mut(q * q).enumerate() {
            let g = groups.map_or(0, |g| g[i]);
            let model = self.find(g).ok_or(Error::UnknownGroup { group: g, sample: i })?;
            let j = MatRef::from_row_major_slice(jacobians.block(i), t, q);
            model
                .null_space_projector_into(
                    j,
                    MatMut::from_row_major_slice_mut(block, q, q),
                    &mut ws,
                )
                .map_err(|e| at_sample(e, i))?;
        }
        Ok(out)
    }

    /// nPPE and nPOE of each group's model on that group's samples, in group order.
    ///
    /// # Errors
    /// As [`ConstraintModel::scores`], and [`Error::UnknownGroup`].
    pub fn scores(
        &self,
        jacobians: StackRef<'_>,
        groups: Option<&[i64]>,
        truth: &ConstraintTruth<'_>,
    ) -> Result<Vec<(i64, ConstraintScores)>> {
        let n = jacobians.len();
        check_lengths(n, truth.u.nrows(), groups)?;
        for (what, m) in
            [("rows of pi", truth.pi), ("rows of ns_u", truth.ns_u), ("rows of u", truth.u)]
        {
            if m.nrows() != n {
                return Err(Error::DimensionMismatch { what, expected: n, found: m.nrows() });
            }
        }
        // One code path with the streamed scorer: the same sums in the same order.
        let mut scorer = self.scorer(jacobians.rows(), jacobians.cols());
        scorer.push(
            jacobians,
            groups,
            &row_major(truth.pi),
            &row_major(truth.ns_u),
            &row_major(truth.u),
        )?;
        scorer.finish()
    }

    /// Stores `scores` beside the models of their groups (for the file).
    pub fn set_scores(&mut self, scores: &[(i64, ConstraintScores)]) {
        for (g, s) in scores {
            if let Ok(k) = self.groups.binary_search_by_key(g, |c| c.group) {
                self.groups[k].scores = Some(*s);
            }
        }
    }

    /// The learned-constraint file (pretty JSON, the layout of `docs/constraints.md`,
    /// with a `format_version`), ending in a newline.
    ///
    /// # Errors
    /// [`Error::BadFile`] if serialisation fails (a non-finite score).
    pub fn to_json(&self) -> Result<String> {
        let mut text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::BadFile { reason: e.to_string() })?;
        text.push('\n');
        Ok(text)
    }

    /// Reads a learned-constraint file, checking every model (orthonormal rows, `s < t`).
    ///
    /// # Errors
    /// [`Error::BadFile`] with the parser's message (which names the field at fault).
    pub fn from_json(text: &str) -> Result<Self> {
        serde_json::from_str(text).map_err(|e| Error::BadFile { reason: e.to_string() })
    }
}

impl ConstraintModel {
    /// nPPE and nPOE of this model on all samples of `truth` (eq. 7-8), with `N̂_n`
    /// from `jacobians`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] for arrays of different lengths, a metric error
    /// (fewer than two samples, constant `u`, non-finite values).
    pub fn scores(
        &self,
        jacobians: StackRef<'_>,
        truth: &ConstraintTruth<'_>,
    ) -> Result<ConstraintScores> {
        let idx: Vec<usize> = (0..jacobians.len()).collect();
        self.scores_on(jacobians, truth, &idx)
    }

    fn scores_on(
        &self,
        jacobians: StackRef<'_>,
        truth: &ConstraintTruth<'_>,
        idx: &[usize],
    ) -> Result<ConstraintScores> {
        let (t, q) = (jacobians.rows(), jacobians.cols());
        for (what, m) in
            [("rows of pi", truth.pi), ("rows of ns_u", truth.ns_u), ("rows of u", truth.u)]
        {
            if m.nrows() != jacobians.len() {
                return Err(Error::DimensionMismatch {
                    what,
                    expected: jacobians.len(),
                    found: m.nrows(),
                });
            }
        }
        let n = idx.len();
        let pick = |m: MatRef<'_, f64>| Mat::from_fn(n, m.ncols(), |k, a| m[(idx[k], a)]);
        let (pi, ns_u, u) = (pick(truth.pi), pick(truth.ns_u), pick(truth.u));
        let mut ws = ProjectorWorkspace::new();
        let (mut v, mut out) = (vec![0.0; q], vec![0.0; q]);
        let mut project = |m: &Mat<f64>| -> Result<Mat<f64>> {
            let mut projected = Mat::zeros(n, q);
            for (k, &i) in idx.iter().enumerate() {
                for a in 0..q {
                    v[a] = m[(k, a)];
                }
                let j = MatRef::from_row_major_slice(jacobians.block(i), t, q);
                self.project_into(j, &v, &mut out, &mut ws).map_err(|e| at_sample(e, i))?;
                for a in 0..q {
                    projected[(k, a)] = out[a];
                }
            }
            Ok(projected)
        };
        let (npi, nns) = (project(&pi)?, project(&ns_u)?);
        // On noise-free data ns_u is the true projected policy N pi.
        Ok(ConstraintScores {
            nppe: nullspace_eval::nppe(ns_u.as_ref(), npi.as_ref(), u.as_ref())?,
            npoe: nullspace_eval::npoe(ns_u.as_ref(), nns.as_ref(), u.as_ref())?,
        })
    }
}

/// A per-matrix error of the model's projector, pointed at the sample it came from.
pub(crate) fn at_sample(e: Error, sample: usize) -> Error {
    match e {
        Error::NonFinite { what, .. } => Error::NonFinite { what, sample },
        e => e,
    }
}

fn check_groups(n: usize, groups: Option<&[i64]>) -> Result<()> {
    match groups {
        Some(g) if g.len() != n => Err(Error::DimensionMismatch {
            what: "length of groups (one per jacobian)",
            expected: n,
            found: g.len(),
        }),
        _ => Ok(()),
    }
}

/// Checks that there is one Jacobian (and one group id) per row.
fn check_lengths(jacobians: usize, rows: usize, groups: Option<&[i64]>) -> Result<()> {
    if rows != jacobians {
        return Err(Error::DimensionMismatch {
            what: "number of jacobians (one per row of u)",
            expected: rows,
            found: jacobians,
        });
    }
    check_groups(jacobians, groups)
}
