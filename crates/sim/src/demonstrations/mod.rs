//! Demonstrations like a person's (paper Section V-C, SPEC section 8): the LWR 4 moved
//! by hand over tilted surfaces, recorded as sampled joint positions.
//!
//! # Model
//! For demonstration `(g, k)` on the plane of orientation `g`, with the person's drifting
//! radius `r(t)`, rate `w(t)` and centre `c(t)` (smooth random signals, seeded), the hand
//! commands
//!
//! `qdot = A^+ (b + b_res) + N pi`, `b = -K te`,
//!
//! `pi` eq. 20-23 at `x = [q; p_ts(c(t))]` with the momentary `r(t)`, `w(t)`; `b` keeps the
//! tool in contact (as in the wiping simulator) and `b_res(t)` is the residual task part, a
//! smooth random direction scaled so that `|A^+ b_res| = F |A^+ b_res + N pi|`. The motion
//! is integrated finely (Runge-Kutta 4), the joints are sampled at `rate` with encoder
//! noise, and `u` is differenced from the samples and their time stamps
//! ([`nullspace_data::differentiate`], as `nullspace import` does): a recording has no
//! velocity of its own.
//!
//! # Reference
//! Armesto et al., ICRA 2017, Section V-C; SPEC sections 8 and 12.

mod config;
mod record;
mod signal;
pub(crate) use signal::SmoothSignal;

use nullspace_data::{Dataset, Matrix, Metadata, Stack};
use nullspace_kinematics::Chain;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use config::DemonstrationConfig;
use record::{attempt, rms_ratio, Accepted, DemoContext, Recording};

use crate::episode::{kinematics, Context, JointLimits, Workspace};
use crate::generate::{surface_normals, RejectionCounts};
use crate::linalg::DOF;
use crate::policy::{WipingPolicy, STATE_DIM};
use crate::rng::{stream, Domain};
use crate::surface::{lambda, Surface, CONSTRAINT_ROWS, TASK_ROWS};
use crate::{Error, Rejection};

/// Measured quality of one accepted demonstration (at the true, noise-free states).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DemonstrationStats {
    /// Largest `|n^T (p_ee - p_s)|` (m): how far the tool left the surface.
    pub max_surface_distance: f64,
    /// Largest tilt `max(|n^T x_ee|, |n^T y_ee|)`.
    pub max_tilt: f64,
    /// Largest `| |p_ee - c(t)| - r(t) | / r(t)`.
    pub max_radius_error: f64,
    /// Mean distance of the tip from the momentary centre (m).
    pub mean_radius: f64,
    /// Unwrapped angle (rad) the tip swept about the (moving) centre.
    pub swept_angle: f64,
    /// Smallest `sigma_min([A; J_xy])`.
    pub min_singular_value: f64,
    /// Smallest distance of a joint to its position limit (rad).
    pub min_limit_distance: f64,
    /// Measured relative size of the residual, `rms |A^+ b_res| / rms |A^+ b_res + N pi|`
    /// over the recorded samples.
    pub residual_fraction: f64,
}

impl DemonstrationStats {
    fn empty() -> Self {
        Self {
            max_surface_distance: 0.0,
            max_tilt: 0.0,
            max_radius_error: 0.0,
            mean_radius: 0.0,
            swept_angle: 0.0,
            min_singular_value: f64::INFINITY,
            min_limit_distance: f64::INFINITY,
            residual_fraction: 0.0,
        }
    }
}

/// One accepted demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    /// Surface orientation (constraint set, the data set's `group`).
    pub orientation: usize,
    /// Index of the demonstration within its orientation.
    pub repeat: usize,
    /// Starts drawn until one was accepted.
    pub attempts: usize,
    /// The orientation's surface (shared by its demonstrations).
    pub surface: Surface,
    /// Index of the first sample in the data set.
    pub first_sample: usize,
    /// Number of samples.
    pub samples: usize,
    /// Drawn length (s); the last sample is at `(samples - 1) / rate`.
    pub duration: f64,
    /// True tip positions `p_ee` (base frame) at the samples.
    pub tip_path: Vec<[f64; 3]>,
    /// The person's momentary wiping centre `c(t)` (base frame) at the samples.
    pub centre_path: Vec<[f64; 3]>,
    /// The person's momentary radius `r(t)` (m) at the samples.
    pub radius_path: Vec<f64>,
    /// Quality of the demonstration.
    pub stats: DemonstrationStats,
    /// Why each rejected attempt was rejected, in order.
    pub rejections: Vec<Rejection>,
}

/// Acceptance and quality over all demonstrations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemonstrationReport {
    /// Accepted demonstrations (`orientations x repeats`).
    pub demonstrations: usize,
    /// Starts drawn in total.
    pub attempts: usize,
    /// `demonstrations / attempts`.
    pub acceptance_rate: f64,
    /// Rejected attempts by reason.
    pub rejections: RejectionCounts,
    /// Samples in the data set.
    pub samples: usize,
    /// Largest distance of the tool from its surface (m).
    pub max_surface_distance: f64,
    /// Largest tilt.
    pub max_tilt: f64,
    /// Measured residual size over the whole data set,
    /// `rms |A^+ b_res| / rms |A^+ b_res + N pi|`.
    pub residual_fraction: f64,
    /// `rms |u - (ts_u + ns_u)| / rms |u|`: how far the differenced `u` is from the
    /// commanded velocity at the recorded states (encoder noise and truncation).
    pub velocity_error: f64,
}

