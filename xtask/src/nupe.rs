//! `cargo xtask reproduce-table2 --nupe-study`: how far LWCPL's nUPE goes below the
//! exact-recovery reference `pî = N pi` (issue 13, part 2).
//!
//! The reference is what a learner scores when it recovers exactly the null-space
//! component each sample shows and predicts nothing in the blocked directions. A model
//! can go below it only by inferring the blocked component `(I - N(x)) pi(x)` from other
//! states, where the constraint blocks other joint directions: through weaker shrinkage
//! (the ridge pulls each local model to the minimum-norm completion), wider or fewer
//! fields (each model sees more variation of `A(q)`), or a global model whose smoothness
//! carries information across the state space. Each setting runs the same trials.

use serde::Serialize;

use crate::common::{write_json, write_markdown, MeanStd};
use crate::table2::{milli, run_trials, table2_noise, Args, Learner, Protocol, Trial};
use nullspace_policy::PolicyModel;

/// One setting's LWCPL scores and their per-trial ratio to the reference.
#[derive(Debug, Serialize)]
struct StudyRow {
    varied: &'static str,
    learner: Learner,
    models: f64,
    nupe: MeanStd,
    ncpe: MeanStd,
    reference: MeanStd,
    /// `nUPE / nUPE(N pi)` of each trial, in trial order.
    ratios: Vec<f64>,
}

/// Median of a non-empty set of values.
fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The settings studied, each beside the tuned LWCPL (`Learner::default()`).
fn settings() -> Vec<(&'static str, Learner)> {
    let tuned = Learner::default();
    let mut out = vec![("tuned", tuned)];
    for ridge in [1e-3, 3e-3, 1e-2, 3e-2] {
        out.push(("ridge", Learner { ridge, ..tuned }));
    }
    for width in [0.8, 1.0, 1.5, 2.0, 3.0] {
        out.push(("width", Learner { ridge: 1e-2, width, ..tuned }));
    }
    out.push(("width and ridge", Learner { ridge: 1e-3, width: 1.5, ..tuned }));
    out.push(("fewer models", Learner { ridge: 1e-2, samples_per_model: 1000.0, ..tuned }));
    for (models, ridge) in [(100, 1e-3), (300, 1e-3), (300, 1e-2), (300, 1e-1), (600, 1e-3)] {
        out.push((
            "global RBF",
            Learner { model: PolicyModel::GlobalRbf, models: Some(models), ridge, ..tuned },
        ));
    }
    out
}

fn row(varied: &'static str, learner: Learner, trials: &[Trial]) -> StudyRow {
    let of = |f: &dyn Fn(&Trial) -> f64| MeanStd::of(&trials.iter().map(f).collect::<Vec<_>>());
    StudyRow {
        varied,
        learner,
        models: of(&|t| t.models as f64).mean,
        nupe: of(&|t| t.cpl.nupe),
        ncpe: of(&|t| t.cpl.ncpe),
        reference: of(&|t| t.nupe_null_space_only),
        ratios: trials.iter().map(|t| t.cpl.nupe / t.nupe_null_space_only).collect(),
    }
}

fn markdown(rows: &[StudyRow], protocol: Protocol, trials: usize) -> String {
    let mut md = format!(
        "## LWCPL's nUPE against the exact-recovery reference `pî = N pi`\n\nNc = 12, {} configurations x 12 orientations x {} points, {trials} trials (the same for every setting), noise U[2%, 20%]; units 1e-3. Ratio: nUPE / nUPE(`N pi`) per trial.\n\n| varied | model | ridge | width h | models | nUPE | nCPE | reference | ratio median | ratio min | trials below 1 |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        protocol.configs, protocol.points
    );
    for r in rows {
        let l = &r.learner;
        let below = r.ratios.iter().filter(|&&x| x < 1.0).count();
        let min = r.ratios.iter().copied().fold(f64::INFINITY, f64::min);
        md.push_str(&format!(
            "| {} | {} | {:e} | {} | {:.0} | {} | {} | {} | {:.3} | {:.3} | {below} of {} |\n",
            r.varied,
            l.model.name(),
            l.ridge,
            l.width,
            r.models,
            milli(r.nupe),
            milli(r.ncpe),
            milli(r.reference),
            median(&r.ratios),
            min,
            r.ratios.len(),
        ));
    }
    md
}

/// Runs the study and writes `table2_nupe.{json,md}` (`_quick` with `--quick`).
pub fn run(a: &Args) -> anyhow::Result<()> {
    let o = &a.options;
    let trials = a.trials.unwrap_or(if o.quick { 1 } else { 6 });
    let protocol = if o.quick { Protocol::quick() } else { Protocol { configs: 12, points: 150 } };
    let mut rows = Vec::new();
    for (varied, learner) in settings() {
        let out = run_trials(&[12], trials, table2_noise, protocol, learner, o.seed, varied)?;
        rows.push(row(varied, learner, &out));
    }
    let name = if o.quick { "table2_nupe_quick" } else { "table2_nupe" };
    write_json(&o.out, name, &rows)?;
    write_markdown(&o.out, name, &markdown(&rows, protocol, trials))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn median_of_odd_and_even_sets() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
