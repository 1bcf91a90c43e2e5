//! `nullspace learn-constraint`.

use std::process::Command;

use crate::common::{nullspace, read_json, run_err, run_ok, stdout_ok};

fn simulate(dir: &std::path::Path) -> std::path::PathBuf {
    let data = dir.join("w.npz");
    let args = ["--configs", "3", "--constraints", "2", "--points", "40", "--seed", "3"];
    run_ok(&mut crate::simulate::simulate("wiping", &args, &data));
    data
}

#[test]
fn learns_one_lambda_per_group_with_errors() {
    let dir = tempfile::tempdir().unwrap();
    let data = simulate(dir.path());
    for method in ["al-newton", "eigen", "spherical-lm"] {
        let model = dir.path().join(format!("{method}.json"));
        let stdout = stdout_ok(&mut learn_with(
            &data,
            &model,
            &["--rows", "3", "--method", method, "--seed", "1"],
        ));
        assert!(stdout.contains("nPPE") && stdout.contains("identifiability"), "{stdout}");
        let json = read_json(&model);
        assert_eq!(json["method"], method);
        let groups = json["groups"].as_array().unwrap();
        assert_eq!(groups.len(), 2);
        for (g, group) in groups.iter().enumerate() {
            assert_eq!(group["group"], g as i64);
            let lam = group["lambda"].as_array().unwrap();
            assert_eq!(lam.len(), 3);
            assert_eq!(lam[0].as_array().unwrap().len(), 9);
            assert!(group["report"]["max_constraint_violation"].as_f64().unwrap() < 1e-12);
            let nppe = group["nppe"].as_f64().unwrap();
            assert!(nppe < if method == "spherical-lm" { 1e-6 } else { 1e-20 }, "{method}: {nppe}");
            let npoe = group["npoe"].as_f64().unwrap();
            assert!(npoe <= nppe * (1.0 + 1e-9), "nPOE {npoe} must not exceed nPPE {nppe}");
        }
    }
}

#[test]
fn automatic_rows_and_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let data = simulate(dir.path());
    let model = dir.path().join("m.json");
    let stdout = stdout_ok(&mut learn_with(&data, &model, &[]));
    assert!(stdout.contains("3 rows (chosen"), "{stdout}");
    run_err(&mut learn_with(&data, &model, &["--method", "newton"]), "newton");
    run_err(
        nullspace().args(["learn-constraint", "--data", "/nonexistent.npz", "--out"]).arg(&model),
        "/nonexistent.npz",
    );
    run_err(&mut learn_with(&data, &model, &["--rows", "9"]), "s = 9");
}

#[test]
fn an_output_path_that_would_overwrite_the_data_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let data = simulate(dir.path());
    let before = std::fs::read(&data).unwrap();
    for (cmd, out) in [
        (vec!["learn-constraint"], data.clone()),
        (vec!["learn-constraint"], dir.path().join("model.npz")),
        (vec!["learn-policy", "--method", "ccl"], data.clone()),
    ] {
        run_err(nullspace().args(&cmd).arg("--data").arg(&data).arg("--out").arg(&out), "--out");
    }
    assert_eq!(std::fs::read(&data).unwrap(), before, "the data file changed");
    assert!(!dir.path().join("model.npz").exists());
}

/// `learn-constraint --rows 3` on `data`, writing `model`.
pub(crate) fn learn(data: &std::path::Path, model: &std::path::Path) -> Command {
    learn_with(data, model, &["--rows", "3"])
}

/// `nullspace learn-constraint --data DATA OPTIONS --out MODEL`.
fn learn_with(data: &std::path::Path, model: &std::path::Path, options: &[&str]) -> Command {
    let mut cmd = nullspace();
    cmd.args(["learn-constraint", "--data"]).arg(data).args(options).arg("--out").arg(model);
    cmd
}

/// The file names in `dir`, sorted.
fn listing(dir: &std::path::Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn the_model_goes_through_a_unique_temporary_that_never_outlives_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let data = simulate(dir.path());
    // Whatever sits at `<out>.json.tmp` (another run's temporary, under the name a fixed
    // scheme would use) is neither overwritten nor moved into place.
    let model = dir.path().join("m.json");
    let other = dir.path().join("m.json.tmp");
    std::fs::write(&other, "another run").unwrap();
    run_ok(&mut learn(&data, &model));
    assert_eq!(std::fs::read_to_string(&other).unwrap(), "another run");
    assert_eq!(read_json(&model)["groups"].as_array().unwrap().len(), 2);
    // Like `File::create`: the model is not private to its owner (0666 less the umask).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let plain = dir.path().join("plain");
        std::fs::File::create(&plain).unwrap();
        let mode = |p: &std::path::Path| std::fs::metadata(p).unwrap().permissions().mode();
        assert_eq!(mode(&model) & 0o777, mode(&plain) & 0o777);
        std::fs::remove_file(&plain).unwrap();
    }
    // A write that fails at the end (the target is a folder) leaves no temporary behind.
    let blocked = dir.path().join("blocked.json");
    std::fs::create_dir(&blocked).unwrap();
    std::fs::write(blocked.join("keep"), "x").unwrap();
    run_err(&mut learn(&data, &blocked), "blocked.json");
    assert_eq!(listing(dir.path()), ["blocked.json", "m.json", "m.json.tmp", "w.npz"]);
    assert_eq!(listing(&blocked), ["keep"]);
}

/// The model the library learns and scores with the whole data set in memory.
fn in_memory(data: &std::path::Path, params: &nullspace_constraints::ConstraintParams) -> String {
    use nullspace_constraints::{ConstraintTruth, GroupedConstraints};
    let ds = nullspace_data::read(data).unwrap();
    let jac = ds.jacobian.as_ref().unwrap().view();
    let mut learned =
        GroupedConstraints::learn(jac, ds.u.view(), ds.group.as_deref(), params).unwrap();
    let (pi, ns_u) = (ds.pi.as_ref().unwrap(), ds.ns_u.as_ref().unwrap());
    let truth = ConstraintTruth { pi: pi.view(), ns_u: ns_u.view(), u: ds.u.view() };
    let scores = learned.scores(jac, ds.group.as_deref(), &truth).unwrap();
    learned.set_scores(&scores);
    learned.to_json().unwrap()
}

#[test]
fn the_streamed_file_gives_the_in_memory_model_byte_for_byte() {
    use nullspace_constraints::{ConstraintMethod, ConstraintParams};
    let dir = tempfile::tempdir().unwrap();
    // More samples than a block of the streamed read, so that blocks split the groups.
    let data = dir.path().join("w.npz");
    let args = ["--configs", "90", "--constraints", "3", "--points", "40", "--seed", "4"];
    run_ok(&mut crate::simulate::simulate("wiping", &args, &data));
    let bin = dir.path().join("w.bin");
    nullspace_data::write(&bin, &nullspace_data::read(&data).unwrap()).unwrap();
    for (method, name) in
        [(ConstraintMethod::AlNewton, "al-newton"), (ConstraintMethod::Eigen, "eigen")]
    {
        let params = ConstraintParams { method, rows: Some(3), seed: 1, ..Default::default() };
        let expected = in_memory(&data, &params);
        for file in [&data, &bin] {
            let model = dir.path().join("m.json");
            run_ok(&mut learn_with(
                file,
                &model,
                &["--rows", "3", "--method", name, "--seed", "1"],
            ));
            assert_eq!(std::fs::read_to_string(&model).unwrap(), expected, "{}", file.display());
        }
    }
}
