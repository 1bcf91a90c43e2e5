//! The global RBF model and the cross-validated selection: an independent least-squares
//! solve, brute-force cross-validation, thread-count determinism, the field's benchmarks.

use faer::linalg::solvers::SolveLstsq;
use faer::Mat;
use nullspace_constraints::GroupedConstraints;
use nullspace_eval::{policy_scores, PolicyTruth};
use nullspace_policy::{
    Allocation, CclWeighting, FieldParams, PolicyModel, PolicyParams, Projection, ReceptiveFields,
    SelectionParams, SelectionRule, WidthRule,
};
use nullspace_sim::{generate_toy, ToyConfig, ToyPolicy};

fn fields(x: &Mat<f64>, models: usize, width: f64) -> ReceptiveFields {
    let p = FieldParams {
        allocation: Allocation::Fixed { models },
        width: WidthRule::Spread(width),
        ..Default::default()
    };
    ReceptiveFields::allocate(x.as_ref(), &p).unwrap()
}

fn toy(policy: ToyPolicy, samples: usize, seed: u64) -> nullspace_data::Dataset {
    generate_toy(&ToyConfig { policy, samples, ..Default::default() }, seed).unwrap()
}

/// The global model against a least-squares solve of its explicit design matrix by QR:
/// rows `(n, a)`, columns `(m, c)`, entries `beta_m(x_n) P_n[a, c]`, `P_n = û_n û_nᵀ`;
/// with CCL's `SquaredNorm` weighting, rows and targets of sample `n` times `|u_n|`.
#[test]
fn global_rbf_equals_least_squares_on_the_explicit_design() {
    for ccl_weighting in [CclWeighting::Uniform, CclWeighting::SquaredNorm] {
        global_rbf_against_qr(ccl_weighting);
    }
}

fn global_rbf_against_qr(ccl_weighting: CclWeighting) {
    let d = toy(ToyPolicy::LimitCycle, 120, 4);
    let x = Mat::from_fn(d.len(), 2, |i, j| d.x.row(i)[j]);
    let u = Mat::from_fn(d.len(), 2, |i, j| d.u.row(i)[j]);
    let rf = fields(&x, 6, 1.0);
    let params = PolicyParams {
        ridge: 0.0,
        model: PolicyModel::GlobalRbf,
        ccl_weighting,
        ..Default::default()
    };
    let policy = params.fit(x.as_ref(), u.as_ref(), Projection::Ccl, &rf).unwrap().policy;
    assert_eq!(policy.report().ccl_weighting, ccl_weighting);
    let (n, k, q) = (d.len(), rf.len(), 2);
    let mut design = Mat::<f64>::zeros(n * q, k * q);
    let mut target = Mat::<f64>::zeros(n * q, 1);
    for s in 0..n {
        let xs = d.x.row(s);
        // Weights below the cutoff are negligible by definition (the fit skips them).
        let cutoff = FieldParams::default().cutoff;
        let w: Vec<f64> =
            (0..k).map(|m| rf.weight(m, xs)).map(|w| if w >= cutoff { w } else { 0.0 }).collect();
        let total: f64 = w.iter().sum();
        let us = d.u.row(s);
        let norm2 = us[0] * us[0] + us[1] * us[1];
        let root = match ccl_weighting {
            CclWeighting::Uniform => 1.0,
            CclWeighting::SquaredNorm => norm2.sqrt(),
        };
        for a in 0..q {
            target[(s * q + a, 0)] = root * us[a];
            for m in 0..k {
                for c in 0..q {
                    design[(s * q + a, m * q + c)] = root * w[m] / total * us[a] * us[c] / norm2;
                }
            }
        }
    }
    let solution = design.qr().solve_lstsq(&target);
    for m in 0..k {
        let b = policy.coefficients(m);
        for a in 0..q {
            // Zero slopes, intercept w_m.
            assert!(b[a * 3..a * 3 + 2].iter().all(|v| *v == 0.0));
            let (ours, theirs) = (b[a * 3 + 2], solution[(m * q + a, 0)]);
            assert!(
                (ours - theirs).abs() < 1e-7 * (1.0 + theirs.abs()),
                "{ccl_weighting:?} w[{m},{a}]: {ours} vs {theirs}"
            );
        }
    }
}

