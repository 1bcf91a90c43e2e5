//! Fig. 3: constraint-learning errors against the number of constraint rows `s`.
//!
//! The constraint acts on the end effector directly (Section V-B): `Lambda_s` is `s` rows
//! of the identity in the 9-D frame space `[p; x_axis; y_axis]`, in the order
//! `p_x, p_y, p_z, x_y, x_z, y_z` (position first, then three rotational rows; the
//! components of one axis alone have rank 2 because `x . dx = 0`). States, Jacobians and
//! the unconstrained policy come from the wiping simulator; the observations are
//! `u = N_s pi` with `N_s = I - A_s^+ A_s`, `A_s = Lambda_s J`. For each `s = 1..6` every
//! method learns `Lambda` from all samples (several random initialisations) and we report
//! log10 nPPE, log10 nPOE and log10 of the constraint-space error `2E / tr(M)`.
//!
//! `--quick`: 5 configurations and 2 initialisations (spherical LM: 1).

use anyhow::Context;
use faer::{Mat, MatRef};
use nullspace_constraints::{
    ConstraintMethod, ConstraintModel, ConstraintParams, Problem, ProjectorWorkspace,
};
use plotters::prelude::*;
use rayon::prelude::*;
use serde::Serialize;

use crate::common::{
    derive_seed, progress, write_atomic, write_json, write_markdown, MeanStd, Options,
};
use crate::plot::{plot_err, swatch};
use crate::table1::{errors, Set};

/// Frame-space rows constrained first to last.
const ROWS: [usize; 6] = [0, 1, 2, 4, 5, 8];

/// One fit: method, rows, log10 nPPE, log10 nPOE, log10 constraint-space error, near-zero
/// eigenvalues of M in the solved space, whether the report calls the subspace unique.
type FitResult = (ConstraintMethod, usize, f64, f64, f64, usize, bool);

#[derive(Debug, Serialize)]
struct Point {
    method: String,
    rows: usize,
    log10_nppe: MeanStd,
    log10_npoe: MeanStd,
    log10_constraint_error: MeanStd,
    /// Near-zero eigenvalues of M (relative to G) in the solved space.
    near_zero_eigenvalues: usize,
    /// Every fit's report calls the subspace unique (`identifiability.unique`); the figure
    /// marks the other points with a cross.
    identifiable: bool,
}

