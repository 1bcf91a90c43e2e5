//! Shared plumbing of the experiments: options, the thread pool, statistics, atomic
//! output files and progress bars.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::Serialize;

/// Options every experiment takes.
#[derive(Debug, Clone, clap::Args)]
pub struct Options {
    /// Run a reduced protocol (seconds, for CI) instead of the paper's.
    #[arg(long)]
    pub quick: bool,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output folder for the JSON, markdown and SVG files.
    #[arg(long, default_value = "docs/results")]
    pub out: PathBuf,
    /// Seed of the whole experiment; every trial derives its own stream from it.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs `f` inside a rayon pool of the requested size.
pub fn in_pool<F>(options: &Options, f: F) -> anyhow::Result<()>
where
    F: FnOnce() -> anyhow::Result<()> + Send,
{
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(t) = options.threads {
        anyhow::ensure!(t > 0, "--threads must be at least 1");
        builder = builder.num_threads(t);
    }
    let pool = builder.build().context("building the thread pool")?;
    pool.install(f)
}

/// Mean and sample standard deviation (N-1 denominator) of a set of values.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize, PartialEq)]
pub struct MeanStd {
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation; 0 for fewer than two values.
    pub std: f64,
}

impl MeanStd {
    /// Statistics of `values` (NaN for an empty slice).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = if values.len() < 2 {
            0.0
        } else {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        Self { mean, std }
    }
}

impl std::fmt::Display for MeanStd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match f.precision() {
            Some(p) => write!(f, "{:.p$} ± {:.p$}", self.mean, self.std),
            None => write!(f, "{} ± {}", self.mean, self.std),
        }
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, then a rename,
/// so a failed run never leaves a half-written result.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    nullspace_data::write_bytes_atomic(path, bytes)?;
    Ok(())
}

/// Serialises `value` as pretty JSON into `DIR/<name>.json`.
pub fn write_json<T: Serialize>(dir: &Path, name: &str, value: &T) -> anyhow::Result<PathBuf> {
    let path = dir.join(format!("{name}.json"));
    let mut text = serde_json::to_string_pretty(value).context("serialising results")?;
    text.push('\n');
    write_atomic(&path, text.as_bytes())?;
    Ok(path)
}

/// Writes a markdown table into `DIR/<name>.md` and prints it.
pub fn write_markdown(dir: &Path, name: &str, text: &str) -> anyhow::Result<PathBuf> {
    let path = dir.join(format!("{name}.md"));
    write_atomic(&path, text.as_bytes())?;
    println!("{text}");
    Ok(path)
}

/// A progress bar on stderr (hidden when stderr is not a terminal, as in CI).
pub fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg:>12} [{elapsed_precise}] {wide_bar} {pos}/{len} (eta {eta})",
    ) {
        bar.set_style(style);
    }
    bar.set_message(what.to_owned());
    bar
}

/// Seed of sub-stream `index` of `seed`: the simulator's SplitMix64 derivation, so the
/// experiments and the data they generate share one formula.
pub use nullspace_data::derive_seed;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_std_of_known_values() {
        let s = MeanStd::of(&[1.0, 2.0, 3.0, 4.0]);
        assert!((s.mean - 2.5).abs() < 1e-15);
        assert!((s.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    }

    #[test]
    fn derived_seeds_differ() {
        let a: Vec<u64> = (0..100).map(|i| derive_seed(7, i)).collect();
        let mut b = a.clone();
        b.sort_unstable();
        b.dedup();
        assert_eq!(a.len(), b.len());
        assert_ne!(derive_seed(7, 0), derive_seed(8, 0));
    }
}
