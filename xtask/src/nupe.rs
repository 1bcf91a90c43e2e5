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
//!
//! One setting is built for the variation of `N(q)`: LWCPL in two layers ([`WideLayer`]).
//! Wide fields see the blocked joint directions turn across many states, so their models
//! can estimate part of the blocked component, at the price of a coarse fit of what is
//! observed; the tuned fields then fit what the wide layer leaves of each `u`. The tuned
//! layer's ridge pulls its models toward the wide layer's instead of toward zero.

use faer::{Mat, MatRef};
use nullspace_data::StackRef;
use nullspace_policy::{
    Policy, PolicyModel, PolicyParams, Projection, ReceptiveFields, WeightTable,
};
use serde::Serialize;

use crate::common::{write_json, write_markdown, MeanStd};
use crate::table2::{milli, run_trials, table2_noise, Args, Learner, Protocol, Trial};

/// The first layer of a two-layer LWCPL: local models on wide fields.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WideLayer {
    /// Width h (standard deviations) of the wide fields.
    pub width: f64,
    /// Relative ridge of the wide models.
    pub ridge: f64,
}

/// The second layer's settings and the fields it shares with the trial's other fits.
pub struct Fine<'a> {
    pub learner: Learner,
    pub fields: &'a ReceptiveFields,
    pub table: &'a WeightTable,
}

/// A fitted two-layer policy: `pî = pî_wide + pî_fine`.
pub struct Layers {
    wide: Policy,
    fine: Policy,
}

impl WideLayer {
    /// Fits the wide layer on `(x, u)` through the projectors `N̂_n`, then the fine layer
    /// on the residuals `u_n - N̂_n pî_wide(x_n)`.
    pub fn fit(
        &self,
        x: MatRef<'_, f64>,
        u: MatRef<'_, f64>,
        projectors: StackRef<'_>,
        fine: Fine<'_>,
        seed: u64,
    ) -> anyhow::Result<Layers> {
        let wide_fields = Learner { width: self.width, ..fine.learner }.field_params(seed);
        let wide_fields = ReceptiveFields::allocate(x, &wide_fields)?;
        let cpl = |ridge| PolicyParams { ridge, ..Default::default() };
        let wide = cpl(self.ridge).fit(x, u, Projection::Cpl(projectors), &wide_fields)?.policy;
        let seen = nullspace_eval::project(projectors, wide.predict(x)?.as_ref())?;
        let residual = u - &seen;
        let fine = cpl(fine.learner.ridge)
            .fit_with_weights(
                x,
                residual.as_ref(),
                Projection::Cpl(projectors),
                fine.fields,
                fine.table,
            )?
            .policy;
        Ok(Layers { wide, fine })
    }
}

impl Layers {
    /// `pî(x)` of every row of `x`.
    pub fn predict(&self, x: MatRef<'_, f64>) -> anyhow::Result<Mat<f64>> {
        Ok(self.wide.predict(x)? + self.fine.predict(x)?)
    }
}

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
    for (width, ridge) in
        [(1.0, 1e-2), (1.2, 1e-2), (1.5, 1e-2), (2.0, 1e-2), (1.5, 3e-3), (1.5, 1e-1)]
    {
        let wide_layer = Some(WideLayer { width, ridge });
        out.push(("two layers", Learner { wide_layer, ..tuned }));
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
            match l.wide_layer {
                Some(w) =>
                    format!("h = {} at ridge {:e}, then {}", w.width, w.ridge, l.model.name()),
                None => l.model.name().to_string(),
            },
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
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nullspace_data::Stack;
    use rand::{Rng, SeedableRng};

    /// A 2-D problem whose single blocked direction turns from sample to sample.
    fn turning_constraint(n: usize) -> (Mat<f64>, Mat<f64>, Stack) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let x = Mat::from_fn(n, 2, |_, _| rng.random_range(-1.0..1.0));
        let mut projectors = Stack::zeros(n, 2, 2);
        let mut u = Mat::zeros(n, 2);
        for i in 0..n {
            let angle: f64 = rng.random_range(0.0..std::f64::consts::PI);
            let a = [angle.cos(), angle.sin()];
            let pi = [1.0 + x[(i, 1)], -x[(i, 0)]];
            let p = projectors.matrix_mut(i);
            for r in 0..2 {
                for c in 0..2 {
                    p[r * 2 + c] = f64::from(u8::from(r == c)) - a[r] * a[c];
                }
            }
            for r in 0..2 {
                u[(i, r)] = p[r * 2] * pi[0] + p[r * 2 + 1] * pi[1];
            }
        }
        (x, u, projectors)
    }

    /// `sum_n ||u_n - N_n pî(x_n)||^2`.
    fn projected_residual(u: &Mat<f64>, projectors: &Stack, prediction: &Mat<f64>) -> f64 {
        (0..u.nrows())
            .map(|n| {
                let p = projectors.matrix(n);
                (0..2)
                    .map(|r| {
                        let fit = p[r * 2] * prediction[(n, 0)] + p[r * 2 + 1] * prediction[(n, 1)];
                        (u[(n, r)] - fit).powi(2)
                    })
                    .sum::<f64>()
            })
            .sum()
    }

    #[test]
    fn two_layers_reduce_to_the_fine_fit_without_a_wide_layer_and_improve_on_the_wide_one() {
        let (x, u, projectors) = turning_constraint(400);
        let learner = Learner { samples_per_model: 40.0, ..Learner::default() };
        let fields = ReceptiveFields::allocate(x.as_ref(), &learner.field_params(1)).unwrap();
        let table = fields.weights(x.as_ref()).unwrap();
        let fine = || Fine { learner, fields: &fields, table: &table };
        let cpl = Projection::Cpl(projectors.view());
        let alone = PolicyParams { ridge: learner.ridge, ..Default::default() }
            .fit_with_weights(x.as_ref(), u.as_ref(), cpl, &fields, &table)
            .unwrap()
            .policy
            .predict(x.as_ref())
            .unwrap();
        // A wide layer shrunk to nothing leaves the fine fit as it is.
        let none = WideLayer { width: 1.5, ridge: 1e12 };
        let layers = none.fit(x.as_ref(), u.as_ref(), projectors.view(), fine(), 1).unwrap();
        let diff = (layers.predict(x.as_ref()).unwrap() - &alone).norm_l2() / alone.norm_l2();
        assert!(diff < 1e-6, "relative difference {diff:e}");
        // A real wide layer: the fine layer fits what it leaves.
        let wide = WideLayer { width: 1.5, ridge: 1e-2 };
        let layers = wide.fit(x.as_ref(), u.as_ref(), projectors.view(), fine(), 1).unwrap();
        let wide_only = layers.wide.predict(x.as_ref()).unwrap();
        let both = layers.predict(x.as_ref()).unwrap();
        let (e_wide, e_both) = (
            projected_residual(&u, &projectors, &wide_only),
            projected_residual(&u, &projectors, &both),
        );
        assert!(e_both < 0.5 * e_wide, "wide {e_wide:e}, both {e_both:e}");
    }

    #[test]
    fn median_of_odd_and_even_sets() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