pub fn run(o: &Options) -> anyhow::Result<()> {
    let (configs, inits): (usize, usize) = if o.quick { (5, 2) } else { (25, 5) };
    let config = nullspace_sim::WipingConfig::default();
    let sim =
        nullspace_sim::generate(&config, configs, 1, o.seed).context("simulating the states")?;
    let ds = &sim.dataset;
    let (t, q, n) = (ds.jacobian()?.rows(), ds.jacobian()?.cols(), ds.len());
    let pi = ds.pi.as_ref().context("simulated data without pi")?.as_slice();
    let jac = ds.jacobian()?.as_slice();
    // observations under each end-effector constraint
    let data: Vec<(usize, Vec<f64>)> =
        (1..=ROWS.len()).map(|s| Ok((s, observations(ds, s)?))).collect::<anyhow::Result<_>>()?;
    let tasks: Vec<(ConstraintMethod, usize, usize)> = ConstraintMethod::ALL
        .iter()
        .flat_map(|&m| {
            let k = if m == ConstraintMethod::SphericalLm { inits.div_ceil(2) } else { inits };
            (1..=ROWS.len()).flat_map(move |s| (0..k).map(move |i| (m, s, i)))
        })
        .collect();
    let bar = progress(tasks.len() as u64, "fig 3 fits");
    let results: Vec<FitResult> = tasks
        .par_iter()
        .map(|&(method, s, i)| -> anyhow::Result<FitResult> {
            let u = &data[s - 1].1;
            let problem =
                Problem::from_row_major(t, q, jac, u, method == ConstraintMethod::SphericalLm)?;
            let params = ConstraintParams {
                method,
                rows: Some(s),
                seed: derive_seed(o.seed, (s * 100 + i) as u64),
                ..Default::default()
            };
            let fitted = params.fit(&problem)?;
            let set = Set { jacobians: jac, u, pi, ns_u: u, n };
            let (nppe, npoe) = errors(&fitted.model, &set, t, q)?;
            bar.inc(1);
            let l = |x: f64| x.max(1e-300).log10();
            Ok((
                method,
                s,
                l(nppe),
                l(npoe),
                l(fitted.report.normalised_error.max(0.0)),
                fitted.report.identifiability.near_zero_solved,
                fitted.report.identifiability.unique,
            ))
        })
        .collect::<anyhow::Result<_>>()?;
    bar.finish_and_clear();

    let mut points = Vec::new();
    for method in ConstraintMethod::ALL {
        for s in 1..=ROWS.len() {
            let mine: Vec<_> = results.iter().filter(|r| r.0 == method && r.1 == s).collect();
            let col = |f: &dyn Fn(&FitResult) -> f64| mine.iter().map(|r| f(r)).collect::<Vec<_>>();
            points.push(Point {
                method: method.name().to_owned(),
                rows: s,
                log10_nppe: MeanStd::of(&col(&|r| r.2)),
                log10_npoe: MeanStd::of(&col(&|r| r.3)),
                log10_constraint_error: MeanStd::of(&col(&|r| r.4)),
                near_zero_eigenvalues: mine.first().map_or(0, |r| r.5),
                identifiable: mine.iter().all(|r| r.6),
            });
        }
    }
    write_json(&o.out, "fig3", &points)?;
    let mut md = format!(
        "# Fig. 3: errors against constraint rows s (end-effector constraint)\n\n{configs} configurations x {} points ({n} samples), rows p_x, p_y, p_z, x_y, x_z, y_z of the frame space; {inits} initialisations (spherical LM {}). Seed {}.\n\nIdentifiable: the fit report's verdict (`identifiability.unique`): at most s near-zero eigenvalues of M relative to the reach G (the generalised problem M x = e G x), and J u not round-off. The figure marks the other points with a cross.\n\n| method | s | log10 nPPE | log10 nPOE | log10 2E/tr(M) | near-zero eigenvalues of M (rel. G) | identifiable |\n|---|---|---|---|---|---|---|\n",
        config.points,
        inits.div_ceil(2),
        o.seed
    );
    for p in &points {
        md.push_str(&format!(
            "| {} | {} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.2} ± {:.2} | {} | {} |\n",
            p.method,
            p.rows,
            p.log10_nppe.mean,
            p.log10_nppe.std,
            p.log10_npoe.mean,
            p.log10_npoe.std,
            p.log10_constraint_error.mean,
            p.log10_constraint_error.std,
            p.near_zero_eigenvalues,
            if p.identifiable { "yes" } else { "**no**" }
        ));
    }
    write_markdown(&o.out, "fig3", &md)?;
    let svg = plot(&points)?;
    write_atomic(&o.out.join("fig3.svg"), svg.as_bytes())?;
    Ok(())
}

/// `u = N_s pi` for every sample of `ds` under the first `s` rows of [`ROWS`].
fn observations(ds: &nullspace_data::Dataset, s: usize) -> anyhow::Result<Vec<f64>> {
    let (t, q, n) = (ds.jacobian()?.rows(), ds.jacobian()?.cols(), ds.len());
    let pi = ds.pi.as_ref().context("simulated data without pi")?.as_slice();
    let jac = ds.jacobian()?.as_slice();
    let lam = Mat::from_fn(s, t, |i, j| if j == ROWS[i] { 1.0 } else { 0.0 });
    let truth = ConstraintModel::new(lam)?;
    let mut ws = ProjectorWorkspace::new();
    let mut u = vec![0.0; n * q];
    for k in 0..n {
        let j = MatRef::from_row_major_slice(&jac[k * t * q..(k + 1) * t * q], t, q);
        truth.project_into(j, &pi[k * q..(k + 1) * q], &mut u[k * q..(k + 1) * q], &mut ws)?;
    }
    Ok(u)
}

