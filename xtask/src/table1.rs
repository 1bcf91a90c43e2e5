//! Table I: learning the constraint `Lambda` (Section III) with AL-Newton, the closed form
//! and the spherical LM baseline \[18\], on simulated wiping data (Section V-B).
//!
//! Protocol (the paper's): 100 random start configurations x 4 surface orientations x
//! 150 points, `s = 3`, `q = 7`, 20 random initialisations per method. A *fit* learns
//! the `Lambda` of one constraint set (one surface orientation) from all of its samples,
//! 100 x 150 = 15,000 of them, so each method makes 4 x 20 = 80 fits. Each fit is timed
//! on its own from the samples in memory to `Lambda` (building `M` included); the solver
//! time alone (from `M`) is reported too. Errors are nPPE and nPOE (eq. 7-8) over the
//! constraint set's samples, with the learned `N̂_n` of each sample.
//!
//! `--quick`: 10 configurations, 3 initialisations.

use std::time::Instant;

use anyhow::Context;
use faer::MatRef;
use nullspace_constraints::{ConstraintMethod, ConstraintParams, ConstraintTruth, Problem};
use nullspace_data::Dataset;
use nullspace_data::StackRef;
use rayon::prelude::*;
use serde::Serialize;

use crate::common::{derive_seed, progress, write_json, write_markdown, MeanStd, Options};

/// One row of `table1.json` (the layout of `docs/results/table1.md`).
#[derive(Debug, Serialize)]
struct Row {
    method: String,
    time_s: MeanStd,
    log10_nppe: MeanStd,
    log10_npoe: MeanStd,
}

/// Extra per-method numbers in `table1_details.json`.
#[derive(Debug, Serialize)]
struct Details {
    method: String,
    fits: usize,
    solver_time_s: MeanStd,
    build_m_time_s: MeanStd,
    worst_log10_nppe: f64,
    worst_log10_npoe: f64,
    max_constraint_violation: f64,
    max_kkt_residual: f64,
    mean_outer_iterations: f64,
    mean_inner_iterations: f64,
    identifiability_note: String,
}

/// The samples of one constraint set, borrowed from the data set.
pub(crate) struct Set<'a> {
    pub jacobians: &'a [f64],
    pub u: &'a [f64],
    pub pi: &'a [f64],
    pub ns_u: &'a [f64],
    pub n: usize,
}

/// Splits a data set into its constraint sets (samples of a set are contiguous in
/// simulator output; checked).
pub(crate) fn sets(ds: &Dataset) -> anyhow::Result<Vec<Set<'_>>> {
    let (t, q) = (ds.jacobian()?.rows(), ds.jacobian()?.cols());
    let pi = ds.pi.as_ref().context("simulated data without pi")?;
    let ns_u = ds.ns_u.as_ref().context("simulated data without ns_u")?;
    let mut out = Vec::new();
    for g in ds.groups() {
        let idx = ds.indices_of_group(g);
        let (a, b) = (idx[0], idx[idx.len() - 1] + 1);
        anyhow::ensure!(b - a == idx.len(), "constraint set {g} is not contiguous");
        out.push(Set {
            jacobians: &ds.jacobian()?.as_slice()[a * t * q..b * t * q],
            u: &ds.u.as_slice()[a * q..b * q],
            pi: &pi.as_slice()[a * q..b * q],
            ns_u: &ns_u.as_slice()[a * q..b * q],
            n: b - a,
        });
    }
    Ok(out)
}

/// nPPE and nPOE of `model` on a set (eq. 7-8); noise-free data, so `ns_u = N pi`.
pub(crate) fn errors(
    model: &nullspace_constraints::ConstraintModel,
    set: &Set<'_>,
    t: usize,
    q: usize,
) -> anyhow::Result<(f64, f64)> {
    let view = |x| MatRef::from_row_major_slice(x, set.n, q);
    let truth = ConstraintTruth { pi: view(set.pi), ns_u: view(set.ns_u), u: view(set.u) };
    let scores = model.scores(StackRef::new(set.jacobians, set.n, t, q)?, &truth)?;
    Ok((scores.nppe, scores.npoe))
}

struct Outcome {
    method: ConstraintMethod,
    total_s: f64,
    build_s: f64,
    solver_s: f64,
    log10_nppe: f64,
    log10_npoe: f64,
    violation: f64,
    kkt: f64,
    outer: usize,
    inner: usize,
    note: String,
}

fn log10(x: f64) -> f64 {
    x.max(1e-300).log10()
}