/// Leave-one-group-out scores computed by refitting on each training subset and
/// predicting the held-out group equal the selection's (which sums per-fold normal
/// equations instead of refitting), and so do their standard errors; with
/// `fold_fields` the brute force also places each fold's local fields on its training
/// subset (the global model's are placed on all the data either way). With CCL's
/// `SquaredNorm` weighting both the refits and the residuals carry the weights `|u|^2`.
/// Raced (`race: Some(1.0)`, only the leaders after each fold go on), the survivors'
/// scores are the same brute-force ones, and the others have none.
#[test]
fn selection_scores_equal_brute_force_refits() {
    for race in [None, Some(1.0)] {
        selection_scores_against_brute_force(race);
    }
}

fn selection_scores_against_brute_force(race: Option<f64>) {
    let d = toy(ToyPolicy::Linear, 90, 8);
    let groups: Vec<i64> = (0..90).map(|i| i / 30).collect();
    let x = Mat::from_fn(d.len(), 2, |i, j| d.x.row(i)[j]);
    let u = Mat::from_fn(d.len(), 2, |i, j| d.u.row(i)[j]);
    let fp = FieldParams { allocation: Allocation::Fixed { models: 4 }, ..Default::default() };
    let ridges = vec![1e-4, 1e-1];
    let pick = |m: &Mat<f64>, idx: &[usize]| Mat::from_fn(idx.len(), 2, |i, j| m[(idx[i], j)]);
    for (fold_fields, ccl_weighting) in [
        (false, CclWeighting::Uniform),
        (true, CclWeighting::Uniform),
        (false, CclWeighting::SquaredNorm),
        (true, CclWeighting::SquaredNorm),
    ] {
        for (model, local, global) in [
            (PolicyModel::LocalLinear, vec![0.8], vec![]),
            (PolicyModel::GlobalRbf, vec![], vec![0.8]),
        ] {
            let sp = SelectionParams {
                folds: 3,
                ridges: ridges.clone(),
                local_widths: local,
                global_widths: global,
                fold_fields,
                ccl_weighting,
                race,
                ..Default::default()
            };
            let fit = sp.fit(x.as_ref(), u.as_ref(), Projection::Ccl, Some(&groups), &fp).unwrap();
            let report = fit.policy.report().selection.clone().unwrap();
            let all_data_fields = fit.policy.fields().clone();
            for (c, &ridge) in report.candidates.iter().zip(&ridges) {
                if race.is_some() && c.score.is_none() {
                    continue;
                }
                let mut per_fold = Vec::new();
                for g in 0..3 {
                    let train: Vec<usize> = (0..90).filter(|i| groups[*i] != g).collect();
                    let test: Vec<usize> = (0..90).filter(|i| groups[*i] == g).collect();
                    // Per-fold fields are the local family's only.
                    let rf = if fold_fields && model == PolicyModel::LocalLinear {
                        let p = FieldParams { width: WidthRule::Spread(0.8), ..fp.clone() };
                        ReceptiveFields::allocate(pick(&x, &train).as_ref(), &p).unwrap()
                    } else {
                        all_data_fields.clone()
                    };
                    let params = PolicyParams { ridge, model, ccl_weighting, ..Default::default() };
                    let (xt, ut) = (pick(&x, &train), pick(&u, &train));
                    let p = params.fit(xt.as_ref(), ut.as_ref(), Projection::Ccl, &rf).unwrap();
                    let pred = p.policy.predict(pick(&x, &test).as_ref()).unwrap();
                    let (mut residual, mut zero) = (0.0, 0.0);
                    for (i, &s) in test.iter().enumerate() {
                        let us = d.u.row(s);
                        let norm2 = us[0] * us[0] + us[1] * us[1];
                        let proj = (us[0] * pred[(i, 0)] + us[1] * pred[(i, 1)]) / norm2;
                        let w = match ccl_weighting {
                            CclWeighting::Uniform => 1.0,
                            CclWeighting::SquaredNorm => norm2,
                        };
                        residual += w * (0..2).map(|a| (us[a] - proj * us[a]).powi(2)).sum::<f64>();
                        zero += w * norm2;
                    }
                    per_fold.push((residual, zero));
                }
                let pooled = per_fold.iter().map(|f| f.0).sum::<f64>()
                    / per_fold.iter().map(|f| f.1).sum::<f64>();
                let own: Vec<f64> = per_fold.iter().map(|(e, z)| e / z).collect();
                let mean = own.iter().sum::<f64>() / 3.0;
                let se = (own.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / 2.0 / 3.0).sqrt();
                let (score, ours_se) = (c.score.unwrap(), c.standard_error.unwrap());
                let what =
                    format!("{model:?} ridge {ridge} fold fields {fold_fields} {ccl_weighting:?}");
                assert!((score - pooled).abs() < 1e-9, "{what}: {score} vs {pooled}");
                assert!((ours_se - se).abs() < 1e-9, "{what}: SE {ours_se} vs {se}");
            }
            // The chosen candidate scores lowest.
            let best = report.best().score.unwrap();
            assert!(report.candidates.iter().all(|c| c.score.is_none_or(|s| s >= best)));
        }
    }
}

