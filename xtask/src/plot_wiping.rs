//! Placeholder, replaced by its owner.
use crate::common::Options;
pub fn run(_o: &Options) -> anyhow::Result<()> {
    anyhow::bail!("plot_wiping: not built yet")
}
