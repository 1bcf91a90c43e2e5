//! `nullspace learn-constraint` (owner: constraints).
/// Arguments of `nullspace learn-constraint`.
#[derive(Debug, clap::Args)]
pub struct Args {}
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("learn-constraint: not built yet")
}
