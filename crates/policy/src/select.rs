//! The ridge, the field width and the model family chosen from the user's data by k-fold
//! cross-validation ([`SelectionParams::fit`]).
//!
//! The score of a candidate is observable without ground truth: the held-out residual in
//! the projection the policy is fitted through, `sum ||ns_u_n - R_n pî(x_n)||^2` over
//! samples the fit did not see (`R_n = N̂_n` for CPL, `P_n = û_n û_nᵀ` for CCL, whose
//! residual is nCCE's numerator), relative to the same sum for `pî = 0`. A score near 1
//! means the policy predicts held-out data no better than zero
//! ([`SelectionReport::poor_fit`]). CCL's samples carry the weights of
//! [`SelectionParams::ccl_weighting`] in both sums, as in the fits.
//!
//! Folds are constraint groups when there are several (a held-out group is a constraint the
//! fit has not seen, as a new task would be), else samples. They are dealt from a seeded
//! shuffle, so the choice is deterministic for a seed; [`SelectionParams::repeats`] pools
//! several deals.
//!
//! By default each fold's local receptive fields are placed on its training folds only
//! ([`SelectionParams::fold_fields`]): fields placed on all the data give a held-out group
//! centres of its own (the coverage rule puts one wherever a state is far from the others),
//! whose models its training folds barely reach, while the final policy meets new states
//! with fields placed on others. The global model's features have no coverage pass (they
//! are `N / global_samples_per_model` k-means centres, and wide), so they are placed once
//! on all the data. The winner is the lowest score, or
//! ([`SelectionRule::OneStandardError`]) the most regularised candidate within one standard
//! error of it.
//!
//! The candidates race over the first deal's folds ([`SelectionParams::race`], by default
//! [`DEFAULT_RACE`]): after each fold but the last, those whose score so far is more than
//! the factor times the lowest are dropped, and only the others are scored on the next
//! fold. A survivor's score is its full cross-validation score to the bit; a dropped
//! candidate has none. The factor is wide (5) because a fold of a few constraint groups
//! is a noisy score: on the planar arm (4 trajectories per fold) a factor of 2 dropped
//! the full cross-validation's winner on 8 of 10 seeds (`docs/policy.md`).
//!
//! # Cost
//! Per family, one k-means run serves every candidate width (per fold for the local
//! family with `fold_fields`); per width, the weights and one pass over the data that accumulates each
//! fold's normal equations. The training system of fold `f` is the sum of the other folds'
//! systems, so every (fold, ridge) pair costs only a small solve and a prediction of the
//! held-out samples (the global model's fold systems are kept while the race runs). The
//! race skips the later folds' placements, weights, assemblies and solves of the
//! candidates it drops (a family none of whose widths is left costs nothing more). The
//! chosen candidate is then refitted on all the data by
//! [`PolicyParams::fit`], so the result is the policy that explicit parameters would give,
//! to the bit.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use faer::MatRef;

use crate::error::{Error, Result};
use crate::fields::{Allocation, FieldParams, ReceptiveFields, WeightTable, WidthRule};
use crate::global::{predict_sample, Features, GlobalSystem};
use crate::policy::{
    CclWeighting, LocalProblems, PolicyFit, PolicyModel, PolicyParams, Projection, Targets,
    TrainingSet, Workspace,
};

/// Default candidate ridges (relative to each normal matrix's mean diagonal).
pub const DEFAULT_RIDGES: [f64; 7] = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0];
/// Default candidate widths `h` of [`WidthRule::Spread`] (standard deviations) of the
/// local models.
pub const DEFAULT_LOCAL_WIDTHS: [f64; 3] = [0.3, 0.6, 1.2];
/// Default candidate widths of the global RBF model: wider, as its features overlap by
/// design (a constant per feature needs neighbours to interpolate).
pub const DEFAULT_GLOBAL_WIDTHS: [f64; 3] = [0.8, 1.4, 2.0];
/// Training samples per centre of the global model's features (when the number of models
/// is not fixed), before the [`SelectionParams::max_global_dim`] cap.
pub const DEFAULT_GLOBAL_SAMPLES_PER_MODEL: usize = 10;
/// Default number of folds.
pub const DEFAULT_FOLDS: usize = 5;
/// Largest `K q` of the global model's joint system: it is `K q` square and every sample
/// adds up to `(K q)^2` terms to it, so the number of its features is capped at
/// `max_global_dim / q`.
pub const DEFAULT_MAX_GLOBAL_DIM: usize = 200;
/// Local models whose held-out predictions are computed (in parallel) before they are
/// summed into the scores.
const MODELS_PER_BLOCK: usize = 64;

/// Default [`SelectionParams::race`] factor.
pub const DEFAULT_RACE: Option<f64> = Some(5.0);
/// A validation score above this is reported as a poor fit.
pub const POOR_FIT: f64 = 0.5;

