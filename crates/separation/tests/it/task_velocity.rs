//! The known-Jacobian estimator on simulated wiping data with a residual task part.

use nullspace_data::Dataset;
use nullspace_separation::{Error, SeparationMethod, SeparationParams};
use nullspace_sim::{add_residual, generate, ResidualConfig, WipingConfig};

fn wiping(fraction: f64) -> Dataset {
    let config = WipingConfig { points: 150, ..WipingConfig::default() };
    let mut data = generate(&config, 6, 2, 3).unwrap().dataset;
    add_residual(&mut data, &ResidualConfig { fraction, ..Default::default() }, 4).unwrap();
    data
}

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    (num / b.iter().map(|y| y * y).sum::<f64>()).sqrt()
}

#[test]
fn removes_a_ten_percent_residual() {
    let data = wiping(0.1);
    let truth = data.ns_u.clone().unwrap();
    let raw = relative_error(data.u.as_slice(), truth.as_slice());
    assert!((raw - 0.1 / (1.0f64 - 0.01).sqrt()).abs() < 1e-3, "raw {raw}");
    let p = SeparationParams { rows: Some(3), ..Default::default() };
    let s = p.fit(&data).unwrap();
    let err = relative_error(s.null_space.as_slice(), truth.as_slice());
    assert!(err < 1e-3, "relative error {err} (raw {raw})");
    // A clear gap after the constraint's rows: the polynomial misses little of b_res.
    for g in &s.report.groups {
        assert_eq!(g.rows, 3, "group {}", g.group);
        assert!(g.spectrum[3] > 1e3 * g.spectrum[2], "group {}: {:?}", g.group, g.spectrum);
    }
}

#[test]
fn without_a_residual_it_changes_nothing() {
    let data = wiping(0.0);
    let s = SeparationParams { rows: Some(3), ..Default::default() }.fit(&data).unwrap();
    let err = relative_error(s.null_space.as_slice(), data.u.as_slice());
    assert!(err < 1e-9, "relative change {err}");
}

#[test]
fn picks_the_constraint_rows_from_the_spectrum() {
    let s = SeparationParams::default().fit(&wiping(0.05)).unwrap();
    assert!(
        s.report.groups.iter().all(|g| g.rows == 3),
        "{:?}",
        s.report.groups.iter().map(|g| g.rows).collect::<Vec<_>>()
    );
}

#[test]
fn needs_the_jacobian_and_refuses_too_many_rows() {
    let mut data = wiping(0.1);
    let p = SeparationParams { rows: Some(9), ..Default::default() };
    assert!(matches!(p.fit(&data), Err(Error::TooManyRows { rows: 9, .. })));
    data.jacobian = None;
    assert!(matches!(
        SeparationParams::default().fit(&data),
        Err(Error::MissingArray { array: "jacobian", .. })
    ));
    let _ = SeparationMethod::Ncl;
}
