//! `cargo xtask ...`: reproduces the paper's experiments (Section V of the paper) and writes a
//! markdown table, `DIR/<name>.json` and, where there is one, an SVG figure.

use clap::{Parser, Subcommand};

mod benchmarks;
mod common;
mod demonstrations;
mod fig3;
mod fig5;
mod fig6;
mod nupe;
mod plot;
mod plot_wiping;
mod residual;
mod scaling;
mod table1;
mod table2;
mod weighting;

#[derive(Debug, Parser)]
#[command(name = "xtask", about = "Reproduce the experiments of Armesto et al. (ICRA 2017)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Table I: constraint learning, AL-Newton vs closed form vs spherical LM.
    ReproduceTable1(common::Options),
    /// Fig. 3: constraint learning errors against the number of constraint rows.
    ReproduceFig3(common::Options),
    /// Table II: LWCPL vs LWCCL policy learning.
    ReproduceTable2(table2::Args),
    /// Fig. 5: ground truth vs learned policies on an unseen constraint.
    ReproduceFig5(common::Options),
    /// Fig. 6: policy errors against noise.
    ReproduceFig6(table2::Args),
    /// Section V-C (Fig. 8-9): person-like demonstrations, LWCPL vs LWCCL, rollouts.
    ReproduceDemonstrations(common::Options),
    /// Fig. 4: tip paths of the wiping simulator with 2% and 20% noise.
    PlotWiping(common::Options),
    /// The field's benchmarks (CCL's 2-D toys, a planar arm) with our default policy
    /// learners, beside the CCL toolbox's figures.
    ReproduceBenchmarks(common::Options),
    /// CCL's sample weights (uniform, |u|^2) against additive and proportional noise.
    ReproduceWeighting(common::Options),
    /// Constraint and policy errors against a residual task part in u, raw and separated (SPEC 9, 12).
    ReproduceResidual(common::Options),
    /// How run time and peak memory grow with samples and local models (issue 14).
    ReproduceScaling(common::Options),
    /// One point of reproduce-scaling, run in a child process for its own peak memory.
    #[command(hide = true)]
    ScalingPoint(scaling::PointArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::ReproduceTable1(o) => common::in_pool(&o, || table1::run(&o)),
        Command::ReproduceFig3(o) => common::in_pool(&o, || fig3::run(&o)),
        Command::ReproduceTable2(a) => common::in_pool(&a.options, || table2::run(&a)),
        Command::ReproduceFig5(o) => common::in_pool(&o, || fig5::run(&o)),
        Command::ReproduceFig6(a) => common::in_pool(&a.options, || fig6::run(&a)),
        Command::ReproduceDemonstrations(o) => common::in_pool(&o, || demonstrations::run(&o)),
        Command::PlotWiping(o) => common::in_pool(&o, || plot_wiping::run(&o)),
        Command::ReproduceBenchmarks(o) => common::in_pool(&o, || benchmarks::run(&o)),
        Command::ReproduceWeighting(o) => common::in_pool(&o, || weighting::run(&o)),
        Command::ReproduceResidual(o) => common::in_pool(&o, || residual::run(&o)),
        Command::ReproduceScaling(o) => common::in_pool(&o, || scaling::run(&o)),
        Command::ScalingPoint(a) => scaling::point(&a),
    }
}
