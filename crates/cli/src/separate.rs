//! `nullspace separate`: estimate the null-space component of `u` (SPEC sections 9 and
//! 12) and write it as `u`, the input's `u` kept as `u_obs`.

use std::path::PathBuf;

use anyhow::Context;
use nullspace_separation::{SeparationMethod, SeparationParams};

/// Arguments of `nullspace separate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Data file (.npz or .bin) with `x`, `u`, and for `task-velocity` `jacobian`
    /// (`group` and `t`, when present, say which samples share a constraint and where a
    /// demonstration starts).
    #[arg(long, value_name = "IN.npz")]
    data: PathBuf,
    /// RBF centres per constraint set (`ncl` only), default 20.
    #[arg(long, value_name = "K")]
    models: Option<usize>,
    /// The estimator: `task-velocity` (Lambda J u = b with b polynomial in time over
    /// windows; needs `jacobian`), `task-attractor` (b = K (target - Lambda r), one gain,
    /// one target per demonstration; needs `jacobian` and the joint positions in `x`) or
    /// `ncl` (Towell et al. 2010, the CCL toolbox's ccl_learnv_ncl). Default:
    /// `task-velocity` when the file has `jacobian`, else `ncl`.
    #[arg(long, value_enum)]
    method: Option<Method>,
    /// Constraint rows s (`task-velocity`); default: the largest gap of the spectrum.
    #[arg(long, value_name = "s")]
    rows: Option<usize>,
    /// Output data file: the input with `u` replaced by the estimate and the input's `u`
    /// kept as `u_obs`.
    #[arg(long, value_name = "OUT.npz")]
    out: PathBuf,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Method {
    TaskVelocity,
    TaskAttractor,
    Ncl,
}

/// Runs `nullspace separate`.
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::check_output(&args.out, &args.data, "npz")?;
    let mut data = nullspace_data::read(&args.data)
        .with_context(|| format!("reading {}", args.data.display()))?;
    let method = match args.method {
        Some(Method::Ncl) => SeparationMethod::Ncl,
        Some(Method::TaskVelocity) => SeparationMethod::TaskVelocity,
        Some(Method::TaskAttractor) => SeparationMethod::TaskAttractor,
        None if data.jacobian.is_some() => SeparationMethod::TaskVelocity,
        None => SeparationMethod::Ncl,
    };
    let d = SeparationParams::default();
    let params = SeparationParams {
        method,
        models: args.models.unwrap_or(d.models),
        rows: args.rows,
        parallel: true,
        ..d
    };
    let separated = params
        .check()
        .context("separation options")?
        .fit(&data)
        .with_context(|| format!("separating {}", args.data.display()))?;
    if data.u_obs.is_some() {
        warning!("{}: replacing its `u_obs` with its `u`", args.data.display());
    }
    data.u_obs = Some(std::mem::replace(&mut data.u, separated.null_space));
    nullspace_data::write_keeping(&args.out, &data, &args.data)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let r = &separated.report;
    say!(
        "separated {} samples in {} constraint set(s) with {} in {:.3} s: |ŵ| / |u| = {:.4}, objective {:.3e}",
        data.len(),
        r.groups.len(),
        method.name(),
        r.seconds,
        r.kept_fraction,
        r.objective
    );
    if let Some(ns_u) = &data.ns_u {
        let num: f64 =
            data.u.as_slice().iter().zip(ns_u.as_slice()).map(|(a, b)| (a - b).powi(2)).sum();
        let den: f64 = ns_u.as_slice().iter().map(|b| b * b).sum();
        if den > 0.0 {
            say!("error against ns_u: |ŵ - ns_u| / |ns_u| = {:.3e}", (num / den).sqrt());
        }
    }
    say!("wrote {}", args.out.display());
    Ok(())
}
