//! `nullspace fk` (owner: kinematics).
/// Arguments of `nullspace fk`.
#[derive(Debug, clap::Args)]
pub struct Args {}
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("fk: not built yet")
}
