//! `learn-policy` and `predict` on a 3-D toy problem: a point robot (`jacobian` = I)
//! moving under a smooth policy, observed on four planes (one constraint row each).

use std::path::Path;
use std::process::Command;

use nullspace_data::{Dataset, Matrix, Stack};

use crate::common::{nullspace, path, run_err, run_err_line, run_ok, stdout_ok, text};

const NORMALS: [[f64; 3]; 4] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.6, 0.8], [0.6, 0.8, 0.0]];

fn policy(x: &[f64]) -> [f64; 3] {
    [-x[1] + 0.3 * x[0], x[0] + 0.2 * x[2], 0.5 - x[2] + 0.4 * x[0] * x[1]]
}

/// Samples on a deterministic grid-like pseudo-random sequence; group g uses NORMALS[g].
pub(crate) fn toy(n_per_group: usize, offset: usize) -> Dataset {
    let groups = NORMALS.len();
    let n = n_per_group * groups;
    let (mut x, mut u, mut pi, mut grp) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (g, a) in NORMALS.iter().enumerate() {
        for k in 0..n_per_group {
            let i = (offset + g * n_per_group + k) as f64;
            let p = [
                (i * 0.754_877).fract() * 2.0 - 1.0,
                (i * 0.569_840).fract() * 2.0 - 1.0,
                (i * 0.362_437).fract() * 2.0 - 1.0,
            ];
            let v = policy(&p);
            let dot: f64 = (0..3).map(|j| a[j] * v[j]).sum();
            x.extend_from_slice(&p);
            pi.extend_from_slice(&v);
            u.extend((0..3).map(|j| v[j] - dot * a[j]));
            grp.push(g as i64);
        }
    }
    let eye: Vec<f64> =
        (0..n).flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).collect();
    let mut d = Dataset::new(
        Matrix::new(n, 3, x).unwrap(),
        Matrix::new(n, 3, u.clone()).unwrap(),
        Stack::new(n, 3, 3, eye).unwrap(),
    )
    .unwrap();
    d.group = Some(grp);
    d.pi = Some(Matrix::new(n, 3, pi).unwrap());
    d.ns_u = Some(Matrix::new(n, 3, u).unwrap());
    d.lambda = Some(Stack::new(groups, 1, 3, NORMALS.iter().flatten().copied().collect()).unwrap());
    d
}

pub(crate) fn write_constraints(path: &Path) {
    let groups: Vec<serde_json::Value> = NORMALS
        .iter()
        .enumerate()
        .map(|(g, a)| serde_json::json!({"group": g, "lambda": [a], "report": {}}))
        .collect();
    let json = serde_json::json!({"method": "al-newton", "groups": groups});
    std::fs::write(path, serde_json::to_string(&json).unwrap()).unwrap();
}

fn metric(stdout: &str, name: &str) -> f64 {
    stdout
        .lines()
        .find_map(|l| l.strip_prefix(name).map(|v| v.trim().parse::<f64>().unwrap()))
        .unwrap_or_else(|| panic!("no {name} in {stdout}"))
}

/// `predict` with `policy` on `data`, writing `out`.
pub(crate) fn predict(policy: &Path, data: &Path, out: &Path) -> Command {
    let mut cmd = nullspace();
    cmd.arg("predict").arg("--policy").arg(policy).arg("--data").arg(data).arg("--out").arg(out);
    cmd
}

#[test]
fn cpl_learns_the_toy_policy_and_beats_ccl() {
    let dir = tempfile::tempdir().unwrap();
    let train = dir.path().join("train.npz");
    let test = dir.path().join("test.npz");
    let model = dir.path().join("model.json");
    nullspace_data::write(&train, &toy(300, 0)).unwrap();
    nullspace_data::write(&test, &toy(25, 10_000)).unwrap();
    write_constraints(&model);
    let mut scores = Vec::new();
    for method in ["cpl", "ccl"] {
        let pol = dir.path().join(format!("{method}.bin"));
        let pred = dir.path().join(format!("{method}.npz"));
        let mut learn = nullspace();
        learn.args([
            "learn-policy",
            "--method",
            method,
            "--models",
            "20",
            "--width",
            "0.5",
            "--ridge",
            "1e-8",
        ]);
        learn.arg("--data").arg(&train).arg("--out").arg(&pol);
        if method == "cpl" {
            learn.arg("--constraints").arg(&model);
        }
        run_ok(&mut learn);
        let stdout = stdout_ok(&mut predict(&pol, &test, &pred));
        let back = nullspace_data::read(&pred).unwrap();
        assert_eq!(back.pi_hat.as_ref().unwrap().shape(), [100, 3]);
        scores.push((metric(&stdout, "nUPE"), metric(&stdout, "nCPE"), metric(&stdout, "nCCE")));
    }
    let (cpl, ccl) = (scores[0], scores[1]);
    // Metric ordering nUPE >= nCPE >= nCCE (eq. 4-6), and CPL's accuracy on a smooth policy.
    assert!(cpl.0 >= cpl.1 && cpl.1 >= cpl.2 - 1e-12, "{cpl:?}");
    assert!(cpl.0 < 0.05 && cpl.1 < 0.02, "cpl {cpl:?}");
    // CCL sees one equation per sample, CPL two: CCL is worse on nUPE and nCPE (1.9x and
    // 1.8x on this deterministic data set).
    assert!(ccl.0 > 1.5 * cpl.0 && ccl.1 > 1.5 * cpl.1, "cpl {cpl:?} ccl {ccl:?}");
}

