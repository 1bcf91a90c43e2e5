//! `reproduce-residual`: constraint and policy errors against the size of a residual task
//! part in `u` (SPEC sections 9 and 12), learned from the raw `u` and from the separated
//! one.
//!
//! # Protocol (one trial at residual size F)
//! 1. `nullspace_sim::generate`: the wiping task, `configs` starts x 12 orientations x 150
//!    points, noise-free; `add_residual` adds `A^+ b_res` with `|A^+ b_res| = F |u|`,
//!    `b_res` a smooth random signal (0.05-0.2 Hz) per trajectory.
//! 2. One orientation held out for testing (as Table II at Nc = 12).
//! 3. Each input (`raw`: the observed `u`; `separated`: `ŵ` of the task-velocity
//!    estimator; `ncl`: `ŵ` of Towell et al.'s) trains AL-Newton (s = 3) per training
//!    orientation, scored by nPPE on the training samples, then LWCPL with those `N̂`,
//!    scored by nCPE on the test orientation with the true `N`.
//! 4. The error of `ŵ` against the true `ns_u`: `|ŵ - ns_u| / |ns_u|` over the training set.
//!
//! # Reaching (Towell et al. 2010), the `reaching` key
//! `nullspace_sim::generate_reaching` at its defaults (40 demonstrations x 100 points,
//! iiwa 7, `b = K (target - p)`, `A = J_pos`, noise-free) for training and a second data
//! set of another seed for testing. Each input (`true`: the true `ns_u`; `raw`: the
//! observed `u`; then `ŵ` of each separator) trains AL-Newton (s = 3) and LWCPL as above;
//! nCPE on the test set with the true `N`, and its ratio to the `true` input's in the same
//! trial.

use anyhow::Context;
use nullspace_constraints::{
    ConstraintMethod, ConstraintParams, ConstraintTruth, GroupedConstraints,
};
use nullspace_data::{Dataset, Matrix, Split};
use nullspace_eval::PolicyTruth;
use nullspace_policy::{FieldParams, KMeansParams, PolicyParams, Projection, ReceptiveFields};
use nullspace_separation::{SeparationMethod, SeparationParams};
use nullspace_sim::{
    add_residual, generate, generate_reaching, ReachingConfig, ResidualConfig, WipingConfig,
    REACHING_ROWS,
};
use plotters::prelude::*;
use rayon::prelude::*;
use serde::Serialize;

use crate::common::{
    derive_seed, progress, write_atomic, write_json, write_markdown, MeanStd, Options,
};
use crate::plot::{draw_legend, plot_err, swatch};

/// Residual sizes, fractions of `|u|`.
const RESIDUALS: [f64; 7] = [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3];
/// Surface orientations per trial.
const ORIENTATIONS: usize = 12;

/// The inputs compared: name in the JSON, and the separator (`None`: raw `u`).
const INPUTS: [(&str, Option<SeparationMethod>); 3] = [
    ("raw", None),
    ("separated", Some(SeparationMethod::TaskVelocity)),
    ("ncl", Some(SeparationMethod::Ncl)),
];

/// One row of `residual.json` (SPEC section 12), with the separation's error and time.
#[derive(Debug, Clone, Serialize)]
struct Row {
    residual: f64,
    input: &'static str,
    /// The separator (`null` for the raw input).
    separator: Option<&'static str>,
    log10_nppe: MeanStd,
    ncpe: MeanStd,
    /// `|ŵ - ns_u| / |ns_u|` on the training samples (for `raw`: `|u - ns_u| / |ns_u|`).
    ns_error: MeanStd,
    /// Seconds of the separation (0 for `raw`), on one thread.
    seconds: MeanStd,
}

/// One input's scores in one trial.
#[derive(Debug, Clone, Copy)]
struct Score {
    log10_nppe: f64,
    ncpe: f64,
    ns_error: f64,
    seconds: f64,
}

fn relative_error(a: &Matrix, b: &Matrix) -> f64 {
    let num: f64 = a.as_slice().iter().zip(b.as_slice()).map(|(x, y)| (x - y).powi(2)).sum();
    let den: f64 = b.as_slice().iter().map(|y| y * y).sum();
    (num / den.max(f64::MIN_POSITIVE)).sqrt()
}

