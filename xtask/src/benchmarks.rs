//! `cargo xtask reproduce-benchmarks`: the field's benchmarks (the CCL toolbox's 2-D toys
//! and a 3-link planar arm) with our defaults (cross-validated ridge, width and model
//! family) beside the wiping task's old tuned settings and the CCL toolbox's figures, and
//! the cost of the selection against one fit.

use std::time::Instant;

use anyhow::Context;
use cpu_time::ThreadTime;
use nullspace_constraints::{ConstraintMethod, ConstraintParams, GroupedConstraints};
use nullspace_data::Dataset;
use nullspace_eval::{policy_scores, PolicyTruth};
use nullspace_policy::{
    Candidate, CclWeighting, FieldParams, Policy, PolicyModel, PolicyParams, Projection,
    ReceptiveFields, SelectionParams,
};
use nullspace_sim::{generate_planar_arm, generate_toy, PlanarArmConfig, ToyConfig, ToyPolicy};
use rayon::prelude::*;
use serde::Serialize;

use crate::common::{derive_seed, progress, write_json, write_markdown, MeanStd, Options};

/// The CCL toolbox's best learner on the 2-D toys (nUPE, nCPE), measured under Octave on
/// files of the same description (issue "Defaults that hold beyond the wiping task").
const CCL_BEST: [(&str, f64, f64); 2] =
    [("linear", 7.6e-3, 1.3e-3), ("limit-cycle", 6.5e-3, 1.2e-3)];

/// Timings of the selection and of the plain fit; the fastest is reported.
const TIMINGS: usize = 3;

/// `f`'s last result, and its fastest wall-clock and thread CPU seconds over [`TIMINGS`]
/// runs. Both fits run on the calling thread (`parallel: false`), so its CPU time is
/// their whole work, without the time slices other jobs of the shared machine take.
fn timed<T>(mut f: impl FnMut() -> anyhow::Result<T>) -> anyhow::Result<(T, f64, f64)> {
    let (mut wall, mut cpu, mut out) = (f64::INFINITY, f64::INFINITY, None);
    for _ in 0..TIMINGS {
        let (t0, c0) = (Instant::now(), ThreadTime::try_now()?);
        out = Some(f()?);
        cpu = cpu.min(c0.try_elapsed()?.as_secs_f64());
        wall = wall.min(t0.elapsed().as_secs_f64());
    }
    Ok((out.context("no timing")?, wall, cpu))
}

/// One problem, one seed, one learner setting.
#[derive(Debug, Clone, Serialize)]
struct Run {
    problem: &'static str,
    method: &'static str,
    setting: &'static str,
    seed: u64,
    nupe: f64,
    ncpe: f64,
    /// What cross-validation chose (defaults only).
    chosen: Option<Candidate>,
    /// Seconds of the fit (selection included).
    seconds: f64,
    /// Thread CPU seconds of the same (defaults only).
    cpu_seconds: Option<f64>,
    /// The selection's thread CPU time over that of one plain fit with the chosen
    /// parameters.
    cost_ratio: Option<f64>,
}

/// A problem's training set, its test set, and the projection the learner fits through.
pub(crate) struct Problem {
    name: &'static str,
    method: &'static str,
    pub(crate) train: Dataset,
    test: Dataset,
    /// CPL: the learned projectors of the training samples.
    projectors: Option<nullspace_data::Stack>,
    /// The true projectors of the test samples (for nCPE).
    test_projectors: nullspace_data::Stack,
}

/// The true projectors `N_n` of every sample of `test`.
fn true_projectors(test: &Dataset) -> anyhow::Result<nullspace_data::Stack> {
    let truth = GroupedConstraints::from_lambdas(test.lambda.as_ref().context("lambda")?.view())?;
    Ok(truth.projectors(test.jacobian()?.view(), test.group.as_deref())?)
}

fn toy(policy: ToyPolicy, name: &'static str, seed: u64) -> anyhow::Result<Problem> {
    toy_with(&ToyConfig { policy, ..Default::default() }, name, seed)
}

/// A toy problem from `cfg` (the test set's noise-free targets score it).
pub(crate) fn toy_with(cfg: &ToyConfig, name: &'static str, seed: u64) -> anyhow::Result<Problem> {
    let test = generate_toy(cfg, derive_seed(seed, 2))?;
    Ok(Problem {
        name,
        method: "ccl",
        train: generate_toy(cfg, derive_seed(seed, 1))?,
        test_projectors: true_projectors(&test)?,
        test,
        projectors: None,
    })
}

