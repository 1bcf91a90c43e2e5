//! Table II: LWCPL against LWCCL on the wiping task (the paper's Section V-B), and the shared
//! policy-learning protocol of Fig. 5 and Fig. 6.
//!
//! # Protocol (one trial)
//! 1. `nullspace_sim::generate(cfg, 25, Nc, seed)`: 25 start configurations under each of
//!    `Nc` random surface orientations, 150 samples each. The noise level of a trial is
//!    drawn uniformly in [2%, 20%] (the paper says the data "contains different noise
//!    levels varying from 2% to 20%"; Fig. 6 fixes it instead).
//! 2. Split by orientation: the last `max(1, round(Nc / 10))` orientations are held out
//!    for testing (1 of 8, 1 of 12, 2 of 20; the paper: "7 for training and 1 for
//!    testing" at Nc = 8). Orientations are random, so the last ones are a random choice.
//! 3. AL-Newton learns `Lambda` (s = 3 rows) of every training orientation from its
//!    samples' `jacobian` and noisy null-space observations `u`; each training sample's
//!    `N̂_n` comes from its orientation's `Lambda`.
//! 4. One set of receptive fields (k-means + coverage rule) on the training states, used
//!    by both LWCPL (through `N̂_n`) and LWCCL (through `P_n = û_n û_nᵀ`).
//! 5. nUPE, nCPE (true `N` of the test orientation) and nCCE (`P` from the noise-free
//!    `ns_u`) on the held-out orientations.

use std::time::Instant;

use anyhow::Context;
use nullspace_constraints::{ConstraintMethod, ConstraintParams, GroupedConstraints};
use nullspace_data::{Dataset, Split, Stack};
use nullspace_eval::{PolicyScores, PolicyTruth};
use nullspace_policy::{
    fit_shared, Allocation, Candidate, CclWeighting, FieldParams, KMeansParams, PolicyModel,
    PolicyParams, Projection, ReceptiveFields, SelectionParams, SharedFit, WidthRule,
};
use nullspace_sim::{generate, WipingConfig};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;

use crate::common::{derive_seed, progress, write_json, write_markdown, MeanStd, Options};

/// Options of the policy experiments.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub options: Options,
    /// Number of trials (default: the paper's 100).
    #[arg(long)]
    pub trials: Option<usize>,
    /// Instead of Table II, run the sensitivity sweep of ridge, number of models and
    /// width on a reduced protocol (writes `table2_sweep.{json,md}`).
    #[arg(long)]
    pub sweep: bool,
    /// Instead of Table II, run the study of how far LWCPL's nUPE goes below the
    /// exact-recovery reference (`pî = N pi`) over ridges, widths, numbers of models and
    /// the global RBF model (writes `table2_nupe.{json,md}`; docs/policy.md).
    #[arg(long, conflicts_with_all = ["sweep", "select"])]
    pub nupe_study: bool,
    /// Override the relative ridge of both learners.
    #[arg(long)]
    pub ridge: Option<f64>,
    /// Override the relative ridge of LWCCL only (after --ridge).
    #[arg(long)]
    pub ridge_ccl: Option<f64>,
    /// Override the receptive-field width h (standard deviations).
    #[arg(long)]
    pub width: Option<f64>,
    /// Override the training samples per k-means centre.
    #[arg(long)]
    pub samples_per_model: Option<f64>,
    /// Only these Nc (comma-separated; default 8,12,20).
    #[arg(long, value_delimiter = ',')]
    pub nc: Option<Vec<usize>>,
    /// Start configurations per orientation (default: the paper's 25, 5 with --quick).
    #[arg(long)]
    pub configs: Option<usize>,
    /// Choose ridge, width and model family by cross-validation, as `learn-policy` does by
    /// default, instead of the tuned settings (writes `table2_selected.{json,md}`).
    #[arg(long, conflicts_with_all = ["ridge", "ridge_ccl", "width", "sweep"])]
    pub select: bool,
    /// Relative ridge of the extra row "LWCCL as in the paper" (near-plain least squares;
    /// 0 leaves the row out).
    #[arg(long, default_value_t = PAPER_CCL_RIDGE)]
    pub paper_ccl_ridge: f64,
    /// LWCPL in two layers (`h,ridge` of the wide layer, then the tuned one on what it
    /// leaves; docs/policy.md), in place of one (writes `table2_layers.{json,md}`).
    #[arg(long, value_name = "h,ridge", value_parser = parse_wide_layer,
          conflicts_with_all = ["sweep", "select", "nupe_study"])]
    pub wide_layer: Option<crate::nupe::WideLayer>,
}

