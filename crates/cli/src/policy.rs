//! `nullspace learn-policy` and `nullspace predict`: locally weighted CPL / CCL on a data
//! file (`docs/policy.md`).
//!
//! CPL needs each sample's learned projector `N̂_n = I - A^+ A`, `A = Lambda_g J_n`, built
//! from the learned constraint file of `learn-constraint` (one `Lambda` per group) and the
//! file's `jacobian`. CCL only needs the observations.

use std::path::{Path, PathBuf};

use anyhow::{bail, ensure, Context};
use nullspace_constraints::GroupedConstraints;
use nullspace_data::{Dataset, Matrix};
use nullspace_eval::PolicyTruth;
use nullspace_policy::{
    CclWeighting, FieldParams, Policy, PolicyModel, Projection, SelectionParams,
};

/// The two policy learners.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Learner {
    /// Constrained policy learning (learned constraints; LWCPL).
    Cpl,
    /// Constraint consistent learning (LWCCL).
    Ccl,
}

/// The policy model families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelArg {
    /// Locally weighted affine models (eq. 18-19).
    LocalLinear,
    /// A jointly fitted model on normalised RBF features.
    GlobalRbf,
}

/// How CCL weights its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CclWeightsArg {
    /// By |u|^2: the inverse variance of a sample's residual when the noise has a fixed level.
    SquaredNorm,
    /// Every sample equally (the paper's and the CCL toolbox's objective): better when the
    /// noise grows with the motion.
    Uniform,
}

/// Arguments of `nullspace learn-policy`.
#[derive(Debug, clap::Args)]
pub struct LearnArgs {
    /// Data file (.npz or .bin) with `x`, `u` (the null-space component), `jacobian`
    /// and optionally `group`.
    #[arg(long)]
    pub data: PathBuf,
    /// cpl (needs --constraints) or ccl.
    #[arg(long, value_enum)]
    pub method: Learner,
    /// Learned constraints (JSON written by `learn-constraint`); required for cpl.
    #[arg(long)]
    pub constraints: Option<PathBuf>,
    /// Fixed number of local models (default: the coverage rule of Section V-B, which adds
    /// models until every training sample has weight >= 0.7 from one of them). With a
    /// fixed number nothing guarantees coverage: too many models, or a small --width,
    /// leave models without samples (warned, or an error when no model has any).
    #[arg(long)]
    pub models: Option<usize>,
    /// Training samples per k-means centre before the coverage pass (coverage rule only;
    /// refused with --models, which it would not affect).
    #[arg(long, default_value_t = nullspace_policy::fields::DEFAULT_SAMPLES_PER_MODEL, conflicts_with = "models")]
    pub samples_per_model: f64,
    /// Receptive-field width h, in standard deviations of each state dimension, between
    /// 1e-150 and 1e150 (default: chosen by cross-validation). Too small: local models get
    /// few or no samples (with the coverage rule, about one model per sample); too large:
    /// every field covers all samples and the policy is one global linear model. Both are
    /// warned about; a width that leaves every model without samples is an error.
    #[arg(long)]
    pub width: Option<f64>,
    /// Ridge, relative to the mean diagonal of each normal matrix (default: chosen by
    /// cross-validation from 1e-6 to 1).
    #[arg(long)]
    pub ridge: Option<f64>,
    /// Policy model: local-linear (eq. 18-19) or global-rbf (normalised RBF features, as
    /// the CCL toolbox's ccl_learnp_pi) (default: chosen by cross-validation).
    #[arg(long, value_enum)]
    pub model: Option<ModelArg>,
    /// Folds of the cross-validation (over constraint groups when the file has several,
    /// else over samples).
    #[arg(long, default_value_t = nullspace_policy::select::DEFAULT_FOLDS)]
    pub folds: usize,
    /// How CCL weights its samples (CPL ignores it): squared-norm suits noise of a fixed
    /// level, uniform noise proportional to the motion (on the CCL toys each is clearly
    /// better than the other on the noise it suits: docs/results/weighting.md).
    #[arg(long, value_enum, default_value_t = CclWeightsArg::SquaredNorm)]
    pub ccl_weights: CclWeightsArg,
    /// Seed of k-means.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output policy file (.bin).
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `nullspace predict`.
#[derive(Debug, clap::Args)]
pub struct PredictArgs {
    /// Policy file written by `learn-policy`.
    #[arg(long)]
    pub policy: PathBuf,
    /// Data file with the states `x` (and optionally ground truth to score against).
    #[arg(long)]
    pub data: PathBuf,
    /// Output data file: the input with `pi_hat` added.
    #[arg(long)]
    pub out: PathBuf,
}

/// Reads the learned constraint file; the library checks every model as it reads it.
fn read_constraints(path: &Path) -> anyhow::Result<GroupedConstraints> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    GroupedConstraints::from_json(&text).with_context(|| path.display().to_string())
}