fn plot(points: &[Point]) -> anyhow::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let lo = points
            .iter()
            .map(|p| p.log10_nppe.mean.min(p.log10_npoe.mean))
            .fold(0.0f64, f64::min)
            .floor()
            - 1.0;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Fig. 3: log10 nPPE (solid) and nPOE (dashed) vs rows s; x = not identifiable",
                ("sans-serif", 18),
            )
            .margin(15)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(0.5f64..6.5f64, lo..0.0f64)
            .map_err(plot_err)?;
        chart.configure_mesh().x_desc("s").y_desc("log10 error").draw().map_err(plot_err)?;
        let colors = [RED, BLUE, GREEN];
        for (method, color) in ConstraintMethod::ALL.iter().zip(colors) {
            let mine: Vec<&Point> = points.iter().filter(|p| p.method == method.name()).collect();
            let nppe: Vec<(f64, f64)> =
                mine.iter().map(|p| (p.rows as f64, p.log10_nppe.mean)).collect();
            let npoe: Vec<(f64, f64)> =
                mine.iter().map(|p| (p.rows as f64, p.log10_npoe.mean)).collect();
            chart
                .draw_series(LineSeries::new(nppe.clone(), color.stroke_width(2)))
                .map_err(plot_err)?
                .label(method.name())
                .legend(swatch(color.into(), 20));
            // identifiable points filled, the others crossed
            chart
                .draw_series(
                    mine.iter()
                        .zip(&nppe)
                        .filter(|(p, _)| p.identifiable)
                        .map(|(_, &xy)| Circle::new(xy, 4, color.filled())),
                )
                .map_err(plot_err)?;
            chart
                .draw_series(
                    mine.iter()
                        .zip(&nppe)
                        .filter(|(p, _)| !p.identifiable)
                        .map(|(_, &xy)| Cross::new(xy, 6, color.stroke_width(2))),
                )
                .map_err(plot_err)?;
            chart
                .draw_series(DashedLineSeries::new(npoe, 6, 4, color.stroke_width(1)))
                .map_err(plot_err)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE)
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four end-effector rows leave a direction that the wiping motions reach only at about
    /// 1e-10 of the strongest: the whitened solve alone stops near log10 nPPE -18, the
    /// refinement in task coordinates (see `nullspace_constraints`' `refine`) takes both
    /// solvers to round-off.
    #[test]
    fn weakly_reached_rows_are_refined_to_round_off() -> anyhow::Result<()> {
        let sim = nullspace_sim::generate(&nullspace_sim::WipingConfig::default(), 5, 1, 1)?;
        let ds = &sim.dataset;
        let (t, q, n) = (ds.jacobian()?.rows(), ds.jacobian()?.cols(), ds.len());
        let jac = ds.jacobian()?.as_slice();
        let pi = ds.pi.as_ref().context("pi")?.as_slice();
        let u = observations(ds, 4)?;
        let problem = Problem::from_row_major(t, q, jac, &u, false)?;
        for method in [ConstraintMethod::AlNewton, ConstraintMethod::Eigen] {
            let params = ConstraintParams { method, rows: Some(4), ..Default::default() };
            let fitted = params.fit(&problem)?;
            let r = &fitted.report;
            assert!(r.identifiability.unique, "{method:?}: {}", r.identifiability.note);
            assert!(r.identifiability.weakest_reach < 1e-8, "{}", r.identifiability.weakest_reach);
            assert!(r.refinement_steps > 0, "{method:?} was not refined");
            let set = Set { jacobians: jac, u: &u, pi, ns_u: &u, n };
            let (nppe, _) = errors(&fitted.model, &set, t, q)?;
            assert!(nppe.log10() < -25.0, "{method:?}: log10 nPPE = {}", nppe.log10());
        }
        Ok(())
    }
}
