//! `cargo xtask reproduce-demonstrations`: the paper's real-robot experiment (Section V-C,
//! Fig. 7-9) on person-like demonstrations (SPEC section 8).
//!
//! # Protocol
//! 1. `nullspace_sim::generate_demonstrations` on the LWR 4: 12 orientations x 15
//!    demonstrations (4 x 3 with `--quick`), with residual task parts of 1%, 3% and 10%
//!    of `|u|`, the same seed for all three (the same people, places and surfaces).
//! 2. Fig. 8: AL-Newton learns `Lambda` (3 rows) of every orientation from its samples'
//!    `jacobian` and differenced `u`; log10 nPPE per orientation (eq. 7, normalised by
//!    the variance of the observed `u`), for each residual.
//! 3. At the paper's residual (3%, the simulator's default): the last orientation is held
//!    out (as Fig. 7's test surface); LWCPL (through the learned `N̂_n`) and LWCCL learn
//!    the policy on the others with one set of receptive fields. nCPE and nCCE on the
//!    held-out orientation, normalised by the variance of the observed `u` there (the
//!    paper's normalisation in V-C), and by that of `pi` (eq. 5-6) for reference.
//! 4. Fig. 9: from the start of every held-out demonstration, `nullspace_sim::rollout`
//!    runs `qdot = A^+ b + N̂(q) pî(x)` under the true surface for 8 s, `pî` the LWCPL
//!    policy and `N̂` the held-out orientation's learned `Lambda` (constraint learning needs
//!    no labels, so the test surface's own demonstrations give it). Each rollout is judged
//!    by its largest distance to the surface, swept angle and mean radius, beside the same
//!    three of the demonstration that started there.

use std::time::Instant;

use anyhow::Context;
use faer::{Mat, MatRef};
use nullspace_constraints::{
    ConstraintMethod, ConstraintParams, ConstraintTruth, GroupedConstraints, ProjectorWorkspace,
};
use nullspace_data::Dataset;
use nullspace_kinematics::Chain;
use nullspace_policy::{Policy, PolicyParams, Projection, ReceptiveFields};
use nullspace_sim::{
    generate_demonstrations, rollout, surface_basis, DemonstrationConfig, Demonstrations,
    LearnedController, PathMetrics, RolloutConfig, RolloutStart,
};
use plotters::prelude::*;
use rayon::prelude::*;
use serde::Serialize;

use crate::common::{
    derive_seed, progress, write_atomic, write_json, write_markdown, MeanStd, Options,
};
use crate::plot::{draw_legend, plot_err, swatch};
use crate::table2::Learner;

/// Residual sizes of Fig. 8, as fractions of `|u|`.
const RESIDUALS: [f64; 3] = [0.01, 0.03, 0.10];
/// The residual the policies and rollouts are learned at (the simulator's default).
const POLICY_RESIDUAL: f64 = 0.03;
/// The paper's nCPE and nCCE (V-C): (method, nCPE, nCCE).
const PAPER: [(&str, f64, f64); 2] = [("lwcpl", 0.2425, 0.1106), ("lwccl", 2.02, 0.115)];
/// A rollout keeps contact when it stays this close to the surface (m), the target.
const CONTACT: f64 = 5e-3;

/// One method's errors on held-out orientations: mean over the leave-one-orientation-out
/// folds, and the fold of the last orientation (the rollouts' surface) apart.
#[derive(Debug, Clone, Serialize)]
struct MethodRow {
    method: &'static str,
    /// Relative ridge of the fit.
    ridge: f64,
    /// nCPE normalised by the variance of the observed `u` (the paper's V-C numbers),
    /// mean over folds.
    ncpe: f64,
    /// nCCE normalised by the variance of the observed `u`, mean over folds.
    ncce: f64,
    ncpe_std: f64,
    ncce_std: f64,
    /// Folds in which this method's nCPE is below the other method's at the same ridge.
    ncpe_wins: Option<usize>,
    folds: usize,
    /// The fold of the last orientation alone.
    last_fold: Scores,
}

/// Errors of one fit on one held-out orientation.
#[derive(Debug, Clone, Copy, Serialize)]
struct Scores {
    ncpe: f64,
    ncce: f64,
    /// nUPE, nCPE and nCCE of eq. 4-6 (normalised by the variance of `pi`).
    nupe_pi: f64,
    ncpe_pi: f64,
    ncce_pi: f64,
}

