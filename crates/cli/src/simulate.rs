//! `nullspace simulate` (owner: sim).
/// Simulators.
#[derive(Debug, clap::Subcommand)]
pub enum Simulate {
    /// The wiping task.
    Wiping,
}
pub fn run(_cmd: Simulate) -> anyhow::Result<()> {
    anyhow::bail!("simulate: not built yet")
}
