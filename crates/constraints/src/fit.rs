//! [`ValidConstraintParams::fit`]: from a [`Problem`] to a [`ConstraintModel`] and a
//! [`ConstraintReport`].

use std::time::Instant;

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use crate::al_newton::{self, AlSettings};
use crate::error::{Error, Result};
use crate::linalg::{max_abs, row_major, sym_eigen, sym_eigenvalues, worse};
use crate::model::ConstraintModel;
use crate::params::{ConstraintMethod, ConstraintParams, ValidConstraintParams};
use crate::problem::Problem;
use crate::spherical;

/// What the spectrum of `M` says about the uniqueness of the learned subspace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Identifiability {
    /// Eigenvalues of `M` below `null_tolerance * max` (whole task space).
    pub near_zero: usize,
    /// Directions of the task space that no `J_n` reaches (null space of `G`).
    pub unreached: usize,
    /// Dimension of the space the problem was solved in (`t - unreached` when restricted).
    pub solved_dimension: usize,
    /// Near-zero eigenvalues of `M` inside the solved space.
    pub near_zero_solved: usize,
    /// True when the `s`-dimensional minimising subspace is unique: at most `s` near-zero
    /// eigenvalues in the solved space, so the `(s+1)`-th eigenvalue is separated.
    pub unique: bool,
    /// Relative gap `(e_{s+1} - e_s) / e_max` of the solved space's spectrum.
    pub relative_gap: f64,
    /// Smallest eigenvalue of `G = sum J_n J_n^T` kept in the solved space, relative to the
    /// largest (1 when the whole task space is solved without restriction). Directions
    /// reached this weakly are kept and whitened, not dropped.
    #[serde(default = "one")]
    pub weakest_reach: f64,
    /// One sentence for people.
    pub note: String,
}

fn one() -> f64 {
    1.0
}

/// Everything a user needs to judge a fit. It holds no wall-clock time: the same data and
/// parameters give the same report, bit for bit (the time is [`ConstraintFit::seconds`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstraintReport {
    /// The learner.
    pub method: ConstraintMethod,
    /// Constraint rows `s` of the result.
    pub rows: usize,
    /// How `s` was chosen.
    pub rows_choice: String,
    /// Samples in the problem.
    pub samples: usize,
    /// AL-Newton: multiplier updates; spherical LM: rows searched; eigen: 0.
    pub outer_iterations: usize,
    /// AL-Newton: Newton steps; spherical LM: LM iterations; eigen: 0.
    pub inner_iterations: usize,
    /// AL-Newton: random restarts after a saddle; spherical LM: random starts in all.
    pub restarts: usize,
    /// `max |Lambda Lambda^T - I|`.
    pub max_constraint_violation: f64,
    /// Stationarity of the Lagrangian, `max |Lambda M + Z Lambda| / max |M|` with the
    /// method's multipliers `Z` (AL-Newton) or their least-squares estimate
    /// `Z = -Lambda M Lambda^T` (other methods).
    pub kkt_residual: f64,
    /// `E = 1/2 sum_n ||Lambda v_n||^2 = 1/2 tr(Lambda M Lambda^T)` (eq. 11-12).
    pub objective: f64,
    /// `2 E / tr(M)`: share of the energy of `v` the constraint rows see.
    pub normalised_error: f64,
    /// `(2 E - sum of the s smallest eigenvalues of M) / max eig`: zero at the global
    /// minimum (Ky Fan), positive otherwise.
    pub optimality_gap: f64,
    /// Eigenvalues of `M` relative to the reach, ascending: with `whiten_by_reach` (the
    /// default) the generalised eigenvalues `e` of `M x = e G x` on the range of `G`, times
    /// `max eig G` (a direction reached as strongly as the best keeps its eigenvalue of
    /// `M`); without whitening the eigenvalues of `M` in the reached space. The directions
    /// no `J_n` reaches are reported as exact zeros.
    pub spectrum: Vec<f64>,
    /// Uniqueness of the answer.
    pub identifiability: Identifiability,
    /// Whether the documented final re-orthonormalisation ran.
    pub polished: bool,
    /// Newton steps of the refinement on the generalised eigenproblem `M x = e G x` with
    /// residuals in task coordinates (0 when it did not run: spherical LM, or no whitening).
    #[serde(default)]
    pub refinement_steps: usize,
}

/// A learned constraint, its report, and how long the fit took.
#[derive(Debug, Clone)]
pub struct ConstraintFit {
    /// `Lambda`.
    pub model: ConstraintModel,
    /// How it went.
    pub report: ConstraintReport,
    /// Wall time of the fit in seconds (from `M` to `Lambda`, spectra included).
    pub seconds: f64,
}

impl ValidConstraintParams {
    /// Learns `Lambda` from `problem` (Section III), in named stages: check the problem,
    /// restrict it to the reached space, take the spectrum and choose the rows, solve, map
    /// back to the task space, report.
    ///
    /// # Requirements
    /// At least one sample with `J u != 0`; `1 <= s < t`; at least `r - s` samples (`r` the
    /// dimension of the reached space); [`ConstraintMethod::SphericalLm`] needs a problem
    /// built with [`Problem::with_samples`].
    ///
    /// # Identifiability
    /// The problem is solved inside the range of `G = sum J_n J_n^T` (unless
    /// `restrict_to_reach` is off): directions no `J_n` reaches do not change
    /// `A = Lambda J` but, if picked as constraint rows, would make `A` rank-deficient.
    ///
    /// # Errors
    /// [`Error::TooFewSamples`], [`Error::InvalidRows`], [`Error::Overflow`],
    /// [`Error::AllZeroActions`], [`Error::SamplesRequired`], or a solver failure.
    pub fn fit(&self, problem: &Problem) -> Result<ConstraintFit> {
        let start = Instant::now();
        let p = &self.0;
        let m = checked_m(problem, p)?;
        // Weakly reached directions are kept (down to round-off) when the refined solution
        // of the generalised problem is unique and converges; otherwise they are dropped
        // below `null_tolerance` as before: then they are as null in M x = e G x as the
        // constraint (the data do not use the little reach they have), so keeping them
        // would make the answer ambiguous, and dropping them changes nothing in A.
        // Any failure of the fine attempt (e.g. too few samples for the larger solved space)
        // falls back as well.
        let attempt = if p.restrict_to_reach
            && p.whiten_by_reach
            && p.method != ConstraintMethod::SphericalLm
        {
            fine_attempt(&m, problem, p).ok().flatten()
        } else {
            None
        };
        let (reach, spectrum, solution, refined) = match attempt {
            Some(a) => a,
            None => {
                let reach = ReachedSpace::of(problem, p, false)?;
                let spectrum = Spectrum::of(&m, &reach, p)?;
                if spectrum.near_zero_solved >= reach.dimension {
                    return Err(Error::AllZeroActions { samples: problem.len() });
                }
                let rows = RowChoice::of(&spectrum, reach.dimension, problem, p)?;
                let solution = solve(problem, &reach, &spectrum, rows, p)?;
                (reach, spectrum, solution, None)
            }
        };
        let informative = informative(&m, problem);
        let report = Report {
            m: &m,
            reach: &reach,
            spectrum,
            samples: problem.len(),
            method: p.method,
            informative,
        };
        let (lambda, report) = report.finish(solution, refined, p.whiten_by_reach)?;
        Ok(ConstraintFit {
            model: ConstraintModel::new(lambda)?,
            report,
            seconds: start.elapsed().as_secs_f64(),
        })
    }
}

