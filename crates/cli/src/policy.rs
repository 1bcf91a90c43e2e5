//! `nullspace learn-policy` and `nullspace predict` (owner: policy).
/// Arguments of `nullspace learn-policy`.
#[derive(Debug, clap::Args)]
pub struct LearnArgs {}
/// Arguments of `nullspace predict`.
#[derive(Debug, clap::Args)]
pub struct PredictArgs {}
pub fn learn(_args: LearnArgs) -> anyhow::Result<()> {
    anyhow::bail!("learn-policy: not built yet")
}
pub fn predict(_args: PredictArgs) -> anyhow::Result<()> {
    anyhow::bail!("predict: not built yet")
}
