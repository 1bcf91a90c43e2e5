//! `nullspace import` on the fixtures of nullspace-import (written by the ROS 2 Python
//! writer): the arrays, the groups in command-line order, the report, and bad input.

use std::path::PathBuf;
use std::process::{Command, Output};

use nullspace_import::{read_csv, read_mcap, ImportParams, JointOrder};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../import/tests/fixtures").join(name)
}

fn import(args: &[&str], out: &std::path::Path) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_nullspace"));
    cmd.arg("import");
    for a in args {
        // Fixture names stand for their paths.
        if a.ends_with(".mcap") || a.ends_with(".csv") {
            cmd.arg(fixture(a));
        } else {
            cmd.arg(a);
        }
    }
    cmd.arg("--out").arg(out).output().unwrap()
}

fn lwr4_params() -> ImportParams {
    let joints = (1..=7).map(|i| format!("lwr4_joint_{i}")).collect();
    ImportParams { joints: JointOrder::Names(joints), ..ImportParams::default() }
}

fn library(name: &str) -> nullspace_import::Recording {
    let file = std::io::BufReader::new(std::fs::File::open(fixture(name)).unwrap());
    if name.ends_with(".csv") {
        read_csv(file, &lwr4_params()).unwrap()
    } else {
        read_mcap(file, &lwr4_params()).unwrap()
    }
}

#[test]
fn one_bag_gives_t_x_u_in_the_robot_joint_order() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec.npz");
    let run = import(&["--mcap", "lwr4.mcap", "--robot", "lwr4"], &out);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("40 messages, 7 joints matched, velocity recorded"), "{stdout}");
    assert!(stdout.contains(" Hz over ") && stdout.contains("no gaps"), "{stdout}");
    let d = nullspace_data::read(&out).unwrap();
    let want = library("lwr4.mcap");
    assert_eq!(d.x.shape(), [40, 7]);
    assert_eq!(d.x.as_slice(), &want.positions[..]);
    assert_eq!(d.u.as_slice(), &want.velocities[..]);
    assert_eq!(d.t.as_deref(), Some(&want.t[..]));
    assert!(d.group.is_none() && d.jacobian.is_none());
}

#[test]
fn several_files_are_groups_in_the_order_given() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("all.npz");
    let args = ["--mcap", "shuffled.mcap", "--csv", "lwr4.csv", "--mcap", "lwr4.mcap"];
    let run = import(&[&args[..], &["--robot", "lwr4"]].concat(), &out);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("2 ignored: gripper_left, gripper_right"), "{stdout}");
    assert!(stdout.contains("velocity differentiated (3-point)"), "{stdout}");
    let d = nullspace_data::read(&out).unwrap();
    assert_eq!(d.groups(), vec![0, 1, 2]);
    let mut x = Vec::new();
    for (g, name) in ["shuffled.mcap", "lwr4.csv", "lwr4.mcap"].iter().enumerate() {
        let rec = library(name);
        let rows = d.indices_of_group(g as i64);
        assert_eq!(rows.len(), rec.len(), "{name}");
        x.extend(rec.positions);
    }
    assert_eq!(d.x.as_slice(), &x[..]);
}

#[test]
fn joints_flag_picks_and_orders_columns() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("two.npz");
    let run = import(&["--mcap", "lwr4.mcap", "--joints", "lwr4_joint_3,lwr4_joint_1"], &out);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let d = nullspace_data::read(&out).unwrap();
    let full = library("lwr4.mcap");
    assert_eq!(d.x.shape(), [40, 2]);
    for i in 0..40 {
        assert_eq!(d.x.row(i), [full.positions[i * 7 + 2], full.positions[i * 7]]);
    }
}

/// Runs a failing import; returns stderr after checking that no output file exists.
fn fails(args: &[&str]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.npz");
    let run = import(args, &out);
    assert!(!run.status.success(), "{args:?} succeeded");
    assert!(!out.exists(), "{args:?} left {}", out.display());
    // Nothing else either (no temporary file of the atomic writer).
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    String::from_utf8_lossy(&run.stderr).into_owned()
}

