//! Many episodes in parallel, assembled into a [`Dataset`].

use nullspace_data::{Dataset, Matrix, Metadata, Stack};
use nullspace_kinematics::Chain;
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::WipingConfig;
use crate::episode::{run_episode, Context, Episode, JointLimits, Rejection, Samples, Workspace};
use crate::linalg::{norm3, normalized, surface_basis, DOF};
use crate::policy::{WipingPolicy, STATE_DIM};
use crate::rng::{stream, Domain};
use crate::surface::{lambda, CONSTRAINT_ROWS, TASK_ROWS};
use crate::Error;

/// Rejected attempts by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RejectionCounts {
    /// [`Rejection::SettleFailed`].
    pub settle_failed: usize,
    /// [`Rejection::StartNearLimits`].
    pub start_near_limits: usize,
    /// [`Rejection::JointLimit`].
    pub joint_limit: usize,
    /// [`Rejection::VelocityLimit`].
    pub velocity_limit: usize,
    /// [`Rejection::NearSingularity`].
    pub near_singularity: usize,
    /// [`Rejection::TaskError`].
    pub task_error: usize,
    /// [`Rejection::OffCircle`].
    pub off_circle: usize,
    /// [`Rejection::NotSweeping`].
    pub not_sweeping: usize,
}

impl RejectionCounts {
    pub(crate) fn add(&mut self, r: Rejection) {
        match r {
            Rejection::SettleFailed => self.settle_failed += 1,
            Rejection::StartNearLimits => self.start_near_limits += 1,
            Rejection::JointLimit => self.joint_limit += 1,
            Rejection::VelocityLimit => self.velocity_limit += 1,
            Rejection::NearSingularity => self.near_singularity += 1,
            Rejection::TaskError => self.task_error += 1,
            Rejection::OffCircle => self.off_circle += 1,
            Rejection::NotSweeping => self.not_sweeping += 1,
        }
    }
}

/// Summary of a generation run: acceptance and the worst trajectory quality.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Accepted episodes (= configurations x constraint sets).
    pub episodes: usize,
    /// Starts drawn in total.
    pub attempts: usize,
    /// `episodes / attempts`.
    pub acceptance_rate: f64,
    /// Rejected attempts by reason.
    pub rejections: RejectionCounts,
    /// Samples in the data set.
    pub samples: usize,
    /// Largest `|n^T (p_ee - p_s)|` over all samples (m).
    pub max_surface_distance: f64,
    /// Largest tilt `|n^T x_ee|`, `|n^T y_ee|` over all samples.
    pub max_tilt: f64,
    /// Largest relative radius error `| |p_ee - c| - r | / r` over all samples.
    pub max_radius_error: f64,
    /// Smallest `sigma_min([A; J_xy])` over all samples.
    pub min_singular_value: f64,
    /// Smallest distance of a joint to its position limit over all samples (rad).
    pub min_limit_distance: f64,
}

/// The output of [`generate`]: the data set, the episodes behind it and a report.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// Samples of all episodes, episode after episode (group-major: all configurations
    /// of set 0, then set 1, ...).
    pub dataset: Dataset,
    /// Accepted episodes in data-set order.
    pub episodes: Vec<Episode>,
    /// Unit surface normal `n_g` of each constraint set.
    pub normals: Vec<[f64; 3]>,
    /// Acceptance and quality summary.
    pub report: Report,
}

/// The normals [`generate`] uses: `constraints` unit vectors drawn uniformly on the
/// spherical cap of half-angle `config.cone_half_angle` around `config.nominal_normal`,
/// set `g` from its own stream of `seed`.
///
/// # Errors
/// [`Error::InvalidConfig`] if the configuration is invalid.
pub fn surface_normals(
    config: &WipingConfig,
    constraints: usize,
    seed: u64,
) -> Result<Vec<[f64; 3]>, Error> {
    config.check()?;
    let nominal = config.unit_nominal_normal();
    let (e1, e2) = surface_basis(nominal);
    let cos_max = config.cone_half_angle.cos();
    Ok((0..constraints)
        .map(|g| {
            let mut rng = stream(seed, Domain::Normal, g as u64, 0);
            // Uniform on the cap: cos(theta) uniform in [cos(alpha), 1].
            let c: f64 = if cos_max < 1.0 { rng.random_range(cos_max..=1.0) } else { 1.0 };
            let s = (1.0 - c * c).max(0.0).sqrt();
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let (sp, cp) = phi.sin_cos();
            let v = [0, 1, 2].map(|k| c * nominal[k] + s * (cp * e1[k] + sp * e2[k]));
            normalized(v)
        })
        .collect())
}