/// A solved space, its spectrum, the solution and its refinement.
type Attempt = (ReachedSpace, Spectrum, Solution, Option<Refined>);

/// The fit in the space cut at round-off, refined ([`refine`]); `None` when it is not unique
/// there or the refinement does not converge.
fn fine_attempt(m: &Mat<f64>, problem: &Problem, p: &ConstraintParams) -> Result<Option<Attempt>> {
    let reach = ReachedSpace::of(problem, p, true)?;
    if !reach.refine {
        return Ok(None);
    }
    let spectrum = Spectrum::of(m, &reach, p)?;
    if spectrum.near_zero_solved >= reach.dimension {
        return Ok(None);
    }
    let rows = RowChoice::of(&spectrum, reach.dimension, problem, p)?;
    if spectrum.near_zero_solved > rows.s {
        return Ok(None);
    }
    // AL-Newton runs in the fine space only when the closed form's rows refine: on a
    // whitened block too inexact to refine it can take many multiplier updates for nothing.
    if p.method == ConstraintMethod::AlNewton {
        let (s, r) = (rows.s, reach.dimension);
        let lam = Mat::from_fn(s, r, |i, j| spectrum.u_r[(j, i)]);
        if refine(m, problem, &reach, &spectrum, &lam, p.null_tolerance)?.is_none() {
            return Ok(None);
        }
    }
    let solution = solve(problem, &reach, &spectrum, rows, p)?;
    let refined = refine(m, problem, &reach, &spectrum, &solution.lambda, p.null_tolerance)?;
    Ok(refined.map(|r| (reach, spectrum, solution, Some(r))))
}

impl ConstraintParams {
    /// Checks the parameters, then learns `Lambda` from `problem`
    /// ([`ValidConstraintParams::fit`]).
    ///
    /// # Errors
    /// A parameter error of [`ConstraintParams::check`], or a fit error.
    pub fn fit(&self, problem: &Problem) -> Result<ConstraintFit> {
        self.check()?.fit(problem)
    }
}

/// `M`, after the checks every method needs: samples present, `s < t`, sums that did not
/// overflow, some action with `J u != 0`.
fn checked_m(problem: &Problem, p: &ConstraintParams) -> Result<Mat<f64>> {
    let t = problem.t();
    let n = problem.len();
    if n == 0 {
        return Err(Error::TooFewSamples { needed: 1, found: 0 });
    }
    if let Some(s) = p.rows {
        if s >= t {
            return Err(Error::InvalidRows { rows: s, t });
        }
    }
    // The inputs were checked finite, so a non-finite entry (inf, or NaN from inf - inf)
    // means a sum of squares overflowed. `norm_max` would skip a NaN: scan every entry.
    let all_finite = |a: &Mat<f64>| (0..a.ncols()).all(|j| a.col(j).iter().all(|v| v.is_finite()));
    let m = problem.m();
    if !all_finite(&m) {
        return Err(Error::Overflow { what: "M = sum v v^T (v = J u)" });
    }
    if m.norm_max() == 0.0 {
        return Err(Error::AllZeroActions { samples: n });
    }
    if p.restrict_to_reach && !problem.reach_is_finite() {
        return Err(Error::Overflow { what: "G = sum J J^T" });
    }
    if p.method == ConstraintMethod::SphericalLm && problem.samples().is_none() {
        return Err(Error::SamplesRequired { method: ConstraintMethod::SphericalLm.name() });
    }
    Ok(m)
}

/// Eigenvalues of `G` up to this fraction of the largest are round-off: `G` is a sum of
/// products with rounding errors of order `eps max|G|` per entry, and its EVD adds as much,
/// so directions no `J_n` reaches show up between exact zero and about `1e-15 max g`. Above
/// it a direction is reached, however weakly, and is kept (whitened). At `1e-13` the
/// whitening scales by at most `3e6`, small enough for the refinement (see [`refine`]) to
/// contract.
pub(crate) const REACH_ROUND_OFF: f64 = 1e-13;

/// The space the problem is solved in: the range of `G = sum J_n J_n^T` (a basis in the
/// columns, scaled by `G^{-1/2}` when whitening), or the whole task space.
///
/// With whitening, AL-Newton and the closed form keep every direction above round-off
/// ([`REACH_ROUND_OFF`]) and the result is refined in task coordinates ([`refine`]).
/// Without whitening (the ordinary eigenproblem of `M`), a weakly reached direction has a
/// small eigenvalue of `M` merely because it is weakly reached and would be taken for a
/// constraint row, so directions below `null_tolerance` are dropped as before. Spherical LM
/// (the literature baseline) keeps that reduction too: its absolute LM tolerances (1e-6)
/// make it far slower when weak directions are scaled up by whitening.
struct ReachedSpace {
    /// `t x r` basis, `None` for the whole task space.
    basis: Option<Mat<f64>>,
    /// Task directions no `J_n` reaches (`t - r`).
    unreached: usize,
    /// `r`.
    dimension: usize,
    /// Smallest kept eigenvalue of `G` relative to the largest.
    weakest: f64,
    /// Kept directions reached below [`WEAK_REACH`] of the strongest.
    weak: usize,
    /// Whether the basis is scaled by `G^{-1/2}`.
    whitened: bool,
    /// Whether the solution is refined in task coordinates ([`refine`]).
    refine: bool,
}