/// log10 nPPE and nPOE of one orientation's learned constraint.
#[derive(Debug, Clone, Serialize)]
struct ConstraintRow {
    residual: f64,
    orientation: usize,
    log10_nppe: f64,
    log10_npoe: f64,
    /// Measured residual fraction of the orientation's samples.
    measured_residual: f64,
}

/// One rollout and the demonstration that started at the same place.
#[derive(Debug, Clone, Serialize)]
struct RolloutRow {
    surface_distance: f64,
    swept_angle: f64,
    radius: f64,
    /// Seconds integrated (shorter than asked when a joint limit stopped it).
    duration: f64,
    /// Why it stopped early, if it did.
    stopped: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
struct DemoRow {
    surface_distance: f64,
    swept_angle: f64,
    radius: f64,
    duration: f64,
}

#[derive(Debug, Serialize)]
struct Output {
    protocol: Protocol,
    rows: Vec<MethodRow>,
    constraints: Vec<ConstraintRow>,
    rollouts: Vec<RolloutRow>,
    /// The held-out demonstrations the rollouts start from, in the same order.
    demonstrations: Vec<DemoRow>,
    models: usize,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct Protocol {
    orientations: usize,
    repeats: usize,
    duration: [f64; 2],
    held_out: usize,
    rollout_duration: f64,
}

impl Protocol {
    fn new(quick: bool) -> Self {
        let d = DemonstrationConfig::default();
        let (orientations, repeats, duration) =
            if quick { (4, 3, [2.0, 3.0]) } else { (d.orientations, d.repeats, d.duration) };
        let held_out = ((orientations as f64 / 10.0).round() as usize).max(1);
        let rollout_duration = if quick { 3.0 } else { RolloutConfig::default().duration };
        Self { orientations, repeats, duration, held_out, rollout_duration }
    }

