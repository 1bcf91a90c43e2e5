//! Wiping data with a 10% residual task part, separated by both estimators: the error of
//! `ŵ` against the true `ns_u`, and the time.
//!
//! `cargo run -p nullspace-separation --example separate --release`

use nullspace_separation::{SeparationMethod, SeparationParams};
use nullspace_sim::{add_residual, generate, ResidualConfig, WipingConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = WipingConfig { points: 150, ..WipingConfig::default() };
    let mut sim = generate(&config, 25, 8, 1)?.dataset;
    add_residual(&mut sim, &ResidualConfig { fraction: 0.1, ..Default::default() }, 2)?;
    let truth = sim.ns_u.clone().ok_or("no ns_u")?;
    let err = |w: &[f64]| {
        let num: f64 = w.iter().zip(truth.as_slice()).map(|(a, b)| (a - b).powi(2)).sum();
        let den: f64 = truth.as_slice().iter().map(|b| b * b).sum();
        (num / den).sqrt()
    };
    println!("raw u: relative error {:.3e}", err(sim.u.as_slice()));
    for method in [SeparationMethod::TaskVelocity, SeparationMethod::Ncl] {
        let p = SeparationParams { method, rows: Some(3), parallel: true, ..Default::default() };
        let s = p.fit(&sim)?;
        println!(
            "{}: relative error {:.3e}, {:.3} s, objective {:.3e}, iterations {}",
            method.name(),
            err(s.null_space.as_slice()),
            s.report.seconds,
            s.report.objective,
            s.report.iterations
        );
    }
    Ok(())
}