/// Generates `configs` episodes under each of `constraints` surface orientations with the
/// shipped iiwa 7 model: `configs x constraints x config.points` samples.
///
/// "Configurations x constraints" means: `constraints` constraint sets (one random
/// normal each, [`surface_normals`]), and under each set `configs` episodes whose start
/// configurations are the same random draws `c = 0..configs` in every set (when
/// `config.share_configurations`; a start rejected under one surface is redrawn for that
/// episode only). Table I of the paper is `generate(&cfg, 100, 4, seed)`, Table II
/// `generate(&cfg, 25, nc, seed)`.
///
/// Episodes run in parallel on the current rayon pool; each draws from its own stream of
/// `seed`, so the result is bit-identical whatever the number of threads.
///
/// # Requirements
/// A valid `config` ([`WipingConfig::check`]) whose start range lies inside the joint
/// limits minus the margin; `configs >= 1`, `constraints >= 1`.
///
/// # Errors
/// [`Error::InvalidConfig`], [`Error::InvalidRequest`] for zero counts,
/// [`Error::EpisodeFailed`] if an episode finds no acceptable start in
/// `config.max_attempts` draws.
pub fn generate(
    config: &WipingConfig,
    configs: usize,
    constraints: usize,
    seed: u64,
) -> Result<Simulation, Error> {
    let normals = surface_normals(config, constraints, seed)?;
    generate_with(config, &Chain::iiwa7(), &normals, configs, seed, &|| {})
}

