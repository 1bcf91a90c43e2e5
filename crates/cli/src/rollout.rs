//! `nullspace rollout`: runs a learned policy in closed loop under the true surface from
//! the starts of the recordings in a data file (paper Section V-C, Fig. 9; an addition to
//! SPEC section 12).
//!
//! A start is the first sample of each recording: sample 0, and every sample whose time
//! stamp `t` does not increase (the demonstrations and several imported files restart
//! their clocks) or whose group changes. Each rollout integrates
//! `qdot = A^+ b + N̂(q) pî(x)` with the policy file's `pî`, the constraint file's `N̂` of
//! the start's group and the true surface: `--normal`, or the file's own `lambda` (the
//! normal is the first three entries of `Lambda(n)`'s first row), through the start's tip.

use std::path::PathBuf;

use anyhow::{bail, Context};
use faer::MatRef;
use nullspace_constraints::{GroupedConstraints, ProjectorWorkspace};
use nullspace_data::Dataset;
use nullspace_kinematics::{Chain, Jacobians};
use nullspace_policy::Policy;
use nullspace_sim::{
    path_metrics, rollout, LearnedController, PathMetrics, RolloutConfig, RolloutStart, DOF,
    STATE_DIM, TASK_ROWS,
};
use rayon::prelude::*;
use serde::Serialize;

/// Arguments of `nullspace rollout`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    chain: crate::fk::ChainArgs,
    /// Policy file written by `nullspace learn-policy` (state `x = [q; p_ts]`, 9 wide).
    #[arg(long, value_name = "POLICY.bin")]
    policy: PathBuf,
    /// Learned constraints written by `nullspace learn-constraint` (frame Jacobian rows).
    #[arg(long, value_name = "MODEL.json")]
    constraints: PathBuf,
    /// Data file whose recordings give the starts (`x`, optional `t`, `group`, `lambda`).
    #[arg(long, value_name = "FILE.npz")]
    data: PathBuf,
    /// Only the starts of this group (constraint set).
    #[arg(long)]
    group: Option<i64>,
    /// The true surface's unit outward normal (base frame), when the file has no `lambda`.
    #[arg(long, value_name = "nx,ny,nz", allow_hyphen_values = true, value_delimiter = ',')]
    normal: Option<Vec<f64>>,
    /// Length of each rollout (s).
    #[arg(long, default_value_t = RolloutConfig::default().duration)]
    duration: f64,
    /// Integration step (s).
    #[arg(long, default_value_t = RolloutConfig::default().step)]
    step: f64,
    /// Output JSON: `{"rollouts": [{"surface_distance", "swept_angle", "radius", ...}]}`.
    #[arg(long, value_name = "ROLLOUTS.json")]
    out: PathBuf,
}

/// One rollout and the recording that starts at the same sample.
#[derive(Debug, Serialize)]
struct Row {
    start_sample: usize,
    group: i64,
    surface_distance: f64,
    swept_angle: f64,
    radius: f64,
    duration: f64,
    stopped: Option<String>,
    /// The same three for the recording itself (about its own centre path).
    recording: PathMetrics,
}

#[derive(Debug, Serialize)]
struct Output {
    rollouts: Vec<Row>,
}

/// First sample of each recording: 0, a non-increasing stamp, or a change of group.
fn starts(data: &Dataset) -> Vec<usize> {
    (0..data.len())
        .filter(|&i| {
            i == 0
                || data.t.as_ref().is_some_and(|t| t[i] <= t[i - 1])
                || data.group_of(i) != data.group_of(i - 1)
        })
        .collect()
}

/// The true normal of group `g`: `--normal`, else the file's `Lambda(n)`.
fn normal_of(args: &Args, data: &Dataset, g: i64) -> anyhow::Result<[f64; 3]> {
    if let Some(n) = &args.normal {
        let [a, b, c] = n[..] else { bail!("--normal needs three values, found {}", n.len()) };
        let len = (a * a + b * b + c * c).sqrt();
        anyhow::ensure!(len.is_finite() && len > 0.0, "--normal {a},{b},{c} has no direction");
        return Ok([a / len, b / len, c / len]);
    }
    let Some(l) = data.lambda_of(g) else {
        bail!(
            "{}: no true surface for group {g}: pass --normal nx,ny,nz or a file with `lambda`",
            args.data.display()
        )
    };
    let n = [l[0], l[1], l[2]];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    anyhow::ensure!(
        (len - 1.0).abs() < 1e-6,
        "{}: `lambda` of group {g} is not a surface constraint blkdiag(n^T, n^T, n^T); pass --normal",
        args.data.display()
    );
    Ok(n)
}

/// The recording's own distance, swept angle and radius, from `x` and the kinematics.
fn recording_metrics(
    chain: &Chain,
    data: &Dataset,
    rows: std::ops::Range<usize>,
    start: &RolloutStart,
) -> anyhow::Result<PathMetrics> {
    let mut jac = Jacobians::new(DOF);
    let (mut tip, mut centre) = (Vec::new(), Vec::new());
    for i in rows {
        let x = data.x.row(i);
        chain.jacobians_into(&x[..DOF], &mut jac)?;
        let pose = jac.pose();
        let p = pose.position;
        tip.push(p);
        centre.push(
            [0, 1, 2]
                .map(|k| p[k] + x[DOF] * pose.rotation[k][0] + x[DOF + 1] * pose.rotation[k][1]),
        );
    }
    Ok(path_metrics(&tip, &centre, &start.surface)?)
}