impl ReachedSpace {
    /// `fine`: cut `G` at round-off and refine (see [`ValidConstraintParams::fit`]);
    /// otherwise at `null_tolerance`.
    fn of(problem: &Problem, p: &ConstraintParams, fine: bool) -> Result<Self> {
        let t = problem.t();
        let whole = ReachedSpace {
            basis: None,
            unreached: 0,
            dimension: t,
            weakest: 1.0,
            weak: 0,
            whitened: false,
            refine: false,
        };
        if !p.restrict_to_reach {
            return Ok(whole);
        }
        let (gw, gu) = problem.reach_eigen()?;
        let gmax = gw.last().copied().unwrap_or(0.0);
        let refine = fine && p.whiten_by_reach && p.method != ConstraintMethod::SphericalLm;
        let tolerance = if refine { REACH_ROUND_OFF } else { p.null_tolerance };
        let keep: Vec<usize> = (0..t).filter(|&i| gw[i] > tolerance * gmax).collect();
        // With `whiten`, basis column k is scaled by sqrt(g_max / g_k): the problem becomes
        // the generalised eigenproblem M x = e G x on range(G), so directions the Jacobians
        // barely reach (tiny g_k) are not mistaken for constraint rows.
        let basis = Mat::from_fn(t, keep.len(), |i, j| {
            let w = if p.whiten_by_reach { (gmax / gw[keep[j]]).sqrt() } else { 1.0 };
            gu[(i, keep[j])] * w
        });
        // s must leave at least one reached direction free; otherwise solve in the whole space
        if p.rows.is_some_and(|s| s >= keep.len()) {
            return Ok(whole);
        }
        let weakest = keep.first().map_or(1.0, |&i| gw[i] / gmax);
        let weak = keep.iter().filter(|&&i| gw[i] < WEAK_REACH * gmax).count();
        Ok(ReachedSpace {
            basis: Some(basis),
            unreached: t - keep.len(),
            dimension: keep.len(),
            weakest,
            weak,
            whitened: p.whiten_by_reach,
            refine,
        })
    }

    /// `B^T X B`, or `X` itself in the whole space.
    fn restrict(&self, x: &Mat<f64>) -> Mat<f64> {
        match &self.basis {
            Some(b) => b.transpose() * x * b,
            None => x.clone(),
        }
    }
}

/// Eigenvalues of `M` in the solved space (`w_r`, ascending; eigenvectors `u_r` only for
/// the closed form) and in the whole task space, with their near-zero counts.
struct Spectrum {
    m_r: Mat<f64>,
    /// `max |M_r|`, and `M_r` divided by it: what the solvers and the KKT residual use.
    scale: f64,
    m_scaled: Mat<f64>,
    w_r: Vec<f64>,
    u_r: Mat<f64>,
    whole: Vec<f64>,
    near_zero: usize,
    near_zero_solved: usize,
    w_max: f64,
}

impl Spectrum {
    fn of(m: &Mat<f64>, reach: &ReachedSpace, p: &ConstraintParams) -> Result<Self> {
        let t = m.nrows();
        let m_r = reach.restrict(m);
        let (w_r, u_r) = if p.method == ConstraintMethod::Eigen || reach.refine {
            sym_eigen(m_r.as_ref())?
        } else {
            (sym_eigenvalues(m_r.as_ref())?, Mat::zeros(0, 0))
        };
        // v_n lies in range(J_n), so M = B M_r B^T and its eigenvalues are those of M_r plus
        // exact zeros for the unreached directions (one EVD saved).
        let whole: Vec<f64> = if reach.basis.is_some() {
            let mut all: Vec<f64> = std::iter::repeat_n(0.0, t - w_r.len())
                .chain(w_r.iter().map(|&e| e.max(0.0)))
                .collect();
            all.sort_by(f64::total_cmp);
            all
        } else {
            sym_eigenvalues(m.as_ref())?
        };
        let scale = m_r.norm_max();
        let m_scaled = Mat::from_fn(m_r.nrows(), m_r.ncols(), |i, j| m_r[(i, j)] / scale);
        let spectrum = Spectrum {
            m_r,
            scale,
            m_scaled,
            w_r,
            u_r,
            whole,
            near_zero: 0,
            near_zero_solved: 0,
            w_max: 0.0,
        };
        Ok(spectrum.with_counts(p.null_tolerance))
    }

    fn with_counts(mut self, null_tolerance: f64) -> Self {
        let e_max = self.whole.last().copied().unwrap_or(0.0).max(f64::MIN_POSITIVE);
        self.near_zero = self.whole.iter().filter(|&&e| e <= null_tolerance * e_max).count();
        self.w_max = self.w_r.last().copied().unwrap_or(0.0).max(f64::MIN_POSITIVE);
        let w_max = self.w_max;
        self.near_zero_solved = self.w_r.iter().filter(|&&e| e <= null_tolerance * w_max).count();
        self
    }
}

/// The number of rows `s` and how it was chosen (0 for spherical LM's own choice).
#[derive(Debug, Clone)]
struct RowChoice {
    s: usize,
    description: String,
}

impl RowChoice {
    fn of(
        spectrum: &Spectrum,
        rdim: usize,
        problem: &Problem,
        p: &ConstraintParams,
    ) -> Result<Self> {
        let t = problem.t();
        let (s, description) = match p.rows {
            Some(s) => (s, format!("given: s = {s}")),
            None if p.method == ConstraintMethod::SphericalLm => (0, String::new()),
            None => choose_rows(&spectrum.w_r, p.rows_tolerance),
        };
        if p.method != ConstraintMethod::SphericalLm || p.rows.is_some() {
            if s == 0 || s >= t {
                return Err(Error::InvalidRows { rows: s, t });
            }
            let n = problem.len();
            if n < rdim - s.min(rdim) {
                return Err(Error::TooFewSamples { needed: rdim - s, found: n });
            }
        }
        Ok(RowChoice { s, description })
    }
}

