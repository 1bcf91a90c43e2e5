//! Learning a constraint from your own arrays: a 3-link planar arm whose tip may not move
//! along a wall normal `n` (one constraint row on the tip's 2-D position Jacobian), observed
//! through joint velocities that respect it.
//!
//! `cargo run -p nullspace-constraints --example learn_from_arrays`

use faer::Mat;
use nullspace_constraints::{ConstraintMethod, ConstraintParams, GroupedConstraints};
use nullspace_data::StackRef;

/// Position Jacobian (2 x 3) of a planar arm with unit links at joint angles `q`.
fn jacobian(q: [f64; 3]) -> [f64; 6] {
    let a = [q[0], q[0] + q[1], q[0] + q[1] + q[2]];
    let (s, c) = (a.map(f64::sin), a.map(f64::cos));
    [-(s[0] + s[1] + s[2]), -(s[1] + s[2]), -s[2], c[0] + c[1] + c[2], c[1] + c[2], c[2]]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let normal = [0.6, 0.8]; // the wall: Lambda = n^T
    let samples = 500;
    let mut jacobians = Vec::with_capacity(samples * 6);
    let mut u = Mat::zeros(samples, 3);
    for i in 0..samples {
        let t = i as f64 * 0.013;
        let q = [0.3 + t.sin(), 0.8 * (1.7 * t).cos(), 0.5 * (0.9 * t).sin()];
        let j = jacobian(q);
        // Any joint velocity, projected onto the null space of A = n^T J.
        let a = [0, 1, 2].map(|k| normal[0] * j[k] + normal[1] * j[3 + k]);
        let v = [(2.1 * t).cos(), (1.3 * t).sin(), 0.4];
        let av: f64 = (0..3).map(|k| a[k] * v[k]).sum();
        let aa: f64 = a.iter().map(|x| x * x).sum();
        for k in 0..3 {
            u[(i, k)] = v[k] - a[k] * av / aa;
        }
        jacobians.extend_from_slice(&j);
    }
    let jacobians = StackRef::new(&jacobians, samples, 2, 3)?;
    for method in [ConstraintMethod::AlNewton, ConstraintMethod::Eigen] {
        let params = ConstraintParams { method, rows: Some(1), ..Default::default() };
        let learned = GroupedConstraints::learn(jacobians, u.as_ref(), None, &params)?;
        let lambda = learned.model_of(0)?.lambda();
        let sign = lambda[(0, 0)].signum();
        println!("{method}: Lambda = [{:.6}, {:.6}]", sign * lambda[(0, 0)], sign * lambda[(0, 1)]);
        assert!((sign * lambda[(0, 0)] - normal[0]).abs() < 1e-9);
        assert!((sign * lambda[(0, 1)] - normal[1]).abs() < 1e-9);
        let report = learned.groups()[0].report.as_ref().ok_or("learned groups have reports")?;
        println!("  {}", report.identifiability.note);
    }
    Ok(())
}