/// Candidates and folds of the cross-validated selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionParams {
    /// Number of folds (at most the number of groups, or of samples).
    pub folds: usize,
    /// Candidate relative ridges; a single value fixes the ridge.
    pub ridges: Vec<f64>,
    /// Candidate widths `h` (standard deviations) of [`PolicyModel::LocalLinear`]; empty:
    /// the family is not tried.
    pub local_widths: Vec<f64>,
    /// Candidate widths of [`PolicyModel::GlobalRbf`]; empty: the family is not tried.
    pub global_widths: Vec<f64>,
    /// Training samples per feature of the global model, when the field parameters do not
    /// fix the number of models.
    pub global_samples_per_model: usize,
    /// Cap on `K q` of the global model.
    pub max_global_dim: usize,
    /// Seed of the fold assignment.
    pub seed: u64,
    /// Run the per-model work on the rayon pool (results do not change).
    pub parallel: bool,
    /// How the winner is picked from the scores.
    pub rule: SelectionRule,
    /// Place each fold's local receptive fields on its training folds only (as the final
    /// fit's fields never saw the states it will be asked about), instead of once on all
    /// the data. The global model's features are placed on all the data either way (no
    /// coverage pass gives a held-out fold centres of its own).
    pub fold_fields: bool,
    /// Cross-validation runs, each over its own deal of the folds (seeds `seed`,
    /// `seed + 1`, ...); the scores pool all of them.
    pub repeats: usize,
    /// How CCL's samples are weighted, in the fits and in the scores (the held-out
    /// residuals and those of predicting zero carry the same weights). The default,
    /// [`CclWeighting::SquaredNorm`], unlike [`PolicyParams`]' (the paper's objective).
    pub ccl_weighting: CclWeighting,
    /// Race the candidates over the first deal's folds: after each fold but the last, a
    /// candidate whose score over the folds seen so far exceeds `factor` times the lowest
    /// such score is dropped (its score becomes `None`), so only the leaders are scored on
    /// every fold. `None`: every candidate on every fold. The survivors' scores are those
    /// of the full cross-validation, to the bit.
    #[serde(default)]
    pub race: Option<f64>,
}

/// How [`SelectionParams::fit`] picks the winner from the scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SelectionRule {
    /// The lowest score (the first of equals).
    Lowest,
    /// The one-standard-error rule: of the candidates of the lowest-scoring one's family
    /// whose score is within one standard error (over folds) of the lowest, the strongest
    /// ridge, then the widest field.
    OneStandardError,
}

impl Default for SelectionParams {
    fn default() -> Self {
        Self {
            folds: DEFAULT_FOLDS,
            ridges: DEFAULT_RIDGES.to_vec(),
            local_widths: DEFAULT_LOCAL_WIDTHS.to_vec(),
            global_widths: DEFAULT_GLOBAL_WIDTHS.to_vec(),
            global_samples_per_model: DEFAULT_GLOBAL_SAMPLES_PER_MODEL,
            max_global_dim: DEFAULT_MAX_GLOBAL_DIM,
            seed: 0,
            parallel: false,
            rule: SelectionRule::Lowest,
            fold_fields: true,
            repeats: 1,
            ccl_weighting: CclWeighting::SquaredNorm,
            race: DEFAULT_RACE,
        }
    }
}

/// What the folds are made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FoldUnit {
    /// Whole constraint groups.
    Groups,
    /// Single samples.
    Samples,
}

/// One candidate and its validation score.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Width `h` (standard deviations).
    pub width: f64,
    /// Model family.
    pub model: PolicyModel,
    /// Relative ridge.
    pub ridge: f64,
    /// Number of local models or features.
    pub models: usize,
    /// Held-out residual relative to predicting zero; `None` when the candidate was not
    /// fitted: a singular system without a ridge, or local fields so narrow that most
    /// models rest on fewer effective samples than their `n + 1` coefficients per action;
    /// or when it fell out of the race ([`SelectionParams::race`]) before the last fold.
    pub score: Option<f64>,
    /// Standard error of the score: the standard deviation over folds (of every repeat)
    /// of each fold's own relative residual, over the square root of their number.
    pub standard_error: Option<f64>,
}

/// How the parameters of a policy were chosen; stored in its report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionReport {
    /// Folds used.
    pub folds: usize,
    /// What the folds are made of.
    pub unit: FoldUnit,
    /// Every candidate, in the order tried.
    pub candidates: Vec<Candidate>,
    /// How the winner was picked.
    pub rule: SelectionRule,
    /// Index of the chosen candidate.
    pub chosen: usize,
}

impl SelectionReport {
    /// The chosen candidate.
    pub fn best(&self) -> &Candidate {
        &self.candidates[self.chosen]
    }
    /// Whether the chosen policy predicts held-out data little better than zero (score
    /// above [`POOR_FIT`]).
    pub fn poor_fit(&self) -> bool {
        self.best().score.is_none_or(|s| s > POOR_FIT)
    }
}

impl SelectionParams {
    /// The default candidates with the caller's choices fixed: a given ridge or width
    /// replaces its candidate list, a given model family drops the other one (as
    /// `nullspace learn-policy --ridge/--width/--model` do).
    pub fn fixing(ridge: Option<f64>, width: Option<f64>, model: Option<PolicyModel>) -> Self {
        let defaults = Self::default();
        let fixed = |list: Vec<f64>| width.map_or(list, |w| vec![w]);
        let (mut local_widths, mut global_widths) =
            (fixed(defaults.local_widths.clone()), fixed(defaults.global_widths.clone()));
        match model {
            Some(PolicyModel::LocalLinear) => global_widths.clear(),
            Some(PolicyModel::GlobalRbf) => local_widths.clear(),
            None => {}
        }
        Self {
            ridges: ridge.map_or(defaults.ridges.clone(), |r| vec![r]),
            local_widths,
            global_widths,
            ..defaults
        }
    }

    /// Checks the candidate lists.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the list.
    pub fn check(&self) -> Result<()> {
        let invalid = |name, reason: String| Err(Error::InvalidParameter { name, reason });
        if self.folds < 2 {
            return invalid("folds", format!("must be >= 2, got {}", self.folds));
        }
        if self.repeats == 0 {
            return invalid("repeats", "must be >= 1".into());
        }
        if let Some(f) = self.race.filter(|f| !(*f >= 1.0 && f.is_finite())) {
            return invalid("race", format!("the factor must be finite and >= 1, got {f}"));
        }
        if self.ridges.is_empty() {
            return invalid("ridges", "no candidate ridge".into());
        }
        if self.local_widths.is_empty() && self.global_widths.is_empty() {
            return invalid("widths", "no candidate width of either model family".into());
        }
        if self.global_samples_per_model == 0 || self.max_global_dim == 0 {
            return invalid(
                "global model size",
                "global_samples_per_model and max_global_dim must be >= 1".into(),
            );
        }
        if let Some(r) = self.ridges.iter().find(|r| !(**r >= 0.0 && r.is_finite())) {
            return invalid("ridges", format!("must be finite and >= 0, got {r}"));
        }
        let mut widths = self.local_widths.iter().chain(&self.global_widths);
        if let Some(w) = widths.find(|w| !(1e-150..=1e150).contains(*w)) {
            return invalid("widths", format!("must be between 1e-150 and 1e150, got {w}"));
        }
        Ok(())
    }