/// The one-standard-error rule picks, among the lowest-scoring candidate's family, the
/// strongest ridge (then the widest field) within one standard error of the lowest score;
/// with one repeat more, the pooled folds double.
#[test]
fn one_standard_error_rule_prefers_the_strongest_ridge_within_reach() {
    let d = toy(ToyPolicy::LimitCycle, 300, 11);
    let x = Mat::from_fn(d.len(), 2, |i, j| d.x.row(i)[j]);
    let u = Mat::from_fn(d.len(), 2, |i, j| d.u.row(i)[j]);
    let fp = FieldParams::default();
    let lowest =
        SelectionParams::default().fit(x.as_ref(), u.as_ref(), Projection::Ccl, None, &fp).unwrap();
    let rule = SelectionParams { rule: SelectionRule::OneStandardError, ..Default::default() };
    let one_se = rule.fit(x.as_ref(), u.as_ref(), Projection::Ccl, None, &fp).unwrap();
    let (a, b) = (
        lowest.policy.report().selection.clone().unwrap(),
        one_se.policy.report().selection.clone().unwrap(),
    );
    // Same folds, same scores: only the pick differs.
    assert_eq!(a.candidates, b.candidates);
    let low = a.best();
    let limit = low.score.unwrap() + low.standard_error.unwrap();
    let within: Vec<_> = b
        .candidates
        .iter()
        .filter(|c| c.model == low.model && c.score.is_some_and(|s| s <= limit))
        .collect();
    let strongest = within.iter().map(|c| c.ridge).fold(0.0, f64::max);
    let pick = b.best();
    assert_eq!(pick.model, low.model);
    assert!(pick.score.unwrap() <= limit);
    assert_eq!(pick.ridge, strongest);
    let widest = within.iter().filter(|c| c.ridge == strongest).map(|c| c.width);
    assert_eq!(pick.width, widest.fold(0.0, f64::max));
    assert!(pick.ridge >= low.ridge);
    // Two repeats: the first deal's folds and another's.
    let twice = SelectionParams { repeats: 2, ..Default::default() }
        .fit(x.as_ref(), u.as_ref(), Projection::Ccl, None, &fp)
        .unwrap();
    let t = twice.policy.report().selection.clone().unwrap();
    assert_eq!(t.candidates.len(), a.candidates.len());
    assert!(t.candidates.iter().zip(&a.candidates).any(|(t, a)| t.score != a.score));
}

#[test]
fn selection_is_the_same_on_one_thread_and_two() {
    let d = toy(ToyPolicy::LimitCycle, 200, 2);
    let x = Mat::from_fn(d.len(), 2, |i, j| d.x.row(i)[j]);
    let u = Mat::from_fn(d.len(), 2, |i, j| d.u.row(i)[j]);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let sp = SelectionParams { parallel: true, ..Default::default() };
            let fit =
                sp.fit(x.as_ref(), u.as_ref(), Projection::Ccl, None, &FieldParams::default());
            fit.unwrap().policy.to_bytes().unwrap()
        })
    };
    assert_eq!(run(1), run(2));
}

