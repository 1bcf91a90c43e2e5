//! The default way to fit a policy to your own data: the ridge, the field width and the
//! model family chosen by cross-validation, on the CCL toolbox's 2-D limit-cycle toy.
//!
//! `cargo run --release -p nullspace-policy --example choose_by_validation`

use nullspace_policy::{FieldParams, Projection, SelectionParams};
use nullspace_sim::{generate_toy, ToyConfig, ToyPolicy};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = ToyConfig { policy: ToyPolicy::LimitCycle, ..Default::default() };
    let train = generate_toy(&config, 1)?;
    // Every sample has its own random constraint, so CCL learns without knowing any.
    let fit = SelectionParams::default().fit(
        train.x.view(),
        train.u.view(),
        Projection::Ccl,
        train.group.as_deref(),
        &FieldParams::default(),
    )?;
    let selection = fit.policy.report().selection.as_ref().ok_or("no selection report")?;
    let best = selection.best();
    println!(
        "chose {} (width {}, ridge {:e}, {} features) from {} candidates by {}-fold cross-validation",
        best.model.name(),
        best.width,
        best.ridge,
        best.models,
        selection.candidates.len(),
        selection.folds
    );
    println!("held-out residual {:.4} of predicting zero", best.score.unwrap_or(f64::NAN));
    if selection.poor_fit() {
        println!("warning: the policy predicts held-out data barely better than zero");
    }
    // The chosen policy predicts like any other.
    let test = generate_toy(&config, 2)?;
    let pi_hat = fit.policy.predict(test.x.view())?;
    let pi = test.pi.as_ref().ok_or("toy data without pi")?;
    let nupe = nullspace_eval::nupe(pi.view(), pi_hat.as_ref())?;
    println!("nUPE on 500 unseen samples: {nupe:.2e}");
    Ok(())
}