    /// Chooses the width, model and ridge by cross-validation, then fits the chosen
    /// candidate on all the data. The receptive fields follow `fields` with each candidate
    /// width; `groups` (one per sample) makes the folds whole groups. With a single
    /// candidate (one ridge, one width, one family) this is the plain
    /// [`PolicyParams::fit`], without folds and without a selection report.
    ///
    /// # Errors
    /// As [`PolicyParams::fit`] and [`ReceptiveFields::allocate`]; invalid candidates;
    /// groups of the wrong length; [`Error::NoValidCandidate`] when no candidate could be
    /// fitted.
    pub fn fit(
        &self,
        x: MatRef<'_, f64>,
        ns_u: MatRef<'_, f64>,
        projection: Projection<'_>,
        groups: Option<&[i64]>,
        fields: &FieldParams,
    ) -> Result<PolicyFit> {
        self.check()?;
        if let (Some((model, width)), 1, 1) =
            (self.families().next(), self.families().count(), self.ridges.len())
        {
            // Nothing to choose: the plain fit, without folds.
            let rf = ReceptiveFields::allocate(
                x,
                &self.field_params(model, width, fields, x.nrows(), ns_u.ncols()),
            )?;
            let params = PolicyParams {
                ridge: self.ridges[0],
                model,
                parallel: self.parallel,
                ccl_weighting: self.ccl_weighting,
            };
            return params.fit(x, ns_u, projection, &rf);
        }
        let deals: Vec<Folds> = (0..self.repeats as u64)
            .map(|r| Folds::deal(x.nrows(), groups, self.folds, self.seed.wrapping_add(r)))
            .collect::<Result<_>>()?;
        // Narrow fields are skipped only when there is something else to choose.
        let skip_starved = self.families().count() > 1;
        // What does not depend on the candidate: the checked data, each sample's targets.
        let probe = PolicyParams {
            ridge: 0.0,
            parallel: self.parallel,
            ccl_weighting: self.ccl_weighting,
            ..Default::default()
        };
        let data = probe.training_set(x, ns_u, projection, x.ncols())?;
        let observed = Observed::of(&data);
        let mut families = Vec::new();
        for model in [PolicyModel::LocalLinear, PolicyModel::GlobalRbf] {
            let widths = self.widths(model).to_vec();
            if widths.is_empty() {
                continue;
            }
            let all = self.place(model, &widths, fields, x, ns_u.ncols())?;
            let per_fold = self.fold_fields && model == PolicyModel::LocalLinear;
            let mut tables = Vec::new();
            let mut tallies = Vec::new();
            for rf in &all {
                let local = model == PolicyModel::LocalLinear;
                let table =
                    (!per_fold || (local && skip_starved)).then(|| rf.weights_row_major(&data.xs));
                let starved = local
                    && skip_starved
                    && table
                        .as_ref()
                        .is_some_and(|t| Validation::new(&observed, rf, t, &deals[0]).starved());
                tallies.push(vec![(!starved).then(Tally::default); self.ridges.len()]);
                // Per-fold fields score with their own tables.
                tables.push(if per_fold { None } else { table });
            }
            let cache = all.iter().map(|_| None).collect();
            families.push(Family { model, widths, all, tables, tallies, cache });
        }
        // The first deal fold by fold when racing (dropping the candidates that fall
        // behind after each fold), else whole; then the other deals whole.
        let racing = self.race.is_some() && deals[0].folds > 1;
        let mut stages: Vec<(usize, Option<u32>)> = if racing {
            (0..deals[0].folds as u32).map(|f| (0, Some(f))).collect()
        } else {
            vec![(0, None)]
        };
        stages.extend((1..deals.len()).map(|d| (d, None)));
        for (d, fold) in stages {
            for family in &mut families {
                self.evaluate(&observed, fields, family, &deals[d], d == 0, fold)?;
            }
            if let (Some(factor), true, Some(f)) = (self.race, d == 0, fold) {
                if (f as usize) + 1 < deals[0].folds {
                    race(&mut families, factor);
                    // A width out of the race needs its weights and systems no more.
                    for family in &mut families {
                        for (w, tally) in family.tallies.iter().enumerate() {
                            if tally.iter().all(Option::is_none) {
                                family.tables[w] = None;
                                family.cache[w] = None;
                            }
                        }
                    }
                }
            }
        }
        let mut candidates = Vec::new();
        let mut placed = Vec::new();
        for Family { model, widths, all, tallies, .. } in families {
            for ((&width, rf), tally) in widths.iter().zip(&all).zip(tallies) {
                for (&ridge, t) in self.ridges.iter().zip(tally) {
                    candidates.push(Candidate {
                        width,
                        model,
                        ridge,
                        models: rf.len(),
                        score: t.as_ref().map(Tally::score),
                        standard_error: t.as_ref().map(Tally::standard_error),
                    });
                }
            }
            placed.extend(all);
        }
        let chosen = self.choose(&candidates)?;
        let best = candidates[chosen];
        let rf = &placed[chosen / self.ridges.len()];
        let params = PolicyParams {
            ridge: best.ridge,
            model: best.model,
            parallel: self.parallel,
            ccl_weighting: self.ccl_weighting,
        };
        let mut fit = params.fit(x, ns_u, projection, rf)?;
        fit.policy.set_selection(SelectionReport {
            folds: deals[0].folds,
            unit: deals[0].unit,
            candidates,
            rule: self.rule,
            chosen,
        });
        Ok(fit)
    }
}