/// `h,ridge` of `--wide-layer`: two positive numbers.
fn parse_wide_layer(s: &str) -> Result<crate::nupe::WideLayer, String> {
    let values: Vec<f64> = s
        .split(',')
        .map(|v| v.trim().parse::<f64>().map_err(|e| format!("{v:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match values[..] {
        [width, ridge] if width > 0.0 && ridge >= 0.0 && width.is_finite() && ridge.is_finite() => {
            Ok(crate::nupe::WideLayer { width, ridge })
        }
        _ => Err(format!("expected h,ridge with h > 0 and ridge >= 0, got {s:?}")),
    }
}

/// The ridge of "LWCCL as in the paper": the paper's LWCCL errors (nUPE ~100, nCPE
/// 20-90) fit plain least squares, which on our data needs a tiny relative ridge only to
/// keep the rank-deficient local systems solvable (1e-9 gives errors 1000x larger still,
/// `docs/policy.md`).
pub const PAPER_CCL_RIDGE: f64 = 1e-6;

impl Args {
    /// The learner with the command line's overrides.
    pub fn learner(&self) -> Learner {
        let d = Learner::default();
        Learner {
            ridge: self.ridge.unwrap_or(d.ridge),
            ridge_ccl: self.ridge_ccl.or(self.ridge).unwrap_or(d.ridge_ccl),
            width: self.width.unwrap_or(d.width),
            samples_per_model: self.samples_per_model.unwrap_or(d.samples_per_model),
            select: self.select,
            wide_layer: self.wide_layer,
            ..d
        }
    }
}

/// Settings of the policy learners shared by CPL and CCL.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Learner {
    /// Relative ridge of LWCPL.
    pub ridge: f64,
    /// Relative ridge of LWCCL.
    pub ridge_ccl: f64,
    /// Width h (standard deviations).
    pub width: f64,
    /// Training samples per k-means centre before the coverage pass.
    pub samples_per_model: f64,
    /// Cross-validated ridge, width and model family (the library's default) in place of
    /// the settings above.
    pub select: bool,
    /// Also fit LWCCL with this relative ridge ("LWCCL as in the paper").
    pub paper_ccl_ridge: Option<f64>,
    /// The model family of both learners.
    pub model: PolicyModel,
    /// How LWCCL weights its samples (the tuned fits; the selection uses its own default).
    pub ccl_weighting: CclWeighting,
    /// Exactly this many k-means centres (no coverage pass) in place of
    /// `samples_per_model`: the global model's size is its number of centres.
    pub models: Option<usize>,
    /// LWCPL in two layers (`crate::nupe::Layers`): a wide layer first, then the
    /// settings above on what it leaves of `u`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wide_layer: Option<crate::nupe::WideLayer>,
}

impl Learner {
    /// The receptive-field parameters of a trial with seed `seed` (k-means from its own
    /// stream).
    pub fn field_params(&self, seed: u64) -> FieldParams {
        let allocation = match self.models {
            Some(models) => Allocation::Fixed { models },
            None => {
                Allocation::Coverage { samples_per_model: self.samples_per_model, threshold: 0.7 }
            }
        };
        FieldParams {
            allocation,
            width: WidthRule::Spread(self.width),
            kmeans: KMeansParams { seed: derive_seed(seed, 1000), ..FieldParams::default().kmeans },
            ..Default::default()
        }
    }
}

impl Default for Learner {
    fn default() -> Self {
        Self {
            ridge: nullspace_policy::policy::DEFAULT_RIDGE_CPL,
            ridge_ccl: nullspace_policy::policy::DEFAULT_RIDGE_CCL,
            width: nullspace_policy::fields::DEFAULT_WIDTH,
            samples_per_model: nullspace_policy::fields::DEFAULT_SAMPLES_PER_MODEL,
            select: false,
            paper_ccl_ridge: None,
            model: PolicyModel::LocalLinear,
            ccl_weighting: CclWeighting::Uniform,
            models: None,
            wide_layer: None,
        }
    }
}

/// Size of one trial's data set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Protocol {
    /// Start configurations per orientation.
    pub configs: usize,
    /// Samples per trajectory.
    pub points: usize,
}

