//! Placeholder, replaced by its owner.
use crate::common::Options;
/// Options of the policy experiments.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub options: Options,
    /// Number of trials (default: the paper's 100).
    #[arg(long)]
    pub trials: Option<usize>,
}
pub fn run(_a: &Args) -> anyhow::Result<()> {
    anyhow::bail!("table2: not built yet")
}
