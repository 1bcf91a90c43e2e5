//! `nullspace learn-constraint`: learn `Lambda` of each constraint set of a data file
//! (Section III), write the learned constraints as JSON (SPEC section 7) and print the fit
//! reports, with nPPE / nPOE (eq. 7-8) when the file holds the ground truth.

use std::path::PathBuf;

use anyhow::{bail, Context};
use faer::MatRef;
use nullspace_constraints::{fit, FitParams, FitReport, Method, Problem, ProjectorWorkspace};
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
    method: Method,
    /// Seed of the random initial point.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output JSON file with one Lambda per group.
    #[arg(long, value_name = "MODEL.json")]
    out: PathBuf,
}

fn parse_method(s: &str) -> Result<Method, String> {
    s.parse::<Method>().map_err(|e| e.to_string())
}

#[derive(Debug, serde::Serialize)]
struct GroupOut {
    group: i64,
    lambda: Vec<Vec<f64>>,
    report: FitReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    nppe: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    npoe: Option<f64>,
}

#[derive(Debug, serde::Serialize)]
struct ModelOut {
    method: String,
    groups: Vec<GroupOut>,
}

/// nPPE and nPOE of a learned model on the samples `idx` (needs `pi` and `ns_u`).
fn errors(
    ds: &Dataset,
    idx: &[usize],
    model: &nullspace_constraints::ConstraintModel,
) -> anyhow::Result<Option<(f64, f64)>> {
    let (Some(pi), Some(ns_u)) = (&ds.pi, &ds.ns_u) else { return Ok(None) };
    let (t, q) = (ds.jacobian()?.rows(), ds.jacobian()?.cols());
    crate::scale::check_squares("pi", pi.as_slice(), q)?;
    crate::scale::check_squares("ns_u", ns_u.as_slice(), q)?;
    let n = idx.len();
    let mut ws = ProjectorWorkspace::new();
    let (mut true_npi, mut npi, mut nns, mut us, mut nsu) =
        (vec![0.0; n * q], vec![0.0; n * q], vec![0.0; n * q], vec![0.0; n * q], vec![0.0; n * q]);
    // the true N pi: with noise-free pi the file's ns_u; Lambda ground truth is not needed
    for (k, &i) in idx.iter().enumerate() {
        let j = MatRef::from_row_major_slice(ds.jacobian()?.matrix(i), t, q);
        let row = k * q..(k + 1) * q;
        model.project_into(j, pi.row(i), &mut npi[row.clone()], &mut ws)?;
        model.project_into(j, ns_u.row(i), &mut nns[row.clone()], &mut ws)?;
        true_npi[row.clone()].copy_from_slice(ns_u.row(i));
        us[row.clone()].copy_from_slice(ds.u.row(i));
        nsu[row].copy_from_slice(ns_u.row(i));
    }
    let v = |x: &[f64]| MatRef::from_row_major_slice(x, n, q).to_owned();
    let nppe = nullspace_eval::nppe(v(&true_npi).as_ref(), v(&npi).as_ref(), v(&us).as_ref())?;
    let nppe = crate::scale::finite_metric("nPPE", "`ns_u` and the learned N `pi`", nppe)?;
    let npoe = nullspace_eval::npoe(v(&nsu).as_ref(), v(&nns).as_ref(), v(&us).as_ref())?;
    let npoe = crate::scale::finite_metric("nPOE", "`ns_u` and the learned N `ns_u`", npoe)?;
    Ok(Some((nppe, npoe)))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    crate::check_output(&args.out, &args.data, "json")?;
    let ds = nullspace_data::read(&args.data)
        .with_context(|| format!("reading {}", args.data.display()))?;
    ds.validate().with_context(|| format!("validating {}", args.data.display()))?;
    let (t, q) = (ds.jacobian()?.rows(), ds.jacobian()?.cols());
    crate::scale::check_squares("u", ds.u.as_slice(), q)
        .and_then(|()| crate::scale::check_squares("jacobian", ds.jacobian()?.as_slice(), t * q))
        .with_context(|| args.data.display().to_string())?;
    let params =
        FitParams { method: args.method, rows: args.rows, seed: args.seed, ..Default::default() };
    params.check().context("fit parameters")?;
    let mut groups = Vec::new();
    for g in ds.groups() {
        let idx = ds.indices_of_group(g);
        let mut problem = if args.method == Method::SphericalLm {
            Problem::with_samples(t)
        } else {
            Problem::new(t)
        }
        .with_context(|| format!("group {g}"))?;
        for &i in &idx {
            problem
                .extend_row_major(q, ds.jacobian()?.matrix(i), ds.u.row(i))
                .with_context(|| format!("group {g}, sample {i}"))?;
        }
        // Each array's squares are finite, but `v = J u` can still overflow `M`, which the
        // fit would report as "all actions zero".
        let m = problem.m();
        if (0..t).any(|a| (0..t).any(|b| !m[(a, b)].is_finite())) {
            let u: Vec<f64> = idx.iter().flat_map(|&i| ds.u.row(i)).copied().collect();
            let jac = ds.jacobian()?;
            let j: Vec<f64> = idx.iter().flat_map(|&i| jac.matrix(i)).copied().collect();
            bail!(
                "{}: `jacobian` and `u` of group {g}: values too large together (overflow): \
                 M = sum (J u)(J u)^T exceeds the largest f64 (about 1.8e308); the largest \
                 |jacobian| is {:.3e}, the largest |u| {:.3e}; rescale the data",
                args.data.display(),
                crate::scale::largest(&j).1,
                crate::scale::largest(&u).1,
            );
        }
        let fitted = fit(&problem, &params)
            .with_context(|| format!("learning the constraint of group {g}"))?;
        let r = &fitted.report;
        say!(
            "group {g}: {} samples, {} rows ({}), method {}, {} outer / {} inner iterations, max|Lambda Lambda^T - I| = {:.1e}, KKT residual {:.1e}, normalised error {:.2e}, {:.2e} s",
            r.samples, r.rows, r.rows_choice, r.method, r.outer_iterations, r.inner_iterations, r.max_constraint_violation,
            r.kkt_residual, r.normalised_error, r.time_s
        );
        say!(
            "  spectrum of M: {:?}",
            r.spectrum.iter().map(|e| format!("{e:.3e}")).collect::<Vec<_>>()
        );
        say!("  identifiability: {}", r.identifiability.note);
        // The metrics are an extra: ground truth that cannot be scored (a group of one
        // sample, say) is reported, not fatal, so the learned model is still written.
        let err = errors(&ds, &idx, &fitted.model).unwrap_or_else(|e| {
            say!("  nPPE/nPOE not computed: {e:#}");
            None
        });
        if let Some((nppe, npoe)) = err {
            say!(
                "  nPPE = {nppe:.3e} (log10 {:.2}), nPOE = {npoe:.3e} (log10 {:.2})",
                nppe.max(1e-300).log10(),
                npoe.max(1e-300).log10()
            );
        }
        let lam = fitted.model.lambda();
        groups.push(GroupOut {
            group: g,
            lambda: (0..lam.nrows())
                .map(|i| (0..lam.ncols()).map(|j| lam[(i, j)]).collect())
                .collect(),
            report: fitted.report,
            nppe: err.map(|e| e.0),
            npoe: err.map(|e| e.1),
        });
    }
    anyhow::ensure!(!groups.is_empty(), "{} holds no samples", args.data.display());
    let doc = ModelOut { method: args.method.name().to_owned(), groups };
    let mut text = serde_json::to_string_pretty(&doc).context("serialising the model")?;
    text.push('\n');
    nullspace_data::write_bytes_atomic(&args.out, text.as_bytes())
        .with_context(|| format!("writing {}", args.out.display()))?;
    say!("wrote {}", args.out.display());
    Ok(())
}