/// What a solver returns, in the solved space.
struct Solution {
    /// `s x r` rows.
    lambda: Mat<f64>,
    /// Multipliers of the orthonormality constraints.
    z: Mat<f64>,
    outer: usize,
    inner: usize,
    restarts: usize,
    polished: bool,
    rows_choice: String,
}

/// Runs the chosen learner on `M_r` scaled to `max |M_r| = 1`.
fn solve(
    problem: &Problem,
    reach: &ReachedSpace,
    spectrum: &Spectrum,
    rows: RowChoice,
    p: &ConstraintParams,
) -> Result<Solution> {
    let rdim = reach.dimension;
    let (scale, m_scaled) = (spectrum.scale, &spectrum.m_scaled);
    let s = rows.s;
    match p.method {
        ConstraintMethod::Eigen => {
            let lambda = Mat::from_fn(s, rdim, |i, j| spectrum.u_r[(j, i)]);
            let z = ls_multipliers(m_scaled.as_ref(), &lambda);
            Ok(Solution {
                lambda,
                z,
                outer: 0,
                inner: 0,
                restarts: 0,
                polished: false,
                rows_choice: rows.description,
            })
        }
        ConstraintMethod::AlNewton => {
            let set = AlSettings {
                max_outer: p.max_outer_iterations,
                max_inner: p.max_inner_iterations,
                ctol: p.constraint_tolerance,
                gtol: p.stationarity_tolerance,
                rho: p.penalty,
            };
            let floor: f64 = spectrum.w_r[..s].iter().sum::<f64>() / scale;
            let mut restarts = 0;
            let mut total_outer = 0;
            let mut total_inner = 0;
            let mut seed = p.seed;
            let best = loop {
                let lam0 = al_newton::random_start(s, rdim, seed);
                let out = al_newton::solve(m_scaled.as_ref(), lam0, &set)?;
                total_outer += out.outer;
                total_inner += out.inner;
                let f = trace_quadratic(m_scaled.as_ref(), &out.lambda);
                // saddle (non-minimal KKT point): Ky Fan says the minimum is `floor`
                if f - floor <= 1e-9 || restarts >= p.max_restarts {
                    break out;
                }
                restarts += 1;
                seed = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
            };
            let mut lambda = best.lambda;
            if p.polish {
                reorthonormalise(&mut lambda);
            }
            Ok(Solution {
                lambda,
                z: best.z,
                outer: total_outer,
                inner: total_inner,
                restarts,
                polished: p.polish,
                rows_choice: rows.description,
            })
        }
        ConstraintMethod::SphericalLm => {
            let v = problem
                .samples()
                .ok_or(Error::SamplesRequired { method: ConstraintMethod::SphericalLm.name() })?;
            let v_r = match &reach.basis {
                Some(b) => v * b,
                None => v.to_owned(),
            };
            let out = spherical::fit(
                v_r.as_ref(),
                p.rows,
                problem.action_variance(),
                &p.spherical,
                p.seed,
            )?;
            let s_found = out.lambda.nrows();
            if s_found == 0 {
                return Err(Error::AllZeroActions { samples: problem.len() });
            }
            let rows_choice = match p.rows {
                Some(_) => rows.description,
                None => format!(
                    "spherical LM added rows while its normalised error improved (toolbox rule): s = {s_found}, errors {:?}",
                    out.nmse
                ),
            };
            let z = ls_multipliers(m_scaled.as_ref(), &out.lambda);
            Ok(Solution {
                lambda: out.lambda,
                z,
                outer: s_found,
                inner: out.iterations,
                restarts: out.starts,
                polished: false,
                rows_choice,
            })
        }
    }
}

/// Whether `J_n u_n` is more than round-off: `tr M = sum |J_n u_n|^2` against
/// `tr G sum |u_n|^2 / N`, the same sum with every `J_n` replaced by the mean `|J_n|^2`.
fn informative(m: &Mat<f64>, problem: &Problem) -> bool {
    let trace = |a: &Mat<f64>| (0..a.nrows()).map(|i| a[(i, i)]).sum::<f64>();
    let n = problem.len().max(1) as f64;
    trace(m) > UNINFORMATIVE * problem.reach_trace() * problem.action_energy() / n
}

/// What the report is built from besides the solution.
struct Report<'a> {
    m: &'a Mat<f64>,
    reach: &'a ReachedSpace,
    spectrum: Spectrum,
    samples: usize,
    method: ConstraintMethod,
    /// `J_n u_n` is not round-off ([`informative`]).
    informative: bool,
}

impl Report<'_> {
    /// Maps the solution back to the task space and reports on it.
    fn finish(
        self,
        solution: Solution,
        refined: Option<Refined>,
        whiten: bool,
    ) -> Result<(Mat<f64>, ConstraintReport)> {
        let Report { m, reach, spectrum, samples, method, informative } = self;
        let lam_r = solution.lambda;
        let s = lam_r.nrows();
        let (t, rdim) = (m.nrows(), reach.dimension);
        let w_r = &spectrum.w_r;
        let m_scaled = &spectrum.m_scaled;
        let trace_m: f64 = (0..t).map(|i| m[(i, i)]).sum();
        let floor: f64 = w_r[..s.min(rdim)].iter().sum();
        // report quantities in the solved space (M = B M_r B^T, so they equal the full ones);
        // after the refinement the same quantities of the refined rows, from M and G
        let (violation_solved, kkt, two_e_solved, refinement_steps, lambda) = match refined {
            // the refined rows' Ĝ-orthonormality holds to eps |L|^2 only (rows of weakly
            // reached constraints have task norms up to g_k^{-1/2}): the returned rows'
            // task orthonormality is the one reported
            Some(r) => (0.0, r.kkt, r.two_e, r.steps, task_rows(r.lambda)?),
            None => (
                orthonormality_error(&lam_r),
                kkt_residual(m_scaled.as_ref(), &lam_r, &solution.z),
                trace_quadratic(spectrum.m_r.as_ref(), &lam_r),
                0,
                to_task_space(lam_r, reach, whiten)?,
            ),
        };
        let violation = orthonormality_error(&lambda);
        let two_e = trace_quadratic(m.as_ref(), &lambda);
        let w_max = spectrum.w_max;
        let identifiability = identifiability(&spectrum, reach, s, informative);
        let report = ConstraintReport {
            method,
            rows: s,
            rows_choice: solution.rows_choice,
            samples,
            outer_iterations: solution.outer,
            inner_iterations: solution.inner,
            restarts: solution.restarts,
            max_constraint_violation: worse(violation, violation_solved),
            kkt_residual: kkt,
            objective: 0.5 * two_e,
            normalised_error: two_e / trace_m,
            optimality_gap: (two_e_solved - floor) / w_max,
            spectrum: spectrum.whole,
            identifiability,
            polished: solution.polished,
            refinement_steps,
        };
        Ok((lambda, report))
    }
}