/// Mean test nUPE and nCPE of `params` on the CCL toolbox's 2-D toys (500 training and
/// 500 test samples, noise 0.01) of `seeds`.
fn toy_scores(policy: ToyPolicy, seeds: &[u64], params: &SelectionParams) -> (f64, f64) {
    let (mut nupe, mut ncpe) = (0.0, 0.0);
    for &seed in seeds {
        let train = toy(policy, 500, seed);
        let test = toy(policy, 500, seed + 1);
        let fit = params
            .fit(
                train.x.view(),
                train.u.view(),
                Projection::Ccl,
                train.group.as_deref(),
                &FieldParams::default(),
            )
            .unwrap();
        let truth = GroupedConstraints::from_lambdas(test.lambda.as_ref().unwrap().view()).unwrap();
        let projectors =
            truth.projectors(test.jacobian().unwrap().view(), test.group.as_deref()).unwrap();
        let pred = fit.policy.predict(test.x.view()).unwrap();
        let scores = policy_scores(
            &PolicyTruth {
                pi: test.pi.as_ref().unwrap().view(),
                ns_u: test.ns_u.as_ref().unwrap().view(),
                projectors: Some(projectors.view()),
            },
            pred.as_ref(),
        )
        .unwrap();
        nupe += scores.nupe / seeds.len() as f64;
        ncpe += scores.ncpe.unwrap() / seeds.len() as f64;
    }
    (nupe, ncpe)
}

/// The toys with our defaults, on seeds that were not used to choose them: at or below
/// the toolbox's best learner, nUPE / nCPE 7.6e-3 / 1.3e-3 (linear) and 6.5e-3 / 1.2e-3
/// (limit cycle) on such data (`docs/policy.md`).
#[test]
fn defaults_on_the_ccl_toys() {
    for (policy, nupe_max, ncpe_max) in
        [(ToyPolicy::Linear, 7.6e-3, 1.3e-3), (ToyPolicy::LimitCycle, 6.5e-3, 1.2e-3)]
    {
        let params = SelectionParams { parallel: true, ..Default::default() };
        let (nupe, ncpe) = toy_scores(policy, &[301, 303, 305], &params);
        assert!(
            nupe <= nupe_max && ncpe <= ncpe_max,
            "{policy:?}: nUPE {nupe:.2e}, nCPE {ncpe:.2e}"
        );
    }
}

/// On the noisy limit cycle, weighting CCL's samples by `|u|^2` is what lifts the limit:
/// with every sample counted equally (the toolbox's objective), the samples whose motion
/// is near the noise level give the fit random directions, and nUPE is at least 5x
/// higher at the same candidates.
#[test]
fn weighting_by_the_squared_norm_beats_uniform_weights_on_the_noisy_limit_cycle() {
    let seeds = [307, 309];
    let at = |ccl_weighting| SelectionParams {
        parallel: true,
        ccl_weighting,
        local_widths: vec![],
        global_widths: vec![1.4],
        ridges: vec![1e-5],
        ..Default::default()
    };
    let (uniform, _) = toy_scores(ToyPolicy::LimitCycle, &seeds, &at(CclWeighting::Uniform));
    let (weighted, _) = toy_scores(ToyPolicy::LimitCycle, &seeds, &at(CclWeighting::SquaredNorm));
    assert!(weighted * 5.0 < uniform, "nUPE weighted {weighted:.2e}, uniform {uniform:.2e}");
}