fn planar(seed: u64, method: &'static str) -> anyhow::Result<Problem> {
    let train = generate_planar_arm(&PlanarArmConfig::default(), derive_seed(seed, 1))?;
    let test = generate_planar_arm(&PlanarArmConfig::default(), derive_seed(seed, 2))?;
    let projectors = if method == "cpl" {
        let params = ConstraintParams {
            method: ConstraintMethod::AlNewton,
            rows: Some(1),
            seed,
            ..Default::default()
        };
        let jac = train.jacobian()?.view();
        let learned =
            GroupedConstraints::learn(jac, train.u.view(), train.group.as_deref(), &params)?;
        Some(learned.projectors(jac, train.group.as_deref())?)
    } else {
        None
    };
    let test_projectors = true_projectors(&test)?;
    Ok(Problem { name: "planar-arm", method, train, test, projectors, test_projectors })
}

impl Problem {
    fn projection(&self) -> Projection<'_> {
        self.projectors.as_ref().map_or(Projection::Ccl, |p| Projection::Cpl(p.view()))
    }

    /// nUPE and nCPE of `policy` on the test set (true projectors).
    pub(crate) fn score(&self, policy: &Policy) -> anyhow::Result<(f64, f64)> {
        let pred = policy.predict(self.test.x.view())?;
        let t = PolicyTruth {
            pi: self.test.pi.as_ref().context("pi")?.view(),
            ns_u: self.test.ns_u.as_ref().context("ns_u")?.view(),
            projectors: Some(self.test_projectors.view()),
        };
        let s = policy_scores(&t, pred.as_ref())?;
        Ok((s.nupe, s.ncpe.context("ncpe")?))
    }

    /// The defaults: cross-validated selection; and its cost over one plain fit (fields
    /// and fit) with the chosen parameters. Each is timed [`TIMINGS`] times and the
    /// fastest kept: a fit of a toy takes a fraction of a millisecond, so a single
    /// timing on the shared machine is mostly the other jobs' noise. `uniform`: the same
    /// with CCL's samples counted equally (the toolbox's objective) instead of the
    /// default weights.
    fn defaults(&self, seed: u64, uniform: bool) -> anyhow::Result<Run> {
        let ccl_weighting =
            if uniform { CclWeighting::Uniform } else { SelectionParams::default().ccl_weighting };
        let (x, u) = (self.train.x.view(), self.train.u.view());
        let (fit, seconds, cpu) = timed(|| {
            Ok(SelectionParams { seed, ccl_weighting, ..Default::default() }.fit(
                x,
                u,
                self.projection(),
                self.train.group.as_deref(),
                &FieldParams::default(),
            )?)
        })?;
        let chosen = fit.policy.report().selection.as_ref().map(|s| *s.best());
        let plain = chosen
            .map(|c| -> anyhow::Result<f64> {
                let single = SelectionParams {
                    ridges: vec![c.ridge],
                    local_widths: if c.model == PolicyModel::LocalLinear {
                        vec![c.width]
                    } else {
                        vec![]
                    },
                    global_widths: if c.model == PolicyModel::GlobalRbf {
                        vec![c.width]
                    } else {
                        vec![]
                    },
                    ccl_weighting,
                    ..Default::default()
                };
                let fit =
                    || Ok(single.fit(x, u, self.projection(), None, &FieldParams::default())?);
                Ok(timed(fit)?.2)
            })
            .transpose()?;
        let (nupe, ncpe) = self.score(&fit.policy)?;
        Ok(Run {
            problem: self.name,
            method: self.method,
            setting: if uniform {
                "defaults, CCL samples unweighted"
            } else {
                "defaults (cross-validated)"
            },
            seed,
            nupe,
            ncpe,
            chosen,
            seconds,
            cpu_seconds: Some(cpu),
            cost_ratio: plain.map(|p| cpu / p),
        })
    }

    /// The wiping task's tuned settings, the defaults before cross-validation.
    fn tuned(&self, seed: u64) -> anyhow::Result<Run> {
        let ridge = if self.method == "cpl" {
            nullspace_policy::policy::DEFAULT_RIDGE_CPL
        } else {
            nullspace_policy::policy::DEFAULT_RIDGE_CCL
        };
        let t0 = Instant::now();
        let fields = ReceptiveFields::allocate(self.train.x.view(), &FieldParams::default())?;
        let fit = PolicyParams { ridge, ..Default::default() }.fit(
            self.train.x.view(),
            self.train.u.view(),
            self.projection(),
            &fields,
        )?;
        let seconds = t0.elapsed().as_secs_f64();
        let (nupe, ncpe) = self.score(&fit.policy)?;
        Ok(Run {
            problem: self.name,
            method: self.method,
            setting: "wiping-tuned (old defaults)",
            seed,
            nupe,
            ncpe,
            chosen: None,
            seconds,
            cpu_seconds: None,
            cost_ratio: None,
        })
    }
}