#[test]
fn bad_input_names_the_problem_and_writes_nothing() {
    let err = fails(&["--mcap", "other_topic.mcap", "--robot", "lwr4"]);
    assert!(
        err.contains("no topic /joint_states") && err.contains("/chatter (std_msgs/msg/String)"),
        "{err}"
    );
    assert!(err.contains("other_topic.mcap"), "{err}");

    let err = fails(&["--mcap", "other_topic.mcap", "--topic", "/chatter", "--robot", "lwr4"]);
    assert!(err.contains("schema \"std_msgs/msg/String\""), "{err}");

    let err = fails(&["--mcap", "truncated.mcap", "--robot", "lwr4"]);
    assert!(err.contains("MCAP container broken") && err.contains("truncated.mcap"), "{err}");

    let err = fails(&["--mcap", "lwr4.mcap", "--robot", "iiwa7"]);
    assert!(err.contains("message 0: missing joint(s)") && err.contains("lwr4_joint_1"), "{err}");

    let err = fails(&["--mcap", "lwr4.mcap"]);
    assert!(err.contains("--mcap needs the joint order"), "{err}");

    // A good file after a bad one: still nothing written.
    let err = fails(&["--mcap", "lwr4.mcap", "--mcap", "truncated.mcap", "--robot", "lwr4"]);
    assert!(err.contains("truncated.mcap"), "{err}");

    let err = fails(&["--mcap", "shuffled.mcap", "--robot", "lwr4", "--velocity", "recorded"]);
    assert!(err.contains("message 0 has no velocity"), "{err}");

    let err = fails(&["--mcap", "lwr4.mcap", "--robot", "lwr4", "--joints", "a"]);
    assert!(err.contains("cannot be used with"), "{err}");

    let err = fails(&["--csv", "missing.csv"]);
    assert!(err.contains("missing.csv"), "{err}");

    let err = fails(&["--robot", "lwr4"]);
    assert!(err.contains("at least one recording"), "{err}");
}

#[test]
fn csv_errors_name_the_line_and_out_must_be_npz() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("bad.csv");
    std::fs::write(&csv, "t,a,b\n0,1,2\n0.1,1,2\n0.05,1,2\n").unwrap();
    let out = dir.path().join("bad.npz");
    let run = Command::new(env!("CARGO_BIN_EXE_nullspace"))
        .args(["import", "--csv"])
        .arg(&csv)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("line 4: t = 0.05 is not after t = 0.1"), "{err}");
    assert!(!out.exists());

    let run = Command::new(env!("CARGO_BIN_EXE_nullspace"))
        .args(["import", "--csv"])
        .arg(fixture("lwr4.csv"))
        .arg("--out")
        .arg(dir.path().join("x.csv"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("writes a .npz file"));
}

#[test]
fn allow_gaps_and_smoothing_flags() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("gap.csv");
    let mut text = String::from("t,q1\n");
    for i in (0..30).chain(60..90) {
        text += &format!("{},{}\n", i as f64 * 0.01, (i as f64 * 0.01).sin());
    }
    std::fs::write(&csv, text).unwrap();
    let out = dir.path().join("gap.npz");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_nullspace"))
            .args(["import", "--csv"])
            .arg(&csv)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let refused = run(&[]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("gap of 0.31"), "{refused:?}");
    assert!(!out.exists());
    let kept = run(&["--allow-gaps", "--smooth", "3"]);
    assert!(kept.status.success(), "{}", String::from_utf8_lossy(&kept.stderr));
    let stdout = String::from_utf8_lossy(&kept.stdout);
    assert!(stdout.contains("1 gap(s), largest 0.310 s"), "{stdout}");
    assert!(stdout.contains("local quadratic, +-3 samples"), "{stdout}");
    assert_eq!(nullspace_data::read(&out).unwrap().x.shape(), [60, 1]);
}
