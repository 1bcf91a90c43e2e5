//! The reaching data of Towell et al. (2010): a task part as large as the null-space part,
//! `b = K (target - p)` with a target of its own per demonstration.

use nullspace_data::Dataset;
use nullspace_separation::{SeparationMethod, SeparationParams};
use nullspace_sim::{generate_reaching, ReachingConfig};

fn reaching(demonstrations: usize) -> Dataset {
    let config = ReachingConfig { demonstrations, ..ReachingConfig::default() };
    generate_reaching(&config, &nullspace_kinematics::Chain::iiwa7(), 5).unwrap().dataset
}

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    (num / b.iter().map(|y| y * y).sum::<f64>()).sqrt()
}

#[test]
fn the_attractor_model_recovers_the_null_space_part_and_the_gain() {
    let data = reaching(10);
    let truth = data.ns_u.clone().unwrap();
    assert!(relative_error(data.u.as_slice(), truth.as_slice()) > 0.5);
    let p = SeparationParams {
        method: SeparationMethod::TaskAttractor,
        rows: Some(3),
        ..Default::default()
    };
    let s = p.fit(&data).unwrap();
    let err = relative_error(s.null_space.as_slice(), truth.as_slice());
    assert!(err < 1e-3, "relative error {err}");
    let g = &s.report.groups[0];
    assert_eq!(g.rows, 3);
    // K = 2 of ReachingConfig::default, found from the data alone.
    let k = g.task_gain.unwrap();
    assert!((k - 2.0).abs() < 1e-2, "K = {k}");
    // The rows span the position rows of the frame Jacobian: Lambda [I_3 0]^T is 3 x 3
    // orthogonal.
    let lambda = &g.lambda;
    for r in 0..3 {
        let on: f64 = (0..3).map(|c| lambda[r * 9 + c].powi(2)).sum();
        assert!((on - 1.0).abs() < 1e-4, "row {r}: {:?}", &lambda[r * 9..(r + 1) * 9]);
    }
}

#[test]
fn without_the_gap_the_spectrum_still_picks_three_rows() {
    let p = SeparationParams { method: SeparationMethod::TaskAttractor, ..Default::default() };
    let s = p.fit(&reaching(6)).unwrap();
    assert_eq!(s.report.groups[0].rows, 3);
}