impl Protocol {
    /// The paper's: 25 configurations, 150 points.
    pub fn paper() -> Self {
        Self { configs: 25, points: 150 }
    }
    /// CI: a few seconds per trial.
    pub fn quick() -> Self {
        Self { configs: 5, points: 150 }
    }
}

/// Errors of one method on the test orientations.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Scores {
    /// nUPE.
    pub nupe: f64,
    /// nCPE.
    pub ncpe: f64,
    /// nCCE.
    pub ncce: f64,
}

/// Seconds per stage of one trial.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Timing {
    pub simulate: f64,
    pub constraints: f64,
    /// k-means and the coverage pass.
    pub fields: f64,
    pub weights: f64,
    pub normal_equations: f64,
    pub solves: f64,
    pub predict: f64,
}

/// One trial's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct Trial {
    pub nc: usize,
    pub noise: f64,
    pub models: usize,
    pub resimulated: usize,
    /// nUPE of `pî = N pi` (the noise-free null-space component, nothing else): the
    /// error of a learner that recovers `N pi` exactly and predicts zero in the
    /// constrained directions, which no training constraint lets through.
    pub nupe_null_space_only: f64,
    pub cpl: Scores,
    pub ccl: Scores,
    pub timing: Timing,
    /// LWCCL with the paper's near-plain least squares (Table II's extra row).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ccl_paper: Option<Scores>,
    /// What cross-validation chose for LWCPL and LWCCL (`--select` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chosen: Option<[Candidate; 2]>,
}

impl TryFrom<PolicyScores> for Scores {
    type Error = anyhow::Error;
    fn try_from(s: PolicyScores) -> anyhow::Result<Self> {
        let ncpe = s.ncpe.context("test data without the true projectors")?;
        Ok(Scores { nupe: s.nupe, ncpe, ncce: s.ncce })
    }
}

/// Everything one trial produces, including the fitted policies (for Fig. 5).
pub struct TrialOutput {
    pub trial: Trial,
    pub test: Dataset,
    pub cpl_pred: faer::Mat<f64>,
    /// True `N_n` of every test sample.
    pub true_n: Stack,
}

