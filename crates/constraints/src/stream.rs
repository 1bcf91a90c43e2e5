//! Constraint learning and scoring fed block by block: the per-group accumulators behind
//! [`GroupedConstraints::learn`] and [`GroupedConstraints::scores`], usable on data that
//! never sits in memory whole (a file read in blocks, `nullspace_data::stream`).
//!
//! Blocks may split a group, and groups may come in any order and interleave. The results
//! do not depend on how the samples are cut into blocks, bit for bit: each group's samples
//! reach its [`Problem`] one chunk of the accumulation kernel (128 samples) per call, the
//! remainder held until the next block or the end; the score sums run over each group's
//! samples in order.

use std::collections::BTreeMap;

use faer::MatRef;
use nullspace_data::StackRef;
use nullspace_eval::RunningError;

use crate::error::{Error, Result};
use crate::groups::{at_sample, ConstraintScores, GroupConstraint, GroupedConstraints};
use crate::model::ProjectorWorkspace;
use crate::params::{ConstraintMethod, ConstraintParams};
use crate::problem::{Problem, CHUNK};

/// A group's problem and the samples not yet in it (fewer than one chunk).
#[derive(Debug)]
struct Pending {
    problem: Problem,
    jacobians: Vec<f64>,
    u: Vec<f64>,
}

/// The statistics of [`GroupedConstraints::learn`], gathered block by block.
///
/// # Example
/// The example of [`GroupedConstraints`], fed in blocks of 7 samples: the same models.
/// ```
/// use faer::Mat;
/// use nullspace_constraints::{ConstraintParams, GroupedConstraints, GroupedLearner};
/// use nullspace_data::StackRef;
///
/// let n = 40;
/// let jacobians: Vec<f64> = (0..n).flat_map(|_| [1.0, 0., 0., 0., 1., 0., 0., 0., 1.]).collect();
/// let groups: Vec<i64> = (0..n).map(|i| (i % 2) as i64).collect();
/// let u: Vec<f64> = (0..n)
///     .flat_map(|i| {
///         let a = i as f64;
///         if i % 2 == 0 { [a.sin(), a.cos(), 0.0] } else { [0.0, a.cos(), a.sin()] }
///     })
///     .collect();
/// let params = ConstraintParams { rows: Some(1), ..Default::default() };
/// let mut learner = GroupedLearner::new(3, 3, params.method);
/// for k in (0..n).step_by(7) {
///     let end = (k + 7).min(n);
///     let jac = StackRef::new(&jacobians[9 * k..9 * end], end - k, 3, 3)?;
///     learner.push(jac, &u[3 * k..3 * end], Some(&groups[k..end]))?;
/// }
/// let streamed = learner.learn(&params)?;
/// let whole = GroupedConstraints::learn(
///     StackRef::new(&jacobians, n, 3, 3)?,
///     Mat::from_fn(n, 3, |i, j| u[3 * i + j]).as_ref(),
///     Some(&groups),
///     &params,
/// )?;
/// assert_eq!(streamed.to_json()?, whole.to_json()?);
/// # Ok::<(), nullspace_constraints::Error>(())
/// ```
#[derive(Debug)]
pub struct GroupedLearner {
    t: usize,
    q: usize,
    method: ConstraintMethod,
    samples: usize,
    groups: BTreeMap<i64, Pending>,
}

/// Runs of consecutive samples of one group in a block: `(group, start, end)`.
fn runs(n: usize, groups: Option<&[i64]>) -> impl Iterator<Item = (i64, usize, usize)> + '_ {
    let mut start = 0;
    std::iter::from_fn(move || {
        if start >= n {
            return None;
        }
        let g = groups.map_or(0, |g| g[start]);
        let end = groups
            .map_or(n, |gs| gs[start..].iter().position(|&x| x != g).map_or(n, |k| start + k));
        let run = (g, start, end);
        start = end;
        Some(run)
    })
}

