//! `nullspace rollout`: the last step of the user's path (docs/own-robot.md), after
//! `simulate demonstrations`, `learn-constraint` and `learn-policy`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn nullspace() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nullspace"))
}

fn ok(out: Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Demonstrations, their learned constraints and an LWCPL policy, made once.
fn fixture() -> &'static (tempfile::TempDir, PathBuf, PathBuf, PathBuf) {
    static CELL: OnceLock<(tempfile::TempDir, PathBuf, PathBuf, PathBuf)> = OnceLock::new();
    CELL.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (data, model, policy) =
            (dir.path().join("d.npz"), dir.path().join("c.json"), dir.path().join("p.bin"));
        let config = dir.path().join("config.json");
        std::fs::write(&config, r#"{"duration": [2.0, 2.5]}"#).unwrap();
        ok(nullspace()
            .args(["simulate", "demonstrations", "--orientations", "2", "--repeats", "2"])
            .arg("--config")
            .arg(&config)
            .arg("--out")
            .arg(&data)
            .output()
            .unwrap());
        ok(nullspace()
            .args(["learn-constraint", "--rows", "3", "--data"])
            .arg(&data)
            .arg("--out")
            .arg(&model)
            .output()
            .unwrap());
        ok(nullspace()
            .args(["learn-policy", "--method", "cpl", "--data"])
            .arg(&data)
            .arg("--constraints")
            .arg(&model)
            .arg("--out")
            .arg(&policy)
            .output()
            .unwrap());
        (dir, data, model, policy)
    })
}

fn rollout(data: &Path, extra: &[&str], out: &Path) -> Output {
    let (_, _, model, policy) = fixture();
    nullspace()
        .args(["rollout", "--robot", "lwr4", "--duration", "1.5", "--policy"])
        .arg(policy)
        .arg("--constraints")
        .arg(model)
        .arg("--data")
        .arg(data)
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn one_rollout_per_recording_with_the_three_metrics() {
    let (_, data, _, _) = fixture();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let stdout = ok(rollout(data, &[], &out));
    assert!(stdout.contains("4 rollouts of 1.5 s"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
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
    let stdout = ok(rollout(data, &["--group", "1"], &out));
    assert!(stdout.contains("2 rollouts"), "{stdout}");
}

#[test]
fn bad_arguments_are_named_and_write_nothing() {
    let (_, data, _, _) = fixture();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let fails = |data: &Path, extra: &[&str], out: &Path| -> String {
        let run = rollout(data, extra, out);
        assert!(!run.status.success(), "{extra:?} succeeded");
        assert!(!out.exists(), "{extra:?} left {}", out.display());
        String::from_utf8_lossy(&run.stderr).into_owned()
    };
    let err = fails(data, &["--group", "7"], &out);
    assert!(err.contains("no recording starts in group"), "{err}");
    let err = fails(data, &["--normal", "0,0,0"], &out);
    assert!(err.contains("--normal 0,0,0 has no direction"), "{err}");
    let err = fails(data, &["--normal", "0,1"], &out);
    assert!(err.contains("--normal needs three values"), "{err}");
    let err = fails(data, &["--step", "0"], &out);
    assert!(err.contains("`step`"), "{err}");
    let err = fails(data, &[], &dir.path().join("r.npz"));
    assert!(err.contains("writes a .json file"), "{err}");
    // Without `lambda` the true surface must be given.
    let mut d = nullspace_data::read(data).unwrap();
    d.lambda = None;
    let bare = dir.path().join("bare.npz");
    nullspace_data::write(&bare, &d).unwrap();
    let err = fails(&bare, &[], &out);
    assert!(err.contains("pass --normal"), "{err}");
    // ... and then it runs.
    ok(rollout(&bare, &["--normal", "0,0,1", "--group", "0"], &out));
    assert!(out.exists());
}
