//! The paper's policy errors of a prediction, with the true projectors.
//!
//! `cargo run -p nullspace-eval --example scores`

use faer::Mat;
use nullspace_data::StackRef;
use nullspace_eval::{policy_scores, PolicyTruth};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // A 2-D policy pi(x) = (x, 1 - x) observed under N = diag(1, 0) or diag(0, 1).
    let n = 6;
    let pi = Mat::from_fn(n, 2, |i, j| if j == 0 { i as f64 } else { 1.0 - i as f64 });
    let blocks: Vec<f64> =
        (0..n).flat_map(|i| if i % 2 == 0 { [1., 0., 0., 0.] } else { [0., 0., 0., 1.] }).collect();
    let projectors = StackRef::new(&blocks, n, 2, 2)?;
    let ns_u = nullspace_eval::project(projectors, pi.as_ref())?;
    // A prediction that is right where it was observed and wrong elsewhere.
    let pi_hat = Mat::from_fn(n, 2, |i, j| if (i + j) % 2 == 0 { pi[(i, j)] } else { 0.0 });
    let truth = PolicyTruth { pi: pi.as_ref(), ns_u: ns_u.as_ref(), projectors: Some(projectors) };
    let s = policy_scores(&truth, pi_hat.as_ref())?;
    println!("nUPE {:.4}, nCPE {:?}, nCCE {:.4}", s.nupe, s.ncpe, s.ncce);
    // Everything observed is predicted exactly: only the unconstrained error remains.
    assert!(s.nupe > 0.0 && s.ncpe == Some(0.0) && s.ncce == 0.0);
    Ok(())
}