/// Runs one trial of the protocol.
pub fn run_trial(
    nc: usize,
    noise: f64,
    protocol: Protocol,
    learner: Learner,
    seed: u64,
) -> anyhow::Result<TrialOutput> {
    let mut timing = Timing::default();
    let t0 = Instant::now();
    let cfg = WipingConfig { noise, points: protocol.points, ..WipingConfig::default() };
    // A draw of orientations under which some episode finds no acceptable trajectory
    // (the simulator rejects starts that leave the circle or the joint limits) is
    // redrawn from the next stream; `resimulated` counts such redraws.
    let mut resimulated = 0;
    let sim = loop {
        match generate(&cfg, protocol.configs, nc, derive_seed(seed, 10_000 + resimulated as u64)) {
            Ok(sim) => break sim,
            Err(nullspace_sim::Error::EpisodeFailed { .. }) if resimulated < 20 => {
                resimulated += 1;
            }
            Err(e) => return Err(e).context("simulating"),
        }
    };
    timing.simulate = t0.elapsed().as_secs_f64();
    let data = sim.dataset;
    let n_test = ((nc as f64 / 10.0).round() as usize).max(1);
    let Split { train, test } = data.hold_out_groups(n_test)?;

    let t1 = Instant::now();
    let train_jacobians = train.jacobian()?.view();
    let constraint_params = ConstraintParams {
        method: ConstraintMethod::AlNewton,
        rows: Some(nullspace_sim::CONSTRAINT_ROWS),
        seed,
        ..Default::default()
    };
    let learned = GroupedConstraints::learn(
        train_jacobians,
        train.u.view(),
        train.group.as_deref(),
        &constraint_params,
    )?;
    let projectors = learned.projectors(train_jacobians, train.group.as_deref())?;
    timing.constraints = t1.elapsed().as_secs_f64();

    let fp = learner.field_params(seed);
    let tf = Instant::now();
    let fields = ReceptiveFields::allocate(train.x.view(), &fp)?;
    timing.fields = tf.elapsed().as_secs_f64();
    let model = learner.model;
    let cpl_params = PolicyParams { ridge: learner.ridge, model, ..Default::default() };
    let ccl_params = PolicyParams {
        ridge: learner.ridge_ccl,
        model,
        ccl_weighting: learner.ccl_weighting,
        ..Default::default()
    };
    let tw = Instant::now();
    let table = fields.weights(train.x.view())?;
    timing.weights = tw.elapsed().as_secs_f64();
    let (x, u) = (train.x.view(), train.u.view());
    let cpl_projection = Projection::Cpl(projectors.view());
    let (cpl, ccl, ccl_paper) = if learner.select {
        let select = SelectionParams { seed, ..Default::default() };
        let groups = train.group.as_deref();
        let ccl_paper = learner
            .paper_ccl_ridge
            .map(|ridge| {
                let params = PolicyParams { ridge, ..Default::default() };
                params.fit_with_weights(x, u, Projection::Ccl, &fields, &table)
            })
            .transpose()?;
        (
            select.fit(x, u, cpl_projection, groups, &fp)?,
            select.fit(x, u, Projection::Ccl, groups, &fp)?,
            ccl_paper,
        )
    } else {
        // One pass over the fields for all three fits: they share the weights, the
        // regressors and (the two LWCCL fits) the normal equations.
        let mut fits = vec![
            SharedFit { projection: cpl_projection, params: cpl_params },
            SharedFit { projection: Projection::Ccl, params: ccl_params },
        ];
        if let Some(ridge) = learner.paper_ccl_ridge {
            let params = PolicyParams { ridge, ..Default::default() };
            fits.push(SharedFit { projection: Projection::Ccl, params });
        }
        let mut fitted = fit_shared(x, u, &fits, &fields, &table)?.into_iter();
        let mut next = || fitted.next().context("a fit of fit_shared is missing");
        (next()?, next()?, learner.paper_ccl_ridge.map(|_| next()).transpose()?)
    };
    for fit in [&cpl, &ccl].into_iter().chain(ccl_paper.as_ref()) {
        timing.normal_equations += fit.timing.normal_equations;
        timing.solves += fit.timing.solves;
    }
    let t2 = Instant::now();
    let cpl_pred = match learner.wide_layer {
        Some(wide) => {
            let fine = crate::nupe::Fine { learner, fields: &fields, table: &table };
            wide.fit(x, u, projectors.view(), fine, seed)?.predict(test.x.view())?
        }
        None => cpl.policy.predict(test.x.view())?,
    };
    let ccl_pred = ccl.policy.predict(test.x.view())?;
    let ccl_paper_pred = ccl_paper.map(|f| f.policy.predict(test.x.view())).transpose()?;
    timing.predict = t2.elapsed().as_secs_f64();
    let truth_models = GroupedConstraints::from_lambdas(
        test.lambda.as_ref().context("test data without lambda")?.view(),
    )?;
    let true_n = truth_models.projectors(test.jacobian()?.view(), test.group.as_deref())?;
    let pi = test.pi.as_ref().context("test data without pi")?.view();
    let ns_u = test.ns_u.as_ref().context("test data without ns_u")?.view();
    let truth = PolicyTruth { pi, ns_u, projectors: Some(true_n.view()) };
    let trial = Trial {
        nc,
        noise,
        models: fields.len(),
        resimulated,
        nupe_null_space_only: nullspace_eval::nupe(pi, ns_u)?,
        cpl: nullspace_eval::policy_scores(&truth, cpl_pred.as_ref())?.try_into()?,
        ccl: nullspace_eval::policy_scores(&truth, ccl_pred.as_ref())?.try_into()?,
        ccl_paper: ccl_paper_pred
            .map(|p| nullspace_eval::policy_scores(&truth, p.as_ref())?.try_into())
            .transpose()?,
        timing,
        chosen: match (&cpl.policy.report().selection, &ccl.policy.report().selection) {
            (Some(a), Some(b)) => Some([*a.best(), *b.best()]),
            _ => None,
        },
    };
    Ok(TrialOutput { trial, test, cpl_pred, true_n })
}

