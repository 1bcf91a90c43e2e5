//! `nullspace import` on the fixtures of nullspace-import (written by the ROS 2 Python
//! writer): the arrays, the groups in command-line order, the report, and bad input.

use std::path::PathBuf;
use std::process::Command;

use nullspace_import::{read_csv, read_mcap, ImportParams, JointOrder};

use crate::common::{nullspace, run_err, run_ok, stdout_ok};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../import/tests/fixtures").join(name)
}

fn import(args: &[&str], out: &std::path::Path) -> Command {
    let mut cmd = nullspace();
    cmd.arg("import");
    for a in args {
        // Fixture names stand for their paths.
        if a.ends_with(".mcap") || a.ends_with(".csv") {
            cmd.arg(fixture(a));
        } else {
            cmd.arg(a);
        }
    }
    cmd.arg("--out").arg(out);
    cmd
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
    let stdout = stdout_ok(&mut import(&["--mcap", "lwr4.mcap", "--robot", "lwr4"], &out));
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
    let stdout = stdout_ok(&mut import(&[&args[..], &["--robot", "lwr4"]].concat(), &out));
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
    run_ok(&mut import(&["--mcap", "lwr4.mcap", "--joints", "lwr4_joint_3,lwr4_joint_1"], &out));
    let d = nullspace_data::read(&out).unwrap();
    let full = library("lwr4.mcap");
    assert_eq!(d.x.shape(), [40, 2]);
    for i in 0..40 {
        assert_eq!(d.x.row(i), [full.positions[i * 7 + 2], full.positions[i * 7]]);
    }
}

/// Runs a failing import ([`run_err`]); returns stderr after checking that no output file
/// exists.
fn fails(args: &[&str], needle: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.npz");
    let err = run_err(&mut import(args, &out), needle);
    assert!(!out.exists(), "{args:?} left {}", out.display());
    // Nothing else either (no temporary file of the atomic writer).
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    err
}

#[test]
fn bad_input_names_the_problem_and_writes_nothing() {
    let err = fails(&["--mcap", "other_topic.mcap", "--robot", "lwr4"], "no topic /joint_states");
    assert!(err.contains("/chatter (std_msgs/msg/String)"), "{err}");
    assert!(err.contains("other_topic.mcap"), "{err}");

    let args = ["--mcap", "other_topic.mcap", "--topic", "/chatter", "--robot", "lwr4"];
    fails(&args, "schema \"std_msgs/msg/String\"");

    let err = fails(&["--mcap", "truncated.mcap", "--robot", "lwr4"], "MCAP container broken");
    assert!(err.contains("truncated.mcap"), "{err}");

    let err = fails(&["--mcap", "lwr4.mcap", "--robot", "iiwa7"], "message 0: missing joint(s)");
    assert!(err.contains("lwr4_joint_1"), "{err}");

    fails(&["--mcap", "lwr4.mcap"], "--mcap needs the joint order");

    // A good file after a bad one: still nothing written.
    fails(
        &["--mcap", "lwr4.mcap", "--mcap", "truncated.mcap", "--robot", "lwr4"],
        "truncated.mcap",
    );

    let args = ["--mcap", "shuffled.mcap", "--robot", "lwr4", "--velocity", "recorded"];
    fails(&args, "message 0 has no velocity");

    fails(&["--mcap", "lwr4.mcap", "--robot", "lwr4", "--joints", "a"], "cannot be used with");

    fails(&["--csv", "missing.csv"], "missing.csv");

    fails(&["--robot", "lwr4"], "at least one recording");
}

#[test]
fn csv_errors_name_the_line_and_out_must_be_npz() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("bad.csv");
    std::fs::write(&csv, "t,a,b\n0,1,2\n0.1,1,2\n0.05,1,2\n").unwrap();
    let out = dir.path().join("bad.npz");
    run_err(
        nullspace().args(["import", "--csv"]).arg(&csv).arg("--out").arg(&out),
        "line 4: t = 0.05 is not after t = 0.1",
    );
    assert!(!out.exists());

    run_err(
        nullspace()
            .args(["import", "--csv"])
            .arg(fixture("lwr4.csv"))
            .arg("--out")
            .arg(dir.path().join("x.csv")),
        "writes a .npz file",
    );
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
    let import = |extra: &[&str]| {
        let mut cmd = nullspace();
        cmd.args(["import", "--csv"]).arg(&csv).args(extra).arg("--out").arg(&out);
        cmd
    };
    run_err(&mut import(&[]), "gap of 0.31");
    assert!(!out.exists());
    let stdout = stdout_ok(&mut import(&["--allow-gaps", "--smooth", "3"]));
    assert!(stdout.contains("1 gap(s), largest 0.310 s"), "{stdout}");
    assert!(stdout.contains("local quadratic, +-3 samples"), "{stdout}");
    assert_eq!(nullspace_data::read(&out).unwrap().x.shape(), [60, 1]);
}