/// [`generate`] with explicit surface normals (one constraint set each, e.g. an unseen
/// orientation for testing), an explicit robot chain (7 revolute joints with limits) and
/// a progress callback called once per finished episode (from worker threads).
///
/// # Errors
/// As [`generate`]; [`Error::InvalidRequest`] for a zero or non-finite normal,
/// [`Error::UnsuitableRobot`] for a chain without 7 limited revolute joints.
pub fn generate_with(
    config: &WipingConfig,
    chain: &Chain,
    normals: &[[f64; 3]],
    configs: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<Simulation, Error> {
    config.check()?;
    if configs == 0 {
        return Err(Error::InvalidRequest {
            what: "configs",
            value: "0".into(),
            reason: "need at least one start configuration per constraint set",
        });
    }
    if normals.is_empty() {
        return Err(Error::InvalidRequest {
            what: "constraints",
            value: "0".into(),
            reason: "need at least one constraint set",
        });
    }
    let mut units = Vec::with_capacity(normals.len());
    for n in normals {
        let len = norm3(*n);
        if !(len.is_finite() && len > 1e-9) {
            return Err(Error::InvalidRequest {
                what: "normals",
                value: format!("{n:?}"),
                reason: "a normal must be finite and non-zero",
            });
        }
        units.push(normalized(*n));
    }
    let limits = JointLimits::of(chain)?;
    for i in 0..DOF {
        let (lo, hi) = limits.start_interval(config, i);
        if lo > hi {
            return Err(Error::InvalidConfig {
                field: "start_nominal",
                value: format!("{:?}", config.start_nominal),
                reason: "the start range of a joint lies outside its limits minus the margin",
            });
        }
    }
    let ctx = Context { config, policy: WipingPolicy::new(config)?, chain, limits, seed };
    // `configs` comes straight from the command line: an overflowing product is a bad
    // request, not an arithmetic panic.
    let total = configs.checked_mul(units.len()).ok_or_else(|| Error::InvalidRequest {
        what: "configs",
        value: configs.to_string(),
        reason: "configs x constraints overflows the sample count",
    })?;
    let results: Vec<Result<(Episode, Samples), Error>> = (0..total)
        .into_par_iter()
        .map_init(
            || Workspace::new(config.points),
            |ws, e| {
                let (g, c) = (e / configs, e % configs);
                let r = run_episode(&ctx, g, c, units[g], ws);
                progress();
                r
            },
        )
        .collect();
    let mut episodes = Vec::with_capacity(total);
    let mut samples = Vec::with_capacity(total);
    for r in results {
        let (e, s) = r?;
        episodes.push(e);
        samples.push(s);
    }
    assemble(config, seed, units, episodes, samples)
}

fn concat(parts: &[Samples], pick: impl Fn(&Samples) -> &Vec<f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(parts.iter().map(|s| pick(s).len()).sum());
    for s in parts {
        out.extend_from_slice(pick(s));
    }
    out
}

fn assemble(
    config: &WipingConfig,
    seed: u64,
    normals: Vec<[f64; 3]>,
    mut episodes: Vec<Episode>,
    samples: Vec<Samples>,
) -> Result<Simulation, Error> {
    let n = samples.iter().map(|s| s.tip.len()).sum::<usize>();
    let mut group = Vec::with_capacity(n);
    let mut first = 0;
    for (e, s) in episodes.iter_mut().zip(&samples) {
        e.first_sample = first;
        first += s.tip.len();
        group.extend(std::iter::repeat_n(e.group as i64, s.tip.len()));
    }
    let mut lambdas = Vec::with_capacity(normals.len() * CONSTRAINT_ROWS * TASK_ROWS);
    for nrm in &normals {
        for row in lambda(*nrm) {
            lambdas.extend_from_slice(&row);
        }
    }
    let mut meta = Metadata::new(format!("nullspace-sim {}", env!("CARGO_PKG_VERSION")));
    meta.seed = Some(seed);
    meta.config = Some(serde_json::to_string(config)?);
    let dataset = Dataset {
        x: Matrix::new(n, STATE_DIM, concat(&samples, |s| &s.x))?,
        u: Matrix::new(n, DOF, concat(&samples, |s| &s.u))?,
        jacobian: Some(Stack::new(n, TASK_ROWS, DOF, concat(&samples, |s| &s.jacobian))?),
        t: None,
        group: Some(group),
        pi: Some(Matrix::new(n, DOF, concat(&samples, |s| &s.pi))?),
        ns_u: Some(Matrix::new(n, DOF, concat(&samples, |s| &s.ns_u))?),
        lambda: Some(Stack::new(normals.len(), CONSTRAINT_ROWS, TASK_ROWS, lambdas)?),
        u_obs: Some(Matrix::new(n, DOF, concat(&samples, |s| &s.u_obs))?),
        ts_u: Some(Matrix::new(n, DOF, concat(&samples, |s| &s.ts_u))?),
        pi_hat: None,
        meta,
    };
    dataset.validate()?;
    let mut rejections = RejectionCounts::default();
    let mut attempts = 0;
    for e in &episodes {
        attempts += e.attempts;
        e.rejections.iter().for_each(|r| rejections.add(*r));
    }
    let fold = |f: fn(&Episode) -> f64, init: f64, op: fn(f64, f64) -> f64| {
        episodes.iter().map(f).fold(init, op)
    };
    let report = Report {
        episodes: episodes.len(),
        attempts,
        acceptance_rate: episodes.len() as f64 / attempts.max(1) as f64,
        rejections,
        samples: n,
        max_surface_distance: fold(|e| e.stats.max_surface_distance, 0.0, f64::max),
        max_tilt: fold(|e| e.stats.max_tilt, 0.0, f64::max),
        max_radius_error: fold(|e| e.stats.max_radius_error, 0.0, f64::max),
        min_singular_value: fold(|e| e.stats.min_singular_value, f64::INFINITY, f64::min),
        min_limit_distance: fold(|e| e.stats.min_limit_distance, f64::INFINITY, f64::min),
    };
    Ok(Simulation { dataset, episodes, normals, report })
}