/// Newton steps of [`refine`] at most (three reach round-off on the Fig. 3 data).
const MAX_REFINEMENT_STEPS: usize = 8;

/// A refinement whose corrections stall at this relative size or below has reached the
/// rounding of its residual (see [`refine`]) and is accepted.
const STALL_ACCEPTED: f64 = 1e-9;

/// The rows refined by [`refine`], in task coordinates, and what the report needs of them.
struct Refined {
    /// `s x t` rows, orthonormal in the metric `G / max eig G`.
    lambda: Mat<f64>,
    steps: usize,
    /// `max |R B| / max |M_r|`: the stationarity of the solved (whitened) problem, with the
    /// residual `R` of the generalised eigenproblem computed in task coordinates.
    kkt: f64,
    /// `tr(L M L^T)`, twice the objective of the solved problem.
    two_e: f64,
}

/// Refines the rows of the whitened solution on the generalised eigenproblem
/// `M x = e G x`, with residuals computed from `M` and `G` in task coordinates.
///
/// Why: the whitened `M_r = B^T M B` is formed with absolute errors of order
/// `eps max|M| / g_k` in the directions reached at `g_k` of the strongest (the basis is
/// scaled by `g_k^{-1/2}`), and its eigenvectors or AL-Newton's minimiser carry them: with
/// directions reached at 5e-11 (Fig. 3) that caps log10 nPPE at about -18 to -21. The rows
/// `L = Lambda_r B^T` (orthonormal in `Ĝ = G / max eig G`) have the residual
/// `R = L M - Theta L Ĝ`, `Theta = L M L^T`, zero exactly at a solution of the solved
/// problem (its KKT conditions, mapped to task coordinates); computed from `M` and `Ĝ`
/// themselves its error is relative to the rows' own products, which are tiny for a
/// constraint row. The Newton correction solves `Delta (M_r) - Theta Delta = -R B` on the
/// complement of the solution in the eigenbasis of `M_r` (iterative refinement: the errors
/// of `M_r` slow the contraction, they do not move its fixed point), then `L += Delta B^T`
/// and the rows are made `Ĝ`-orthonormal again. Eigen-directions of `M_r` whose gap to a
/// Ritz value is below `null_tolerance` (a subspace that is not unique) are left alone.
///
/// The rows are first rotated (an orthogonal `s x s` rotation in whitened coordinates, so
/// the same solution) to be orthogonal in task coordinates too: a row that mixed a strongly
/// and a weakly reached direction would have a task norm of `g_k^{-1/2}` and keep its
/// strong part only to `eps g_k^{-1/2}`.
fn refine(
    m: &Mat<f64>,
    problem: &Problem,
    reach: &ReachedSpace,
    spectrum: &Spectrum,
    lam_r: &Mat<f64>,
    null_tolerance: f64,
) -> Result<Option<Refined>> {
    let b = reach.basis.as_ref().ok_or(Error::Decomposition { what: "reached-space basis" })?;
    let (s, r, t) = (lam_r.nrows(), b.ncols(), b.nrows());
    let gmax = problem.reach_eigen()?.0.last().copied().unwrap_or(1.0);
    let g = problem.reach();
    let mut w = RefineWork::new(m, &g, gmax, b, s);
    let (wr, u) = (&spectrum.w_r, &spectrum.u_r);
    // task-orthogonal rows: eigenvectors of Y B^T B Y^T, B^T B = diag(|b_k|^2)
    let d2: Vec<f64> = (0..r).map(|k| (0..t).map(|i| b[(i, k)] * b[(i, k)]).sum()).collect();
    let k_task =
        Mat::from_fn(s, s, |i, j| (0..r).map(|k| lam_r[(i, k)] * d2[k] * lam_r[(j, k)]).sum());
    let (_, rot) = sym_eigen(k_task.as_ref())?;
    // Y = rot^T Lambda_r, then L = Y B^T
    let y: Vec<f64> =
        (0..s * r).map(|x| (0..s).map(|k| rot[(k, x / r)] * lam_r[(k, x % r)]).sum()).collect();
    mul_t_into(&y, &w.b, s, r, t, &mut w.l);
    let floor = null_tolerance * spectrum.w_max;
    let (mut steps, mut last, mut converged) = (0, f64::INFINITY, false);
    while steps < MAX_REFINEMENT_STEPS {
        if !w.metric_reorthonormalise() {
            return Ok(None);
        }
        w.generalised_residual();
        let (tw, tv) = sym_eigen(MatRef::from_row_major_slice(&w.theta, s, s))?;
        // correction in the Ritz basis of Theta: x'_ik = -(V^T R_w u_k) / (w_k - theta_i)
        for (e, p) in w.p.iter_mut().enumerate() {
            let (i, j) = (e / r, e % r);
            *p = (0..s).map(|k| tv[(k, i)] * w.rw[k * r + j]).sum();
        }
        w.x.fill(0.0);
        for k in s..r {
            for i in 0..s {
                let gap = wr[k] - tw[i];
                if gap <= floor {
                    continue;
                }
                let c = -(0..r).map(|j| w.p[i * r + j] * u[(j, k)]).sum::<f64>() / gap;
                for j in 0..r {
                    w.x[i * r + j] += c * u[(j, k)];
                }
            }
        }
        // delta = V X B^T
        for (e, vx) in w.vx.iter_mut().enumerate() {
            let (i, j) = (e / r, e % r);
            *vx = (0..s).map(|k| tv[(i, k)] * w.x[k * r + j]).sum();
        }
        mul_t_into(&w.vx, &w.b, s, r, t, &mut w.tmp);
        let size = max_abs(&w.tmp) / max_abs(&w.l);
        if !size.is_finite() || size > 0.1 {
            return Ok(None);
        }
        for (l, d) in w.l.iter_mut().zip(&w.tmp) {
            *l += d;
        }
        steps += 1;
        // converged to round-off, or no longer contracting (the residual's own round-off)
        if size <= 4.0 * f64::EPSILON {
            converged = true;
            break;
        }
        // No longer contracting: the residual's own rounding is reached. For a constraint
        // row that is not axis-aligned that floor is `eps max|M| / (g_k e_k)` in the weak
        // direction, above `4 eps`; accepted when small.
        if size > 0.5 * last {
            converged = steps >= 2 && size <= STALL_ACCEPTED;
            break;
        }
        last = size;
    }
    if !w.metric_reorthonormalise() {
        return Ok(None);
    }
    w.generalised_residual();
    let two_e = (0..s).map(|i| w.theta[i * s + i]).sum();
    // L Ĝ L^T - I
    mul_into(&w.l, &w.g_hat, s, t, t, &mut w.tmp);
    mul_t_into(&w.tmp, &w.l, s, t, s, &mut w.c);
    let mut violation = 0.0;
    for i in 0..s {
        for j in 0..s {
            violation = worse(violation, w.c[i * s + j] - if i == j { 1.0 } else { 0.0 });
        }
    }
    if !(converged && max_abs(&w.l).is_finite() && violation < 1e-6) {
        return Ok(None);
    }
    let kkt = max_abs(&w.rw) / spectrum.scale;
    let lambda = Mat::from_fn(s, t, |i, j| w.l[i * t + j]);
    Ok(Some(Refined { lambda, steps, kkt, two_e }))
}

