//! Data whose values are finite but so large that their squares overflow f64: every
//! command names the array and says the values are too large, instead of reporting "all
//! actions zero", "non-finite" or a metric of inf, NaN or 0.

use std::path::Path;
use std::process::Command;

use nullspace_data::Dataset;

use crate::common::{nullspace, path, run_err_line, run_ok, stdout_ok};
use crate::policy::{predict, toy, write_constraints};

fn scaled(d: &Dataset, pick: impl Fn(&mut Dataset) -> &mut [f64], factor: f64) -> Dataset {
    let mut d = d.clone();
    pick(&mut d).iter_mut().for_each(|v| *v *= factor);
    d
}

/// Runs `cmd`, asserts a one-line error that names `array` and says the values overflow;
/// returns the error.
fn fails_naming(cmd: &mut Command, array: &str) -> String {
    let err = run_err_line(cmd, &format!("`{array}`"));
    assert!(err.contains("too large") && err.contains("overflow"), "{array}: {err}");
    for wrong in ["= 0", "zero", "non-finite", "NaN"] {
        assert!(!err.contains(wrong), "{array}: {err}");
    }
    err
}

fn learn_constraint(data: &Path, dir: &Path) -> Command {
    let mut cmd = nullspace();
    cmd.args(["learn-constraint", "--rows", "1", "--data"])
        .arg(data)
        .arg("--out")
        .arg(dir.join("m.json"));
    cmd
}

fn learn_policy(data: &Path, dir: &Path, method: &str) -> Command {
    let model = dir.join("truth.json");
    write_constraints(&model);
    let options = ["--models", "8", "--method", method, "--constraints", path(&model)];
    crate::policy::learn_policy(data, &dir.join("p.bin"), &options)
}

#[test]
fn learn_constraint_names_the_array_that_overflows() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("d.npz");
    let base = toy(30, 0);
    for (d, array) in [
        (scaled(&base, |d| d.u.as_mut_slice(), 1e300), "u"),
        (scaled(&base, |d| d.jacobian.as_mut().unwrap().as_mut_slice(), 1e300), "jacobian"),
    ] {
        nullspace_data::write(&data, &d).unwrap();
        fails_naming(&mut learn_constraint(&data, dir.path()), array);
    }
    // Each array alone is fine, but v = J u is 1e160 and M = sum v v^T overflows.
    let both = scaled(
        &scaled(&base, |d| d.u.as_mut_slice(), 1e80),
        |d| d.jacobian.as_mut().unwrap().as_mut_slice(),
        1e80,
    );
    nullspace_data::write(&data, &both).unwrap();
    let err = fails_naming(&mut learn_constraint(&data, dir.path()), "u");
    assert!(err.contains("`jacobian`"), "{err}");
    // Ground truth too large to score: the model is still learned and written, and the
    // metrics are reported as not computed, naming the array (not nPPE = inf).
    for (d, array) in [
        (scaled(&base, |d| d.pi.as_mut().unwrap().as_mut_slice(), 1e300), "pi"),
        (scaled(&base, |d| d.ns_u.as_mut().unwrap().as_mut_slice(), 1e300), "ns_u"),
    ] {
        nullspace_data::write(&data, &d).unwrap();
        let stdout = stdout_ok(&mut learn_constraint(&data, dir.path()));
        assert_eq!(stdout.matches("nPPE/nPOE not computed").count(), 1, "{stdout}");
        assert!(stdout.contains(&format!("`{array}`")) && stdout.contains("overflow"), "{stdout}");
        assert!(!stdout.contains("inf") && !stdout.contains("NaN"), "{stdout}");
    }
}

#[test]
fn learn_policy_names_the_array_that_overflows() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("d.npz");
    let base = toy(30, 0);
    for (d, method, array) in [
        (scaled(&base, |d| d.x.as_mut_slice(), 1e300), "cpl", "x"),
        (scaled(&base, |d| d.x.as_mut_slice(), 1e300), "ccl", "x"),
        (scaled(&base, |d| d.u.as_mut_slice(), 1e300), "ccl", "u"),
        (scaled(&base, |d| d.u.as_mut_slice(), 1e300), "cpl", "u"),
        (scaled(&base, |d| d.jacobian.as_mut().unwrap().as_mut_slice(), 1e300), "cpl", "jacobian"),
    ] {
        nullspace_data::write(&data, &d).unwrap();
        fails_naming(&mut learn_policy(&data, dir.path(), method), array);
        assert!(!dir.path().join("p.bin").exists(), "{method} {array}: a policy was written");
    }
}

#[test]
fn predict_names_the_array_that_overflows() {
    let dir = tempfile::tempdir().unwrap();
    let train = dir.path().join("train.npz");
    nullspace_data::write(&train, &toy(30, 0)).unwrap();
    run_ok(&mut learn_policy(&train, dir.path(), "cpl"));
    let pol = dir.path().join("p.bin");
    let pred = dir.path().join("pred.npz");
    let data = dir.path().join("d.npz");
    let base = toy(5, 500);
    nullspace_data::write(&data, &scaled(&base, |d| d.x.as_mut_slice(), 1e300)).unwrap();
    fails_naming(&mut predict(&pol, &data, &pred), "x");
    // x^2 = 1e308 is finite, but standardised by the training spread (about 0.6) the
    // state's squared distance to every centre overflows.
    let mut far = base.subset(&[0]);
    far.x.as_mut_slice().copy_from_slice(&[1e154, 0.0, 0.0]);
    nullspace_data::write(&data, &far).unwrap();
    fails_naming(&mut predict(&pol, &data, &pred), "x");
    assert!(!pred.exists());
    // Ground truth too large to score: the predictions are written, the metrics are
    // reported as not computed, naming the array (not nUPE NaN, nCPE 0).
    for (d, array) in [
        (scaled(&base, |d| d.pi.as_mut().unwrap().as_mut_slice(), 1e300), "pi"),
        (scaled(&base, |d| d.ns_u.as_mut().unwrap().as_mut_slice(), 1e300), "ns_u"),
    ] {
        nullspace_data::write(&data, &d).unwrap();
        let stdout = stdout_ok(&mut predict(&pol, &data, &pred));
        assert!(stdout.contains("not computed"), "{stdout}");
        assert!(stdout.contains(&format!("`{array}`")) && stdout.contains("overflow"), "{stdout}");
        assert!(!stdout.contains("nUPE ") && !stdout.contains("nCPE "), "{stdout}");
        assert!(nullspace_data::read(&pred).unwrap().pi_hat.is_some());
    }
}