/// The output of [`generate_demonstrations`].
#[derive(Debug, Clone)]
pub struct Demonstrations {
    /// All samples, orientation after orientation, demonstration after demonstration:
    /// `t` (from 0 in each demonstration), `x = [q; p_ts]` at the encoder readings, `u`
    /// differenced, `jacobian` at the readings, `group` = orientation, ground truth
    /// `pi`, `ns_u = N pi`, `ts_u = A^+ (b + b_res)` at the recorded states, `lambda`.
    pub dataset: Dataset,
    /// `A^+ b_res` at the recorded states, `(N, 7)`: the residual part of `ts_u`.
    pub residual: Matrix,
    /// Accepted demonstrations in data-set order.
    pub demonstrations: Vec<Demonstration>,
    /// Unit normal of each orientation.
    pub normals: Vec<[f64; 3]>,
    /// Acceptance and quality summary.
    pub report: DemonstrationReport,
}

/// Generates `config.orientations x config.repeats` person-like demonstrations with
/// `chain` (7 revolute joints with limits, e.g. [`Chain::lwr4`]).
///
/// Orientation `g`'s normal is drawn as [`surface_normals`] draws it (the same normals as
/// the wiping simulator's for the same seed and cone); its plane passes through the tip
/// at `config.start_nominal`. Each demonstration draws a start, settles it onto the
/// plane (so the places differ), and records a drifting, noisy wipe of its own length.
/// Demonstrations run in parallel on the current rayon pool, each from its own seed
/// stream, so the result does not depend on the thread count. `progress` is called once
/// per finished demonstration (from worker threads).
///
/// # Requirements
/// A valid `config` ([`DemonstrationConfig::check`]) whose start range lies inside the
/// chain's joint limits minus the margin.
///
/// # Errors
/// [`Error::InvalidDemonstrationConfig`], [`Error::UnsuitableRobot`],
/// [`Error::InvalidRequest`] when `orientations x repeats` overflows,
/// [`Error::DemonstrationFailed`] when a demonstration finds no acceptable start in
/// `config.max_attempts` draws.
///
/// # Example
/// ```
/// use nullspace_sim::{generate_demonstrations, DemonstrationConfig};
///
/// let config = DemonstrationConfig {
///     orientations: 2, repeats: 2, duration: [1.0, 1.5], residual: 0.05,
///     ..DemonstrationConfig::default()
/// };
/// let demos = generate_demonstrations(&config, &nullspace_kinematics::Chain::lwr4(), 1, &|| {})?;
/// assert_eq!(demos.demonstrations.len(), 4);
/// assert_eq!(demos.dataset.x.cols(), 9);
/// // Lengths differ; the residual has the asked size.
/// assert_ne!(demos.demonstrations[0].samples, demos.demonstrations[1].samples);
/// assert!((demos.report.residual_fraction - 0.05).abs() < 1e-9);
/// # Ok::<(), nullspace_sim::Error>(())
/// ```
pub fn generate_demonstrations(
    config: &DemonstrationConfig,
    chain: &Chain,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<Demonstrations, Error> {
    config.check()?;
    let wiping = config.wiping();
    let limits = JointLimits::of(chain)?;
    for i in 0..DOF {
        let (lo, hi) = limits.start_interval(&wiping, i);
        if lo > hi {
            return Err(Error::InvalidDemonstrationConfig {
                field: "start_nominal",
                value: format!("{:?}", config.start_nominal),
                reason: "the start range of a joint lies outside its limits minus the margin",
            });
        }
    }
    let total =
        config.orientations.checked_mul(config.repeats).ok_or_else(|| Error::InvalidRequest {
            what: "repeats",
            value: config.repeats.to_string(),
            reason: "orientations x repeats overflows the demonstration count",
        })?;
    let normals = surface_normals(&wiping, config.orientations, seed)?;
    let ctx = DemoContext {
        config,
        wiping: Context {
            config: &wiping,
            policy: WipingPolicy::new(&wiping)?,
            chain,
            limits,
            seed,
        },
    };
    let mut ws = Workspace::new(0);
    let point = kinematics(&ctx.wiping, &config.start_nominal, &mut ws)?.position;
    let surfaces: Vec<Surface> = normals.iter().map(|&normal| Surface { normal, point }).collect();
    let results: Vec<Result<(Demonstration, Recording), Error>> = (0..total)
        .into_par_iter()
        .map_init(
            || Workspace::new(0),
            |ws, e| {
                let (g, k) = (e / config.repeats, e % config.repeats);
                let r = run(&ctx, g, k, surfaces[g], ws);
                progress();
                r
            },
        )
        .collect();
    let mut demos = Vec::with_capacity(total);
    let mut recordings = Vec::with_capacity(total);
    for r in results {
        let (d, rec) = r?;
        demos.push(d);
        recordings.push(rec);
    }
    assemble(config, seed, normals, demos, &recordings)
}

fn run(
    ctx: &DemoContext<'_>,
    orientation: usize,
    repeat: usize,
    surface: Surface,
    ws: &mut Workspace,
) -> Result<(Demonstration, Recording), Error> {
    let mut rng = stream(ctx.wiping.seed, Domain::Demonstration, orientation as u64, repeat as u64);
    let mut rejections = Vec::new();
    for n in 0..ctx.config.max_attempts {
        match attempt(ctx, surface, &mut rng, ws)? {
            Ok(Accepted { surface, duration, mut recording, stats }) => {
                let demo = Demonstration {
                    orientation,
                    repeat,
                    attempts: n + 1,
                    surface,
                    first_sample: 0,
                    samples: recording.t.len(),
                    duration,
                    tip_path: std::mem::take(&mut recording.tip),
                    centre_path: std::mem::take(&mut recording.centre),
                    radius_path: std::mem::take(&mut recording.radius),
                    stats,
                    rejections,
                };
                return Ok((demo, recording));
            }
            Err(why) => rejections.push(why),
        }
    }
    Err(Error::DemonstrationFailed {
        orientation,
        repeat,
        attempts: ctx.config.max_attempts,
        last: rejections.last().copied().unwrap_or(Rejection::SettleFailed),
    })
}

fn concat(parts: &[Recording], pick: impl Fn(&Recording) -> &Vec<f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(parts.iter().map(|s| pick(s).len()).sum());
    for s in parts {
        out.extend_from_slice(pick(s));
    }
    out
}

fn assemble(
    config: &DemonstrationConfig,
    seed: u64,
    normals: Vec<[f64; 3]>,
    mut demos: Vec<Demonstration>,
    recordings: &[Recording],
) -> Result<Demonstrations, Error> {
    let n = recordings.iter().map(|r| r.t.len()).sum::<usize>();
    let mut group = Vec::with_capacity(n);
    let mut first = 0;
    for d in &mut demos {
        d.first_sample = first;
        first += d.samples;
        group.extend(std::iter::repeat_n(d.orientation as i64, d.samples));
    }
    let mut lambdas = Vec::with_capacity(normals.len() * CONSTRAINT_ROWS * TASK_ROWS);
    for nrm in &normals {
        for row in lambda(*nrm) {
            lambdas.extend_from_slice(&row);
        }
    }
    let mut meta =
        Metadata::new(format!("nullspace-sim {} demonstrations", env!("CARGO_PKG_VERSION")));
    meta.seed = Some(seed);
    meta.config = Some(serde_json::to_string(config)?);
    let u = concat(recordings, |r| &r.u);
    let ns_u = concat(recordings, |r| &r.ns_u);
    let ts_u = concat(recordings, |r| &r.ts_u);
    let residual = concat(recordings, |r| &r.residual);
    let residual_fraction = rms_ratio(&residual, &ns_u);
    let (mut err, mut size) = (0.0, 0.0);
    for ((u, w), v) in u.iter().zip(&ns_u).zip(&ts_u) {
        err += (u - w - v) * (u - w - v);
        size += u * u;
    }
    let velocity_error = if size > 0.0 { (err / size).sqrt() } else { 0.0 };
    let dataset = Dataset {
        x: Matrix::new(n, STATE_DIM, concat(recordings, |r| &r.x))?,
        u: Matrix::new(n, DOF, u)?,
        jacobian: Some(Stack::new(n, TASK_ROWS, DOF, concat(recordings, |r| &r.jacobian))?),
        t: Some(concat(recordings, |r| &r.t)),
        group: Some(group),
        pi: Some(Matrix::new(n, DOF, concat(recordings, |r| &r.pi))?),
        ns_u: Some(Matrix::new(n, DOF, ns_u)?),
        lambda: Some(Stack::new(normals.len(), CONSTRAINT_ROWS, TASK_ROWS, lambdas)?),
        u_obs: None,
        ts_u: Some(Matrix::new(n, DOF, ts_u)?),
        pi_hat: None,
        meta,
    };
    dataset.validate()?;
    let mut rejections = RejectionCounts::default();
    let mut attempts = 0;
    for d in &demos {
        attempts += d.attempts;
        d.rejections.iter().for_each(|r| rejections.add(*r));
    }
    let report = DemonstrationReport {
        demonstrations: demos.len(),
        attempts,
        acceptance_rate: demos.len() as f64 / attempts.max(1) as f64,
        rejections,
        samples: n,
        max_surface_distance: demos
            .iter()
            .map(|d| d.stats.max_surface_distance)
            .fold(0.0, f64::max),
        max_tilt: demos.iter().map(|d| d.stats.max_tilt).fold(0.0, f64::max),
        residual_fraction,
        velocity_error,
    };
    Ok(Demonstrations {
        dataset,
        residual: Matrix::new(n, DOF, residual)?,
        demonstrations: demos,
        normals,
        report,
    })
}
