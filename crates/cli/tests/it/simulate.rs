//! `nullspace simulate wiping`, `nullspace simulate demonstrations` and `nullspace simulate reaching`.

use std::path::Path;
use std::process::Command;

use crate::common::{nullspace, run_err, run_ok, stdout_ok};
use crate::separate::separate;

/// `nullspace simulate SIMULATOR ARGS... --out OUT`.
pub(crate) fn simulate(simulator: &str, args: &[&str], out: &Path) -> Command {
    let mut cmd = nullspace();
    cmd.args(["simulate", simulator]).args(args).arg("--out").arg(out);
    cmd
}

#[test]
fn wiping_writes_a_loadable_data_set_with_the_documented_arrays() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.npz");
    let args = |threads| {
        let common = ["--configs", "2", "--constraints", "2", "--points", "20", "--noise", "0.02"];
        [&common[..], &["--seed", "3", "--threads", threads]].concat()
    };
    let stdout = stdout_ok(&mut simulate("wiping", &args("2"), &out));
    assert!(stdout.contains("80 samples") && stdout.contains("acceptance"), "{stdout}");
    let d = nullspace_data::read(&out).unwrap();
    assert_eq!([d.x.rows(), d.x.cols()], [80, 9]);
    assert_eq!(d.jacobian.as_ref().unwrap().shape(), [80, 9, 7]);
    assert_eq!(d.lambda.as_ref().map(|l| l.shape()), Some([2, 3, 9]));
    assert_eq!(d.groups(), vec![0, 1]);
    assert!(d.pi.is_some() && d.ns_u.is_some() && d.u_obs.is_some() && d.ts_u.is_some());
    assert_eq!(d.meta.seed, Some(3));

    // Same seed, one thread, .bin: the same data.
    let bin = dir.path().join("w.bin");
    run_ok(&mut simulate("wiping", &args("1"), &bin));
    assert_eq!(nullspace_data::read(&bin).unwrap(), d);
}

#[test]
fn wiping_rejects_bad_arguments_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    for (args, needle) in [
        (vec!["--noise=-1"], "noise"),
        (vec!["--points", "1"], "points"),
        (vec!["--configs", "0"], "configs"),
        (vec!["--configs", "18446744073709551615", "--constraints", "2"], "samples"),
        (vec!["--configs", "100000", "--constraints", "1000"], "samples"),
    ] {
        run_err(&mut simulate("wiping", &args, &dir.path().join("x.npz")), needle);
    }
    let args = ["--configs", "1", "--constraints", "1"];
    run_err(&mut simulate("wiping", &args, &dir.path().join("x.csv")), "--out");
}

#[test]
fn wiping_runs_on_the_lwr4_and_names_a_missing_robot_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.npz");
    let small = ["--configs", "1", "--constraints", "1", "--points", "20"];
    run_ok(&mut simulate("wiping", &[&["--robot", "lwr4"], &small[..]].concat(), &out));
    let lwr = nullspace_data::read(&out).unwrap();
    run_ok(&mut simulate("wiping", &small, &dir.path().join("i.npz")));
    assert_ne!(nullspace_data::read(&dir.path().join("i.npz")).unwrap().x, lwr.x);
    let missing = ["--robot", "no/such.urdf"];
    run_err(&mut simulate("wiping", &missing, &dir.path().join("x.npz")), "no/such.urdf");
}