/// `out = a b` for row-major `a` (`n x k`) and `b` (`k x m`).
fn mul_into(a: &[f64], b: &[f64], n: usize, k: usize, m: usize, out: &mut [f64]) {
    for i in 0..n {
        let row = &mut out[i * m..(i + 1) * m];
        row.fill(0.0);
        for (l, &ail) in a[i * k..(i + 1) * k].iter().enumerate() {
            for (o, blj) in row.iter_mut().zip(&b[l * m..(l + 1) * m]) {
                *o += ail * blj;
            }
        }
    }
}

/// `out = a b^T` for row-major `a` (`n x k`) and `b` (`m x k`).
fn mul_t_into(a: &[f64], b: &[f64], n: usize, k: usize, m: usize, out: &mut [f64]) {
    for i in 0..n {
        let ai = &a[i * k..(i + 1) * k];
        for j in 0..m {
            out[i * m + j] = ai.iter().zip(&b[j * k..(j + 1) * k]).map(|(x, y)| x * y).sum();
        }
    }
}

/// The matrices of [`refine`] row-major, and its buffers: allocated once per refinement,
/// so that its steps allocate nothing.
struct RefineWork {
    s: usize,
    t: usize,
    r: usize,
    /// `M`, `t x t`.
    m: Vec<f64>,
    /// `Ĝ = G / max eig G`, `t x t`.
    g_hat: Vec<f64>,
    /// The basis `B`, `t x r`.
    b: Vec<f64>,
    /// The rows `L`, `s x t`.
    l: Vec<f64>,
    /// `s x t` scratch.
    tmp: Vec<f64>,
    tmp2: Vec<f64>,
    /// `L M`, then (after [`RefineWork::generalised_residual`]) `L M - Theta L Ĝ`, `s x t`.
    lm: Vec<f64>,
    /// `s x s`: `Theta = L M L^T`, and `c`, `c^2` and the factor of the reorthonormalisation.
    theta: Vec<f64>,
    c: Vec<f64>,
    cc: Vec<f64>,
    f: Vec<f64>,
    /// The whitened residual `(L M - Theta L Ĝ) B`, `s x r`.
    rw: Vec<f64>,
    /// `s x r`: the residual in the Ritz basis of `Theta` (`V^T R_w`), the correction `X`
    /// there, and `V X`.
    p: Vec<f64>,
    x: Vec<f64>,
    vx: Vec<f64>,
}

impl RefineWork {
    fn new(m: &Mat<f64>, g: &Mat<f64>, gmax: f64, b: &Mat<f64>, s: usize) -> Self {
        let (t, r) = (b.nrows(), b.ncols());
        let mut g_hat = row_major(g.as_ref());
        g_hat.iter_mut().for_each(|x| *x /= gmax);
        RefineWork {
            s,
            t,
            r,
            m: row_major(m.as_ref()),
            g_hat,
            b: row_major(b.as_ref()),
            l: vec![0.0; s * t],
            tmp: vec![0.0; s * t],
            tmp2: vec![0.0; s * t],
            lm: vec![0.0; s * t],
            theta: vec![0.0; s * s],
            c: vec![0.0; s * s],
            cc: vec![0.0; s * s],
            f: vec![0.0; s * s],
            rw: vec![0.0; s * r],
            p: vec![0.0; s * r],
            x: vec![0.0; s * r],
            vx: vec![0.0; s * r],
        }
    }

    /// `theta = L M L^T` and `rw = (L M - Theta L Ĝ) B`.
    fn generalised_residual(&mut self) {
        let (s, t, r) = (self.s, self.t, self.r);
        mul_into(&self.l, &self.m, s, t, t, &mut self.lm);
        mul_t_into(&self.lm, &self.l, s, t, s, &mut self.theta);
        // (Theta L) Ĝ, subtracted from L M
        mul_into(&self.theta, &self.l, s, s, t, &mut self.tmp);
        mul_into(&self.tmp, &self.g_hat, s, t, t, &mut self.tmp2);
        for (x, y) in self.lm.iter_mut().zip(&self.tmp2) {
            *x -= y;
        }
        mul_into(&self.lm, &self.b, s, t, r, &mut self.rw);
    }