/// One candidate's held-out residuals and those of predicting zero, fold by fold.
#[derive(Debug, Clone, Default)]
struct Tally {
    /// `(residual, zero residual)` of every fold of every repeat.
    folds: Vec<(f64, f64)>,
}

impl Tally {
    /// All held-out residuals over all zero residuals.
    fn score(&self) -> f64 {
        let (e, z) = self.folds.iter().fold((0.0, 0.0), |(e, z), f| (e + f.0, z + f.1));
        e / z
    }

    /// Standard deviation of the folds' own scores over the square root of their number.
    fn standard_error(&self) -> f64 {
        let scores: Vec<f64> =
            self.folds.iter().filter(|f| f.1 > 0.0).map(|(e, z)| e / z).collect();
        let k = scores.len() as f64;
        if k < 2.0 {
            return 0.0;
        }
        let mean = scores.iter().sum::<f64>() / k;
        let var = scores.iter().map(|s| (s - mean) * (s - mean)).sum::<f64>() / (k - 1.0);
        (var / k).sqrt()
    }
}

impl SelectionParams {
    /// The index of the winner under [`Self::rule`].
    fn choose(&self, candidates: &[Candidate]) -> Result<usize> {
        let scored = || candidates.iter().enumerate().filter_map(|(i, c)| c.score.map(|s| (i, s)));
        let lowest = scored()
            .fold(None, |best: Option<(usize, f64)>, (i, s)| match best {
                Some((_, b)) if b <= s => best,
                _ => Some((i, s)),
            })
            .map(|(i, _)| i)
            .ok_or(Error::NoValidCandidate { candidates: candidates.len() })?;
        if self.rule == SelectionRule::Lowest {
            return Ok(lowest);
        }
        let best = candidates[lowest];
        let limit = best.score.unwrap_or(f64::INFINITY) + best.standard_error.unwrap_or(0.0);
        // The strongest ridge, then the widest field; the first of equals.
        let simpler = |a: &Candidate, b: &Candidate| (a.ridge, a.width) > (b.ridge, b.width);
        Ok(scored().filter(|&(i, s)| candidates[i].model == best.model && s <= limit).fold(
            lowest,
            |at, (i, _)| {
                if simpler(&candidates[i], &candidates[at]) {
                    i
                } else {
                    at
                }
            },
        ))
    }

    /// Adds to a family's tallies the residuals of `deal`'s fold `fold` (`None`: every
    /// fold), for the candidates still in the race. `first`: `deal` is the first deal,
    /// whose global systems are kept between its folds.
    fn evaluate(
        &self,
        observed: &Observed<'_>,
        fields: &FieldParams,
        family: &mut Family,
        deal: &Folds,
        first: bool,
        fold: Option<u32>,
    ) -> Result<()> {
        let Family { model, widths, all, tables, tallies, cache } = family;
        let model = *model;
        if self.fold_fields && model == PolicyModel::LocalLinear {
            return self.fold_field_residuals(observed, model, fields, widths, deal, fold, tallies);
        }
        for (w, tally) in tallies.iter_mut().enumerate() {
            let (rf, Some(table)) = (&all[w], tables[w].as_ref()) else { continue };
            let mut v = Validation::new(observed, rf, table, deal);
            let kept = match (model, first) {
                (PolicyModel::GlobalRbf, true) if tally.iter().any(Option::is_some) => {
                    // Every fold's system, for this fold and the later ones.
                    Some(&*cache[w].get_or_insert_with(|| v.global_cache()))
                }
                _ => None,
            };
            v.evaluated = fold;
            score_live(tally, &self.ridges, fold.map(|f| f as usize), |ridges| {
                v.residuals(model, ridges, self.parallel, kept)
            });
        }
        Ok(())
    }

    /// Adds to `tallies` (per width, per ridge) the residuals of `deal`'s fold `fold`
    /// (`None`: every fold), each fold scored with receptive fields placed on its training
    /// folds only; only the widths and ridges still in the race are placed and scored.
    #[allow(clippy::too_many_arguments)]
    fn fold_field_residuals(
        &self,
        observed: &Observed<'_>,
        model: PolicyModel,
        fields: &FieldParams,
        widths: &[f64],
        deal: &Folds,
        fold: Option<u32>,
        tallies: &mut [Vec<Option<Tally>>],
    ) -> Result<()> {
        let data = observed.data;
        let n = observed.norms.len();
        let d = data.xs.len() / n.max(1);
        for f in (0..deal.folds as u32).filter(|f| fold.is_none_or(|o| o == *f)) {
            let live: Vec<usize> =
                (0..widths.len()).filter(|&w| tallies[w].iter().any(Option::is_some)).collect();
            if live.is_empty() {
                return Ok(());
            }
            let train: Vec<usize> = (0..n).filter(|&s| deal.of[s] != f).collect();
            let xt = faer::Mat::from_fn(train.len(), d, |i, j| data.xs[train[i] * d + j]);
            // One k-means run serves every width, so placing only the widths still in the
            // race gives them the fields they would have among all.
            let racing: Vec<f64> = live.iter().map(|&w| widths[w]).collect();
            // Too few training samples for the fields (more models than samples): the
            // family cannot be scored on this fold.
            let Ok(per_width) = self.place(model, &racing, fields, xt.as_ref(), data.q) else {
                tallies.iter_mut().flatten().for_each(|t| *t = None);
                return Ok(());
            };
            let split = Folds {
                of: deal.of.iter().map(|&g| u32::from(g == f)).collect(),
                folds: 2,
                unit: deal.unit,
            };
            for (rf, &w) in per_width.iter().zip(&live) {
                let table = rf.weights_row_major(&data.xs);
                let mut v = Validation::new(observed, rf, &table, &split);
                v.evaluated = Some(1);
                score_live(&mut tallies[w], &self.ridges, Some(1), |ridges| {
                    v.residuals(model, ridges, self.parallel, None)
                });
            }
        }
        Ok(())
    }

