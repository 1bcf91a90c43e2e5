//! `nullspace learn-constraint`: learn `Lambda` of each constraint set of a data file
//! (Section III), write the learned constraints as JSON (`docs/constraints.md`) and print the fit
//! reports, with nPPE / nPOE (eq. 7-8) when the file holds the ground truth.

use std::path::PathBuf;

use anyhow::{bail, Context};
use nullspace_constraints::{
    ConstraintMethod, ConstraintParams, ConstraintScores, ConstraintTruth, GroupedConstraints,
};
use nullspace_data::Dataset;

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

/// nPPE and nPOE of every group, when the file has the ground truth `pi` and `ns_u`.
fn scores(
    ds: &Dataset,
    learned: &GroupedConstraints,
) -> anyhow::Result<Vec<(i64, ConstraintScores)>> {
    let (Some(pi), Some(ns_u)) = (&ds.pi, &ds.ns_u) else { return Ok(Vec::new()) };
    let q = ds.action_dim();
    crate::scale::check_squares("pi", pi.as_slice(), q)?;
    crate::scale::check_squares("ns_u", ns_u.as_slice(), q)?;
    let truth = ConstraintTruth { pi: pi.view(), ns_u: ns_u.view(), u: ds.u.view() };
    let scores = learned.scores(ds.jacobian()?.view(), ds.group.as_deref(), &truth)?;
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
    say!("{} groups learned in {seconds:.3} s", learned.groups().len());
}

pub fn run(args: Args) -> anyhow::Result<()> {
    crate::check_output(&args.out, &args.data, "json")?;
    let ds = nullspace_data::read(&args.data)
        .with_context(|| format!("reading {}", args.data.display()))?;
    let file = args.data.display().to_string();
    let jacobian =
        ds.jacobian().with_context(|| format!("{file} (add it with `nullspace jacobians`)"))?;
    let (t, q) = (jacobian.rows(), jacobian.cols());
    crate::scale::check_squares("u", ds.u.as_slice(), q)
        .and_then(|()| crate::scale::check_squares("jacobian", jacobian.as_slice(), t * q))
        .with_context(|| file.clone())?;
    anyhow::ensure!(!ds.is_empty(), "{file} holds no samples");
    let params = ConstraintParams {
        method: args.method,
        rows: args.rows,
        seed: args.seed,
        ..Default::default()
    };
    params.check().context("fit parameters")?;
    let start = std::time::Instant::now();
    let mut learned =
        match GroupedConstraints::learn(jacobian.view(), ds.u.view(), ds.group.as_deref(), &params)
        {
            // Each array's squares are finite, but `v = J u` can still overflow `M`.
            Err(nullspace_constraints::Error::Overflow { .. }) => bail!(
                "{file}: `jacobian` and `u`: values too large together (overflow): \
                 M = sum (J u)(J u)^T exceeds the largest f64 (about 1.8e308); the largest \
                 |jacobian| is {:.3e}, the largest |u| {:.3e}; rescale the data",
                crate::scale::largest(jacobian.as_slice()).1,
                crate::scale::largest(ds.u.as_slice()).1,
            ),
            r => r.context("learning the constraints")?,
        };
    let seconds = start.elapsed().as_secs_f64();
    // The metrics are an extra: ground truth that cannot be scored (a group of one
    // sample, say) is reported, not fatal, so the learned model is still written.
    match scores(&ds, &learned) {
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
