//! `nullspace rollout`: the last step of the user's path (docs/own-robot.md), after
//! `simulate demonstrations`, `learn-constraint` and `learn-policy`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use crate::common::{nullspace, path, read_json, run_err, run_ok, stdout_ok};
use crate::learn_constraint::learn;
use crate::policy::learn_policy;
use crate::simulate::simulate;

/// Demonstrations, their learned constraints and an LWCPL policy, made once.
fn fixture() -> &'static (tempfile::TempDir, PathBuf, PathBuf, PathBuf) {
    static CELL: OnceLock<(tempfile::TempDir, PathBuf, PathBuf, PathBuf)> = OnceLock::new();
    CELL.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (data, model, policy) =
            (dir.path().join("d.npz"), dir.path().join("c.json"), dir.path().join("p.bin"));
        let config = dir.path().join("config.json");
        std::fs::write(&config, r#"{"duration": [2.0, 2.5]}"#).unwrap();
        let args = ["--orientations", "2", "--repeats", "2", "--config", path(&config)];
        run_ok(&mut simulate("demonstrations", &args, &data));
        run_ok(&mut learn(&data, &model));
        run_ok(&mut learn_policy(
            &data,
            &policy,
            &["--method", "cpl", "--constraints", path(&model)],
        ));
        (dir, data, model, policy)
    })
}

fn rollout(data: &Path, extra: &[&str], out: &Path) -> Command {
    let (_, _, model, policy) = fixture();
    let mut cmd = nullspace();
    cmd.args(["rollout", "--robot", "lwr4", "--duration", "1.5", "--policy"])
        .arg(policy)
        .arg("--constraints")
        .arg(model)
        .arg("--data")
        .arg(data)
        .args(extra)
        .arg("--out")
        .arg(out);
    cmd
}

#[test]
fn one_rollout_per_recording_with_the_three_metrics() {
    let (_, data, _, _) = fixture();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let stdout = stdout_ok(&mut rollout(data, &[], &out));
    assert!(stdout.contains("4 rollouts of 1.5 s"), "{stdout}");
    let v = read_json(&out);
    let rows = v["rollouts"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let d = nullspace_data::read(data).unwrap();
    let mut groups = Vec::new();
    for r in rows {
        for key in ["surface_distance", "swept_angle", "radius"] {
            assert!(r[key].as_f64().unwrap().is_finite(), "{r}");
            assert!(r["recording"][key].as_f64().unwrap().is_finite(), "{r}");
        }
        // Starts are where a recording's clock restarts.
        let s = r["start_sample"].as_u64().unwrap() as usize;
        assert_eq!(d.t.as_ref().unwrap()[s], 0.0);
        groups.push(r["group"].as_i64().unwrap());
        // The recording wipes in contact: its own metrics are those of a wipe.
        assert!(r["recording"]["surface_distance"].as_f64().unwrap() < 5e-3, "{r}");
        assert!(r["recording"]["radius"].as_f64().unwrap() > 0.01, "{r}");
    }
    assert_eq!(groups, vec![0, 0, 1, 1]);
    // One group only.
    let stdout = stdout_ok(&mut rollout(data, &["--group", "1"], &out));
    assert!(stdout.contains("2 rollouts"), "{stdout}");
}

#[test]
fn bad_arguments_are_named_and_write_nothing() {
    let (_, data, _, _) = fixture();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let fails = |data: &Path, extra: &[&str], out: &Path, needle: &str| {
        run_err(&mut rollout(data, extra, out), needle);
        assert!(!out.exists(), "{extra:?} left {}", out.display());
    };
    fails(data, &["--group", "7"], &out, "no recording starts in group");
    fails(data, &["--normal", "0,0,0"], &out, "--normal 0,0,0 has no direction");
    fails(data, &["--normal", "0,1"], &out, "--normal needs three values");
    fails(data, &["--step", "0"], &out, "`step`");
    fails(data, &[], &dir.path().join("r.npz"), "writes a .json file");
    // Without `lambda` the true surface must be given.
    let mut d = nullspace_data::read(data).unwrap();
    d.lambda = None;
    let bare = dir.path().join("bare.npz");
    nullspace_data::write(&bare, &d).unwrap();
    fails(&bare, &[], &out, "pass --normal");
    // ... and then it runs.
    run_ok(&mut rollout(&bare, &["--normal", "0,0,1", "--group", "0"], &out));
    assert!(out.exists());
}