/// Aggregated row of Table II (the JSON layout of `docs/results/table2.md`).
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub method: &'static str,
    pub nc: usize,
    pub nupe: MeanStd,
    pub ncpe: MeanStd,
    pub ncce: MeanStd,
}

/// The paper's Table II (units of 1e-3): (method, nc, nUPE, nCPE, nCCE) as mean, std.
pub const PAPER: [(&str, usize, [f64; 6]); 6] = [
    ("lwccl", 8, [98934.0, 129330.0, 20240.0, 26286.0, 2.5, 3.8]),
    ("lwccl", 12, [121223.0, 120067.0, 54208.0, 79345.0, 1.7, 1.9]),
    ("lwccl", 20, [129474.0, 87438.0, 90864.0, 82809.0, 2.0, 1.7]),
    ("lwcpl", 8, [309.3, 113.2, 27.1, 22.6, 8.4, 6.3]),
    ("lwcpl", 12, [306.9, 151.1, 13.7, 8.9, 6.4, 4.6]),
    ("lwcpl", 20, [300.9, 102.9, 8.5, 4.2, 4.9, 3.0]),
];

/// Aggregates trials into one row per method and `nc`.
pub fn aggregate(trials: &[Trial], ncs: &[usize]) -> Vec<Row> {
    let mut rows = Vec::new();
    let paper_rows = trials.iter().all(|t| t.ccl_paper.is_some());
    let methods: &[&'static str] =
        if paper_rows { &["lwccl", "lwccl-paper", "lwcpl"] } else { &["lwccl", "lwcpl"] };
    for &method in methods {
        for &nc in ncs {
            let pick = |f: &dyn Fn(&Trial) -> f64| -> MeanStd {
                MeanStd::of(&trials.iter().filter(|t| t.nc == nc).map(f).collect::<Vec<_>>())
            };
            let s = |t: &Trial| match method {
                "lwcpl" => t.cpl,
                "lwccl-paper" => t.ccl_paper.unwrap_or(t.ccl),
                _ => t.ccl,
            };
            rows.push(Row {
                method,
                nc,
                nupe: pick(&|t| s(t).nupe),
                ncpe: pick(&|t| s(t).ncpe),
                ncce: pick(&|t| s(t).ncce),
            });
        }
    }
    rows
}

pub(crate) fn milli(m: MeanStd) -> String {
    format!("{:.1} ± {:.1}", 1e3 * m.mean, 1e3 * m.std)
}

/// Runs `trials` trials for every `nc` in parallel (one trial per rayon task).
pub fn run_trials(
    ncs: &[usize],
    trials: usize,
    noise: impl Fn(u64) -> f64 + Sync,
    protocol: Protocol,
    learner: Learner,
    seed: u64,
    label: &str,
) -> anyhow::Result<Vec<Trial>> {
    let jobs: Vec<(usize, usize)> =
        ncs.iter().flat_map(|&nc| (0..trials).map(move |k| (nc, k))).collect();
    let bar = progress(jobs.len() as u64, label);
    let out: anyhow::Result<Vec<Trial>> = jobs
        .par_iter()
        .map(|&(nc, k)| {
            let s = derive_seed(derive_seed(seed, nc as u64), k as u64);
            let r = run_trial(nc, noise(s), protocol, learner, s)
                .map(|o| o.trial)
                .with_context(|| format!("trial {k} at Nc = {nc}"));
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    out
}

/// Noise of a Table II trial: uniform in [2%, 20%] from the trial's seed.
pub fn table2_noise(seed: u64) -> f64 {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(derive_seed(seed, 77));
    rng.random_range(0.02..=0.20)
}

/// `cargo xtask reproduce-table2`.
pub fn run(a: &Args) -> anyhow::Result<()> {
    if a.sweep {
        return sweep(a);
    }
    if a.nupe_study {
        return crate::nupe::run(a);
    }
    let o = &a.options;
    let (mut protocol, trials) = if o.quick {
        (Protocol::quick(), a.trials.unwrap_or(2))
    } else {
        (Protocol::paper(), a.trials.unwrap_or(100))
    };
    if let Some(c) = a.configs {
        protocol.configs = c;
    }
    let ncs = a.nc.clone().unwrap_or_else(|| vec![8, 12, 20]);
    let learner = Learner {
        paper_ccl_ridge: (a.paper_ccl_ridge > 0.0).then_some(a.paper_ccl_ridge),
        ..a.learner()
    };
    let start = Instant::now();
    let all = run_trials(&ncs, trials, table2_noise, protocol, learner, o.seed, "table2")?;
    let wall = start.elapsed().as_secs_f64();
    let rows = aggregate(&all, &ncs);
    let mut md = String::new();
    md.push_str(&format!(
        "## Table II: wiping policy learning errors (units 1e-3)\n\n{trials} trials per Nc, {} configurations x Nc orientations x {} points, noise U[2%, 20%], held-out orientations; ours beside the paper's.\n\n",
        protocol.configs, protocol.points
    ));
    md.push_str("| method | Nc | nUPE (ours) | nUPE (paper) | nCPE (ours) | nCPE (paper) | nCCE (ours) | nCCE (paper) |\n|---|---|---|---|---|---|---|---|\n");
    for r in &rows {
        // The paper's LWCCL numbers stand beside both of our LWCCL rows.
        let paper_method = if r.method == "lwccl-paper" { "lwccl" } else { r.method };
        let p = PAPER
            .iter()
            .find(|p| p.0 == paper_method && p.1 == r.nc)
            .map(|p| p.2)
            .unwrap_or([f64::NAN; 6]);
        md.push_str(&format!(
            "| {} | {} | {} | {} ± {} | {} | {} ± {} | {} | {} ± {} |\n",
            match r.method {
                "lwccl-paper" => format!("LWCCL as in the paper (ridge {:e})", a.paper_ccl_ridge),
                "lwccl" => "LWCCL, tuned".to_string(),
                m => m.to_uppercase(),
            },
            r.nc,
            milli(r.nupe),
            p[0],
            p[1],
            milli(r.ncpe),
            p[2],
            p[3],
            milli(r.ncce),
            p[4],
            p[5]
        ));
    }
    md.push_str("\nnUPE of `pî = N pi` (the exact null-space component and nothing in the constrained directions, which no training orientation lets through; see docs/policy.md):");
    for &nc in &ncs {
        let v: Vec<f64> =
            all.iter().filter(|t| t.nc == nc).map(|t| t.nupe_null_space_only).collect();
        md.push_str(&format!(" Nc = {nc}: {};", milli(MeanStd::of(&v))));
    }
    md.pop();
    md.push_str(".\n");
    if all.iter().all(|t| t.ccl_paper.is_some()) {
        md.push_str("\nThe paper's nCCE claim (LWCCL <= LWCPL), trials where it holds:");
        for &nc in &ncs {
            let these: Vec<&Trial> = all.iter().filter(|t| t.nc == nc).collect();
            let count =
                |f: &dyn Fn(&Trial) -> f64| these.iter().filter(|t| f(t) <= t.cpl.ncce).count();
            md.push_str(&format!(
                " Nc = {nc}: {} of {} as in the paper, {} tuned;",
                count(&|t| t.ccl_paper.map_or(f64::INFINITY, |s| s.ncce)),
                these.len(),
                count(&|t| t.ccl.ncce)
            ));
        }
        md.pop();
        md.push_str(".\n");
    }
    let mean = |f: &dyn Fn(&Timing) -> f64| {
        all.iter().map(|t| f(&t.timing)).sum::<f64>() / all.len() as f64
    };
    let models = MeanStd::of(&all.iter().map(|t| t.models as f64).collect::<Vec<_>>());
    let redraws: usize = all.iter().map(|t| t.resimulated).sum();
    md.push_str(&format!("\nSimulation redraws (an orientation draw with an infeasible episode): {redraws} over {} trials.\n", all.len()));
    md.push_str(&format!(
        "\nLocal models per trial: {:.0} ± {:.0}. Wall time {:.1} s for {} trials on {} threads.\n\nMean seconds per trial (one thread): simulate {:.3}, constraints (AL-Newton + N̂) {:.3}, receptive fields (k-means and coverage) {:.3}, weights {:.3}, normal equations {:.3}, solves {:.3}, prediction {:.3} (fits and predictions summed over LWCPL and LWCCL).\n",
        models.mean,
        models.std,
        wall,
        all.len(),
        rayon::current_num_threads(),
        mean(&|t| t.simulate),
        mean(&|t| t.constraints),
        mean(&|t| t.fields),
        mean(&|t| t.weights),
        mean(&|t| t.normal_equations),
        mean(&|t| t.solves),
        mean(&|t| t.predict),
    ));
    let name = match (a.select, a.wide_layer.is_some()) {
        (true, _) => "table2_selected",
        (false, true) => "table2_layers",
        (false, false) => "table2",
    };
    let name = if o.quick { format!("{name}_quick") } else { name.to_string() };
    let name = name.as_str();
    write_json(&o.out, name, &rows)?;
    write_json(&o.out, &format!("{name}_trials"), &all)?;
    write_markdown(&o.out, name, &md)?;
    Ok(())
}

/// Sensitivity of both learners to the ridge, the number of models and the width on a
/// reduced protocol (Nc = 12).
fn sweep(a: &Args) -> anyhow::Result<()> {
    let o = &a.options;
    let trials = a.trials.unwrap_or(if o.quick { 1 } else { 6 });
    let protocol = if o.quick { Protocol::quick() } else { Protocol { configs: 12, points: 150 } };
    let base = a.learner();
    let mut settings: Vec<(&str, Learner)> = Vec::new();
    // The ridge is varied for both learners together (same value).
    for ridge in [1e-6, 1e-4, 1e-2, 1e-1, 1.0, 3.0] {
        settings.push(("ridge", Learner { ridge, ridge_ccl: ridge, ..base }));
    }
    for width in [0.25, 0.4, 0.6, 0.8, 1.0] {
        settings.push(("width", Learner { width, ..base }));
    }
    for samples_per_model in [30.0, 300.0] {
        settings.push(("samples_per_model", Learner { samples_per_model, ..base }));
    }
    #[derive(Serialize)]
    struct SweepRow {
        parameter: &'static str,
        learner: Learner,
        models: f64,
        rows: Vec<Row>,
    }
    let mut out = Vec::new();
    let mut md = format!(
        "## Sensitivity (Nc = 12, {} configurations x {} points, {trials} trials, noise U[2%, 20%]; units 1e-3)\n\n| varied | ridge (CPL / CCL) | width h | samples/model | models | LWCPL nUPE | LWCPL nCPE | LWCPL nCCE | LWCCL nUPE | LWCCL nCPE | LWCCL nCCE |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        protocol.configs, protocol.points
    );
    for (what, l) in settings {
        let trials_out = run_trials(&[12], trials, table2_noise, protocol, l, o.seed, what)?;
        let rows = aggregate(&trials_out, &[12]);
        let models =
            trials_out.iter().map(|t| t.models as f64).sum::<f64>() / trials_out.len() as f64;
        let (ccl, cpl) = (&rows[0], &rows[1]);
        md.push_str(&format!(
            "| {what} | {:e} / {:e} | {} | {} | {:.0} | {} | {} | {} | {} | {} | {} |\n",
            l.ridge,
            l.ridge_ccl,
            l.width,
            l.samples_per_model,
            models,
            milli(cpl.nupe),
            milli(cpl.ncpe),
            milli(cpl.ncce),
            milli(ccl.nupe),
            milli(ccl.ncpe),
            milli(ccl.ncce)
        ));
        out.push(SweepRow { parameter: what, learner: l, models, rows });
    }
    let name = if o.quick { "table2_sweep_quick" } else { "table2_sweep" };
    write_json(&o.out, name, &out)?;
    write_markdown(&o.out, name, &md)?;
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Median of a set of values.
    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    /// The paper's qualitative claims on a reduced protocol (8 configurations x Nc
    /// orientations x 150 points, 5 trials per Nc (3 tuned at Nc = 12), noise
    /// U[2%, 20%]); about 10 s in the test profile.
    ///
    /// With the same ridge for both learners (the paper's setting: same fields, same
    /// regression) LWCPL beats LWCCL on nUPE and nCPE by a wide margin, and more
    /// orientations lower LWCPL's nCPE. With each learner at its own best ridge LWCPL
    /// still wins on nCPE, and its nUPE is near the exact-recovery reference (the score of
    /// `N pi`, which says nothing of the never-observed constrained directions). LWCCL's nCCE <= LWCPL's is not asserted: it does not
    /// hold reliably on our generator (about half the trials; see docs/policy.md).
    #[test]
    fn paper_claims_hold_on_a_reduced_protocol() {
        let protocol = Protocol { configs: 8, points: 150 };
        let same = Learner { ridge: 1e-2, ridge_ccl: 1e-2, ..Learner::default() };
        let trials = run_trials(&[8, 20], 5, table2_noise, protocol, same, 3, "test").unwrap();
        let pick = |trials: &[Trial], nc: usize, f: &dyn Fn(&Trial) -> f64| -> f64 {
            median(trials.iter().filter(|t| t.nc == nc).map(f).collect())
        };
        for nc in [8, 20] {
            let (cpl_u, ccl_u) =
                (pick(&trials, nc, &|t| t.cpl.nupe), pick(&trials, nc, &|t| t.ccl.nupe));
            let (cpl_c, ccl_c) =
                (pick(&trials, nc, &|t| t.cpl.ncpe), pick(&trials, nc, &|t| t.ccl.ncpe));
            assert!(ccl_u > 1.3 * cpl_u, "Nc {nc}: nUPE cpl {cpl_u} ccl {ccl_u}");
            assert!(ccl_c > 5.0 * cpl_c, "Nc {nc}: nCPE cpl {cpl_c} ccl {ccl_c}");
            // Metric ordering nUPE >= nCPE >= nCCE (eq. 4-6) (held-out data, per trial).
            for t in trials.iter().filter(|t| t.nc == nc) {
                assert!(t.cpl.nupe >= t.cpl.ncpe && t.cpl.ncpe >= t.cpl.ncce, "{t:?}");
            }
        }
        let (c8, c20) = (pick(&trials, 8, &|t| t.cpl.ncpe), pick(&trials, 20, &|t| t.cpl.ncpe));
        assert!(c20 < c8, "nCPE Nc=8 {c8}, Nc=20 {c20}");
        // Each learner at its own best ridge (the defaults).
        let tuned =
            run_trials(&[12], 3, table2_noise, protocol, Learner::default(), 4, "test").unwrap();
        let (cpl_c, ccl_c) = (pick(&tuned, 12, &|t| t.cpl.ncpe), pick(&tuned, 12, &|t| t.ccl.ncpe));
        assert!(ccl_c > 1.3 * cpl_c, "tuned nCPE cpl {cpl_c} ccl {ccl_c}");
        // Tuned LWCPL's nUPE is near the exact-recovery reference (the score of `N pi`: the
        // constrained directions are never observed where they act, docs/policy.md).
        let ratio = pick(&tuned, 12, &|t| t.cpl.nupe / t.nupe_null_space_only);
        assert!(ratio < 1.05, "tuned LWCPL nUPE / reference {ratio}");
    }
}