pub fn run(o: &Options) -> anyhow::Result<()> {
    let wall = Instant::now();
    let (configs, inits) = if o.quick { (10, 3) } else { (100, 20) };
    let constraints = 4;
    let config = nullspace_sim::WipingConfig::default();
    let sim = nullspace_sim::generate(&config, configs, constraints, o.seed)
        .context("simulating the wiping data")?;
    let gen_s = wall.elapsed().as_secs_f64();
    let ds = &sim.dataset;
    let (t, q) = (ds.jacobian()?.rows(), ds.jacobian()?.cols());
    let sets = sets(ds)?;
    let tasks: Vec<(ConstraintMethod, usize, usize)> = ConstraintMethod::ALL
        .iter()
        .flat_map(|&m| (0..sets.len()).flat_map(move |g| (0..inits).map(move |i| (m, g, i))))
        .collect();
    let bar = progress(tasks.len() as u64, "table I fits");
    let outcomes: Vec<Outcome> = tasks
        .par_iter()
        .map(|&(method, g, i)| -> anyhow::Result<Outcome> {
            let set = &sets[g];
            let seed = derive_seed(o.seed, (g * 1000 + i) as u64);
            let params = ConstraintParams { method, rows: Some(3), seed, ..Default::default() };
            let start = Instant::now();
            let problem = Problem::from_row_major(
                t,
                q,
                set.jacobians,
                set.u,
                method == ConstraintMethod::SphericalLm,
            )?;
            let build_s = start.elapsed().as_secs_f64();
            let fitted = params.fit(&problem)?;
            let total_s = start.elapsed().as_secs_f64();
            let (nppe, npoe) = errors(&fitted.model, set, t, q)?;
            bar.inc(1);
            let r = fitted.report;
            Ok(Outcome {
                method,
                total_s,
                build_s,
                solver_s: fitted.seconds,
                log10_nppe: log10(nppe),
                log10_npoe: log10(npoe),
                violation: r.max_constraint_violation,
                kkt: r.kkt_residual,
                outer: r.outer_iterations,
                inner: r.inner_iterations,
                note: r.identifiability.note,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    bar.finish_and_clear();

    let mut rows = Vec::new();
    let mut details = Vec::new();
    for method in ConstraintMethod::ALL {
        let mine: Vec<&Outcome> = outcomes.iter().filter(|x| x.method == method).collect();
        let col = |f: &dyn Fn(&Outcome) -> f64| mine.iter().map(|x| f(x)).collect::<Vec<f64>>();
        rows.push(Row {
            method: method.name().to_owned(),
            time_s: MeanStd::of(&col(&|x| x.total_s)),
            log10_nppe: MeanStd::of(&col(&|x| x.log10_nppe)),
            log10_npoe: MeanStd::of(&col(&|x| x.log10_npoe)),
        });
        let max = |v: Vec<f64>| v.into_iter().fold(f64::NEG_INFINITY, f64::max);
        details.push(Details {
            method: method.name().to_owned(),
            fits: mine.len(),
            solver_time_s: MeanStd::of(&col(&|x| x.solver_s)),
            build_m_time_s: MeanStd::of(&col(&|x| x.build_s)),
            worst_log10_nppe: max(col(&|x| x.log10_nppe)),
            worst_log10_npoe: max(col(&|x| x.log10_npoe)),
            max_constraint_violation: max(col(&|x| x.violation)),
            max_kkt_residual: max(col(&|x| x.kkt)),
            mean_outer_iterations: col(&|x| x.outer as f64).iter().sum::<f64>() / mine.len() as f64,
            mean_inner_iterations: col(&|x| x.inner as f64).iter().sum::<f64>() / mine.len() as f64,
            identifiability_note: mine.first().map(|x| x.note.clone()).unwrap_or_default(),
        });
    }
    write_json(&o.out, "table1", &rows)?;
    write_json(&o.out, "table1_details", &details)?;

    let mut md = String::new();
    md.push_str(&format!(
        "# Table I: learning the projection matrix N\n\n{} configurations x {} constraints x {} points, s = 3, q = 7, {} initialisations per method; one fit = one constraint set ({} samples). Seed {}. Time = samples in memory to Lambda (building M included); solver = from M.\n\n",
        configs, sets.len(), config.points, inits, sets.first().map_or(0, |s| s.n), o.seed
    ));
    md.push_str("| method | time [s] | solver [s] | log10 nPPE | log10 nPOE | worst log10 nPPE |\n|---|---|---|---|---|---|\n");
    for (r, d) in rows.iter().zip(&details) {
        md.push_str(&format!(
            "| {} | {:.3e} ± {:.1e} | {:.3e} ± {:.1e} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.2} |\n",
            r.method,
            r.time_s.mean,
            r.time_s.std,
            d.solver_time_s.mean,
            d.solver_time_s.std,
            r.log10_nppe.mean,
            r.log10_nppe.std,
            r.log10_npoe.mean,
            r.log10_npoe.std,
            d.worst_log10_nppe
        ));
    }
    md.push_str("| paper: literature [18] (MATLAB, i7 2.3 GHz) | 470.89 ± 152.34 | | -12.86 ± 0.83 | -13.52 ± 0.54 | |\n");
    md.push_str("| paper: proposed (MATLAB fmincon) | 0.039 ± 0.009 | | -27.47 ± 2.84 | -28.31 ± 2.58 | |\n\n");
    let speedup = details[2].solver_time_s.mean / details[0].solver_time_s.mean;
    md.push_str(&format!(
        "Spherical LM / AL-Newton solver time: {speedup:.0}x. Max |Lambda Lambda^T - I|: al-newton {:.1e}, eigen {:.1e}, spherical-lm {:.1e}; max KKT residual: {:.1e}, {:.1e}, {:.1e}. Identifiability: {}.\n\nData generation {:.2} s, whole run {:.2} s (wall).\n",
        details[0].max_constraint_violation, details[1].max_constraint_violation, details[2].max_constraint_violation,
        details[0].max_kkt_residual, details[1].max_kkt_residual, details[2].max_kkt_residual,
        details[0].identifiability_note, gen_s, wall.elapsed().as_secs_f64()
    ));
    write_markdown(&o.out, "table1", &md)?;
    Ok(())
}