/// `nullspace learn-policy`.
pub fn learn(args: LearnArgs) -> anyhow::Result<()> {
    crate::check_output(&args.out, &args.data, "bin")?;
    let data = nullspace_data::read(&args.data)
        .with_context(|| format!("reading {}", args.data.display()))?;
    let q = data.action_dim();
    crate::scale::check_squares("x", data.x.as_slice(), data.state_dim())
        .and_then(|()| crate::scale::check_squares("u", data.u.as_slice(), q))
        .and_then(|()| match args.method {
            Learner::Cpl => {
                let jacobian = data.jacobian()?;
                crate::scale::check_squares("jacobian", jacobian.as_slice(), jacobian.rows() * q)
            }
            Learner::Ccl => Ok(()),
        })
        .with_context(|| args.data.display().to_string())?;
    if let Some(width) = args.width {
        // Outside this range h^2 or 1/h^2 of the weights (eq. 19) under- or overflows.
        ensure!(
            (1e-150..=1e150).contains(&width),
            "--width {}: must be between 1e-150 and 1e150 standard deviations (or omit it \
             to choose it by cross-validation)",
            number(width),
        );
    }
    let field_params = FieldParams::with_models(args.models, args.samples_per_model, args.seed);
    let selection = selection_params(&args);
    let projectors = match args.method {
        Learner::Cpl => {
            let Some(path) = &args.constraints else {
                bail!("--method cpl needs --constraints MODEL.json (from `nullspace learn-constraint`)");
            };
            let learned = read_constraints(path)?;
            let jacobian = data.jacobian().with_context(|| args.data.display().to_string())?;
            let projectors = learned
                .projectors(jacobian.view(), data.group.as_deref())
                .with_context(|| format!("projectors from {}", path.display()))?;
            Some(projectors)
        }
        Learner::Ccl => None,
    };
    let projection = projectors.as_ref().map_or(Projection::Ccl, |p| Projection::Cpl(p.view()));
    let policy = selection
        .fit(data.x.view(), data.u.view(), projection, data.group.as_deref(), &field_params)
        .context("fitting the policy")?
        .policy;
    let mut warnings = judge_fields(&policy, &args, field_params.cutoff, data.len())?;
    if let Some(chosen) = &policy.report().selection {
        let best = chosen.best();
        say!(
            "chose {} with width {} and ridge {} by {}-fold cross-validation over {} ({} \
             candidates); held-out residual {:.2e} of predicting zero",
            best.model.name(),
            number(best.width),
            number(best.ridge),
            chosen.folds,
            match chosen.unit {
                nullspace_policy::FoldUnit::Groups => "constraint groups",
                nullspace_policy::FoldUnit::Samples => "samples",
            },
            chosen.candidates.len(),
            best.score.unwrap_or(f64::NAN)
        );
        if chosen.poor_fit() {
            warnings.push(format!(
                "the best policy predicts held-out data barely better than zero (residual \
                 {:.3} of predicting zero): the data may not determine the policy, or the \
                 states may not be what it depends on",
                best.score.unwrap_or(f64::NAN)
            ));
        }
    }
    policy.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    let r = policy.report();
    let fr = policy.fields().report();
    let unit = match r.model {
        nullspace_policy::PolicyModel::LocalLinear => "local models",
        nullspace_policy::PolicyModel::GlobalRbf => "RBF features",
    };
    say!(
        "{} {unit} ({} from k-means, {} added for coverage; min max-weight {:.3}), {} weighted pairs",
        policy.models(),
        fr.kmeans_models,
        fr.added_models,
        fr.min_max_weight,
        r.pairs
    );
    if args.method == Learner::Ccl {
        say!(
            "CCL's samples {}",
            match r.ccl_weighting {
                CclWeighting::SquaredNorm => "weighted by |u|^2 (--ccl-weights squared-norm)",
                CclWeighting::Uniform => "counted equally (--ccl-weights uniform)",
            }
        );
    }
    let worst = r.models.iter().map(|m| m.condition_estimate).fold(0.0, f64::max);
    let mut samples: Vec<usize> = r.models.iter().map(|m| m.samples).collect();
    let mut effective: Vec<f64> = r.models.iter().map(|m| m.effective_samples).collect();
    samples.sort_unstable();
    effective.sort_unstable_by(f64::total_cmp);
    say!(
        "samples per local model: min {}, median {}, max {}; effective samples: median {:.1}; {} without samples",
        samples[0],
        samples[samples.len() / 2],
        samples[samples.len() - 1],
        effective[effective.len() / 2],
        samples.iter().filter(|&&s| s == 0).count()
    );
    say!("worst local condition estimate {worst:.3e}; wrote {}", args.out.display());
    warnings.iter().for_each(|w| warning!("{w}"));
    Ok(())
}