/// Runs `nullspace rollout`.
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::check_output(&args.out, &args.data, "json")?;
    let chain = args.chain.load()?;
    let policy =
        Policy::load(&args.policy).with_context(|| format!("reading {}", args.policy.display()))?;
    let text = std::fs::read_to_string(&args.constraints)
        .with_context(|| format!("reading {}", args.constraints.display()))?;
    let constraints = GroupedConstraints::from_json(&text)
        .with_context(|| args.constraints.display().to_string())?;
    let data = nullspace_data::read(&args.data)
        .with_context(|| format!("reading {}", args.data.display()))?;
    anyhow::ensure!(
        data.state_dim() == STATE_DIM && chain.dof() == DOF,
        "{}: rollouts need x = [q; p_ts] ({STATE_DIM} columns) and a {DOF}-joint robot; found {} columns and {} joints",
        args.data.display(),
        data.state_dim(),
        chain.dof()
    );
    anyhow::ensure!(
        policy.state_dim() == STATE_DIM && policy.action_dim() == DOF,
        "{}: the policy maps {} states to {} actions; rollouts need {STATE_DIM} to {DOF}",
        args.policy.display(),
        policy.state_dim(),
        policy.action_dim()
    );
    let config = RolloutConfig { duration: args.duration, step: args.step, ..Default::default() };
    config.check()?;
    let all = starts(&data);
    let mut jobs = Vec::new();
    for (k, &s) in all.iter().enumerate() {
        let g = data.group_of(s);
        if args.group.is_some_and(|want| want != g) {
            continue;
        }
        let end = all.get(k + 1).copied().unwrap_or(data.len());
        let model = constraints.model_of(g).with_context(|| {
            format!("{}: no learned constraint for group {g}", args.constraints.display())
        })?;
        anyhow::ensure!(
            model.lambda().ncols() == TASK_ROWS,
            "{}: group {g} was learned from {}-row Jacobians; rollouts use the {TASK_ROWS}-row frame Jacobian",
            args.constraints.display(),
            model.lambda().ncols()
        );
        let normal = normal_of(&args, &data, g)?;
        let start = RolloutStart::from_state(&chain, data.x.row(s), normal, None)
            .with_context(|| format!("start at sample {s}"))?;
        jobs.push((s, end, g, model, start));
    }
    if jobs.is_empty() {
        bail!("{}: no recording starts in group {:?}", args.data.display(), args.group);
    }
    // Every rollout's result first, then the first error in start order (rayon's collect
    // into a `Result` keeps whichever error a thread meets first).
    let rows: Vec<anyhow::Result<Row>> = jobs
        .par_iter()
        .map(|(s, end, g, model, start)| {
            // One workspace per rollout, not one per step.
            let ws = std::cell::RefCell::new(ProjectorWorkspace::new());
            let controller = LearnedController {
                policy: |x: &[f64], out: &mut [f64]| policy.predict_into(x, out),
                projector: |j: MatRef<'_, f64>, v: &[f64], out: &mut [f64]| {
                    model.project_into(j, v, out, &mut ws.borrow_mut())
                },
            };
            let r = rollout(&chain, start, &controller, &config)
                .with_context(|| format!("rollout from sample {s}"))?;
            Ok(Row {
                start_sample: *s,
                group: *g,
                surface_distance: r.metrics.surface_distance,
                swept_angle: r.metrics.swept_angle,
                radius: r.metrics.radius,
                duration: r.t.last().copied().unwrap_or(0.0),
                stopped: r.stopped.map(|s| s.to_string()),
                recording: recording_metrics(&chain, &data, *s..*end, start)?,
            })
        })
        .collect();
    let rows = rows.into_iter().collect::<anyhow::Result<Vec<Row>>>()?;
    let tau = std::f64::consts::TAU;
    for r in &rows {
        say!(
            "start {} (group {}): {:.1} s, surface distance {:.2} mm, swept {:.2} rev, radius {:.1} mm{}; its recording: {:.2} mm, {:.2} rev, {:.1} mm",
            r.start_sample,
            r.group,
            r.duration,
            1e3 * r.surface_distance,
            r.swept_angle / tau,
            1e3 * r.radius,
            r.stopped.as_ref().map_or(String::new(), |s| format!(", stopped: {s}")),
            1e3 * r.recording.surface_distance,
            r.recording.swept_angle / tau,
            1e3 * r.recording.radius,
        );
    }
    let n = rows.len();
    let contact = rows.iter().filter(|r| r.surface_distance <= 5e-3).count();
    let sweeping = rows.iter().filter(|r| r.swept_angle.abs() >= tau).count();
    let mut text = serde_json::to_string_pretty(&Output { rollouts: rows })?;
    text.push('\n');
    nullspace_data::write_bytes_atomic(&args.out, text.as_bytes())?;
    say!(
        "wrote {}: {n} rollouts of {} s; within 5 mm of the surface: {contact}/{n}, at least one revolution: {sweeping}/{n}",
        args.out.display(),
        config.duration
    );
    Ok(())
}