    /// The candidate widths of a family.
    fn widths(&self, model: PolicyModel) -> &[f64] {
        match model {
            PolicyModel::LocalLinear => &self.local_widths,
            PolicyModel::GlobalRbf => &self.global_widths,
        }
    }

    /// The receptive fields of every width of a family on the states `x` (one k-means
    /// run for all of them).
    fn place(
        &self,
        model: PolicyModel,
        widths: &[f64],
        fields: &FieldParams,
        x: MatRef<'_, f64>,
        actions: usize,
    ) -> Result<Vec<ReceptiveFields>> {
        let Some(&first) = widths.first() else { return Ok(Vec::new()) };
        let params = self.field_params(model, first, fields, x.nrows(), actions);
        let rules: Vec<WidthRule> = widths.iter().map(|&w| WidthRule::Spread(w)).collect();
        ReceptiveFields::allocate_widths(x, &params, &rules)
    }
}

/// Scores the ridges of one width still in the race (`residuals` of those ridges, per
/// ridge per fold) and adds every fold, or only fold `only`, to their tallies; a ridge
/// without residuals (a singular system) loses its tally.
fn score_live(
    tally: &mut [Option<Tally>],
    ridges: &[f64],
    only: Option<usize>,
    residuals: impl FnOnce(&[f64]) -> Vec<Option<Vec<(f64, f64)>>>,
) {
    let live: Vec<usize> = (0..ridges.len()).filter(|&r| tally[r].is_some()).collect();
    if live.is_empty() {
        return;
    }
    let racing: Vec<f64> = live.iter().map(|&r| ridges[r]).collect();
    for (&r, res) in live.iter().zip(residuals(&racing)) {
        let t = &mut tally[r];
        match (t.as_mut(), res) {
            (Some(t), Some(res)) => match only {
                Some(f) => t.folds.push(res[f]),
                None => t.folds.extend(res),
            },
            _ => *t = None,
        }
    }
}

/// One family's candidates during the selection.
struct Family {
    model: PolicyModel,
    widths: Vec<f64>,
    /// Per width, the fields on all the data.
    all: Vec<ReceptiveFields>,
    /// Per width, the weights of `all` (`None` where the family scores fields placed per
    /// fold).
    tables: Vec<Option<WeightTable>>,
    /// Per width, per ridge: the folds scored so far, or `None` (not fitted, or out of the
    /// race).
    tallies: Vec<Vec<Option<Tally>>>,
    /// Per width, the global model's features and fold systems of the first deal.
    cache: Vec<Option<GlobalCache>>,
}

/// Drops every candidate whose score over the folds seen so far exceeds `factor` times
/// the lowest such score.
fn race(families: &mut [Family], factor: f64) {
    let scores =
        || families.iter().flat_map(|f| f.tallies.iter().flatten().flatten().map(Tally::score));
    let best = scores().filter(|s| s.is_finite()).fold(f64::INFINITY, f64::min);
    if !best.is_finite() {
        return;
    }
    for t in families.iter_mut().flat_map(|f| f.tallies.iter_mut().flatten()) {
        if t.as_ref().is_some_and(|t| t.score() > factor * best) {
            *t = None;
        }
    }
}

impl SelectionParams {
    /// The (family, width) pairs tried, in order.
    fn families(&self) -> impl Iterator<Item = (PolicyModel, f64)> + '_ {
        let local = self.local_widths.iter().map(|w| (PolicyModel::LocalLinear, *w));
        local.chain(self.global_widths.iter().map(|w| (PolicyModel::GlobalRbf, *w)))
    }

    /// The field parameters of a candidate: the caller's, with the candidate width; the
    /// global model gets `N / global_samples_per_model` features (at most
    /// `max_global_dim / q`) unless the caller fixed the number of models.
    fn field_params(
        &self,
        model: PolicyModel,
        width: f64,
        fields: &FieldParams,
        samples: usize,
        actions: usize,
    ) -> FieldParams {
        let mut params = FieldParams { width: WidthRule::Spread(width), ..fields.clone() };
        if model == PolicyModel::GlobalRbf
            && matches!(fields.allocation, Allocation::Coverage { .. })
        {
            let cap = (self.max_global_dim / actions.max(1)).max(1);
            let models = (samples / self.global_samples_per_model).clamp(1, cap);
            params.allocation = Allocation::Fixed { models };
        }
        params
    }
}

/// The fold of every sample.
struct Folds {
    of: Vec<u32>,
    folds: usize,
    unit: FoldUnit,
}

