//! `nullspace simulate wiping`.

use std::process::Command;

fn nullspace() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nullspace"))
}

#[test]
fn wiping_writes_a_loadable_data_set_with_the_documented_arrays() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.npz");
    let status = nullspace()
        .args(["simulate", "wiping", "--configs", "2", "--constraints", "2", "--points", "20"])
        .args(["--noise", "0.02", "--seed", "3", "--threads", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let stdout = String::from_utf8_lossy(&status.stdout);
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
    let again = nullspace()
        .args(["simulate", "wiping", "--configs", "2", "--constraints", "2", "--points", "20"])
        .args(["--noise", "0.02", "--seed", "3", "--threads", "1", "--out"])
        .arg(&bin)
        .output()
        .unwrap();
    assert!(again.status.success());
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
        let out = nullspace()
            .args(["simulate", "wiping"])
            .args(&args)
            .arg("--out")
            .arg(dir.path().join("x.npz"))
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let out = nullspace()
        .args(["simulate", "wiping", "--configs", "1", "--constraints", "1", "--out"])
        .arg(dir.path().join("x.csv"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
}
