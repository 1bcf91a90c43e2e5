//! CCL's sample weights against the noise model (issue 15): `CclWeighting::SquaredNorm`
//! is the inverse variance of a sample's residual when the noise is additive (a fixed
//! level, as in the CCL toolbox's toys), and not when it is proportional to the policy (the
//! wiping simulator's model, `pi_i + noise |pi_i| z`, then projected). Both weightings on
//! both noise models, on the same data:
//!
//! - the CCL toys (500 + 500 samples; `ToyNoise::Additive` 0.01 on `u`, as the toolbox's
//!   toys have it, or `ToyNoise::Proportional` to `pi` before the constraint), each fitted
//!   by the default selection with either weighting;
//! - the wiping task (Table II's protocol, its first trials per Nc, the tuned LWCCL with
//!   either weighting).

use nullspace_policy::{CclWeighting, FieldParams, Projection, SelectionParams};
use nullspace_sim::{ToyConfig, ToyNoise, ToyPolicy};
use rayon::prelude::*;
use serde::Serialize;

use crate::benchmarks::{toy_with, Problem};
use crate::common::{derive_seed, progress, write_json, write_markdown, MeanStd, Options};
use crate::table2::{run_trials, table2_noise, Learner, Protocol};

/// How the toys' training actions are made noisy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
enum Noise {
    /// `u = N pi + sigma z`: every sample's noise has the same level.
    Additive(f64),
    /// `u = N (pi + sigma |pi| z)` componentwise: noise proportional to the policy.
    Proportional(f64),
}

impl Noise {
    fn label(self) -> String {
        match self {
            Noise::Additive(s) => format!("additive {s}"),
            Noise::Proportional(s) => format!("proportional {}%", s * 100.0),
        }
    }
}

const NOISES: [Noise; 3] =
    [Noise::Additive(0.01), Noise::Proportional(0.1), Noise::Proportional(0.2)];
const WEIGHTINGS: [CclWeighting; 2] = [CclWeighting::Uniform, CclWeighting::SquaredNorm];

#[derive(Debug, Serialize)]
struct Row {
    problem: String,
    noise: String,
    weighting: CclWeighting,
    nupe: MeanStd,
    ncpe: MeanStd,
    /// Seeds (or trials) on which this weighting's nUPE is below the other's.
    better: usize,
    cases: usize,
}

/// The toy problem with `noise` in its training actions (its test set is scored on the
/// noise-free targets).
fn noisy_problem(policy: ToyPolicy, noise: Noise, seed: u64) -> anyhow::Result<Problem> {
    let (noise, noise_model) = match noise {
        Noise::Additive(s) => (s, ToyNoise::Additive),
        Noise::Proportional(s) => (s, ToyNoise::Proportional),
    };
    toy_with(&ToyConfig { policy, noise, noise_model, ..Default::default() }, "toy", seed)
}

fn toy_rows(seeds: &[u64]) -> anyhow::Result<Vec<Row>> {
    let problems = [(ToyPolicy::Linear, "linear toy"), (ToyPolicy::LimitCycle, "limit-cycle toy")];
    let jobs: Vec<(usize, usize, u64)> = (0..problems.len())
        .flat_map(|p| (0..NOISES.len()).flat_map(move |k| seeds.iter().map(move |&s| (p, k, s))))
        .collect();
    let bar = progress(jobs.len() as u64, "toys");
    // per job: (nUPE, nCPE) for each weighting
    let scores: Vec<[(f64, f64); 2]> = jobs
        .par_iter()
        .map(|&(p, k, seed)| -> anyhow::Result<[(f64, f64); 2]> {
            let problem = noisy_problem(problems[p].0, NOISES[k], seed)?;
            let mut out = [(0.0, 0.0); 2];
            for (slot, &w) in out.iter_mut().zip(&WEIGHTINGS) {
                let fit = SelectionParams { seed, ccl_weighting: w, ..Default::default() }.fit(
                    problem.train.x.view(),
                    problem.train.u.view(),
                    Projection::Ccl,
                    None,
                    &FieldParams::default(),
                )?;
                *slot = problem.score(&fit.policy)?;
            }
            bar.inc(1);
            Ok(out)
        })
        .collect::<anyhow::Result<_>>()?;
    bar.finish_and_clear();
    let mut rows = Vec::new();
    for (p, &(_, name)) in problems.iter().enumerate() {
        for (k, noise) in NOISES.iter().enumerate() {
            let these: Vec<&[(f64, f64); 2]> = jobs
                .iter()
                .zip(&scores)
                .filter(|(j, _)| j.0 == p && j.1 == k)
                .map(|(_, s)| s)
                .collect();
            rows.extend(rows_of(name, &noise.label(), &these));
        }
    }
    Ok(rows)
}

