//! `nullspace simulate`: generate demonstration data with a simulator.

use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use nullspace_kinematics::Chain;
use nullspace_sim::WipingConfig;

/// Simulators.
#[derive(Debug, clap::Subcommand)]
pub enum Simulate {
    /// The wiping task of the paper (Section V-A): a KUKA iiwa 7 circling on tilted
    /// surfaces; writes x, u (= N pi, noisy), jacobian, group, pi, ns_u, lambda, u_obs, ts_u.
    Wiping(WipingArgs),
}

/// Arguments of `nullspace simulate wiping`.
#[derive(Debug, clap::Args)]
pub struct WipingArgs {
    /// Start configurations per constraint set (the same draws in every set).
    #[arg(long, default_value_t = 100)]
    configs: usize,
    /// Constraint sets: surface orientations, each a random normal in the cone.
    #[arg(long, default_value_t = 4)]
    constraints: usize,
    /// Samples per episode (overrides the configuration file).
    #[arg(long)]
    points: Option<usize>,
    /// Noise fraction: std of the additive Gaussian noise on pi is F |pi_i| (overrides the
    /// configuration file).
    #[arg(long, value_name = "F")]
    noise: Option<f64>,
    /// Master seed; every episode draws from its own stream of it.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// A JSON file of WipingConfig fields (missing fields take their defaults).
    #[arg(long, value_name = "FILE.json")]
    config: Option<PathBuf>,
    /// Output data set: `.npz` (numpy) or `.bin`.
    #[arg(long, value_name = "FILE.npz|FILE.bin")]
    out: PathBuf,
}

/// Runs `nullspace simulate ...`.
pub fn run(cmd: Simulate) -> anyhow::Result<()> {
    match cmd {
        Simulate::Wiping(args) => wiping(args),
    }
}

fn wiping(args: WipingArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            serde_json::from_str::<WipingConfig>(&text)
                .with_context(|| format!("parsing {}", path.display()))?
        }
        None => WipingConfig::default(),
    };
    if let Some(p) = args.points {
        config.points = p;
    }
    if let Some(f) = args.noise {
        config.noise = f;
    }
    config.check().context("--points/--noise/--config")?;
    // Fail on a bad extension before spending time on the simulation.
    nullspace_data::Format::from_path(&args.out).context("--out")?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(t) = args.threads {
        anyhow::ensure!(t > 0, "--threads must be at least 1");
        pool = pool.num_threads(t);
    }
    let pool = pool.build().context("building the thread pool")?;
    // Refuse requests whose arrays could not fit in memory before allocating anything
    // (about 0.9 kB a sample for the wiping task's arrays).
    const MAX_SAMPLES: usize = 10_000_000;
    let episodes = args
        .configs
        .checked_mul(args.constraints)
        .filter(|e| e.checked_mul(config.points).is_some_and(|n| n <= MAX_SAMPLES))
        .with_context(|| {
            format!(
                "--configs {} x --constraints {} x --points {} is more than {MAX_SAMPLES} samples",
                args.configs, args.constraints, config.points
            )
        })? as u64;
    let normals = nullspace_sim::surface_normals(&config, args.constraints, args.seed)?;
    let bar = indicatif::ProgressBar::new(episodes);
    if std::io::stderr().is_terminal() {
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} episodes (eta {eta})",
        ) {
            bar.set_style(style);
        }
        bar.set_message("wiping");
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let start = Instant::now();
    let chain = Chain::iiwa7();
    let sim = pool
        .install(|| {
            nullspace_sim::generate_with(
                &config,
                &chain,
                &normals,
                args.configs,
                args.seed,
                &|| bar.inc(1),
            )
        })
        .context("simulating")?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    nullspace_data::write(&args.out, &sim.dataset)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let r = &sim.report;
    say!(
        "wiping: {} samples ({} episodes x {} points, {} constraint sets), acceptance {:.1}% \
         ({} attempts), max radius error {:.1}%, {:.2} s -> {}",
        r.samples,
        r.episodes,
        config.points,
        sim.normals.len(),
        100.0 * r.acceptance_rate,
        r.attempts,
        100.0 * r.max_radius_error,
        elapsed,
        args.out.display()
    );
    Ok(())
}