    /// `L <- (I - c/2 + 3c^2/8) L` with `c = L Ĝ L^T - I`, three times: the series of
    /// `(L Ĝ L^T)^{-1/2} L` for rows already close to `Ĝ`-orthonormal. It mixes rows only by
    /// `O(|c|)`, so rows of very different task norms stay apart. False (rows unchanged
    /// from the failing pass on) when `|c|` is too large for the series.
    fn metric_reorthonormalise(&mut self) -> bool {
        let (s, t) = (self.s, self.t);
        for _ in 0..3 {
            mul_into(&self.l, &self.g_hat, s, t, t, &mut self.tmp);
            mul_t_into(&self.tmp, &self.l, s, t, s, &mut self.c);
            for i in 0..s {
                self.c[i * s + i] -= 1.0;
            }
            let size = max_abs(&self.c);
            if size.is_nan() || size >= 0.1 {
                return false;
            }
            mul_into(&self.c, &self.c, s, s, s, &mut self.cc);
            for i in 0..s {
                for j in 0..s {
                    let e = i * s + j;
                    self.f[e] =
                        (if i == j { 1.0 } else { 0.0 } - self.c[e] * 0.5) + self.cc[e] * 0.375;
                }
            }
            mul_into(&self.f, &self.l, s, s, t, &mut self.tmp);
            std::mem::swap(&mut self.l, &mut self.tmp);
        }
        true
    }
}

/// Orthonormal rows with the span of `l`'s: each row scaled to unit norm, then modified
/// Gram-Schmidt twice (the rows are close to orthogonal already, see [`refine`]).
fn task_rows(mut l: Mat<f64>) -> Result<Mat<f64>> {
    let (s, t) = (l.nrows(), l.ncols());
    for _ in 0..2 {
        for i in 0..s {
            for j in 0..i {
                let d: f64 = (0..t).map(|k| l[(i, k)] * l[(j, k)]).sum();
                for k in 0..t {
                    l[(i, k)] -= d * l[(j, k)];
                }
            }
            let norm = (0..t).map(|k| l[(i, k)] * l[(i, k)]).sum::<f64>().sqrt();
            if !(norm > 0.0 && norm.is_finite()) {
                return Err(Error::Decomposition { what: "orthonormal constraint rows" });
            }
            for k in 0..t {
                l[(i, k)] /= norm;
            }
        }
    }
    Ok(l)
}

/// `Lambda = Lambda_r B^T`; with whitening its rows span the answer but are not
/// orthonormal, so they become `(L L^T)^{-1/2} L`.
fn to_task_space(lam_r: Mat<f64>, reach: &ReachedSpace, whiten: bool) -> Result<Mat<f64>> {
    let s = lam_r.nrows();
    let Some(b) = &reach.basis else { return Ok(lam_r) };
    let mut lambda = &lam_r * b.transpose();
    if whiten {
        let (w, u) = crate::linalg::sym_eigen((&lambda * lambda.transpose()).as_ref())?;
        let inv_sqrt = Mat::from_fn(s, s, |i, j| {
            (0..s).map(|k| u[(i, k)] * u[(j, k)] / w[k].max(f64::MIN_POSITIVE).sqrt()).sum::<f64>()
        });
        lambda = inv_sqrt * lambda;
        reorthonormalise(&mut lambda);
    }
    Ok(lambda)
}

/// A kept direction of `G` below this fraction of the largest eigenvalue is called weakly
/// reached in the report's note.
const WEAK_REACH: f64 = 1e-6;

/// `J_n u_n` below this fraction of `|J_n| |u_n|` (in the mean square) is round-off: the
/// actions lie in the null space of every `J_n` and `M` holds no information on `Lambda`.
const UNINFORMATIVE: f64 = 1e-26;

/// What the spectrum says about the uniqueness of an `s`-row answer.
fn identifiability(
    spectrum: &Spectrum,
    reach: &ReachedSpace,
    s: usize,
    informative: bool,
) -> Identifiability {
    let (rdim, unreached) = (reach.dimension, reach.unreached);
    let (near_zero, near_zero_solved) = (spectrum.near_zero, spectrum.near_zero_solved);
    let w_r = &spectrum.w_r;
    let relative_gap = if s < rdim { (w_r[s] - w_r[s - 1]) / spectrum.w_max } else { 0.0 };
    let unique = informative && near_zero_solved <= s;
    let mut note = String::new();
    if unreached > 0 {
        note.push_str(&format!(
            "{unreached} directions no J_n reaches are projected out (solved in the {rdim}-dimensional reached space); "
        ));
    }
    if reach.weak > 0 {
        note.push_str(&format!(
            "{} directions are reached weakly (down to {:.1e} of the strongest) and kept, whitened; ",
            reach.weak, reach.weakest
        ));
    }
    let relative = if reach.whitened { " (relative to G, M x = e G x)" } else { "" };
    if !informative {
        note.push_str(
            "J_n u_n vanishes to round-off: the actions lie in the null space of every J_n, so M holds no information on Lambda and the subspace is NOT identifiable (any Lambda with Lambda J_n of the same row space gives the same projectors on these samples)",
        );
    } else if unique {
        note.push_str(&format!(
            "{near_zero_solved} near-zero eigenvalues of M{relative} for s = {s} rows: the constraint subspace is unique"
        ));
        if near_zero_solved < s {
            note.push_str(&format!(
                ", but rows beyond the first {near_zero_solved} see data energy (the data do not fit {s} rows; see normalised_error)"
            ));
        }
    } else {
        note.push_str(&format!(
            "{near_zero_solved} near-zero eigenvalues of M{relative} remain in the solved space for s = {s}: the subspace is NOT unique, any {s} of those directions fit the data equally well"
        ));
    }
    Identifiability {
        near_zero,
        unreached,
        solved_dimension: rdim,
        near_zero_solved,
        unique,
        relative_gap,
        weakest_reach: reach.weakest,
        note,
    }
}

// The report's products of the small s x r `Lambda` are summed in place: as faer products
// each allocated its result, and together they took 2.4 of a closed-form fit's 15.5 µs.

/// `lambda_i^T M lambda_j` (rows `i`, `j` of `lam`).
fn row_form(m: MatRef<'_, f64>, lam: &Mat<f64>, i: usize, j: usize) -> f64 {
    let r = lam.ncols();
    (0..r).map(|k| lam[(i, k)] * (0..r).map(|l| m[(k, l)] * lam[(j, l)]).sum::<f64>()).sum()
}