/// Checks that a block's arrays hold `n` samples of `t x q` Jacobians and `q` actions.
fn check_block(
    t: usize,
    q: usize,
    jacobians: StackRef<'_>,
    rows: usize,
    groups: Option<&[i64]>,
) -> Result<usize> {
    if jacobians.cols() != q {
        return Err(Error::DimensionMismatch {
            what: "columns of each jacobian (q, the columns of u)",
            expected: q,
            found: jacobians.cols(),
        });
    }
    if jacobians.rows() != t {
        return Err(Error::DimensionMismatch {
            what: "rows of each jacobian (t)",
            expected: t,
            found: jacobians.rows(),
        });
    }
    if rows != jacobians.len() {
        return Err(Error::DimensionMismatch {
            what: "number of jacobians (one per row of u)",
            expected: rows,
            found: jacobians.len(),
        });
    }
    if let Some(g) = groups {
        if g.len() != rows {
            return Err(Error::DimensionMismatch {
                what: "length of groups (one per jacobian)",
                expected: rows,
                found: g.len(),
            });
        }
    }
    Ok(rows)
}

/// Rows of a row-major block of `q` columns.
fn rows_of(what: &'static str, values: &[f64], q: usize) -> Result<usize> {
    if q == 0 || !values.len().is_multiple_of(q) {
        return Err(Error::DimensionMismatch {
            what,
            expected: q * (values.len() / q.max(1) + 1),
            found: values.len(),
        });
    }
    Ok(values.len() / q)
}

impl GroupedLearner {
    /// An empty learner for `t x q` Jacobians; `method` decides whether each group keeps
    /// its samples `v_n` ([`ConstraintMethod::SphericalLm`] needs them: `t` values per
    /// sample, the one part of the memory that grows with the samples).
    pub fn new(t: usize, q: usize, method: ConstraintMethod) -> Self {
        GroupedLearner { t, q, method, samples: 0, groups: BTreeMap::new() }
    }

    /// Samples pushed so far.
    pub fn len(&self) -> usize {
        self.samples
    }

    /// True before the first sample.
    pub fn is_empty(&self) -> bool {
        self.samples == 0
    }

    /// Adds a block of samples: `jacobians` (`n` of `t x q`), `u` row-major (`n x q`),
    /// the group of each (`None`: all in group 0). The block is checked before anything
    /// of it is added, so an error leaves the learner as it was.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] naming the argument, [`Error::NonFinite`] naming the
    /// array and the sample (counted over all blocks pushed).
    pub fn push(
        &mut self,
        jacobians: StackRef<'_>,
        u: &[f64],
        groups: Option<&[i64]>,
    ) -> Result<()> {
        let (t, q) = (self.t, self.q);
        let n = rows_of("length of u (a multiple of q)", u, q)?;
        check_block(t, q, jacobians, n, groups)?;
        let first = self.samples;
        // Named here, with the sample's index in the whole data: inside a group's chunk
        // the problem would only know its place in the chunk.
        if let Some(i) = u.chunks_exact(q).position(|r| r.iter().any(|x| !x.is_finite())) {
            return Err(Error::NonFinite { what: "u", sample: first + i });
        }
        let jac = jacobians.as_slice();
        if let Some(i) = jac.chunks_exact(t * q).position(|r| r.iter().any(|x| !x.is_finite())) {
            return Err(Error::NonFinite { what: "jacobian", sample: first + i });
        }
        for (g, a, b) in runs(n, groups) {
            self.add_run(g, &jac[a * t * q..b * t * q], &u[a * q..b * q])?;
        }
        self.samples += n;
        Ok(())
    }

