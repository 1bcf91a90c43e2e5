//! `nullspace separate`: `u` replaced by the estimate, the input's `u` kept as `u_obs`,
//! every other array kept; bad input refused with no output file.

use std::path::Path;
use std::process::Command;

use nullspace_data::Dataset;
use nullspace_sim::{add_residual, generate, ResidualConfig, WipingConfig};

use crate::common::{nullspace, run_err, run_err_line, run_ok, stdout_ok};

fn residual_data(dir: &std::path::Path) -> (std::path::PathBuf, Dataset) {
    let config = WipingConfig { points: 150, ..WipingConfig::default() };
    let mut data = generate(&config, 3, 2, 5).unwrap().dataset;
    add_residual(&mut data, &ResidualConfig { fraction: 0.1, ..Default::default() }, 6).unwrap();
    let file = dir.join("in.npz");
    nullspace_data::write(&file, &data).unwrap();
    (file, data)
}

/// `nullspace separate --data INPUT OPTIONS... --out OUT`.
pub(crate) fn separate(input: &Path, out: &Path, options: &[&str]) -> Command {
    let mut cmd = nullspace();
    cmd.args(["separate", "--data"]).arg(input).args(options).arg("--out").arg(out);
    cmd
}

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    (num / b.iter().map(|y| y * y).sum::<f64>()).sqrt()
}

#[test]
fn replaces_u_keeps_u_obs_and_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let (input, data) = residual_data(dir.path());
    let out = dir.path().join("out.npz");
    let stdout = stdout_ok(&mut separate(&input, &out, &[]));
    assert!(stdout.contains("task-velocity") && stdout.contains("error against ns_u"), "{stdout}");
    let sep = nullspace_data::read(&out).unwrap();
    assert_eq!(sep.u_obs.as_ref(), Some(&data.u));
    assert_eq!(
        (&sep.x, &sep.jacobian, &sep.group, &sep.ns_u),
        (&data.x, &data.jacobian, &data.group, &data.ns_u)
    );
    let truth = data.ns_u.as_ref().unwrap().as_slice();
    assert!(relative_error(data.u.as_slice(), truth) > 0.09);
    assert!(relative_error(sep.u.as_slice(), truth) < 1e-3);
}

#[test]
fn ncl_runs_with_models_and_bad_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (input, data) = residual_data(dir.path());
    let out = dir.path().join("ncl.npz");
    run_ok(&mut separate(&input, &out, &["--method", "ncl", "--models", "5"]));
    assert_eq!(nullspace_data::read(&out).unwrap().u.shape(), data.u.shape());

    // Zero models, and more RBF centres than a group has samples: one line, no file.
    for (models, needle) in [("0", "models"), ("1000", "group 0")] {
        let bad = dir.path().join(format!("bad{models}.npz"));
        run_err_line(&mut separate(&input, &bad, &["--method", "ncl", "--models", models]), needle);
        assert!(!bad.exists());
    }
    // Output over the input.
    run_err(&mut separate(&input, &input, &[]), "is the input data file");
}