#[test]
fn demonstrations_write_time_stamps_and_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.npz");
    let config = dir.path().join("c.json");
    std::fs::write(&config, r#"{"duration": [1.0, 1.5]}"#).unwrap();
    let run = |threads: &str, out: &Path| {
        let mut cmd = nullspace();
        cmd.args(["simulate", "demonstrations", "--orientations", "2", "--repeats", "2"])
            .args(["--rate", "200", "--residual", "0.05", "--seed", "4", "--threads", threads])
            .arg("--config")
            .arg(&config)
            .arg("--out")
            .arg(out);
        cmd
    };
    let stdout = stdout_ok(&mut run("2", &out));
    assert!(stdout.contains("4 demonstrations") && stdout.contains("residual 5.0%"), "{stdout}");
    let d = nullspace_data::read(&out).unwrap();
    let n = d.len();
    assert!((4 * 201..=4 * 301).contains(&n), "{n} samples");
    assert_eq!(d.t.as_ref().map(Vec::len), Some(n));
    assert_eq!(d.jacobian.as_ref().unwrap().shape(), [n, 9, 7]);
    assert_eq!(d.lambda.as_ref().map(|l| l.shape()), Some([2, 3, 9]));
    assert_eq!(d.groups(), vec![0, 1]);
    assert!(d.pi.is_some() && d.ns_u.is_some() && d.ts_u.is_some());
    let t = d.t.as_ref().unwrap();
    assert_eq!(t.iter().filter(|t| **t == 0.0).count(), 4);
    assert!((t[1] - 0.005).abs() < 1e-12);
    let bin = dir.path().join("d.bin");
    run_ok(&mut run("1", &bin));
    assert_eq!(nullspace_data::read(&bin).unwrap(), d);

    for (args, needle) in [
        (vec!["--rate", "50"], "rate"),
        (vec!["--residual", "1.5"], "residual"),
        (vec!["--robot", "no/such.urdf"], "no/such.urdf"),
        (vec!["--orientations", "100000", "--repeats", "1000"], "samples"),
    ] {
        run_err(&mut simulate("demonstrations", &args, &dir.path().join("x.npz")), needle);
    }
}

#[test]
fn demonstrations_take_a_urdf_path_for_the_robot() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("lwr4.urdf");
    std::fs::write(&urdf, nullspace_kinematics::models::LWR4_URDF).unwrap();
    let config = dir.path().join("c.json");
    std::fs::write(&config, r#"{"duration": [0.5, 0.8], "orientations": 1, "repeats": 2}"#)
        .unwrap();
    let run = |robot: &std::ffi::OsStr, out: &Path| {
        run_ok(
            simulate("demonstrations", &[], out)
                .arg("--robot")
                .arg(robot)
                .arg("--config")
                .arg(&config),
        );
        nullspace_data::read(out).unwrap()
    };
    let shipped = run("lwr4".as_ref(), &dir.path().join("a.npz"));
    let from_file = run(urdf.as_os_str(), &dir.path().join("b.npz"));
    assert_eq!(shipped, from_file);
    assert_eq!(shipped.groups(), vec![0]);
}

#[test]
fn reaching_writes_the_documented_arrays_and_separates() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.npz");
    let args = ["--demonstrations", "4", "--points", "60", "--seed", "2", "--threads", "2"];
    let stdout = stdout_ok(&mut simulate("reaching", &args, &out));
    assert!(stdout.contains("240 samples") && stdout.contains("|ts_u| / |ns_u|"), "{stdout}");
    let d = nullspace_data::read(&out).unwrap();
    assert_eq!([d.x.rows(), d.x.cols()], [240, 7]);
    assert_eq!(d.jacobian.as_ref().unwrap().shape(), [240, 9, 7]);
    assert_eq!(d.lambda.as_ref().map(|l| l.shape()), Some([1, 3, 9]));
    assert_eq!(d.groups(), vec![0]);
    assert!(d.pi.is_some() && d.ns_u.is_some() && d.ts_u.is_some() && d.t.is_some());
    assert!(d.u_obs.is_none());
    assert_eq!(d.meta.seed, Some(2));

    // The task-attractor separation recovers ns_u from the file.
    let sep = dir.path().join("s.npz");
    run_ok(&mut separate(&out, &sep, &["--method", "task-attractor", "--rows", "3"]));
    let s = nullspace_data::read(&sep).unwrap();
    let truth = s.ns_u.as_ref().unwrap().as_slice();
    let num: f64 = s.u.as_slice().iter().zip(truth).map(|(a, b)| (a - b).powi(2)).sum();
    let err = (num / truth.iter().map(|b| b * b).sum::<f64>()).sqrt();
    assert!(err < 1e-3, "relative error {err}");

    for (args, needle) in [
        (vec!["--demonstrations", "0"], "demonstrations"),
        (vec!["--noise=-1"], "noise"),
        (vec!["--points", "1"], "points"),
    ] {
        run_err(&mut simulate("reaching", &args, &dir.path().join("x.npz")), needle);
    }
}