    fn config(&self, residual: f64) -> DemonstrationConfig {
        DemonstrationConfig {
            orientations: self.orientations,
            repeats: self.repeats,
            duration: self.duration,
            residual,
            ..DemonstrationConfig::default()
        }
    }
}

/// Learns `Lambda` of every orientation and scores it (Fig. 8).
fn constraints(
    demos: &Demonstrations,
    residual: f64,
    seed: u64,
) -> anyhow::Result<(GroupedConstraints, Vec<ConstraintRow>)> {
    let d = &demos.dataset;
    let params = ConstraintParams {
        method: ConstraintMethod::AlNewton,
        rows: Some(nullspace_sim::CONSTRAINT_ROWS),
        seed,
        ..Default::default()
    };
    let jac = d.jacobian()?.view();
    let learned = GroupedConstraints::learn(jac, d.u.view(), d.group.as_deref(), &params)
        .context("learning the constraints")?;
    let truth = ConstraintTruth {
        pi: d.pi.as_ref().context("no pi")?.view(),
        ns_u: d.ns_u.as_ref().context("no ns_u")?.view(),
        u: d.u.view(),
    };
    let scores = learned.scores(jac, d.group.as_deref(), &truth)?;
    let mut rows = Vec::with_capacity(scores.len());
    for (g, s) in scores {
        let idx = d.indices_of_group(g);
        let (mut r2, mut w2) = (0.0, 0.0);
        let ns_u = d.ns_u.as_ref().context("no ns_u")?;
        for &i in &idx {
            for (r, w) in demos.residual.row(i).iter().zip(ns_u.row(i)) {
                r2 += r * r;
                w2 += (r + w) * (r + w);
            }
        }
        rows.push(ConstraintRow {
            residual,
            orientation: g as usize,
            log10_nppe: s.nppe.log10(),
            log10_npoe: s.npoe.log10(),
            measured_residual: (r2 / w2).sqrt(),
        });
    }
    Ok((learned, rows))
}

/// `sum_n |a_n - b_n|^2 / N / var(u)` through the eval crate (it names bad arguments).
fn by_u(a: MatRef<'_, f64>, b: MatRef<'_, f64>, u: MatRef<'_, f64>) -> anyhow::Result<f64> {
    Ok(nullspace_eval::ncpe(a, b, u)?)
}

/// `P_n v_n`, `P_n = û_n û_nᵀ` from `ns_u` (the nCCE projection).
fn ccl_rows(ns_u: MatRef<'_, f64>, v: MatRef<'_, f64>) -> Mat<f64> {
    let q = v.ncols();
    let mut out = Mat::zeros(v.nrows(), q);
    let (mut a, mut b, mut o) = (vec![0.0; q], vec![0.0; q], vec![0.0; q]);
    for i in 0..v.nrows() {
        for j in 0..q {
            a[j] = ns_u[(i, j)];
            b[j] = v[(i, j)];
        }
        nullspace_eval::ccl_project(&a, &b, &mut o);
        for j in 0..q {
            out[(i, j)] = o[j];
        }
    }
    out
}

fn scores(
    test: &Dataset,
    true_n: nullspace_data::StackRef<'_>,
    pred: MatRef<'_, f64>,
) -> anyhow::Result<Scores> {
    let pi = test.pi.as_ref().context("no pi")?.view();
    let ns_u = test.ns_u.as_ref().context("no ns_u")?.view();
    let u = test.u.view();
    let n_pred = nullspace_eval::project(true_n, pred)?;
    let p_pred = ccl_rows(ns_u, pred);
    Ok(Scores {
        ncpe: by_u(ns_u, n_pred.as_ref(), u)?,
        ncce: by_u(ns_u, p_pred.as_ref(), u)?,
        nupe_pi: nullspace_eval::nupe(pi, pred)?,
        ncpe_pi: nullspace_eval::ncpe(ns_u, n_pred.as_ref(), pi)?,
        ncce_pi: nullspace_eval::ncce(ns_u, p_pred.as_ref(), pi)?,
    })
}

/// The fits compared: both methods at LWCPL's default ridge and at LWCCL's (each method's
/// best in the Table II sweep, docs/policy.md), on the same fields: the paper compares
/// them with the same regression.
fn fits() -> [(&'static str, bool, f64); 4] {
    let l = Learner::default();
    [
        ("lwcpl", true, l.ridge),
        ("lwccl", false, l.ridge),
        ("lwcpl", true, l.ridge_ccl),
        ("lwccl", false, l.ridge_ccl),
    ]
}

/// One fold: the policies fitted without orientation `held`, scored on it.
struct Fold {
    scores: Vec<Scores>,
    cpl: Policy,
    models: usize,
}

fn fold(
    demos: &Demonstrations,
    learned: &GroupedConstraints,
    held: i64,
    seed: u64,
) -> anyhow::Result<Fold> {
    let d = &demos.dataset;
    let train_groups: Vec<i64> = d.groups().into_iter().filter(|g| *g != held).collect();
    let (train, test) = (d.subset_groups(&train_groups), d.subset_groups(&[held]));
    let projectors = learned.projectors(train.jacobian()?.view(), train.group.as_deref())?;
    let learner = Learner::default();
    let fp = learner.field_params(seed);
    let fields = ReceptiveFields::allocate(train.x.view(), &fp)?;
    let table = fields.weights(train.x.view())?;
    let (x, u) = (train.x.view(), train.u.view());
    let truth =
        GroupedConstraints::from_lambdas(test.lambda.as_ref().context("no lambda")?.view())?;
    let true_n = truth.projectors(test.jacobian()?.view(), test.group.as_deref())?;
    let mut out = Vec::new();
    let mut cpl = None;
    for (_, is_cpl, ridge) in fits() {
        let projection = if is_cpl { Projection::Cpl(projectors.view()) } else { Projection::Ccl };
        let fit = PolicyParams { ridge, ..Default::default() }
            .fit_with_weights(x, u, projection, &fields, &table)?;
        out.push(scores(&test, true_n.view(), fit.policy.predict(test.x.view())?.as_ref())?);
        if is_cpl && cpl.is_none() {
            cpl = Some(fit.policy);
        }
    }
    let cpl = cpl.context("no LWCPL fit")?;
    Ok(Fold { scores: out, cpl, models: fields.len() })
}

/// The policies of step 3: every orientation held out in turn (in parallel, results in
/// order); the last fold's LWCPL policy drives the rollouts.
struct Policies {
    cpl: Policy,
    rows: Vec<MethodRow>,
    models: usize,
}

fn policies(
    demos: &Demonstrations,
    learned: &GroupedConstraints,
    seed: u64,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<Policies> {
    let groups = demos.dataset.groups();
    let folds: Vec<Fold> = groups
        .par_iter()
        .map(|&g| {
            let f = fold(demos, learned, g, seed)
                .with_context(|| format!("fold holding out orientation {g}"));
            bar.inc(1);
            f
        })
        .collect::<anyhow::Result<_>>()?;
    let mut rows = Vec::new();
    for (k, (method, _, ridge)) in fits().into_iter().enumerate() {
        let pick = |f: &dyn Fn(&Scores) -> f64| -> Vec<f64> {
            folds.iter().map(|fo| f(&fo.scores[k])).collect()
        };
        let (ncpe, ncce) = (MeanStd::of(&pick(&|s| s.ncpe)), MeanStd::of(&pick(&|s| s.ncce)));
        // The other method at the same ridge: LWCCL's for LWCPL, LWCPL's for LWCCL.
        let peer = fits().iter().position(|f| f.0 != method && f.2 == ridge);
        let ncpe_wins =
            peer.map(|p| folds.iter().filter(|fo| fo.scores[k].ncpe < fo.scores[p].ncpe).count());
        let last = folds.last().context("no folds")?;
        rows.push(MethodRow {
            method,
            ridge,
            ncpe: ncpe.mean,
            ncce: ncce.mean,
            ncpe_std: ncpe.std,
            ncce_std: ncce.std,
            ncpe_wins,
            folds: folds.len(),
            last_fold: last.scores[k],
        });
    }
    let last = folds.into_iter().last().context("no folds")?;
    Ok(Policies { cpl: last.cpl, rows, models: last.models })
}

/// A rollout's tip path and its demonstration's, in surface coordinates about the start's
/// centre (mm), for Fig. 9.
type Paths = (Vec<(f64, f64)>, Vec<(f64, f64)>);

/// Step 4: one rollout per held-out demonstration, in parallel (results in order).
fn rollouts(
    demos: &Demonstrations,
    learned: &GroupedConstraints,
    policy: &Policy,
    protocol: &Protocol,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<(RolloutRow, DemoRow, Paths)>> {
    let chain = Chain::lwr4();
    let first_test = protocol.orientations - protocol.held_out;
    let held: Vec<_> =
        demos.demonstrations.iter().filter(|d| d.orientation >= first_test).collect();
    let config = RolloutConfig { duration: protocol.rollout_duration, ..RolloutConfig::default() };
    held.par_iter()
        .map(|d| {
            let g = d.orientation;
            let model = learned.model_of(g as i64)?;
            let x = demos.dataset.x.row(d.first_sample);
            let start =
                RolloutStart::from_state(&chain, x, d.surface.normal, Some(d.surface.point))?;
            // One workspace per rollout, not one per step.
            let ws = std::cell::RefCell::new(ProjectorWorkspace::new());
            let controller = LearnedController {
                policy: |x: &[f64], out: &mut [f64]| policy.predict_into(x, out),
                projector: |j: MatRef<'_, f64>, v: &[f64], out: &mut [f64]| {
                    model.project_into(j, v, out, &mut ws.borrow_mut())
                },
            };
            let r = rollout(&chain, &start, &controller, &config).with_context(|| {
                format!("rollout from demonstration {} of orientation {g}", d.repeat)
            })?;
            let m = d.metrics()?;
            let (e1, e2) = surface_basis(d.surface.normal);
            let plane = |p: &[f64; 3]| {
                let rel = [0, 1, 2].map(|k| p[k] - start.centre[k]);
                let along = |e: [f64; 3]| 1e3 * (0..3).map(|k| e[k] * rel[k]).sum::<f64>();
                (along(e1), along(e2))
            };
            let row = |m: PathMetrics| (m.surface_distance, m.swept_angle, m.radius);
            let (sd, sa, ra) = row(r.metrics);
            let out = RolloutRow {
                surface_distance: sd,
                swept_angle: sa,
                radius: ra,
                duration: r.t.last().copied().unwrap_or(0.0),
                stopped: r.stopped.map(|s| s.to_string()),
            };
            let (sd, sa, ra) = row(m);
            let demo =
                DemoRow { surface_distance: sd, swept_angle: sa, radius: ra, duration: d.duration };
            let paths =
                (r.tip_path.iter().map(plane).collect(), d.tip_path.iter().map(plane).collect());
            bar.inc(1);
            Ok((out, demo, paths))
        })
        .collect()
}

/// Runs `cargo xtask reproduce-demonstrations`.
pub fn run(o: &Options) -> anyhow::Result<()> {
    let start = Instant::now();
    let protocol = Protocol::new(o.quick);
    let per_set = protocol.orientations * protocol.repeats;
    let bar = progress(
        (RESIDUALS.len() * per_set + protocol.orientations + protocol.held_out * protocol.repeats)
            as u64,
        "demonstrations",
    );
    let chain = Chain::lwr4();
    let mut constraint_rows = Vec::new();
    let mut at_policy = None;
    for &residual in &RESIDUALS {
        let demos =
            generate_demonstrations(&protocol.config(residual), &chain, o.seed, &|| bar.inc(1))
                .with_context(|| format!("generating demonstrations with residual {residual}"))?;
        let (learned, rows) = constraints(&demos, residual, derive_seed(o.seed, 1))?;
        constraint_rows.extend(rows);
        if residual == POLICY_RESIDUAL {
            at_policy = Some((demos, learned));
        }
    }
    let (demos, learned) = at_policy.context("the policy residual is one of RESIDUALS")?;
    let pol = policies(&demos, &learned, derive_seed(o.seed, 2), &bar)?;
    let results = rollouts(&demos, &learned, &pol.cpl, &protocol, &bar)?;
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();

    let (rollout_rows, demo_rows, paths): (Vec<_>, Vec<_>, Vec<_>) =
        results.into_iter().fold((vec![], vec![], vec![]), |mut acc, (r, d, p)| {
            acc.0.push(r);
            acc.1.push(d);
            acc.2.push(p);
            acc
        });
    let md = markdown(&protocol, &pol, &constraint_rows, &rollout_rows, &demo_rows, &demos);
    // The SPEC's names with --quick too (as fig3): CI checks them in a scratch folder.
    let name = "demonstrations";
    let output = Output {
        protocol,
        rows: pol.rows.clone(),
        constraints: constraint_rows.clone(),
        rollouts: rollout_rows,
        demonstrations: demo_rows,
        models: pol.models,
    };
    write_json(&o.out, name, &output)?;
    let mut svg = String::new();
    fig8(&mut svg, &constraint_rows, protocol.orientations)?;
    write_atomic(&o.out.join("fig8.svg"), svg.as_bytes())?;
    let mut svg = String::new();
    fig9(&mut svg, &paths)?;
    write_atomic(&o.out.join("fig9.svg"), svg.as_bytes())?;
    write_markdown(&o.out, name, &md)?;
    // Not in the files: they are byte-identical for a seed whatever the thread count.
    println!("Wall time {wall:.1} s on {} threads.", rayon::current_num_threads());
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn markdown(
    p: &Protocol,
    pol: &Policies,
    constraints: &[ConstraintRow],
    rollouts: &[RolloutRow],
    demos_rows: &[DemoRow],
    demos: &Demonstrations,
) -> String {
    let mut md = format!(
        "## Section V-C: person-like demonstrations on the LWR 4\n\n{} orientations x {} demonstrations of {}-{} s, residual task part 1%, 3%, 10% of |u|; the last {} orientation(s) is the rollouts' test surface (Fig. 7). Acceptance {:.0}% of drawn starts at 3%.\n\n",
        p.orientations, p.repeats, p.duration[0], p.duration[1], p.held_out,
        100.0 * demos.report.acceptance_rate
    );
    md.push_str(&format!("### Policy errors on held-out orientations (residual 3%), normalised by the variance of the observed u\n\nEach of the {} orientations held out in turn (mean ± std over the folds); the last orientation's fold (the rollouts' surface) apart.\n\n| method | ridge | nCPE (ours) | nCPE (paper) | nCCE (ours) | nCCE (paper) | nCPE lower than the other method's at this ridge | last fold nCPE / nCCE | last fold nUPE / nCPE / nCCE by var(pi) |\n|---|---|---|---|---|---|---|---|---|\n", p.orientations));
    for r in &pol.rows {
        let paper =
            PAPER.iter().find(|x| x.0 == r.method).map_or((f64::NAN, f64::NAN), |x| (x.1, x.2));
        let l = &r.last_fold;
        md.push_str(&format!(
            "| {} | {} | {:.3} ± {:.3} | {} | {:.3} ± {:.3} | {} | {}/{} folds | {:.3} / {:.3} | {:.3} / {:.3} / {:.3} |\n",
            r.method.to_uppercase(), r.ridge, r.ncpe, r.ncpe_std, paper.0, r.ncce, r.ncce_std, paper.1,
            r.ncpe_wins.map_or("–".to_owned(), |w| w.to_string()), r.folds, l.ncpe, l.ncce, l.nupe_pi, l.ncpe_pi, l.ncce_pi
        ));
    }
    md.push_str(&format!("\n{} local models.\n\n### Fig. 8: learned constraint, log10 nPPE per orientation\n\n| orientation |", pol.models));
    for r in RESIDUALS {
        md.push_str(&format!(" residual {:.0}% |", 100.0 * r));
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(RESIDUALS.len()));
    md.push('\n');
    for g in 0..p.orientations {
        md.push_str(&format!("| {g} |"));
        for r in RESIDUALS {
            let v = constraints
                .iter()
                .find(|c| c.orientation == g && c.residual == r)
                .map_or(f64::NAN, |c| c.log10_nppe);
            md.push_str(&format!(" {v:.2} |"));
        }
        md.push('\n');
    }
    md.push_str("| median |");
    for r in RESIDUALS {
        let v: Vec<f64> =
            constraints.iter().filter(|c| c.residual == r).map(|c| c.log10_nppe).collect();
        md.push_str(&format!(" **{:.2}** |", median(v)));
    }
    md.push_str("\n\n### Fig. 9: LWCPL rollouts under the true surface from the held-out starts\n\n| start | surface distance (mm) | swept angle (rev) | radius (mm) | demonstration: distance (mm) / swept (rev) / radius (mm) / duration (s) | note |\n|---|---|---|---|---|---|\n");
    let tau = std::f64::consts::TAU;
    for (k, (r, d)) in rollouts.iter().zip(demos_rows).enumerate() {
        md.push_str(&format!(
            "| {k} | {:.2} | {:.2} | {:.1} | {:.2} / {:.2} / {:.1} / {:.1} | {} |\n",
            1e3 * r.surface_distance,
            r.swept_angle / tau,
            1e3 * r.radius,
            1e3 * d.surface_distance,
            d.swept_angle / tau,
            1e3 * d.radius,
            d.duration,
            r.stopped
                .as_ref()
                .map_or(String::new(), |s| format!("stopped after {:.1} s: {s}", r.duration))
        ));
    }
    let med = |f: &dyn Fn(f64, f64, f64) -> f64,
               rows: &mut dyn Iterator<Item = (f64, f64, f64)>| {
        median(rows.map(|(a, b, c)| f(a, b, c)).collect())
    };
    let roll = || rollouts.iter().map(|r| (r.swept_angle, r.radius, r.duration));
    let demo = || demos_rows.iter().map(|d| (d.swept_angle, d.radius, d.duration));
    md.push_str(&format!(
        "| median | | {:.2} | {:.1} | – / {:.2} / {:.1} / – | sweep rate (rev/s): rollouts {:.3}, demonstrations {:.3} |\n",
        med(&|s, _, _| s.abs() / tau, &mut roll()),
        1e3 * med(&|_, r, _| r, &mut roll()),
        med(&|s, _, _| s.abs() / tau, &mut demo()),
        1e3 * med(&|_, r, _| r, &mut demo()),
        med(&|s, _, d| s.abs() / tau / d, &mut roll()),
        med(&|s, _, d| s.abs() / tau / d, &mut demo()),
    ));
    let n = rollouts.len().max(1) as f64;
    let contact = rollouts.iter().filter(|r| r.surface_distance <= CONTACT).count();
    let sweeping = rollouts.iter().filter(|r| r.swept_angle.abs() >= tau).count();
    let both = rollouts
        .iter()
        .filter(|r| r.surface_distance <= CONTACT && r.swept_angle.abs() >= tau)
        .count();
    md.push_str(&format!(
        "\nWithin {:.0} mm of the surface: {contact}/{} ({:.0}%); at least one revolution: {sweeping}/{} ({:.0}%); both: {both}/{} ({:.0}%). Rollouts last {} s.\n",
        1e3 * CONTACT, rollouts.len(), 100.0 * contact as f64 / n, rollouts.len(), 100.0 * sweeping as f64 / n,
        rollouts.len(), 100.0 * both as f64 / n, p.rollout_duration
    ));
    md
}

fn fig8(svg: &mut String, rows: &[ConstraintRow], orientations: usize) -> anyhow::Result<()> {
    let root = SVGBackend::with_string(svg, (720, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let (lo, hi) = rows.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
        (a.min(r.log10_nppe), b.max(r.log10_nppe))
    });
    let (lo, hi) = ((lo - 0.5).floor(), (hi + 0.5).ceil());
    let mut chart = ChartBuilder::on(&root)
        .caption("Fig. 8: learned constraint errors per orientation (LWR 4)", ("sans-serif", 18))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5f64..(orientations as f64 - 0.5), lo..hi)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("surface orientation")
        .y_desc("log10 nPPE")
        .draw()
        .map_err(plot_err)?;
    let colours = [BLUE, GREEN, RED];
    for (k, (&res, colour)) in RESIDUALS.iter().zip(colours).enumerate() {
        // Bars side by side: a third of the slot each.
        let offset = (k as f64 - 1.0) * 0.25;
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.residual == res)
            .map(|r| (r.orientation as f64 + offset, r.log10_nppe))
            .collect();
        chart
            .draw_series(pts.iter().map(|&(x, y)| {
                Rectangle::new([(x - 0.11, lo), (x + 0.11, y)], colour.mix(0.7).filled())
            }))
            .map_err(plot_err)?
            .label(format!("residual {:.0}%", 100.0 * res))
            .legend(swatch(colour.stroke_width(6), 18));
    }
    draw_legend(&mut chart)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

fn fig9(svg: &mut String, paths: &[Paths]) -> anyhow::Result<()> {
    let root = SVGBackend::with_string(svg, (640, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    // Scaled to the demonstrations: a rollout that diverges leaves the frame (its row in
    // the table says how far) instead of shrinking the others to dots.
    let extent =
        paths.iter().flat_map(|(_, d)| d).map(|p| p.0.abs().max(p.1.abs())).fold(10.0f64, f64::max);
    let lim = 1.5 * extent;
    let mut chart = ChartBuilder::on(&root)
        .caption("Fig. 9: LWCPL rollouts on the held-out surface", ("sans-serif", 18))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(-lim..lim, -lim..lim)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .x_desc("tip - start's centre along e1 (mm)")
        .y_desc("tip - start's centre along e2 (mm)")
        .draw()
        .map_err(plot_err)?;
    let grey = RGBColor(150, 150, 150);
    for (i, (roll, demo)) in paths.iter().enumerate() {
        let s = chart
            .draw_series(LineSeries::new(demo.iter().copied(), grey.stroke_width(1)))
            .map_err(plot_err)?;
        if i == 0 {
            s.label("demonstration").legend(swatch(grey.stroke_width(1), 18));
        }
        let colour = Palette99::pick(i).to_rgba();
        let s = chart
            .draw_series(LineSeries::new(roll.iter().copied(), colour.stroke_width(2)))
            .map_err(plot_err)?;
        if i == 0 {
            s.label("rollout (LWCPL, closed loop)").legend(swatch(colour.stroke_width(2), 18));
        }
        if let Some(&p) = roll.first() {
            chart
                .draw_series(std::iter::once(Circle::new(p, 4, colour.filled())))
                .map_err(plot_err)?;
        }
    }
    draw_legend(&mut chart)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Fig. 8's behaviour on a small set: a larger residual gives a less accurate
    /// constraint in every orientation, and the measured residual is the asked one.
    #[test]
    fn constraint_error_grows_with_the_residual() {
        let protocol = Protocol { orientations: 2, repeats: 3, ..Protocol::new(true) };
        let rows = |residual: f64| {
            let config = protocol.config(residual);
            let demos = generate_demonstrations(&config, &Chain::lwr4(), 3, &|| {}).unwrap();
            constraints(&demos, residual, 5).unwrap().1
        };
        let (low, high) = (rows(0.01), rows(0.1));
        assert_eq!((low.len(), high.len()), (2, 2));
        for (l, h) in low.iter().zip(&high) {
            assert_eq!(l.orientation, h.orientation);
            assert!(l.log10_nppe.is_finite() && h.log10_nppe.is_finite());
            assert!(h.log10_nppe > l.log10_nppe + 0.3, "{l:?} {h:?}");
            assert!((h.measured_residual - 0.1).abs() < 1e-6, "{h:?}");
        }
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(vec![]).is_nan());
    }
}