/// The race only drops candidates: the survivors' scores and standard errors are the full
/// cross-validation's to the bit (fold by fold in the same order), a dropped candidate has
/// none, and the winner is the lowest survivor; on folds of samples and of groups, with
/// local fields per fold and on all the data, and over two deals. A factor of 1 keeps
/// only the leaders after each fold, so it must drop some; a large factor none.
#[test]
fn racing_keeps_the_survivors_scores_to_the_bit() {
    let d = toy(ToyPolicy::LimitCycle, 240, 5);
    let x = Mat::from_fn(d.len(), 2, |i, j| d.x.row(i)[j]);
    let u = Mat::from_fn(d.len(), 2, |i, j| d.u.row(i)[j]);
    let groups: Vec<i64> = (0..240).map(|i| i / 12).collect();
    let fp = FieldParams::default();
    for (grouped, fold_fields, repeats) in
        [(false, true, 1), (true, true, 1), (true, false, 1), (false, true, 2)]
    {
        let g = grouped.then_some(groups.as_slice());
        let at = |race| SelectionParams { fold_fields, repeats, race, ..Default::default() };
        let full = at(None).fit(x.as_ref(), u.as_ref(), Projection::Ccl, g, &fp).unwrap();
        let full = full.policy.report().selection.clone().unwrap();
        assert!(full.candidates.iter().filter(|c| c.score.is_some()).count() > 20);
        for (factor, drops) in [(1.0, true), (3.0, false), (1e300, false)] {
            let raced = at(Some(factor)).fit(x.as_ref(), u.as_ref(), Projection::Ccl, g, &fp);
            let raced = raced.unwrap().policy.report().selection.clone().unwrap();
            let what = format!("grouped {grouped} fold fields {fold_fields} x{repeats} {factor}");
            let mut dropped = 0;
            for (r, f) in raced.candidates.iter().zip(&full.candidates) {
                match r.score {
                    Some(s) => {
                        assert_eq!(s.to_bits(), f.score.unwrap().to_bits(), "{what}");
                        let (a, b) = (r.standard_error.unwrap(), f.standard_error.unwrap());
                        assert_eq!(a.to_bits(), b.to_bits(), "{what}");
                    }
                    None => dropped += usize::from(f.score.is_some()),
                }
            }
            if drops {
                assert!(dropped > 0, "{what}: nothing dropped");
            } else if factor > 1e100 {
                assert_eq!(dropped, 0, "{what}");
            }
            let best = raced.best().score.unwrap();
            assert!(raced.candidates.iter().all(|c| c.score.is_none_or(|s| s >= best)), "{what}");
        }
    }
}

/// A ridge of 0 that is singular on some model and fold is the only candidate it removes:
/// the other ridges score as they do without it. Folds by region (x_0), narrow fields on
/// all the data: a model in one region sees almost nothing of the other regions' samples,
/// so without a ridge its fold system is singular.
#[test]
fn a_singular_ridge_of_zero_leaves_the_other_ridges_scores_alone() {
    let d = toy(ToyPolicy::Linear, 150, 4);
    let x = Mat::from_fn(d.len(), 2, |i, j| d.x.row(i)[j]);
    let u = Mat::from_fn(d.len(), 2, |i, j| d.u.row(i)[j]);
    let groups: Vec<i64> = (0..d.len()).map(|i| ((x[(i, 0)] + 1.0) * 1.5).floor() as i64).collect();
    let fp = FieldParams { allocation: Allocation::Fixed { models: 40 }, ..Default::default() };
    let select = |ridges: Vec<f64>| {
        let sp = SelectionParams {
            folds: 3,
            ridges,
            local_widths: vec![0.15],
            global_widths: vec![],
            fold_fields: false,
            race: None,
            ..Default::default()
        };
        let fit = sp.fit(x.as_ref(), u.as_ref(), Projection::Ccl, Some(&groups), &fp).unwrap();
        fit.policy.report().selection.clone().unwrap()
    };
    let with_zero = select(vec![0.0, 1e-3, 1e-1]);
    let without = select(vec![1e-3, 1e-1]);
    assert!(with_zero.candidates[0].score.is_none(), "ridge 0 was not singular here");
    for (a, b) in with_zero.candidates[1..].iter().zip(&without.candidates) {
        assert_eq!(a.score.map(f64::to_bits), b.score.map(f64::to_bits), "ridge {}", b.ridge);
        assert!(b.score.is_some());
    }
}