/// One row of the summary: a problem, method and setting over the seeds.
#[derive(Debug, Serialize)]
struct Row {
    problem: &'static str,
    method: &'static str,
    setting: &'static str,
    nupe: MeanStd,
    ncpe: MeanStd,
    cost_ratio: Option<MeanStd>,
    seconds: MeanStd,
}

pub fn run(o: &Options) -> anyhow::Result<()> {
    let seeds: Vec<u64> =
        (0..if o.quick { 2 } else { 10 }).map(|k| derive_seed(o.seed, 500 + k)).collect();
    let jobs: Vec<(usize, u64)> = (0..4).flat_map(|p| seeds.iter().map(move |&s| (p, s))).collect();
    let bar = progress(jobs.len() as u64, "benchmarks");
    let runs: Vec<Vec<Run>> = jobs
        .par_iter()
        .map(|&(p, seed)| {
            let problem = match p {
                0 => toy(ToyPolicy::Linear, "linear", seed),
                1 => toy(ToyPolicy::LimitCycle, "limit-cycle", seed),
                2 => planar(seed, "ccl"),
                _ => planar(seed, "cpl"),
            }?;
            let mut out = vec![problem.defaults(seed, false)?];
            if problem.method == "ccl" {
                out.push(problem.defaults(seed, true)?);
            }
            out.push(problem.tuned(seed)?);
            bar.inc(1);
            Ok(out)
        })
        .collect::<anyhow::Result<_>>()?;
    bar.finish_and_clear();
    let runs: Vec<Run> = runs.into_iter().flatten().collect();
    let mut rows = Vec::new();
    for key in runs.iter().map(|r| (r.problem, r.method, r.setting)) {
        if rows.iter().any(|r: &Row| (r.problem, r.method, r.setting) == key) {
            continue;
        }
        let these: Vec<&Run> =
            runs.iter().filter(|r| (r.problem, r.method, r.setting) == key).collect();
        let of =
            |f: &dyn Fn(&Run) -> f64| MeanStd::of(&these.iter().map(|r| f(r)).collect::<Vec<_>>());
        let ratios: Vec<f64> = these.iter().filter_map(|r| r.cost_ratio).collect();
        rows.push(Row {
            problem: key.0,
            method: key.1,
            setting: key.2,
            nupe: of(&|r| r.nupe),
            ncpe: of(&|r| r.ncpe),
            cost_ratio: (!ratios.is_empty()).then(|| MeanStd::of(&ratios)),
            seconds: of(&|r| r.seconds),
        });
    }
    let mut md = format!(
        "## The field's benchmarks with our defaults\n\n{} seeds per problem (test sets of their own seeds); mean ± std. CCL 2-D toys: 500 training and 500 test samples, noise 0.01, one random 1-D constraint per sample, LWCCL (`--method ccl`). Planar arm: 20 trajectories x 40 points, one task-space constraint direction per trajectory; CPL through constraints learned per trajectory (AL-Newton, 1 row). Defaults: CCL's samples weighted by |u|² (`CclWeighting::SquaredNorm`; the unweighted rows count them equally, as the CCL toolbox and the paper do); seconds are the fastest of {} wall-clock timings of the selection (the final fit included), and the cost is its fastest thread CPU time over that of {} plain fits (fields and fit) with the chosen parameters (CPU time: on the shared machine wall clock counts other jobs' time slices against the longer timings only).\n\n| problem | method | setting | nUPE | nCPE | seconds per fit | selection cost / one fit | CCL toolbox best (nUPE / nCPE) |\n|---|---|---|---|---|---|---|---|\n",
        seeds.len(),
        TIMINGS,
        TIMINGS
    );
    for r in &rows {
        let ccl = CCL_BEST
            .iter()
            .find(|c| c.0 == r.problem)
            .map_or("".to_string(), |c| format!("{:.1e} / {:.1e}", c.1, c.2));
        md.push_str(&format!(
            "| {} | {} | {} | {:.2e} ± {:.1e} | {:.2e} ± {:.1e} | {:.4} | {} | {} |\n",
            r.problem,
            r.method,
            r.setting,
            r.nupe.mean,
            r.nupe.std,
            r.ncpe.mean,
            r.ncpe.std,
            r.seconds.mean,
            r.cost_ratio.map_or("".into(), |c| format!("{:.1} ± {:.1}", c.mean, c.std)),
            ccl
        ));
    }
    let name = if o.quick { "benchmarks_quick" } else { "benchmarks" };
    write_json(&o.out, name, &rows)?;
    write_json(&o.out, &format!("{name}_runs"), &runs)?;
    let path = write_markdown(&o.out, name, &md)?;
    print!("{md}");
    println!("wrote {}", path.display());
    Ok(())
}