impl Folds {
    /// Deals groups (when there are at least two) or samples to `folds` folds from a
    /// seeded shuffle.
    fn deal(n: usize, groups: Option<&[i64]>, folds: usize, seed: u64) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        if let Some(g) = groups {
            if g.len() != n {
                return Err(Error::DimensionMismatch {
                    what: "groups (one per sample)",
                    expected: n,
                    found: g.len(),
                });
            }
            let mut distinct: Vec<i64> = g.to_vec();
            distinct.sort_unstable();
            distinct.dedup();
            if distinct.len() >= 2 {
                let folds = folds.min(distinct.len());
                distinct.shuffle(&mut rng);
                let fold_of: std::collections::BTreeMap<i64, u32> =
                    distinct.iter().enumerate().map(|(at, &v)| (v, (at % folds) as u32)).collect();
                let of = g.iter().map(|v| fold_of[v]).collect();
                return Ok(Self { of, folds, unit: FoldUnit::Groups });
            }
        }
        if n < 2 {
            return Err(Error::EmptyData { what: "cross-validation needs at least 2 samples" });
        }
        let folds = folds.min(n);
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(&mut rng);
        let mut of = vec![0u32; n];
        for (at, &s) in order.iter().enumerate() {
            of[s] = (at % folds) as u32;
        }
        Ok(Self { of, folds, unit: FoldUnit::Samples })
    }
}

/// The training data and what every candidate's score needs of them.
struct Observed<'a> {
    data: &'a TrainingSet<'a>,
    targets: Targets,
    /// `|ns_u_s|^2` of every sample, times its weight (as its targets).
    norms: Vec<f64>,
}

impl<'a> Observed<'a> {
    fn of(data: &'a TrainingSet<'a>) -> Self {
        let q = data.q;
        let targets = crate::policy::targets(&data.us, q, &data.projection, data.ccl_weighting);
        let weights = data.ccl_weighting.weights(&data.us, q, &data.projection);
        let norms = data
            .us
            .chunks_exact(q)
            .zip(weights)
            .map(|(u, w)| w * u.iter().map(|v| v * v).sum::<f64>())
            .collect();
        Self { data, targets, norms }
    }
}

/// The cross-validation of one set of receptive fields: every ridge.
struct Validation<'a> {
    data: &'a TrainingSet<'a>,
    fields: &'a ReceptiveFields,
    folds: &'a Folds,
    targets: &'a Targets,
    norms: &'a [f64],
    /// The weights of `fields` at every sample.
    table: &'a WeightTable,
    /// The only held-out fold scored (`None`: every fold).
    evaluated: Option<u32>,
}

/// The global model's normalised features and the normal equations of every fold.
struct GlobalCache {
    features: Features,
    systems: Vec<GlobalSystem>,
}

impl<'a> Validation<'a> {
    fn new(
        observed: &'a Observed<'a>,
        fields: &'a ReceptiveFields,
        table: &'a WeightTable,
        folds: &'a Folds,
    ) -> Self {
        let Observed { data, targets, norms } = observed;
        Self { data, fields, folds, targets, norms, table, evaluated: None }
    }

    /// Whether held-out fold `f` is scored.
    fn scores(&self, f: u32) -> bool {
        self.evaluated.is_none_or(|e| e == f)
    }

    /// Per ridge, `(held-out residual, held-out residual of predicting zero)` of every
    /// fold (zeros for folds not scored); `None` where a fold's system is singular. The
    /// global model's systems come from `cache` when given.
    fn residuals(
        &self,
        model: PolicyModel,
        ridges: &[f64],
        parallel: bool,
        cache: Option<&GlobalCache>,
    ) -> Vec<Option<Vec<(f64, f64)>>> {
        let per_fold = match model {
            PolicyModel::LocalLinear => self.local_residuals(ridges, parallel),
            PolicyModel::GlobalRbf => match cache {
                Some(c) => self.global_residuals(ridges, c),
                None => self.global_residuals(ridges, &self.global_cache()),
            },
        };
        let mut zero = vec![0.0; self.folds.folds];
        for (s, &f) in self.folds.of.iter().enumerate() {
            if self.scores(f) {
                zero[f as usize] += self.norms[s];
            }
        }
        per_fold
            .into_iter()
            .map(|r| r.map(|e| e.into_iter().zip(zero.iter().copied()).collect()))
            .collect()
    }

    /// Whether most local models rest on fewer effective samples (Kish) than the `n + 1`
    /// coefficients per action of an affine model: their slopes would come from the
    /// ridge, not the data. Such fields are not tried (their many models also make them
    /// the most expensive candidates), unless they are the only family and width asked for.
    fn starved(&self) -> bool {
        let p = (self.fields.dim() + 1) as f64;
        let k = self.table.models();
        let starved = (0..k)
            .filter(|&m| {
                let w = self.table.model(m).1;
                let (s, s2) = w.iter().fold((0.0, 0.0), |(s, s2), v| (s + v, s2 + v * v));
                !(s2 > 0.0 && s * s / s2 >= p)
            })
            .count();
        2 * starved > k
    }

    /// Whether fold `g`'s samples train some scored fold's models.
    fn trains(&self, g: u32) -> bool {
        self.evaluated.is_none_or(|e| e != g)
    }

    /// The scored samples in increasing order, and each sample's place among them
    /// (`u32::MAX` for samples not scored).
    fn scored_samples(&self) -> (Vec<usize>, Vec<u32>) {
        let mut at = vec![u32::MAX; self.folds.of.len()];
        let mut scored = Vec::new();
        for (s, &f) in self.folds.of.iter().enumerate() {
            if self.scores(f) {
                at[s] = scored.len() as u32;
                scored.push(s);
            }
        }
        (scored, at)
    }

