//! The whole LWCPL pipeline of the paper with the crates alone: simulated wiping data, one
//! constraint per surface orientation (AL-Newton), each sample's learned projector, a
//! locally weighted policy through those projectors, and its errors on an orientation it
//! never saw.
//!
//! `cargo run --release -p nullspace-policy --example lwcpl_pipeline`

use nullspace_constraints::{ConstraintParams, GroupedConstraints};
use nullspace_eval::{policy_scores, PolicyTruth};
use nullspace_policy::{FieldParams, PolicyParams, Projection, ReceptiveFields};
use nullspace_sim::{generate, WipingConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // 10 start configurations under each of 8 surface orientations, 150 samples each.
    let data = generate(&WipingConfig { noise: 0.05, ..Default::default() }, 10, 8, 1)?.dataset;
    let split = data.hold_out_groups(1)?; // the last orientation is for testing
    let (train, test) = (&split.train, &split.test);

    // Learn Lambda of each training orientation, then N̂_n of every training sample.
    let (jacobians, groups) = (train.jacobian()?.view(), train.group.as_deref());
    let rows = ConstraintParams { rows: Some(3), ..Default::default() };
    let constraints = GroupedConstraints::learn(jacobians, train.u.view(), groups, &rows)?;
    let projectors = constraints.projectors(jacobians, groups)?;

    // LWCPL: receptive fields by k-means, one weighted least-squares fit per field.
    let fields = ReceptiveFields::allocate(train.x.view(), &FieldParams::default())?;
    let fit = PolicyParams::default().fit(
        train.x.view(),
        train.u.view(),
        Projection::Cpl(projectors.view()),
        &fields,
    )?;
    let pi_hat = fit.policy.predict(test.x.view())?;

    // Score against the ground truth of the unseen orientation.
    let truth_lambda = test.lambda.as_ref().ok_or("no ground-truth lambda")?;
    let true_projectors = GroupedConstraints::from_lambdas(truth_lambda.view())?
        .projectors(test.jacobian()?.view(), test.group.as_deref())?;
    let truth = PolicyTruth {
        pi: test.pi.as_ref().ok_or("no pi")?.view(),
        ns_u: test.ns_u.as_ref().ok_or("no ns_u")?.view(),
        projectors: Some(true_projectors.view()),
    };
    let scores = policy_scores(&truth, pi_hat.as_ref())?;

    for g in constraints.groups() {
        let r = g.report.as_ref().ok_or("a learned group has a report")?;
        println!(
            "orientation {}: {} samples, KKT residual {:.1e}",
            g.group, r.samples, r.kkt_residual
        );
    }
    println!("{} local models; on the unseen orientation:", fit.policy.models());
    println!(
        "nUPE {:.4}  nCPE {:.4}  nCCE {:.4}",
        scores.nupe,
        scores.ncpe.ok_or("nCPE needs the true projectors")?,
        scores.ncce
    );
    // The learned constraints are near exact, so CPL recovers the projected policy well.
    assert!(scores.ncpe.is_some_and(|e| e < 0.05), "nCPE {:?}", scores.ncpe);
    Ok(())
}