    fn add_run(&mut self, group: i64, jac: &[f64], u: &[f64]) -> Result<()> {
        let (t, q) = (self.t, self.q);
        let pending = match self.groups.entry(group) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => {
                let problem = if self.method == ConstraintMethod::SphericalLm {
                    Problem::with_samples(t)
                } else {
                    Problem::new(t)
                }?;
                e.insert(Pending { problem, jacobians: Vec::new(), u: Vec::new() })
            }
        };
        let n = u.len() / q;
        let mut k = 0;
        if !pending.u.is_empty() {
            let held = pending.u.len() / q;
            k = (CHUNK - held).min(n);
            pending.jacobians.extend_from_slice(&jac[..k * t * q]);
            pending.u.extend_from_slice(&u[..k * q]);
            if pending.u.len() == CHUNK * q {
                pending.problem.extend_row_major(q, &pending.jacobians, &pending.u)?;
                pending.jacobians.clear();
                pending.u.clear();
            }
        }
        // Whole chunks straight from the block, without a copy, one call each: the
        // kernel sums the last sample of a call on its own, so calls must end where they
        // would whatever the blocks (on chunk boundaries and at the group's end).
        while n - k >= CHUNK {
            pending.problem.extend_row_major(
                q,
                &jac[k * t * q..(k + CHUNK) * t * q],
                &u[k * q..(k + CHUNK) * q],
            )?;
            k += CHUNK;
        }
        if k < n {
            if pending.u.capacity() == 0 {
                pending.jacobians.reserve_exact(CHUNK * t * q);
                pending.u.reserve_exact(CHUNK * q);
            }
            pending.jacobians.extend_from_slice(&jac[k * t * q..]);
            pending.u.extend_from_slice(&u[k * q..]);
        }
        Ok(())
    }

    /// Learns one `Lambda` per group seen, as [`GroupedConstraints::learn`] does (group
    /// `g` from the random stream `derive_seed(params.seed, 1 + g)`).
    ///
    /// # Errors
    /// [`Error::BadFile`] when no sample was pushed, the parameters' and each group's fit
    /// errors.
    pub fn learn(self, params: &ConstraintParams) -> Result<GroupedConstraints> {
        params.check()?;
        let mut learned = Vec::with_capacity(self.groups.len());
        for (group, pending) in self.groups {
            let Pending { mut problem, jacobians, u } = pending;
            if !u.is_empty() {
                problem.extend_row_major(self.q, &jacobians, &u)?;
            }
            drop((jacobians, u));
            let seed = nullspace_data::derive_seed(params.seed, (group as u64).wrapping_add(1));
            let fitted = ConstraintParams { seed, ..*params }.fit(&problem)?;
            learned.push(GroupConstraint {
                group,
                model: fitted.model,
                report: Some(fitted.report),
                scores: None,
            });
        }
        GroupedConstraints::new(Some(params.method), learned)
    }
}

/// A group's running sums for nPPE and nPOE.
#[derive(Debug, Clone)]
struct ScoreSums {
    /// First sample of the group (for [`Error::UnknownGroup`]).
    first: usize,
    known: bool,
    /// `||ns_u_n - N̂_n pi_n||^2` and `||ns_u_n - N̂_n ns_u_n||^2`, over `var(u)`.
    nppe: RunningError,
    npoe: RunningError,
}

/// nPPE and nPOE (eq. 7-8) of learned constraints, gathered block by block: per group,
/// `mean ||ns_u - N̂ pi||^2 / var(u)` and `mean ||ns_u - N̂ ns_u||^2 / var(u)`, summed over
/// the group's samples in order (the variance by Welford's update). Made by
/// [`GroupedConstraints::scorer`].
#[derive(Debug)]
pub struct GroupedScorer<'a> {
    model: &'a GroupedConstraints,
    t: usize,
    q: usize,
    samples: usize,
    groups: BTreeMap<i64, ScoreSums>,
    ws: ProjectorWorkspace,
    out: Vec<f64>,
}

impl GroupedConstraints {
    /// A scorer of these models on `t x q` Jacobians, fed by [`GroupedScorer::push`].
    pub fn scorer(&self, t: usize, q: usize) -> GroupedScorer<'_> {
        GroupedScorer {
            model: self,
            t,
            q,
            samples: 0,
            groups: BTreeMap::new(),
            ws: ProjectorWorkspace::new(),
            out: vec![0.0; q],
        }
    }
}

