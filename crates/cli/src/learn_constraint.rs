//! `nullspace learn-constraint`: learn `Lambda` of each constraint set of a data file
//! (Section III), write the learned constraints as JSON (`docs/constraints.md`) and print the fit
//! reports, with nPPE / nPOE (eq. 7-8) when the file holds the ground truth. An `.npz`
//! file is read in blocks (`nullspace_data::stream`), so its size is not bounded by memory.

use std::path::PathBuf;

use anyhow::{bail, Context};
use nullspace_constraints::{
    ConstraintMethod, ConstraintParams, ConstraintScores, GroupedConstraints, GroupedLearner,
};
use nullspace_data::stream::{Array, SampleFile, BLOCK_ROWS};
use nullspace_data::StackRef;

use crate::scale::Squares;

/// Arguments of `nullspace learn-constraint`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Data file (.npz or .bin) with `u` (N x q) and `jacobian` (N x t x q), optionally
    /// `group`, and ground truth `pi`, `ns_u` for the error report.
    #[arg(long, value_name = "FILE.npz")]
    data: PathBuf,
    /// Constraint rows s (default: chosen from the spectrum of M, see the report).
    #[arg(long, value_name = "s")]
    rows: Option<usize>,
    /// Learner.
    #[arg(long, default_value = "al-newton", value_parser = parse_method, value_name = "al-newton|eigen|spherical-lm")]
    method: ConstraintMethod,
    /// Seed of the random initial point.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output JSON file with one Lambda per group.
    #[arg(long, value_name = "MODEL.json")]
    out: PathBuf,
}

fn parse_method(s: &str) -> Result<ConstraintMethod, String> {
    s.parse::<ConstraintMethod>().map_err(|e| e.to_string())
}

/// nPPE and nPOE of every group, when the file has the ground truth `pi` and `ns_u`, by a
/// second pass over the file. The outer error (reading the file) is fatal; the inner one
/// says why the metrics were not computed.
fn scores(
    file: &mut SampleFile,
    learned: &GroupedConstraints,
    t: usize,
) -> anyhow::Result<anyhow::Result<Vec<(i64, ConstraintScores)>>> {
    if !(file.has(Array::Pi) && file.has(Array::NsU)) {
        return Ok(Ok(Vec::new()));
    }
    let q = file.action_dim();
    let reading = format!("reading {}", file.path().display());
    let arrays = [Array::U, Array::Jacobian, Array::Group, Array::Pi, Array::NsU];
    let mut blocks = file.blocks(&arrays, BLOCK_ROWS).context(reading.clone())?;
    let (mut pi_sq, mut ns_sq) = (Squares::default(), Squares::default());
    let mut scorer = learned.scorer(t, q);
    let mut failed = None;
    while let Some(b) = blocks.next_block().context(reading.clone())? {
        let (Some(pi), Some(ns_u)) = (b.pi, b.ns_u) else { continue };
        pi_sq.add(pi);
        ns_sq.add(ns_u);
        if failed.is_none() {
            let jac = StackRef::new(b.jacobian, b.len, t, q)?;
            if let Err(e) = scorer.push(jac, b.group, pi, ns_u, b.u) {
                failed = Some(e);
            }
        }
    }
    let inner = || -> anyhow::Result<Vec<(i64, ConstraintScores)>> {
        pi_sq.check("pi", q)?;
        ns_sq.check("ns_u", q)?;
        if let Some(e) = failed {
            return Err(e.into());
        }
        let scores = scorer.finish()?;
        for (g, s) in &scores {
            crate::scale::finite_metric(
                "nPPE",
                &format!("`ns_u` and the learned N `pi` of group {g}"),
                s.nppe,
            )?;
            crate::scale::finite_metric(
                "nPOE",
                &format!("`ns_u` and the learned N `ns_u` of group {g}"),
                s.npoe,
            )?;
        }
        Ok(scores)
    };
    Ok(inner())
}