/// One row per weighting from paired scores (index 0 Uniform, 1 SquaredNorm).
fn rows_of(problem: &str, noise: &str, these: &[&[(f64, f64); 2]]) -> Vec<Row> {
    (0..2)
        .map(|w| Row {
            problem: problem.to_owned(),
            noise: noise.to_owned(),
            weighting: WEIGHTINGS[w],
            nupe: MeanStd::of(&these.iter().map(|s| s[w].0).collect::<Vec<_>>()),
            ncpe: MeanStd::of(&these.iter().map(|s| s[w].1).collect::<Vec<_>>()),
            better: these.iter().filter(|s| s[w].0 < s[1 - w].0).count(),
            cases: these.len(),
        })
        .collect()
}

fn wiping_rows(trials: usize, protocol: Protocol, seed: u64) -> anyhow::Result<Vec<Row>> {
    let ncs = [8, 12, 20];
    let mut per_weighting = Vec::new();
    for w in WEIGHTINGS {
        let learner = Learner { ccl_weighting: w, ..Learner::default() };
        let label = format!("wiping {w:?}");
        per_weighting.push(run_trials(
            &ncs,
            trials,
            table2_noise,
            protocol,
            learner,
            seed,
            &label,
        )?);
    }
    let mut rows = Vec::new();
    for nc in ncs {
        let paired: Vec<[(f64, f64); 2]> = per_weighting[0]
            .iter()
            .zip(&per_weighting[1])
            .filter(|(a, _)| a.nc == nc)
            .map(|(a, b)| [(a.ccl.nupe, a.ccl.ncpe), (b.ccl.nupe, b.ccl.ncpe)])
            .collect();
        let refs: Vec<&[(f64, f64); 2]> = paired.iter().collect();
        let name = format!("wiping, LWCCL tuned, Nc = {nc}");
        rows.extend(rows_of(&name, "proportional 2-20% (the simulator's)", &refs));
    }
    Ok(rows)
}

/// `cargo xtask reproduce-weighting`.
pub fn run(o: &Options) -> anyhow::Result<()> {
    let (seeds, trials, protocol) =
        if o.quick { (2, 1, Protocol::quick()) } else { (10, 5, Protocol::paper()) };
    let seeds: Vec<u64> = (0..seeds).map(|k| derive_seed(o.seed, 900 + k)).collect();
    let mut rows = toy_rows(&seeds)?;
    rows.extend(wiping_rows(trials, protocol, o.seed)?);
    write_json(&o.out, "weighting", &rows)?;
    let mut md = format!(
        "## CCL's sample weights against the noise model\n\n`CclWeighting::Uniform` (the paper's and the CCL toolbox's objective) against `SquaredNorm` (samples weighted by |u|², the selection's default). Toys: {} seeds, the default selection with either weighting, noise-free data with the noise added as the row says. Wiping: Table II's first {trials} trials per Nc (seed {}), the tuned LWCCL (ridge 1, h = 0.6) with either weighting. \"lower nUPE\": cases where this weighting's nUPE is below the other's.\n\n| problem | noise | weighting | nUPE | nCPE | lower nUPE |\n|---|---|---|---|---|---|\n",
        seeds.len(),
        o.seed
    );
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {:?} | {:.3e} ± {:.1e} | {:.3e} ± {:.1e} | {} of {} |\n",
            r.problem,
            r.noise,
            r.weighting,
            r.nupe.mean,
            r.nupe.std,
            r.ncpe.mean,
            r.ncpe.std,
            r.better,
            r.cases
        ));
    }
    write_markdown(&o.out, "weighting", &md)?;
    Ok(())
}