/// Learns the constraint and LWCPL from `train` with `u` as given, scores them.
fn learn_and_score(
    train: &Dataset,
    test: &Dataset,
    rows: usize,
    seed: u64,
) -> anyhow::Result<(f64, f64)> {
    let jac = train.jacobian()?.view();
    let params = ConstraintParams {
        method: ConstraintMethod::AlNewton,
        rows: Some(rows),
        seed,
        ..Default::default()
    };
    let learned = GroupedConstraints::learn(jac, train.u.view(), train.group.as_deref(), &params)?;
    let pi = train.pi.as_ref().context("no pi")?;
    let ns_u = train.ns_u.as_ref().context("no ns_u")?;
    let truth = ConstraintTruth { pi: pi.view(), ns_u: ns_u.view(), u: train.u.view() };
    let scores = learned.scores(jac, train.group.as_deref(), &truth)?;
    // Pooled over the training orientations: the mean of the groups' nPPE weighted by size.
    let mut nppe = 0.0;
    for (g, s) in &scores {
        nppe += s.nppe * train.indices_of_group(*g).len() as f64;
    }
    nppe /= train.len() as f64;

    let projectors = learned.projectors(jac, train.group.as_deref())?;
    let fp = FieldParams {
        kmeans: KMeansParams { seed: derive_seed(seed, 1000), ..FieldParams::default().kmeans },
        ..Default::default()
    };
    let fields = ReceptiveFields::allocate(train.x.view(), &fp)?;
    let cpl = PolicyParams::default().fit(
        train.x.view(),
        train.u.view(),
        Projection::Cpl(projectors.view()),
        &fields,
    )?;
    let pred = cpl.policy.predict(test.x.view())?;
    let true_models =
        GroupedConstraints::from_lambdas(test.lambda.as_ref().context("no lambda")?.view())?;
    let true_n = true_models.projectors(test.jacobian()?.view(), test.group.as_deref())?;
    let t = PolicyTruth {
        pi: test.pi.as_ref().context("no pi")?.view(),
        ns_u: test.ns_u.as_ref().context("no ns_u")?.view(),
        projectors: Some(true_n.view()),
    };
    let ncpe = nullspace_eval::policy_scores(&t, pred.as_ref())?.ncpe.context("no ncpe")?;
    Ok((nppe.max(1e-300).log10(), ncpe))
}

/// Replaces `data.u` by the null-space part `method` separates from it (`rows` constraint
/// rows, the trial's separation seed); returns the separation's seconds.
fn separate(
    data: &mut Dataset,
    method: SeparationMethod,
    rows: usize,
    seed: u64,
) -> anyhow::Result<f64> {
    let p = SeparationParams {
        method,
        rows: Some(rows),
        seed: derive_seed(seed, 30_000),
        ..Default::default()
    };
    let s = p.fit(data)?;
    data.u = s.null_space;
    Ok(s.report.seconds)
}

fn trial(fraction: f64, configs: usize, seed: u64) -> anyhow::Result<Vec<Score>> {
    let cfg = WipingConfig::default();
    let mut redraw = 0u64;
    let mut data = loop {
        match generate(&cfg, configs, ORIENTATIONS, derive_seed(seed, 10_000 + redraw)) {
            Ok(sim) => break sim.dataset,
            Err(nullspace_sim::Error::EpisodeFailed { .. }) if redraw < 20 => redraw += 1,
            Err(e) => return Err(e).context("simulating"),
        }
    };
    let rc = ResidualConfig { fraction, points: cfg.points, dt: cfg.dt, ..Default::default() };
    add_residual(&mut data, &rc, derive_seed(seed, 20_000))?;
    let Split { train, test } = data.hold_out_groups(1)?;
    let ns_u = train.ns_u.clone().context("no ns_u")?;
    INPUTS
        .iter()
        .map(|&(_, separator)| {
            let mut input = train.clone();
            let mut seconds = 0.0;
            if let Some(method) = separator {
                seconds = separate(&mut input, method, nullspace_sim::CONSTRAINT_ROWS, seed)?;
            }
            let ns_error = relative_error(&input.u, &ns_u);
            let (log10_nppe, ncpe) = learn_and_score(
                &input,
                &test,
                nullspace_sim::CONSTRAINT_ROWS,
                derive_seed(seed, 40_000),
            )?;
            Ok(Score { log10_nppe, ncpe, ns_error, seconds })
        })
        .collect()
}

/// The inputs of the reaching experiment: name, and where `u` comes from.
#[derive(Debug, Clone, Copy)]
enum ReachInput {
    True,
    Raw,
    Separated(SeparationMethod),
}

const REACH_INPUTS: [ReachInput; 5] = [
    ReachInput::True,
    ReachInput::Raw,
    ReachInput::Separated(SeparationMethod::TaskAttractor),
    ReachInput::Separated(SeparationMethod::TaskVelocity),
    ReachInput::Separated(SeparationMethod::Ncl),
];

impl ReachInput {
    fn name(self) -> &'static str {
        match self {
            ReachInput::True => "true",
            ReachInput::Raw => "raw",
            ReachInput::Separated(m) => m.name(),
        }
    }
}