    /// Held-out residual sums of the local models, per fold, at every ridge (`None` where
    /// a fold's system is singular).
    fn local_residuals(&self, ridges: &[f64], parallel: bool) -> Vec<Option<Vec<f64>>> {
        let (q, d) = (self.data.q, self.fields.dim());
        let p = d + 1;
        let zs = self.fields.standardise_rows(&self.data.xs);
        let problems = LocalProblems { fields: self.fields, zs: &zs, targets: self.targets, q };
        let k = self.fields.len();
        // Only the scored samples are predicted and summed (with per-fold fields, a fifth
        // of them).
        let (scored, at) = self.scored_samples();
        let ns = scored.len();
        // Each model returns its weighted predictions of its scored samples, sample by
        // sample and ridge by ridge; they are summed below in model order, whatever the
        // thread count.
        let one = |ws: &mut Workspace, m: usize| {
            self.local_model_predictions(&problems, ws, m, ridges, &at)
        };
        let nr = ridges.len();
        let mut numerator = vec![0.0; nr * ns * q];
        let mut denominator = vec![0.0; ns];
        let mut singular = vec![false; nr];
        // Models in blocks, so that only one block's predictions are held at a time (all of
        // them would be pairs x ridges x q values: gigabytes on wiping-sized data).
        let mut ws = Workspace::new(q, p);
        for block in (0..k).collect::<Vec<_>>().chunks(MODELS_PER_BLOCK) {
            let per_model: Vec<Result<ModelPredictions>> = if parallel {
                block.par_iter().map_init(|| Workspace::new(q, p), |ws, &m| one(ws, m)).collect()
            } else {
                block.iter().map(|&m| one(&mut ws, m)).collect()
            };
            for (&m, contributions) in block.iter().zip(per_model) {
                let (idx, w) = self.table.model(m);
                let Ok(ModelPredictions { values: c, failed }) = contributions else {
                    // Only a ridge of 0 can fail (its failure is reported in `failed`);
                    // anything else marks every ridge of 0, as a refit would fail.
                    for (r, &ridge) in ridges.iter().enumerate() {
                        singular[r] |= ridge == 0.0;
                    }
                    continue;
                };
                for (s, f) in singular.iter_mut().zip(&failed) {
                    *s |= f;
                }
                let mut i = 0;
                for (&s, &wt) in idx.iter().zip(w) {
                    let j = at[s as usize];
                    if j == u32::MAX {
                        continue;
                    }
                    let j = j as usize;
                    denominator[j] += wt;
                    for r in 0..nr {
                        let src = &c[(i * nr + r) * q..(i * nr + r + 1) * q];
                        let dst = &mut numerator[(r * ns + j) * q..(r * ns + j + 1) * q];
                        for (o, v) in dst.iter_mut().zip(src) {
                            *o += v;
                        }
                    }
                    i += 1;
                }
            }
        }
        let mut prediction = vec![0.0; q];
        (0..nr)
            .map(|r| {
                if singular[r] {
                    return None;
                }
                let mut sums = vec![0.0; self.folds.folds];
                for (j, &s) in scored.iter().enumerate() {
                    let f = self.folds.of[s];
                    let num = &numerator[(r * ns + j) * q..(r * ns + j + 1) * q];
                    let den = denominator[j];
                    for (o, v) in prediction.iter_mut().zip(num) {
                        // A held-out sample that no field reaches is predicted as zero.
                        *o = if den > 0.0 { v / den } else { 0.0 };
                    }
                    sums[f as usize] += self.targets.residual(s, q, self.norms[s], &prediction);
                }
                Some(sums)
            })
            .collect()
    }

    /// For model `m`: `w_s B_{m,f(s),r} phi_m(z_s)` for each of its scored samples `s` (in
    /// table order; `at` marks the scored samples) and ridge `r`, where `B_{m,f,r}` is
    /// fitted without fold `f`. A ridge of 0 whose system is singular on some fold is
    /// marked failed (its values are zero) without touching the other ridges' values.
    fn local_model_predictions(
        &self,
        problems: &LocalProblems<'_>,
        ws: &mut Workspace,
        m: usize,
        ridges: &[f64],
        at: &[u32],
    ) -> Result<ModelPredictions> {
        let (q, d) = (self.data.q, self.fields.dim());
        let p = d + 1;
        let nf = self.folds.folds;
        let (idx, w) = self.table.model(m);
        // Positions (in table order) of this model's samples, fold by fold; the place of
        // each scored one in the output.
        let mut by_fold = vec![Vec::new(); nf];
        let mut out_at = vec![0usize; idx.len()];
        let mut outputs = 0;
        for (i, &s) in idx.iter().enumerate() {
            by_fold[self.folds.of[s as usize] as usize].push(i);
            if at[s as usize] != u32::MAX {
                out_at[i] = outputs;
                outputs += 1;
            }
        }
        // Each fold's packed normal equations of this model (only the folds that train a
        // scored fold's models).
        let mut packed_m = Vec::with_capacity(nf);
        let mut packed_r = Vec::with_capacity(nf);
        for (g, members) in by_fold.iter().enumerate() {
            ws.m.fill(0.0);
            ws.r.fill(0.0);
            if self.trains(g as u32) {
                let fi: Vec<u32> = members.iter().map(|&i| idx[i]).collect();
                let fw: Vec<f64> = members.iter().map(|&i| w[i]).collect();
                problems.assemble(ws, m, &fi, &fw);
            }
            packed_m.push(ws.m.clone());
            packed_r.push(ws.r.clone());
        }
        let nr = ridges.len();
        let mut out = vec![0.0; outputs * nr * q];
        let mut coefficients = vec![vec![0.0; q * p]; nr];
        let mut failed = vec![false; nr];
        let centre = &self.fields.centres[m * d..(m + 1) * d];
        let inv_h = 1.0 / self.fields.width;
        let mut phi = vec![0.0; p];
        let (mut train_m, mut train_r) = (ws.m.clone(), ws.r.clone());
        for f in (0..nf).filter(|f| self.scores(*f as u32)) {
            if by_fold[f].is_empty() && ridges.iter().all(|r| *r > 0.0) {
                // Nothing to predict, and with a ridge nothing can fail (without one, the
                // refit of the fold would fail on this model: so must its score).
                continue;
            }
            train_m.fill(0.0);
            train_r.fill(0.0);
            for g in (0..nf).filter(|g| *g != f) {
                train_m += &packed_m[g];
                train_r += &packed_r[g];
            }
            ws.m.copy_from(&train_m);
            ws.r.copy_from(&train_r);
            problems.expand(ws);
            for (r, &ridge) in ridges.iter().enumerate() {
                if failed[r] {
                    continue;
                }
                match problems.solve_expanded(ws, m, ridge, &mut coefficients[r]) {
                    Ok(_) => {}
                    Err(_) if ridge == 0.0 => {
                        failed[r] = true;
                        coefficients[r].fill(0.0);
                    }
                    Err(e) => return Err(e),
                }
            }
            for &i in &by_fold[f] {
                let (s, wt) = (idx[i] as usize, w[i]);
                let z = &problems.zs[s * d..(s + 1) * d];
                for ((o, zv), c) in phi.iter_mut().zip(z).zip(centre) {
                    *o = (zv - c) * inv_h;
                }
                phi[d] = 1.0;
                let o0 = out_at[i];
                for (r, b) in coefficients.iter().enumerate() {
                    let dst = &mut out[(o0 * nr + r) * q..(o0 * nr + r + 1) * q];
                    for (a, o) in dst.iter_mut().enumerate() {
                        let row = &b[a * p..(a + 1) * p];
                        *o = wt * row.iter().zip(&phi).map(|(b, f)| b * f).sum::<f64>();
                    }
                }
            }
        }
        Ok(ModelPredictions { values: out, failed })
    }

