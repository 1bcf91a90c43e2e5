//! Reaching data (Towell et al. 2010), separated by each estimator: the error of `ŵ`
//! against the true `ns_u`, and the time.
//!
//! `cargo run -p nullspace-separation --example reaching --release [-- DEMONSTRATIONS MODELS POINTS SEED]`

use nullspace_separation::{SeparationMethod, SeparationParams};
use nullspace_sim::{generate_reaching, ReachingConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let demos: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(40);
    let models: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(20);
    let points: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let seed: u64 = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(1);
    let config = ReachingConfig { demonstrations: demos, points, ..ReachingConfig::default() };
    let sim = generate_reaching(&config, &nullspace_kinematics::Chain::iiwa7(), seed)?.dataset;
    let truth = sim.ns_u.clone().ok_or("no ns_u")?;
    let err = |w: &[f64]| {
        let num: f64 = w.iter().zip(truth.as_slice()).map(|(a, b)| (a - b).powi(2)).sum();
        let den: f64 = truth.as_slice().iter().map(|b| b * b).sum();
        (num / den).sqrt()
    };
    println!("raw u: relative error {:.3e}", err(sim.u.as_slice()));
    for method in
        [SeparationMethod::TaskAttractor, SeparationMethod::TaskVelocity, SeparationMethod::Ncl]
    {
        let p = SeparationParams { method, models, rows: Some(3), ..Default::default() };
        let s = p.fit(&sim)?;
        println!(
            "{}: relative error {:.3e}, {:.3} s, objective {:.3e}, iterations {}, K {:?} spectrum {:?}",
            method.name(),
            err(s.null_space.as_slice()),
            s.report.seconds,
            s.report.objective,
            s.report.iterations,
            s.report.groups.first().and_then(|g| g.task_gain),
            s.report.groups.first().map(|g| g.spectrum.clone())
        );
    }
    Ok(())
}