/// `tr(Lambda M Lambda^T)`.
fn trace_quadratic(m: MatRef<'_, f64>, lam: &Mat<f64>) -> f64 {
    (0..lam.nrows()).map(|i| row_form(m, lam, i, i)).sum()
}

/// Least-squares multipliers of a point with orthonormal rows: `Z = -Lambda M Lambda^T`
/// (symmetrised).
fn ls_multipliers(m: MatRef<'_, f64>, lam: &Mat<f64>) -> Mat<f64> {
    let s = lam.nrows();
    Mat::from_fn(s, s, |i, j| -0.5 * (row_form(m, lam, i, j) + row_form(m, lam, j, i)))
}

/// `max |Lambda Lambda^T - I|`.
fn orthonormality_error(lam: &Mat<f64>) -> f64 {
    let (s, r) = (lam.nrows(), lam.ncols());
    let mut e = 0.0;
    for i in 0..s {
        for j in 0..=i {
            let d: f64 = (0..r).map(|k| lam[(i, k)] * lam[(j, k)]).sum();
            e = worse(e, d - if i == j { 1.0 } else { 0.0 });
        }
    }
    e
}

/// `max |Lambda M + Z Lambda|`, the stationarity of the Lagrangian.
fn kkt_residual(m: MatRef<'_, f64>, lam: &Mat<f64>, z: &Mat<f64>) -> f64 {
    let (s, r) = (lam.nrows(), lam.ncols());
    let mut e = 0.0;
    for i in 0..s {
        for k in 0..r {
            let g = (0..r).map(|l| lam[(i, l)] * m[(l, k)]).sum::<f64>()
                + (0..s).map(|j| z[(i, j)] * lam[(j, k)]).sum::<f64>();
            e = worse(e, g);
        }
    }
    e
}

/// `Lambda <- (I - c/2 + 3c^2/8) Lambda` with `c = Lambda Lambda^T - I`, twice: the
/// series of `(Lambda Lambda^T)^{-1/2} Lambda`, which maps rows off by `|c| ~ 1e-14` to
/// orthonormality at round-off while moving them by `O(|c|)`.
fn reorthonormalise(lam: &mut Mat<f64>) {
    const S: usize = 6;
    const R: usize = 12;
    let (s, r) = (lam.nrows(), lam.ncols());
    if s > S || r > R {
        for _ in 0..2 {
            let c = &*lam * lam.transpose() - Mat::<f64>::identity(s, s);
            let f = Mat::<f64>::identity(s, s) - &c * 0.5 + &c * &c * 0.375;
            *lam = f * &*lam;
        }
        return;
    }
    // the same on the stack (the fit's small sizes): no allocation
    let mut l = [[0.0f64; R]; S];
    for (i, row) in l.iter_mut().enumerate().take(s) {
        for (k, x) in row.iter_mut().enumerate().take(r) {
            *x = lam[(i, k)];
        }
    }
    for _ in 0..2 {
        let mut c = [[0.0f64; S]; S];
        for i in 0..s {
            for j in 0..=i {
                let d: f64 =
                    (0..r).map(|k| l[i][k] * l[j][k]).sum::<f64>() - if i == j { 1.0 } else { 0.0 };
                c[i][j] = d;
                c[j][i] = d;
            }
        }
        let mut f = [[0.0f64; S]; S];
        for i in 0..s {
            for j in 0..s {
                let cc: f64 = (0..s).map(|k| c[i][k] * c[k][j]).sum();
                f[i][j] = if i == j { 1.0 } else { 0.0 } - 0.5 * c[i][j] + 0.375 * cc;
            }
        }
        let mut out = [[0.0f64; R]; S];
        for i in 0..s {
            for k in 0..r {
                out[i][k] = (0..s).map(|j| f[i][j] * l[j][k]).sum();
            }
        }
        l = out;
    }
    for (i, row) in l.iter().enumerate().take(s) {
        for (k, x) in row.iter().enumerate().take(r) {
            lam[(i, k)] = *x;
        }
    }
}

/// `s` from the spectrum `w` (ascending) of `M`: the largest `s` whose normalised error
/// `sum_{k<=s} w_k / sum w` is below `tol`; if none is, the largest gap of `log w`.
fn choose_rows(w: &[f64], tol: f64) -> (usize, String) {
    let total: f64 = w.iter().map(|x| x.max(0.0)).sum();
    let mut cum = 0.0;
    let mut s = 0;
    for (k, &x) in w.iter().enumerate().take(w.len() - 1) {
        cum += x.max(0.0);
        if cum / total <= tol {
            s = k + 1;
        }
    }
    if s > 0 {
        let err = w[..s].iter().map(|x| x.max(0.0)).sum::<f64>() / total;
        return (s, format!("chosen: largest s with normalised error sum_(k<=s) e_k / tr(M) <= {tol:e} (s = {s}, error {err:.3e})"));
    }
    let floor = f64::MIN_POSITIVE;
    let mut best = (1, f64::NEG_INFINITY);
    for k in 0..w.len() - 1 {
        let gap = (w[k + 1].max(floor)).ln() - (w[k].max(floor)).ln();
        if gap > best.1 {
            best = (k + 1, gap);
        }
    }
    (best.0, format!("chosen: no s has normalised error <= {tol:e}; s = {} at the largest gap of log eigenvalues", best.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_from_spectrum() {
        let (s, how) = choose_rows(&[1e-20, 2e-19, 1e-18, 0.5, 1.0, 2.0], 1e-6);
        assert_eq!(s, 3);
        assert!(how.contains("normalised error"));
        let (s, how) = choose_rows(&[0.01, 0.02, 10.0, 11.0], 1e-6);
        assert_eq!(s, 2);
        assert!(how.contains("gap"));
    }

    #[test]
    fn reorthonormalise_reaches_round_off() {
        let mut lam = Mat::from_fn(2, 4, |i, j| {
            if i == j {
                1.0 + 1e-9
            } else if j == 3 {
                1e-9
            } else {
                0.0
            }
        });
        reorthonormalise(&mut lam);
        let c = &lam * lam.transpose() - Mat::<f64>::identity(2, 2);
        assert!(c.norm_max() < 1e-15);
    }
}