    /// The global model's features and the system of every fold that trains a scored
    /// fold's model (the others are zero).
    fn global_cache(&self) -> GlobalCache {
        let q = self.data.q;
        let n = self.norms.len();
        let features = Features::of(self.table, n);
        let k = self.fields.len();
        let systems = (0..self.folds.folds)
            .map(|f| {
                let mut s = GlobalSystem::zeros(k, q);
                if self.trains(f as u32) {
                    let members = (0..n).filter(|s| self.folds.of[*s] == f as u32);
                    s.add_samples(&features, self.targets, members);
                }
                s
            })
            .collect();
        GlobalCache { features, systems }
    }

    /// Held-out residual sums of the global RBF model, per fold, at every ridge, from the
    /// fold systems of `cache`.
    fn global_residuals(&self, ridges: &[f64], cache: &GlobalCache) -> Vec<Option<Vec<f64>>> {
        let q = self.data.q;
        let n = self.norms.len();
        let nf = self.folds.folds;
        let k = self.fields.len();
        let GlobalCache { features, systems } = cache;
        let mut sums: Vec<Option<Vec<f64>>> = vec![Some(vec![0.0; nf]); ridges.len()];
        let mut prediction = vec![0.0; q];
        for f in (0..nf).filter(|f| self.scores(*f as u32)) {
            let mut train = GlobalSystem::zeros(k, q);
            for (g, s) in systems.iter().enumerate() {
                if g != f {
                    train.add(s);
                }
            }
            let solutions = train.solve_ridges(ridges);
            for (r, solution) in solutions.into_iter().enumerate() {
                if sums[r].is_none() {
                    continue;
                }
                let Ok((w, _)) = solution else {
                    sums[r] = None;
                    continue;
                };
                let mut e = 0.0;
                for s in (0..n).filter(|s| self.folds.of[*s] == f as u32) {
                    predict_sample(features, &w, q, s, &mut prediction);
                    e += self.targets.residual(s, q, self.norms[s], &prediction);
                }
                if let Some(per_fold) = sums[r].as_mut() {
                    per_fold[f] = e;
                }
            }
        }
        sums
    }
}

/// What [`Validation::local_model_predictions`] gives for one model: the weighted predictions,
/// and which ridges (only a ridge of 0 can) failed on a singular system.
struct ModelPredictions {
    values: Vec<f64>,
    failed: Vec<bool>,
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn groups_stay_whole_and_the_deal_is_seeded() {
        let groups: Vec<i64> = (0..40).map(|i| i / 5).collect();
        let a = Folds::deal(40, Some(&groups), 3, 7).unwrap();
        assert_eq!(a.unit, FoldUnit::Groups);
        assert_eq!(a.folds, 3);
        for g in 0..8 {
            let f: Vec<u32> = (0..40).filter(|i| groups[*i] == g).map(|i| a.of[i]).collect();
            assert!(f.windows(2).all(|w| w[0] == w[1]), "group {g} split: {f:?}");
        }
        let b = Folds::deal(40, Some(&groups), 3, 7).unwrap();
        assert_eq!(a.of, b.of);
        // One group only: folds of samples.
        let single = vec![4i64; 40];
        let c = Folds::deal(40, Some(&single), 5, 7).unwrap();
        assert_eq!(c.unit, FoldUnit::Samples);
        for f in 0..5u32 {
            assert_eq!(c.of.iter().filter(|v| **v == f).count(), 8);
        }
    }

    #[test]
    fn bad_candidates_are_named() {
        let bad = [
            SelectionParams { folds: 1, ..Default::default() },
            SelectionParams { ridges: vec![], ..Default::default() },
            SelectionParams { ridges: vec![f64::NAN], ..Default::default() },
            SelectionParams { local_widths: vec![0.0], ..Default::default() },
            SelectionParams { local_widths: vec![], global_widths: vec![], ..Default::default() },
            SelectionParams { race: Some(0.5), ..Default::default() },
            SelectionParams { race: Some(f64::NAN), ..Default::default() },
        ];
        for (i, p) in bad.iter().enumerate() {
            assert!(matches!(p.check(), Err(Error::InvalidParameter { .. })), "case {i}");
        }
        assert!(SelectionParams::default().check().is_ok());
    }
}