/// One row of the `reaching` key of `residual.json`.
#[derive(Debug, Clone, Serialize)]
struct ReachRow {
    /// `true` (the true `ns_u`), `raw` (the observed `u`) or the separator's name.
    input: &'static str,
    /// `|ŵ - ns_u| / |ns_u|` on the training samples.
    ns_error: MeanStd,
    log10_nppe: MeanStd,
    ncpe: MeanStd,
    /// nCPE over the `true` input's nCPE in the same trial.
    ncpe_ratio: MeanStd,
    /// Seconds of the separation on one thread (0 for `true` and `raw`).
    seconds: MeanStd,
}

/// The `reaching` key: its protocol and rows.
#[derive(Debug, Clone, Serialize)]
struct ReachingResult {
    demonstrations: usize,
    points: usize,
    test_demonstrations: usize,
    trials: usize,
    rows: Vec<ReachRow>,
}

fn reaching_trial(config: &ReachingConfig, seed: u64) -> anyhow::Result<Vec<Score>> {
    let chain = nullspace_kinematics::Chain::iiwa7();
    let train = generate_reaching(config, &chain, derive_seed(seed, 50_000))?.dataset;
    let test = generate_reaching(config, &chain, derive_seed(seed, 50_001))?.dataset;
    let ns_u = train.ns_u.clone().context("no ns_u")?;
    REACH_INPUTS
        .iter()
        .map(|&which| {
            let mut input = train.clone();
            let mut seconds = 0.0;
            match which {
                ReachInput::True => input.u = ns_u.clone(),
                ReachInput::Raw => {}
                ReachInput::Separated(method) => {
                    seconds = separate(&mut input, method, REACHING_ROWS, seed)?;
                }
            }
            let ns_error = relative_error(&input.u, &ns_u);
            let (log10_nppe, ncpe) =
                learn_and_score(&input, &test, REACHING_ROWS, derive_seed(seed, 40_000))?;
            Ok(Score { log10_nppe, ncpe, ns_error, seconds })
        })
        .collect()
}

fn reaching(o: &Options) -> anyhow::Result<ReachingResult> {
    let (demonstrations, trials) = if o.quick { (8, 1) } else { (40, 3) };
    let config = ReachingConfig { demonstrations, ..ReachingConfig::default() };
    let results: Vec<Vec<Score>> = (0..trials)
        .into_par_iter()
        .map(|k| {
            reaching_trial(&config, derive_seed(o.seed, 60_000 + k as u64))
                .with_context(|| format!("reaching trial {k}"))
        })
        .collect::<anyhow::Result<_>>()?;
    let rows = REACH_INPUTS
        .iter()
        .enumerate()
        .map(|(i, &which)| {
            let col = |f: &dyn Fn(&[Score]) -> f64| {
                MeanStd::of(&results.iter().map(|r| f(r)).collect::<Vec<_>>())
            };
            ReachRow {
                input: which.name(),
                ns_error: col(&|r| r[i].ns_error),
                log10_nppe: col(&|r| r[i].log10_nppe),
                ncpe: col(&|r| r[i].ncpe),
                ncpe_ratio: col(&|r| r[i].ncpe / r[0].ncpe.max(f64::MIN_POSITIVE)),
                seconds: col(&|r| r[i].seconds),
            }
        })
        .collect();
    Ok(ReachingResult {
        demonstrations,
        points: config.points,
        test_demonstrations: demonstrations,
        trials,
        rows,
    })
}

fn reaching_markdown(r: &ReachingResult, seed: u64) -> String {
    let mut md = format!(
        "\n## Reaching (Towell et al. 2010)\n\n`nullspace_sim::generate_reaching`: iiwa 7, {} demonstrations x {} points for training and {} of another seed for testing, each to its own random target (`b = K (target - p)`, `A = J_pos`, K = 2/s), one null-space policy (rest-posture attractor), noise-free. {} trial(s), seed {seed}. `true`: learned from the true `ns_u`; `raw`: from the observed `u`; then from `ŵ` of each separator (s = 3). AL-Newton (s = 3), nPPE on the training samples; LWCPL, nCPE on the test set with the true `N`; ratio: nCPE over the `true` input's in the same trial. Targets (issue 11): ŵ error < 1e-2, nCPE ratio < 2.\n\n| input | ŵ error | log10 nPPE | nCPE | nCPE / nCPE(true) | separation (s) |\n|---|---|---|---|---|---|\n",
        r.demonstrations, r.points, r.test_demonstrations, r.trials
    );
    for row in &r.rows {
        md.push_str(&format!(
            "| {} | {:.2e} ± {:.1e} | {:.2} ± {:.2} | {:.3e} ± {:.1e} | {:.3} ± {:.3} | {:.3} |\n",
            row.input,
            row.ns_error.mean,
            row.ns_error.std,
            row.log10_nppe.mean,
            row.log10_nppe.std,
            row.ncpe.mean,
            row.ncpe.std,
            row.ncpe_ratio.mean,
            row.ncpe_ratio.std,
            row.seconds.mean
        ));
    }
    md
}