#[test]
fn ccl_weights_reach_the_fit_and_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let train = dir.path().join("train.npz");
    nullspace_data::write(&train, &toy(300, 0)).unwrap();
    let fixed = ["--models", "20", "--width", "0.5", "--ridge", "1e-8"];
    let mut bytes = Vec::new();
    for (weights, said) in [("squared-norm", "weighted by |u|^2"), ("uniform", "counted equally")] {
        let pol = dir.path().join(format!("{weights}.bin"));
        let out = stdout_ok(&mut learn_ccl(
            &train,
            &pol,
            &[&fixed[..], &["--ccl-weights", weights]].concat(),
        ));
        assert!(out.contains(said), "{weights}: {out}");
        bytes.push(std::fs::read(&pol).unwrap());
    }
    // the default is squared-norm, and the two weightings give different fits
    let pol = dir.path().join("default.bin");
    let out = stdout_ok(&mut learn_ccl(&train, &pol, &fixed));
    assert!(out.contains("weighted by |u|^2"), "{out}");
    assert_eq!(std::fs::read(&pol).unwrap(), bytes[0]);
    assert_ne!(bytes[0], bytes[1]);
}

#[test]
fn learn_policy_errors_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let train = dir.path().join("train.npz");
    nullspace_data::write(&train, &toy(20, 0)).unwrap();
    let pol = dir.path().join("p.bin");
    // CPL without constraints.
    run_err(&mut learn_policy(&train, &pol, &["--method", "cpl"]), "--constraints");
    // A group without learned constraints.
    let model = dir.path().join("m.json");
    std::fs::write(
        &model,
        r#"{"method":"eigen","groups":[{"group":0,"lambda":[[0,0,1]],"report":{}}]}"#,
    )
    .unwrap();
    run_err(
        &mut learn_policy(&train, &pol, &["--method", "cpl", "--constraints", path(&model)]),
        "constraint set (group) 1 has no constraint model",
    );
    // More models than samples.
    let mut cmd = learn_policy(&train, &pol, &["--method", "ccl", "--models", "1000"]);
    run_err(&mut cmd, "local models requested");
    // A corrupt policy file.
    std::fs::write(&pol, b"NSPOLICY but not really").unwrap();
    run_err(&mut predict(&pol, &train, &dir.path().join("o.npz")), path(&pol));
}

