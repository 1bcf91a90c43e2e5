//! Placeholder, replaced by its owner.
use crate::table2::Args;
pub fn run(_a: &Args) -> anyhow::Result<()> {
    anyhow::bail!("fig6: not built yet")
}
