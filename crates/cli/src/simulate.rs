//! `nullspace simulate`: generate demonstration data with a simulator.

use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use nullspace_sim::{DemonstrationConfig, ReachingConfig, WipingConfig};

use crate::fk::load_robot;

/// Simulators.
#[derive(Debug, clap::Subcommand)]
pub enum Simulate {
    /// The wiping task of the paper (Section V-A): a KUKA iiwa 7 circling on tilted
    /// surfaces; writes x, u (= N pi, noisy), jacobian, group, pi, ns_u, lambda, u_obs, ts_u.
    Wiping(WipingArgs),
    /// Person-like demonstrations (Section V-C): a KUKA LWR 4 moved by hand over tilted
    /// surfaces with drifting radius, rate and centre and a residual task part, recorded
    /// as joint positions with encoder noise; writes t, x, u (differenced), jacobian,
    /// group, pi, ns_u, ts_u, lambda.
    Demonstrations(DemonstrationArgs),
    /// Reaching as in Towell et al. (2010): the hand reaches a random target per
    /// demonstration (b = K (target - p), A = J_pos) while the redundancy follows one
    /// null-space policy; writes t, x, u (= ts_u + ns_u, noisy), jacobian, group, lambda,
    /// pi, ns_u, ts_u.
    Reaching(ReachingArgs),
}

/// Arguments of `nullspace simulate reaching`.
#[derive(Debug, clap::Args)]
pub struct ReachingArgs {
    /// The robot: `iiwa7`, `lwr4` (shipped models) or the path of a URDF file with 7
    /// limited revolute joints.
    #[arg(long, value_name = "iiwa7|lwr4|PATH.urdf", default_value = "iiwa7")]
    robot: String,
    /// Demonstrations, each to its own target, default 40 (overrides the configuration
    /// file).
    #[arg(long)]
    demonstrations: Option<usize>,
    /// Samples per demonstration, default 100 (overrides the configuration file).
    #[arg(long)]
    points: Option<usize>,
    /// Standard deviation of the Gaussian noise on u in rad/s, default 0 (overrides the
    /// configuration file).
    #[arg(long, value_name = "RAD/S")]
    noise: Option<f64>,
    /// Master seed; every demonstration draws from its own stream of it.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// A JSON file of ReachingConfig fields (missing fields take their defaults).
    #[arg(long, value_name = "FILE.json")]
    config: Option<PathBuf>,
    /// Output data set: `.npz` (numpy) or `.bin`.
    #[arg(long, value_name = "FILE.npz|FILE.bin")]
    out: PathBuf,
}

/// Arguments of `nullspace simulate demonstrations`.
#[derive(Debug, clap::Args)]
pub struct DemonstrationArgs {
    /// The robot: `lwr4`, `iiwa7` (shipped models) or the path of a URDF file with 7
    /// limited revolute joints.
    #[arg(long, value_name = "lwr4|iiwa7|PATH.urdf", default_value = "lwr4")]
    robot: String,
    /// Surface orientations (constraint sets), default 12 (overrides the configuration
    /// file).
    #[arg(long)]
    orientations: Option<usize>,
    /// Demonstrations per orientation, default 15 (overrides the configuration file).
    #[arg(long)]
    repeats: Option<usize>,
    /// Sampling rate of the joint positions in Hz, 100 to 1000, default 100 (overrides
    /// the configuration file).
    #[arg(long, value_name = "HZ")]
    rate: Option<f64>,
    /// Residual task part: |A^+ b_res| = F |A^+ b_res + N pi|, default 0.03 (overrides the
    /// configuration file).
    #[arg(long, value_name = "F")]
    residual: Option<f64>,
    /// Standard deviation of the encoder noise in rad, default 1e-4 (overrides the
    /// configuration file).
    #[arg(long, value_name = "RAD")]
    encoder_noise: Option<f64>,
    /// Master seed; every demonstration draws from its own stream of it.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// A JSON file of DemonstrationConfig fields (missing fields take their defaults).
    #[arg(long, value_name = "FILE.json")]
    config: Option<PathBuf>,
    /// Output data set: `.npz` (numpy) or `.bin`.
    #[arg(long, value_name = "FILE.npz|FILE.bin")]
    out: PathBuf,
}

/// Arguments of `nullspace simulate wiping`.
#[derive(Debug, clap::Args)]
pub struct WipingArgs {
    /// The robot: `iiwa7`, `lwr4` (shipped models) or the path of a URDF file with 7
    /// limited revolute joints.
    #[arg(long, value_name = "iiwa7|lwr4|PATH.urdf", default_value = "iiwa7")]
    robot: String,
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
        Simulate::Demonstrations(args) => demonstrations(args),
        Simulate::Reaching(args) => reaching(args),
    }
}

/// A JSON configuration file, or the defaults.
fn read_config<T: serde::de::DeserializeOwned + Default>(
    path: Option<&PathBuf>,
) -> anyhow::Result<T> {
    match path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            serde_json::from_str::<T>(&text).with_context(|| format!("parsing {}", path.display()))
        }
        None => Ok(T::default()),
    }
}

fn thread_pool(threads: Option<usize>) -> anyhow::Result<rayon::ThreadPool> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        anyhow::ensure!(t > 0, "--threads must be at least 1");
        pool = pool.num_threads(t);
    }
    pool.build().context("building the thread pool")
}