/// Runs the experiment.
pub fn run(o: &Options) -> anyhow::Result<()> {
    // First, and printed at once: it is short next to the wiping trials' NCL fits.
    let reach = reaching(o)?;
    let reach_md = reaching_markdown(&reach, o.seed);
    print!("{reach_md}");
    let (configs, trials) = if o.quick { (4, 1) } else { (25, 3) };
    let residuals: &[f64] = if o.quick { &[0.0, 0.1] } else { &RESIDUALS };
    let tasks: Vec<(usize, usize)> =
        (0..residuals.len()).flat_map(|r| (0..trials).map(move |k| (r, k))).collect();
    let bar = progress(tasks.len() as u64, "residual trials");
    let results: Vec<Vec<Score>> = tasks
        .par_iter()
        .map(|&(r, k)| {
            // The same data and residual signals at every size: only F changes between rows.
            let out = trial(residuals[r], configs, derive_seed(o.seed, k as u64));
            bar.inc(1);
            out.with_context(|| format!("residual {} trial {k}", residuals[r]))
        })
        .collect::<anyhow::Result<_>>()?;
    bar.finish_and_clear();

    let mut rows = Vec::new();
    for (r, &fraction) in residuals.iter().enumerate() {
        for (i, &(input, separator)) in INPUTS.iter().enumerate() {
            let mine: Vec<Score> =
                tasks.iter().zip(&results).filter(|(t, _)| t.0 == r).map(|(_, s)| s[i]).collect();
            let col = |f: fn(&Score) -> f64| MeanStd::of(&mine.iter().map(f).collect::<Vec<_>>());
            rows.push(Row {
                residual: fraction,
                input,
                separator: separator.map(SeparationMethod::name),
                log10_nppe: col(|s| s.log10_nppe),
                ncpe: col(|s| s.ncpe),
                ns_error: col(|s| s.ns_error),
                seconds: col(|s| s.seconds),
            });
        }
    }
    // `residual.json` stays the bare array of SPEC 12 rows that users read; the reaching
    // experiment has its own file.
    write_json(&o.out, "residual", &rows)?;
    write_json(&o.out, "residual_reaching", &reach)?;
    let mut md = format!(
        "# Learning with a residual task part in u (SPEC 9)\n\nWiping task, {configs} starts x {ORIENTATIONS} orientations x 150 points, noise-free, one orientation held out; residual `|A^+ b_res| = F |u|` with `b_res` smooth (0.05-0.2 Hz) per trajectory. {trials} trial(s) per size, seed {}. `raw`: learned from the observed u; `separated`: from ŵ of the task-velocity estimator; `ncl`: from ŵ of Towell et al. (2010). AL-Newton (s = 3) per orientation, nPPE on the training samples; LWCPL, nCPE on the held-out orientation; `|ŵ - ns_u| / |ns_u|` on the training samples.\n\n| residual | input | log10 nPPE | nCPE | ŵ error | separation (s) |\n|---|---|---|---|---|---|\n",
        o.seed
    );
    for row in &rows {
        md.push_str(&format!(
            "| {:.2} | {} | {:.2} ± {:.2} | {:.4} ± {:.4} | {:.2e} | {:.3} |\n",
            row.residual,
            row.input,
            row.log10_nppe.mean,
            row.log10_nppe.std,
            row.ncpe.mean,
            row.ncpe.std,
            row.ns_error.mean,
            row.seconds.mean
        ));
    }
    md.push_str(&reach_md);
    write_markdown(&o.out, "residual", &md)?;
    write_atomic(&o.out.join("residual.svg"), plot(&rows)?.as_bytes())?;
    Ok(())
}

fn plot(rows: &[Row]) -> anyhow::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let lo = rows.iter().map(|r| r.log10_nppe.mean).fold(0.0, f64::min).floor() - 1.0;
        let hi =
            rows.iter().map(|r| r.log10_nppe.mean).fold(f64::NEG_INFINITY, f64::max).ceil() + 1.0;
        let xmax = rows.iter().map(|r| r.residual).fold(0.0, f64::max).max(0.01);
        let mut chart = ChartBuilder::on(&root)
            .caption("log10 nPPE against the residual task part", ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..xmax * 1.05, lo..hi)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("residual |A^+ b_res| / |u|")
            .y_desc("log10 nPPE")
            .draw()
            .map_err(plot_err)?;
        for (input, color) in [("raw", RED), ("separated", BLUE), ("ncl", GREEN)] {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.input == input)
                .map(|r| (r.residual, r.log10_nppe.mean))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(plot_err)?
                .label(input)
                .legend(swatch(color.stroke_width(2), 20));
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(plot_err)?;
        }
        draw_legend(&mut chart)?;
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}
