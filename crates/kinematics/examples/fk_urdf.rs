//! Forward kinematics and Jacobians of your own robot from its URDF.
//!
//! `cargo run -p nullspace-kinematics --example fk_urdf -- [PATH.urdf]` (default: the
//! shipped KUKA LWR 4 model file).

use nullspace_kinematics::Chain;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let default = concat!(env!("CARGO_MANIFEST_DIR"), "/models/kuka_lwr4.urdf");
    let path = std::env::args().nth(1).unwrap_or_else(|| default.to_owned());
    let chain = Chain::from_urdf_file(&path)?;
    println!(
        "{}: {} joints from {} to {}",
        chain.robot_name(),
        chain.dof(),
        chain.base_link(),
        chain.tip_link()
    );
    let q: Vec<f64> = (0..chain.dof()).map(|i| 0.1 * (i + 1) as f64).collect();
    let pose = chain.forward(&q)?;
    println!("tip position at q = {q:?}: {:?}", pose.position);
    let jac = chain.jacobians(&q)?;
    for r in 0..3 {
        println!("linear-velocity row {r} of the geometric Jacobian: {:?}", jac.geometric_row(r));
    }
    // Finite differences of the position agree with the Jacobian's linear rows.
    let h = 1e-7;
    for k in 0..chain.dof() {
        let mut qh = q.clone();
        qh[k] += h;
        let p = chain.forward(&qh)?.position;
        for (r, (moved, at)) in p.iter().zip(&pose.position).enumerate() {
            let fd = (moved - at) / h;
            assert!((fd - jac.geometric_row(r)[k]).abs() < 1e-5, "joint {k}, row {r}");
        }
    }
    println!("finite differences agree with the Jacobian");
    Ok(())
}