/// The candidates of the cross-validation: the explicit options fix theirs.
fn selection_params(args: &LearnArgs) -> SelectionParams {
    let model = args.model.map(|m| match m {
        ModelArg::LocalLinear => PolicyModel::LocalLinear,
        ModelArg::GlobalRbf => PolicyModel::GlobalRbf,
    });
    SelectionParams {
        folds: args.folds,
        seed: args.seed,
        parallel: true,
        ccl_weighting: match args.ccl_weights {
            CclWeightsArg::SquaredNorm => CclWeighting::SquaredNorm,
            CclWeightsArg::Uniform => CclWeighting::Uniform,
        },
        ..SelectionParams::fixing(args.ridge, args.width, model)
    }
}

/// `v` as typed on a command line: plain for ordinary magnitudes, `1e-9` style otherwise.
fn number(v: f64) -> String {
    if v == 0.0 || (1e-4..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// What the data each local model got say about the field options (`--width`,
/// `--models`): an error when the policy would be untrained (no training sample has a
/// weight of at least `cutoff` in any receptive field, so every model predicts zero), and
/// warnings when it is degenerate; `n` is the number of training samples.
fn judge_fields(
    policy: &Policy,
    args: &LearnArgs,
    cutoff: f64,
    n: usize,
) -> anyhow::Result<Vec<String>> {
    let models = &policy.report().models;
    let k = models.len();
    let width = number(policy.fields().width());
    let options = match args.models {
        Some(m) => format!("--width {width} with --models {m}"),
        None => format!("--width {width}"),
    };
    let default_width = nullspace_policy::fields::DEFAULT_WIDTH;
    let empty = models.iter().filter(|m| m.samples == 0).count();
    ensure!(
        empty < k,
        "{options}: no training sample has weight >= {cutoff} in any of the {k} receptive \
         fields, so every local model is untrained and the policy would predict zero \
         everywhere; use a larger --width (default {default_width})"
    );
    let mut warnings = Vec::new();
    if policy.report().model == nullspace_policy::PolicyModel::GlobalRbf {
        // Its features are meant to overlap and it has no local slopes to starve.
        return Ok(warnings);
    }
    // A local linear model has n + 1 coefficients per action dimension.
    let p = policy.state_dim() + 1;
    let starved = models.iter().filter(|m| m.effective_samples < p as f64).count();
    let fewer = if args.models.is_some() { " or fewer --models" } else { "" };
    if 2 * empty > k {
        warnings.push(format!(
            "{empty} of {k} local models have no training sample in their receptive field \
             ({options}): they are untrained and pull the predictions near their centres \
             towards zero; use a larger --width{fewer}"
        ));
    } else if 2 * starved > k {
        warnings.push(format!(
            "{starved} of {k} local models rest on fewer effective samples than the {p} \
             coefficients of a local linear model ({options}): their slopes come from the \
             ridge, not from the data; use a larger --width{fewer}"
        ));
    }
    // With a single model a global fit is what was asked for.
    if k > 1 && models.iter().all(|m| m.weight_sum > 0.99 * n as f64) {
        warnings.push(format!(
            "all {k} receptive fields weigh the {n} training samples by more than 0.99 on \
             average ({options}): the local models coincide and the policy is one global \
             linear model; use a smaller --width (default {default_width})"
        ));
    }
    Ok(warnings)
}

/// `nullspace predict`.
pub fn predict(args: PredictArgs) -> anyhow::Result<()> {
    let policy =
        Policy::load(&args.policy).with_context(|| format!("reading {}", args.policy.display()))?;
    // Fail on a bad output extension before spending time on the predictions.
    nullspace_data::Format::from_path(&args.out).context("--out")?;
    let mut data = nullspace_data::read(&args.data)
        .with_context(|| format!("reading {}", args.data.display()))?;
    ensure!(
        data.action_dim() == policy.action_dim(),
        "{}: actions have {} columns, the policy predicts {}",
        args.data.display(),
        data.action_dim(),
        policy.action_dim()
    );
    crate::scale::check_squares("x", data.x.as_slice(), data.state_dim())
        .with_context(|| args.data.display().to_string())?;
    // Finite states far enough from the training data overflow the standardised distances
    // to the centres (eq. 19); the library says which (and never returns a non-finite
    // prediction).
    let pred = match policy.predict(data.x.view()) {
        Err(nullspace_policy::Error::StateTooFar { row }) => bail!(
            "{}: `x`: values too large (overflow) for this policy: sample {row} (largest |x| \
             {:.3e}) lies so far from the training states that its prediction overflows",
            args.data.display(),
            crate::scale::largest(data.x.row(row)).1
        ),
        r => r.context("predicting")?,
    };
    let (n, q) = (pred.nrows(), pred.ncols());
    let flat: Vec<f64> =
        (0..n).flat_map(|i| (0..q).map(move |j| (i, j))).map(|(i, j)| pred[(i, j)]).collect();
    data.pi_hat = Some(Matrix::new(n, q, flat).context("building pi_hat")?);
    nullspace_data::write_keeping(&args.out, &data, &args.data)
        .with_context(|| format!("writing {}", args.out.display()))?;
    say!("wrote {} ({n} predictions)", args.out.display());
    // The metrics are an extra: ground truth that cannot be scored (a single sample, say)
    // is reported, not fatal, and the predictions are already on disk.
    match score(&data) {
        Ok(lines) => lines.iter().for_each(|line| say!("{line}")),
        Err(e) => say!("nUPE/nCPE/nCCE not computed: {e:#}"),
    }
    Ok(())
}

/// nUPE / nCPE / nCCE lines for whatever ground truth the file has.
pub(crate) fn score(data: &Dataset) -> anyhow::Result<Vec<String>> {
    let (Some(pi_hat), Some(pi)) = (&data.pi_hat, &data.pi) else { return Ok(Vec::new()) };
    let q = data.action_dim();
    let (ns_u, ns_u_name) = match &data.ns_u {
        Some(ns_u) => (ns_u, "ns_u"),
        None => (&data.u, "u"),
    };
    crate::scale::check_squares("pi", pi.as_slice(), q)?;
    crate::scale::check_squares(ns_u_name, ns_u.as_slice(), q)?;
    // True N_n from the ground-truth Lambda of the sample's group, when the file has it.
    let true_projectors = match (&data.lambda, &data.jacobian) {
        (Some(lambda), Some(jacobian)) => Some(
            GroupedConstraints::from_lambdas(lambda.view())
                .context("ground-truth lambda")?
                .projectors(jacobian.view(), data.group.as_deref())
                .context("true projectors from the file's lambda")?,
        ),
        _ => None,
    };
    let truth = PolicyTruth {
        pi: pi.view(),
        ns_u: ns_u.view(),
        projectors: true_projectors.as_ref().map(|p| p.view()),
    };
    let scores = nullspace_eval::policy_scores(&truth, pi_hat.view())?;
    let finite = crate::scale::finite_metric;
    let mut lines = vec![format!("nUPE {:.6e}", finite("nUPE", "`pi` and `pi_hat`", scores.nupe)?)];
    if let Some(ncpe) = scores.ncpe {
        let ncpe = finite("nCPE", &format!("`{ns_u_name}` and N `pi_hat`"), ncpe)?;
        lines.push(format!("nCPE {ncpe:.6e}"));
    }
    let ncce = finite("nCCE", &format!("`{ns_u_name}` and P `pi_hat`"), scores.ncce)?;
    lines.push(format!("nCCE {ncce:.6e}"));
    Ok(lines)
}