#[test]
fn constraint_files_that_are_not_orthonormal_constraints_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let train = dir.path().join("train.npz");
    nullspace_data::write(&train, &toy(20, 0)).unwrap();
    let model = dir.path().join("m.json");
    let every_group = |lambda: &str| {
        let groups: Vec<String> = (0..NORMALS.len())
            .map(|g| format!(r#"{{"group":{g},"lambda":{lambda},"report":{{}}}}"#))
            .collect();
        format!(r#"{{"method":"eigen","groups":[{}]}}"#, groups.join(","))
    };
    let duplicate = r#"{"method":"eigen","groups":[{"group":0,"lambda":[[0,0,1]],"report":{}},{"group":0,"lambda":[[0,0,1]],"report":{}}]}"#;
    for (text, needle) in [
        // A zero Lambda would silently act as no constraint.
        (every_group("[[0,0,0]]"), "not orthonormal"),
        (every_group("[[1,0,0],[1,0,0]]"), "not orthonormal"),
        // s = t leaves no null space.
        (every_group("[[1,0,0],[0,1,0],[0,0,1]]"), "1 <= s < t"),
        (duplicate.to_owned(), "appears twice"),
    ] {
        std::fs::write(&model, &text).unwrap();
        let pol = dir.path().join("p.bin");
        run_err(
            &mut learn_policy(&train, &pol, &["--method", "cpl", "--constraints", path(&model)]),
            needle,
        );
    }
}

#[test]
fn predict_writes_its_output_even_when_the_ground_truth_cannot_be_scored() {
    let dir = tempfile::tempdir().unwrap();
    let train = dir.path().join("train.npz");
    nullspace_data::write(&train, &toy(20, 0)).unwrap();
    let pol = dir.path().join("p.bin");
    run_ok(&mut learn_policy(&train, &pol, &["--method", "ccl"]));
    // One sample with ground truth: the metrics' variance is undefined.
    let one = dir.path().join("one.npz");
    let d = toy(20, 0).subset(&[0]);
    nullspace_data::write(&one, &d).unwrap();
    let out_file = dir.path().join("pred.npz");
    let stdout = stdout_ok(&mut predict(&pol, &one, &out_file));
    assert!(stdout.contains("not computed"), "{stdout}");
    assert!(nullspace_data::read(&out_file).unwrap().pi_hat.is_some());
}

/// `learn-policy` on `train` with `options`, writing `out`.
pub(crate) fn learn_policy(train: &Path, out: &Path, options: &[&str]) -> Command {
    let mut cmd = nullspace();
    cmd.arg("learn-policy").args(options).arg("--data").arg(train).arg("--out").arg(out);
    cmd
}

/// `learn-policy --method ccl` on `train` with extra options.
fn learn_ccl(train: &Path, out: &Path, options: &[&str]) -> Command {
    learn_ccl_model(train, out, "local-linear", options)
}

/// [`learn_ccl`] with the model family `model` (`""`: chosen by cross-validation).
fn learn_ccl_model(train: &Path, out: &Path, model: &str, options: &[&str]) -> Command {
    let family: &[&str] = if model.is_empty() { &[] } else { &["--model", model] };
    learn_policy(train, out, &[&["--method", "ccl"], family, options].concat())
}

#[test]
fn degenerate_field_options_are_refused_or_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let train = dir.path().join("train.npz");
    nullspace_data::write(&train, &toy(100, 0)).unwrap();
    let pol = dir.path().join("p.bin");
    // No sample in any receptive field: the policy would be zero everywhere; nothing written.
    let mut cmd = learn_ccl(&train, &pol, &["--width", "1e-9", "--models", "10"]);
    let err = run_err_line(&mut cmd, "no training sample");
    assert!(err.contains("--width 1e-9"), "{err}");
    assert!(!pol.exists());
    // Widths whose square under- or overflows are refused by name.
    for width in ["1e-200", "1e200", "0"] {
        let err = run_err(&mut learn_ccl(&train, &pol, &["--width", width]), "between");
        assert!(err.contains("--width"), "{width}: {err}");
        assert!(!pol.exists());
    }
    // Tiny fields under the coverage rule: about one model per sample, written but warned.
    let out = run_ok(&mut learn_ccl(&train, &pol, &["--width", "1e-9"]));
    let (stdout, err) = (text(&out.stdout), text(&out.stderr));
    assert!(err.starts_with("warning: ") && err.contains("--width 1e-9"), "{err}");
    assert!(err.contains("fewer effective samples than the 4 coefficients"), "{err}");
    assert!(stdout.contains("effective samples: median 1.0"), "{stdout}");
    assert!(pol.exists());
    // Fixed models with small fields: most of them get no sample at all.
    let out = run_ok(&mut learn_ccl(&train, &pol, &["--width", "0.02", "--models", "40"]));
    let err = text(&out.stderr);
    assert!(err.contains("local models have no training sample") && err.contains("--models 40"));
    // Huge fields: every model sees every sample alike, one global linear model.
    let out = run_ok(&mut learn_ccl(&train, &pol, &["--width", "1e9", "--models", "10"]));
    let err = text(&out.stderr);
    assert!(err.contains("one global linear model") && err.contains("--width 1e9"), "{err}");
    // The defaults warn about nothing, and say what cross-validation chose.
    let out = run_ok(&mut learn_ccl_model(&train, &pol, "", &[]));
    let (stdout, err) = (text(&out.stdout), text(&out.stderr));
    assert!(err.is_empty(), "{err}");
    assert!(stdout.contains("samples per local model"), "{stdout}");
    assert!(stdout.contains("-fold cross-validation over constraint groups"), "{stdout}");
    // --samples-per-model only steers the coverage rule: with --models it is refused.
    let mut cmd = learn_ccl(&train, &pol, &["--models", "5", "--samples-per-model", "3"]);
    run_err(&mut cmd, "--samples-per-model");
}

#[test]
fn learn_policy_help_explains_the_degenerate_fields() {
    let help = stdout_ok(nullspace().args(["learn-policy", "--help"]));
    for needle in ["no training sample in any", "warning line", "one global linear model"] {
        assert!(help.contains(needle), "{needle:?} not in\n{help}");
    }
}

#[test]
fn policy_files_are_byte_identical_across_runs_and_thread_counts() {
    let dir = tempfile::tempdir().unwrap();
    let train = dir.path().join("train.npz");
    nullspace_data::write(&train, &toy(40, 0)).unwrap();
    let model = dir.path().join("truth.json");
    write_constraints(&model);
    for method in ["cpl", "ccl"] {
        let mut files = Vec::new();
        for threads in ["1", "2", "2"] {
            let out = dir.path().join(format!("{method}-{}.bin", files.len()));
            let options = ["--method", method, "--models", "6", "--constraints", path(&model)];
            run_ok(learn_policy(&train, &out, &options).env("RAYON_NUM_THREADS", threads));
            files.push(std::fs::read(&out).unwrap());
        }
        assert!(files.windows(2).all(|w| w[0] == w[1]), "{method}: policy files differ");
    }
}
