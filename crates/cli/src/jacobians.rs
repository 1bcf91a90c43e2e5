//! `nullspace jacobians`: add the `jacobian` array to a recording (SPEC section 12),
//! computed at the joint positions, the first n columns of `x`.
//!
//! Positions outside the joint limits are a warning, not an error: recorded encoder
//! values overshoot a limit by a little (noise, calibration), and the Jacobian is as well
//! defined there as inside; refusing would make such a recording unusable. The warning
//! gives the count and the first offending sample, which is what tells a wrong `--robot`,
//! a wrong column order or degrees for radians apart from noise.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use nullspace_data::{Dataset, Stack};
use nullspace_kinematics::{Chain, JacobianRows};
use rayon::prelude::*;

/// Arguments of `nullspace jacobians`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    chain: crate::fk::ChainArgs,
    /// Which Jacobian: `frame` (9 x n, d/dq [p; x_axis; y_axis]), `geometric` (6 x n,
    /// linear then angular velocity) or `position` (3 x n).
    #[arg(long, value_enum, default_value_t = Rows::Frame)]
    rows: Rows,
    /// Data file (.npz or .bin) with `x` (N x n or wider: its first n columns are the
    /// joint positions, base to tip) and `u` (N x n).
    #[arg(long, value_name = "IN.npz")]
    data: PathBuf,
    /// Output data file: the input's arrays with `jacobian` (N x rows x n) added.
    #[arg(long, value_name = "OUT.npz")]
    out: PathBuf,
}

/// `--rows`, spelled as SPEC section 12 spells it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Rows {
    Frame,
    Geometric,
    Position,
}

impl From<Rows> for JacobianRows {
    fn from(rows: Rows) -> JacobianRows {
        match rows {
            Rows::Frame => JacobianRows::Frame,
            Rows::Geometric => JacobianRows::Geometric,
            Rows::Position => JacobianRows::Position,
        }
    }
}

/// Samples per rayon task: large enough that scheduling is noise, small enough that two
/// cores share a recording of a few thousand samples.
const CHUNK: usize = 2048;

/// Runs `nullspace jacobians`.
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::check_output(&args.out, &args.data, "npz")?;
    let chain = args.chain.load()?;
    let rows = JacobianRows::from(args.rows);
    let mut data = nullspace_data::read(&args.data)
        .with_context(|| format!("reading {}", args.data.display()))?;
    check_shapes(&data, &chain, rows, &args)?;
    warn_outside_limits(&data, &chain);
    if let Some(old) = &data.jacobian {
        let [_, t, q] = old.shape();
        warning!("{}: replacing its `jacobian` ({t} x {q} per sample)", args.data.display());
    }

    let start = Instant::now();
    let jacobian = jacobians(&chain, &data, rows)
        .with_context(|| format!("`x` of {}", args.data.display()))?;
    let seconds = start.elapsed().as_secs_f64();
    data.jacobian = Some(jacobian);

    nullspace_data::write_keeping(&args.out, &data, &args.data)
        .with_context(|| format!("writing {}", args.out.display()))?;
    say!(
        "wrote {}: jacobian ({}, {}, {}), the {rows} Jacobian of {} ({} to {}), computed in {seconds:.3} s",
        args.out.display(),
        data.len(),
        rows.rows(),
        chain.dof(),
        chain.robot_name(),
        chain.base_link(),
        chain.tip_link(),
    );
    Ok(())
}

/// Refuses data the Jacobians cannot be computed for, or would not fit in the file.
fn check_shapes(
    data: &Dataset,
    chain: &Chain,
    rows: JacobianRows,
    args: &Args,
) -> anyhow::Result<()> {
    let n = chain.dof();
    let file = args.data.display();
    if n == 0 {
        bail!(
            "robot {}: no moving joint between {} and {}, so there is no Jacobian",
            args.chain.robot,
            chain.base_link(),
            chain.tip_link()
        );
    }
    let names = || chain.joints().iter().map(|j| j.name.as_str()).collect::<Vec<_>>().join(", ");
    if data.state_dim() < n {
        bail!(
            "{file}: `x` has {} columns but robot {} has {n} joints ({}); the first {n} columns \
             of `x` must be the joint positions",
            data.state_dim(),
            args.chain.robot,
            names()
        );
    }
    if data.action_dim() != n {
        bail!(
            "{file}: `u` has {} columns but the Jacobian of robot {} has {n} (one per joint); \
             `jacobian` is (N, t, q) with q the columns of `u`",
            data.action_dim(),
            args.chain.robot
        );
    }
    if let Some(lambda) = &data.lambda {
        if lambda.cols() != rows.rows() {
            bail!(
                "{file}: `lambda` is (G, s, t) with t = {} but --rows {rows} gives {} rows; \
                 choose the --rows the constraints were written for",
                lambda.cols(),
                rows.rows()
            );
        }
    }
    Ok(())
}

/// One warning line for positions outside the joint limits: how many samples, and the
/// first of them.
fn warn_outside_limits(data: &Dataset, chain: &Chain) {
    let n = chain.dof();
    let outside = |row: &[f64]| {
        chain
            .joints()
            .iter()
            .zip(row)
            .position(|(joint, &value)| joint.limits.is_some_and(|l| !l.contains(value)))
    };
    let rows = || (0..data.len()).into_par_iter().map(|i| &data.x.row(i)[..n]);
    let count = rows().filter(|row| outside(row).is_some()).count();
    let first = (0..data.len()).find_map(|i| outside(&data.x.row(i)[..n]).map(|j| (i, j)));
    if let Some((sample, j)) = first {
        let joint = &chain.joints()[j];
        let value = data.x.get(sample, j);
        let (lower, upper) = joint.limits.map_or((f64::NAN, f64::NAN), |l| (l.lower, l.upper));
        warning!(
            "{count} of {} samples have joint positions outside the limits of the robot; the \
             first is sample {sample}: x[{sample}][{j}] = {value} for {} (limits [{lower}, \
             {upper}]). Their Jacobians are computed all the same; check --robot, the column \
             order of `x` and that positions are in radians (metres)",
            data.len(),
            joint.name,
        );
    }
}

/// The `(N, rows, n)` Jacobians at the first n columns of `x`, in parallel over chunks of
/// samples. Each sample depends only on its own row, so the result does not depend on the
/// number of threads.
fn jacobians(chain: &Chain, data: &Dataset, rows: JacobianRows) -> anyhow::Result<Stack> {
    let (samples, n, width) = (data.len(), chain.dof(), data.state_dim());
    let block = rows.rows() * n;
    let mut jacobian = Stack::zeros(samples, rows.rows(), n);
    let x = data.x.as_slice();
    let results: Vec<Result<(), nullspace_kinematics::Error>> = jacobian
        .as_mut_slice()
        .par_chunks_mut(CHUNK * block)
        .zip(x.par_chunks(CHUNK * width))
        .map(|(out, x)| {
            if width == n {
                return chain.jacobians_batch(x, rows, out);
            }
            let q: Vec<f64> = x.chunks_exact(width).flat_map(|row| &row[..n]).copied().collect();
            chain.jacobians_batch(&q, rows, out)
        })
        .collect();
    // The first failing chunk in sample order, with its sample number made global.
    for (chunk, result) in results.into_iter().enumerate() {
        match result {
            Ok(()) => {}
            Err(nullspace_kinematics::Error::NonFiniteInBatch { sample, index, value }) => {
                bail!("x[{}][{index}] = {value} is not a joint position", chunk * CHUNK + sample)
            }
            Err(other) => return Err(other.into()),
        }
    }
    Ok(jacobian)
}