/// A progress bar over `len` episodes on a terminal, hidden otherwise.
fn progress_bar(len: u64, message: &'static str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    if std::io::stderr().is_terminal() {
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} episodes (eta {eta})",
        ) {
            bar.set_style(style);
        }
        bar.set_message(message);
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}

fn wiping(args: WipingArgs) -> anyhow::Result<()> {
    let mut config: WipingConfig = read_config(args.config.as_ref())?;
    if let Some(p) = args.points {
        config.points = p;
    }
    if let Some(f) = args.noise {
        config.noise = f;
    }
    config.check().context("--points/--noise/--config")?;
    // Fail on a bad extension before spending time on the simulation.
    nullspace_data::Format::from_path(&args.out).context("--out")?;
    let chain = load_robot(&args.robot, None, None)?;
    let pool = thread_pool(args.threads)?;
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
    let bar = progress_bar(episodes, "wiping");
    let start = Instant::now();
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

fn demonstrations(args: DemonstrationArgs) -> anyhow::Result<()> {
    let mut config: DemonstrationConfig = read_config(args.config.as_ref())?;
    // Each flag overrides its field of the configuration file.
    config.orientations = args.orientations.unwrap_or(config.orientations);
    config.repeats = args.repeats.unwrap_or(config.repeats);
    config.rate = args.rate.unwrap_or(config.rate);
    config.residual = args.residual.unwrap_or(config.residual);
    config.encoder_noise = args.encoder_noise.unwrap_or(config.encoder_noise);
    config
        .check()
        .context("--orientations/--repeats/--rate/--residual/--encoder-noise/--config")?;
    nullspace_data::Format::from_path(&args.out).context("--out")?;
    // As for wiping: refuse a request whose arrays could not fit in memory (the longest
    // demonstration bounds the samples).
    const MAX_SAMPLES: usize = 10_000_000;
    let longest = (config.duration[1] * config.rate).ceil() as usize + 1;
    let demos = config
        .orientations
        .checked_mul(config.repeats)
        .filter(|d| d.checked_mul(longest).is_some_and(|n| n <= MAX_SAMPLES))
        .with_context(|| {
            format!(
                "--orientations {} x --repeats {} x up to {longest} samples is more than \
                 {MAX_SAMPLES} samples",
                config.orientations, config.repeats
            )
        })? as u64;
    let chain = load_robot(&args.robot, None, None)?;
    let pool = thread_pool(args.threads)?;
    let bar = progress_bar(demos, "demonstrations");
    let start = Instant::now();
    let sim = pool
        .install(|| {
            nullspace_sim::generate_demonstrations(&config, &chain, args.seed, &|| bar.inc(1))
        })
        .context("simulating")?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    nullspace_data::write(&args.out, &sim.dataset)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let r = &sim.report;
    let within = sim.demonstrations.iter().filter(|d| d.stats.max_surface_distance <= 5e-3).count();
    say!(
        "demonstrations: {} samples ({} demonstrations, {} orientations, {} Hz), acceptance \
         {:.1}% ({} attempts), residual {:.1}%, max distance to the surface {:.2} mm \
         ({within} within 5 mm), u error {:.1}%, {:.2} s -> {}",
        r.samples,
        r.demonstrations,
        sim.normals.len(),
        config.rate,
        100.0 * r.acceptance_rate,
        r.attempts,
        100.0 * r.residual_fraction,
        1e3 * r.max_surface_distance,
        100.0 * r.velocity_error,
        elapsed,
        args.out.display()
    );
    Ok(())
}

fn reaching(args: ReachingArgs) -> anyhow::Result<()> {
    let mut config: ReachingConfig = read_config(args.config.as_ref())?;
    config.demonstrations = args.demonstrations.unwrap_or(config.demonstrations);
    config.points = args.points.unwrap_or(config.points);
    config.noise = args.noise.unwrap_or(config.noise);
    config.check().context("--demonstrations/--points/--noise/--config")?;
    nullspace_data::Format::from_path(&args.out).context("--out")?;
    let chain = load_robot(&args.robot, None, None)?;
    let pool = thread_pool(args.threads)?;
    let start = Instant::now();
    let sim = pool
        .install(|| nullspace_sim::generate_reaching(&config, &chain, args.seed))
        .context("simulating")?;
    let elapsed = start.elapsed().as_secs_f64();
    nullspace_data::write(&args.out, &sim.dataset)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let d = &sim.dataset;
    let size = |m: Option<&nullspace_data::Matrix>| {
        m.map_or(0.0, |m| m.as_slice().iter().map(|v| v * v).sum::<f64>())
    };
    let ratio = (size(d.ts_u.as_ref()) / size(d.ns_u.as_ref()).max(f64::MIN_POSITIVE)).sqrt();
    let worst = sim
        .reaches
        .iter()
        .map(|r| r.final_distance / r.initial_distance.max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max);
    let attempts: usize = sim.reaches.iter().map(|r| r.attempts).sum();
    say!(
        "reaching: {} samples ({} demonstrations x {} points, {attempts} draws), \
         |ts_u| / |ns_u| = {ratio:.2}, distance left at the end at most {:.1}% of the start, \
         {elapsed:.2} s -> {}",
        d.len(),
        sim.reaches.len(),
        config.points,
        100.0 * worst,
        args.out.display()
    );
    Ok(())
}
