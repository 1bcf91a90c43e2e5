//! Simulated wiping demonstrations (the paper's Section V-A) written to a numpy file.
//!
//! `cargo run --release -p nullspace-sim --example simulate_wiping -- [OUT.npz]`

use nullspace_sim::{generate, WipingConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = WipingConfig { noise: 0.02, ..Default::default() };
    // 5 start configurations under each of 3 random surface orientations.
    let sim = generate(&config, 5, 3, 42)?;
    let data = &sim.dataset;
    println!(
        "{} samples: x {:?}, u {:?}, jacobian {:?}, {} orientations, acceptance {:.0}%",
        data.len(),
        data.x.shape(),
        data.u.shape(),
        data.jacobian()?.shape(),
        data.groups().len(),
        100.0 * sim.report.acceptance_rate
    );
    let out = std::env::args().nth(1).map(std::path::PathBuf::from);
    let out = out.unwrap_or_else(|| std::env::temp_dir().join("nullspace-wiping-example.npz"));
    nullspace_data::write(&out, data)?;
    println!("wrote {} (np.load it from Python)", out.display());
    Ok(())
}