/// What the reports say, group by group.
fn print_reports(learned: &GroupedConstraints, seconds: f64) {
    for g in learned.groups() {
        let Some(r) = &g.report else { continue };
        say!(
            "group {}: {} samples, {} rows ({}), method {}, {} outer / {} inner iterations, max|Lambda Lambda^T - I| = {:.1e}, KKT residual {:.1e}, normalised error {:.2e}",
            g.group, r.samples, r.rows, r.rows_choice, r.method, r.outer_iterations, r.inner_iterations, r.max_constraint_violation,
            r.kkt_residual, r.normalised_error
        );
        say!(
            "  spectrum of M: {:?}",
            r.spectrum.iter().map(|e| format!("{e:.3e}")).collect::<Vec<_>>()
        );
        say!("  identifiability: {}", r.identifiability.note);
        if let Some(s) = &g.scores {
            say!(
                "  nPPE = {:.3e} (log10 {:.2}), nPOE = {:.3e} (log10 {:.2})",
                s.nppe,
                s.nppe.max(1e-300).log10(),
                s.npoe,
                s.npoe.max(1e-300).log10()
            );
        }
    }
    say!(
        "{} groups learned in {seconds:.3} s (one pass over the file, reading included)",
        learned.groups().len()
    );
}

/// Learns from the file in one streamed pass (`nullspace_data::stream`: an `.npz` file is
/// never in memory whole), scores in a second, and writes the model only after both.
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::check_output(&args.out, &args.data, "json")?;
    let reading = format!("reading {}", args.data.display());
    let mut file = SampleFile::open(&args.data).context(reading.clone())?;
    let name = args.data.display().to_string();
    let Some(t) = file.task_dim() else {
        return Err(anyhow::Error::new(nullspace_data::Error::MissingArray {
            array: "jacobian".into(),
        })
        .context(format!("{name} (add it with `nullspace jacobians`)")));
    };
    let q = file.action_dim();
    let params = ConstraintParams {
        method: args.method,
        rows: args.rows,
        seed: args.seed,
        ..Default::default()
    };
    params.check().context("fit parameters")?;
    let start = std::time::Instant::now();
    let mut learner = GroupedLearner::new(t, q, args.method);
    let (mut u_sq, mut j_sq) = (Squares::default(), Squares::default());
    {
        let arrays = [Array::U, Array::Jacobian, Array::Group];
        let mut blocks = file.blocks(&arrays, BLOCK_ROWS).context(reading.clone())?;
        while let Some(b) = blocks.next_block().context(reading.clone())? {
            u_sq.add(b.u);
            j_sq.add(b.jacobian);
            let jac = StackRef::new(b.jacobian, b.len, t, q)?;
            learner.push(jac, b.u, b.group).context("learning the constraints")?;
        }
    }
    u_sq.check("u", q)
        .and_then(|()| j_sq.check("jacobian", t * q))
        .with_context(|| name.clone())?;
    anyhow::ensure!(!file.is_empty(), "{name} holds no samples");
    let mut learned = match learner.learn(&params) {
        // Each array's squares are finite, but `v = J u` can still overflow `M`.
        Err(nullspace_constraints::Error::Overflow { .. }) => bail!(
            "{name}: `jacobian` and `u`: values too large together (overflow): \
             M = sum (J u)(J u)^T exceeds the largest f64 (about 1.8e308); the largest \
             |jacobian| is {:.3e}, the largest |u| {:.3e}; rescale the data",
            j_sq.largest(),
            u_sq.largest(),
        ),
        r => r.context("learning the constraints")?,
    };
    let seconds = start.elapsed().as_secs_f64();
    // The metrics are an extra: ground truth that cannot be scored (a group of one
    // sample, say) is reported, not fatal, so the learned model is still written.
    match scores(&mut file, &learned, t)? {
        Ok(s) => learned.set_scores(&s),
        Err(e) => say!("nPPE/nPOE not computed: {e:#}"),
    }
    print_reports(&learned, seconds);
    let text = learned.to_json().context("serialising the model")?;
    nullspace_data::write_bytes_atomic(&args.out, text.as_bytes())
        .with_context(|| format!("writing {}", args.out.display()))?;
    say!("wrote {}", args.out.display());
    Ok(())
}