impl GroupedScorer<'_> {
    /// Adds a block of samples: Jacobians, groups (`None`: group 0), and the row-major
    /// `n x q` ground truth `pi`, `ns_u` and actions `u`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] naming the argument, [`Error::NonFinite`] naming the
    /// sample (counted over all blocks) whose projector is not finite.
    pub fn push(
        &mut self,
        jacobians: StackRef<'_>,
        groups: Option<&[i64]>,
        pi: &[f64],
        ns_u: &[f64],
        u: &[f64],
    ) -> Result<()> {
        let (t, q) = (self.t, self.q);
        let n = rows_of("length of u (a multiple of q)", u, q)?;
        check_block(t, q, jacobians, n, groups)?;
        for (what, m) in [("rows of pi", pi), ("rows of ns_u", ns_u)] {
            if m.len() != n * q {
                return Err(Error::DimensionMismatch { what, expected: n, found: m.len() / q });
            }
        }
        for (g, a, b) in runs(n, groups) {
            let first = self.samples + a;
            let sums = self.groups.entry(g).or_insert_with(|| ScoreSums {
                first,
                known: self.model.model_of(g).is_ok(),
                nppe: RunningError::new(q),
                npoe: RunningError::new(q),
            });
            let Ok(model) = self.model.model_of(g) else { continue };
            for i in a..b {
                let j = MatRef::from_row_major_slice(jacobians.block(i), t, q);
                let (ns, u) = (&ns_u[i * q..(i + 1) * q], &u[i * q..(i + 1) * q]);
                for (v, sum) in [(&pi[i * q..(i + 1) * q], &mut sums.nppe), (ns, &mut sums.npoe)] {
                    model
                        .project_into(j, v, &mut self.out, &mut self.ws)
                        .map_err(|e| at_sample(e, self.samples + i))?;
                    sum.push(ns, &self.out, u);
                }
            }
        }
        self.samples += n;
        Ok(())
    }

    /// The scores of each group, ascending by group.
    ///
    /// # Errors
    /// [`Error::UnknownGroup`] for the first group (ascending) without a model, naming its
    /// first sample; a metric error (nullspace-eval's) for a group of fewer than two
    /// samples, `u` of zero variance, or sums that overflow, naming the argument as
    /// `nullspace_eval::nppe` and `npoe` do.
    pub fn finish(self) -> Result<Vec<(i64, ConstraintScores)>> {
        let mut out = Vec::with_capacity(self.groups.len());
        for (g, s) in self.groups {
            if !s.known {
                return Err(Error::UnknownGroup { group: g, sample: s.first });
            }
            let nppe = s.nppe.value(["N pi", "learned N pi", "u"])?;
            let npoe = s.npoe.value(["ns_u", "learned N ns_u", "u"])?;
            out.push((g, ConstraintScores { nppe, npoe }));
        }
        Ok(out)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn runs_cover_the_block_in_order() {
        let g = [3, 3, 0, 0, 0, 3, 1];
        let r: Vec<_> = runs(g.len(), Some(&g)).collect();
        assert_eq!(r, [(3, 0, 2), (0, 2, 5), (3, 5, 6), (1, 6, 7)]);
        assert_eq!(runs(4, None).collect::<Vec<_>>(), [(0, 0, 4)]);
        assert_eq!(runs(0, None).count(), 0);
    }

    #[test]
    fn a_group_gets_one_call_per_chunk_whatever_the_blocks() {
        // the pending samples of a group reach its problem only in whole chunks
        let (t, q) = (3, 2);
        let n = 2 * CHUNK + 9;
        let jac: Vec<f64> = (0..n * t * q).map(|k| ((k * 7 % 11) as f64) - 5.0).collect();
        let u: Vec<f64> = (0..n * q).map(|k| (k % 5) as f64 - 2.0).collect();
        let mut learner = GroupedLearner::new(t, q, ConstraintMethod::Eigen);
        for (a, b) in [(0, 5), (5, CHUNK + 3), (CHUNK + 3, n)] {
            let block = StackRef::new(&jac[a * t * q..b * t * q], b - a, t, q).unwrap();
            learner.push(block, &u[a * q..b * q], None).unwrap();
            let pending = &learner.groups[&0];
            assert_eq!(pending.problem.len() % CHUNK, 0);
            assert_eq!(pending.problem.len() + pending.u.len() / q, b);
        }
    }
}
