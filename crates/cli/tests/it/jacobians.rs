//! `nullspace jacobians`: the added `jacobian` against `nullspace fk` and the library,
//! every other array kept, bad input refused with no output file left behind.

use std::path::Path;
use std::process::Command;

use nullspace_data::{Dataset, Matrix, Stack};
use nullspace_kinematics::{Chain, JacobianRows};

use crate::common::{nullspace, path, run_err, run_err_line, run_ok, text};

/// `n_joints` positions per sample, inside the iiwa 7 / LWR 4 limits, followed by
/// `extra` columns that are not positions (velocities, say).
fn recording(samples: usize, n_joints: usize, extra: usize) -> Dataset {
    let width = n_joints + extra;
    let x: Vec<f64> = (0..samples * width)
        .map(|k| 1.5 * (0.37 * k as f64 + 0.11 * (k % width) as f64).sin())
        .collect();
    let u: Vec<f64> = (0..samples * n_joints).map(|k| 0.1 * (1.3 * k as f64).cos()).collect();
    let mut d = Dataset::from_states(
        Matrix::new(samples, width, x).unwrap(),
        Matrix::new(samples, n_joints, u).unwrap(),
    )
    .unwrap();
    d.t = Some((0..samples).map(|k| 0.01 * k as f64).collect());
    d.group = Some((0..samples).map(|k| (k % 3) as i64).collect());
    d
}

fn jacobians(data: &Path, out: &Path, options: &[&str]) -> Command {
    let mut cmd = nullspace();
    cmd.arg("jacobians").args(options).args(["--data", path(data), "--out", path(out)]);
    cmd
}

/// Runs `cmd`, asserts success and returns the written data set.
fn succeeds(cmd: &mut Command, out: &Path) -> Dataset {
    run_ok(cmd);
    nullspace_data::read(out).unwrap()
}

/// Runs `cmd`, asserts a one-line error containing every one of `needles`, and no output
/// file.
fn fails(cmd: &mut Command, out: &Path, needles: &[&str]) {
    let err = run_err_line(cmd, needles[0]);
    for needle in &needles[1..] {
        assert!(err.contains(needle), "{needle:?} not in {err}");
    }
    assert!(!out.exists(), "{} left behind", out.display());
    let dir = out.parent().unwrap();
    let stray: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|name| name.starts_with(".") || name.contains("tmp"))
        .collect();
    assert!(stray.is_empty(), "temporary files left: {stray:?}");
}

/// `nullspace fk --json`'s frame Jacobian at `q`, 9 x n row-major.
fn fk_frame_jacobian(robot: &str, q: &[f64]) -> Vec<f64> {
    let q = q.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(",");
    let out = run_ok(nullspace().args(["fk", "--robot", robot, "--q", &q, "--json"]));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows: Vec<Vec<f64>> = serde_json::from_value(v["frame_jacobian"].clone()).unwrap();
    rows.concat()
}

#[test]
fn adds_the_frame_jacobian_of_fk_and_keeps_every_array() {
    let dir = tempfile::tempdir().unwrap();
    let (input, out) = (dir.path().join("rec.npz"), dir.path().join("with_j.npz"));
    let data = recording(40, 7, 7);
    nullspace_data::write(&input, &data).unwrap();
    let written = succeeds(&mut jacobians(&input, &out, &["--robot", "iiwa7"]), &out);

    let jacobian = written.jacobian().unwrap();
    assert_eq!(jacobian.shape(), [40, 9, 7]);
    let chain = Chain::iiwa7();
    for sample in 0..40 {
        let q = &data.x.row(sample)[..7];
        // The library's numbers, to the bit.
        assert_eq!(jacobian.matrix(sample), chain.jacobians(q).unwrap().frame(), "{sample}");
    }
    for sample in [0, 17, 39] {
        let q = &data.x.row(sample)[..7];
        let from_fk = fk_frame_jacobian("iiwa7", q);
        for (a, b) in jacobian.matrix(sample).iter().zip(&from_fk) {
            // serde_json's float parser may be an ulp off the printed shortest form.
            assert!((a - b).abs() <= 1e-15, "sample {sample}: {a} vs fk {b}");
        }
    }
    let mut without = written.clone();
    without.jacobian = None;
    assert_eq!(without.x, data.x);
    assert_eq!(without.u, data.u);
    assert_eq!(without.t, data.t);
    assert_eq!(without.group, data.group);
}

#[test]
fn geometric_and_position_rows_of_a_sub_chain_and_a_urdf_file() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("rec.npz");
    // iiwa7_link_0 to iiwa7_link_4: the first four joints.
    nullspace_data::write(&input, &recording(25, 4, 3)).unwrap();
    let out = dir.path().join("geometric.npz");
    let options = ["--robot", "iiwa7", "--tip", "iiwa7_link_4", "--rows", "geometric"];
    let written = succeeds(&mut jacobians(&input, &out, &options), &out);
    let sub = Chain::from_urdf_str_between(
        nullspace_kinematics::models::IIWA7_URDF,
        None,
        Some("iiwa7_link_4"),
    )
    .unwrap();
    let jacobian = written.jacobian().unwrap();
    assert_eq!(jacobian.shape(), [25, 6, 4]);
    for sample in 0..25 {
        let q = &written.x.row(sample)[..4];
        assert_eq!(jacobian.matrix(sample), sub.jacobians(q).unwrap().geometric());
    }

    let input = dir.path().join("lwr.npz");
    nullspace_data::write(&input, &recording(10, 7, 0)).unwrap();
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../kinematics/models/kuka_lwr4.urdf");
    let out = dir.path().join("position.npz");
    let written =
        succeeds(&mut jacobians(&input, &out, &["--robot", urdf, "--rows", "position"]), &out);
    let jacobian = written.jacobian().unwrap();
    assert_eq!(jacobian.shape(), [10, 3, 7]);
    let lwr = Chain::lwr4();
    for sample in 0..10 {
        let mut want = vec![0.0; 21];
        lwr.jacobian_into(written.x.row(sample), JacobianRows::Position, &mut want).unwrap();
        assert_eq!(jacobian.matrix(sample), &want[..]);
    }
}

#[test]
fn the_result_does_not_depend_on_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("rec.npz");
    // More samples than one parallel chunk.
    nullspace_data::write(&input, &recording(5000, 7, 2)).unwrap();
    let mut files = Vec::new();
    for threads in ["1", "2", "3"] {
        let out = dir.path().join(format!("t{threads}.npz"));
        run_ok(jacobians(&input, &out, &["--robot", "lwr4"]).env("RAYON_NUM_THREADS", threads));
        files.push(std::fs::read(&out).unwrap());
    }
    assert!(files.windows(2).all(|w| w[0] == w[1]));
}

#[test]
fn positions_outside_the_limits_warn_and_are_computed() {
    let dir = tempfile::tempdir().unwrap();
    let (input, out) = (dir.path().join("rec.npz"), dir.path().join("out.npz"));
    let mut data = recording(6, 7, 0);
    // Degrees for radians in two samples: A4 is limited to +-120 deg = +-2.09 rad.
    for sample in [2, 4] {
        data.x.row_mut(sample)[3] = 100.0;
    }
    nullspace_data::write(&input, &data).unwrap();
    let output = run_ok(&mut jacobians(&input, &out, &["--robot", "iiwa7"]));
    let written = nullspace_data::read(&out).unwrap();
    let err = text(&output.stderr);
    assert!(err.starts_with("warning: 2 of 6 samples"), "{err}");
    assert!(err.contains("sample 2") && err.contains("iiwa7_joint_4"), "{err}");
    let q = &data.x.row(2)[..7];
    assert_eq!(written.jacobian().unwrap().matrix(2), Chain::iiwa7().jacobians(q).unwrap().frame());
}

#[test]
fn too_few_columns_in_x_or_the_wrong_number_in_u() {
    let dir = tempfile::tempdir().unwrap();
    let (input, out) = (dir.path().join("rec.npz"), dir.path().join("out.npz"));
    nullspace_data::write(&input, &recording(5, 6, 0)).unwrap();
    fails(
        &mut jacobians(&input, &out, &["--robot", "iiwa7"]),
        &out,
        &["`x` has 6 columns", "7 joints"],
    );

    let mut data = recording(5, 7, 0);
    data.u = Matrix::new(5, 3, vec![0.0; 15]).unwrap();
    nullspace_data::write(&input, &data).unwrap();
    fails(&mut jacobians(&input, &out, &["--robot", "lwr4"]), &out, &["`u` has 3 columns"]);
}

#[test]
fn constraints_for_other_rows_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (input, out) = (dir.path().join("rec.npz"), dir.path().join("out.npz"));
    let mut data = recording(6, 7, 0);
    data.lambda = Some(Stack::new(3, 1, 9, vec![0.5; 27]).unwrap());
    nullspace_data::write(&input, &data).unwrap();
    let mut cmd = jacobians(&input, &out, &["--robot", "iiwa7", "--rows", "position"]);
    fails(&mut cmd, &out, &["`lambda`", "t = 9", "--rows position"]);
    // The rows it was written for are fine.
    succeeds(&mut jacobians(&input, &out, &["--robot", "iiwa7"]), &out);
}

#[test]
fn bad_robots_and_links() {
    let dir = tempfile::tempdir().unwrap();
    let (input, out) = (dir.path().join("rec.npz"), dir.path().join("out.npz"));
    nullspace_data::write(&input, &recording(5, 7, 0)).unwrap();
    let broken = dir.path().join("broken.urdf");
    std::fs::write(&broken, "<robot name=\"r\"><link").unwrap();
    fails(&mut jacobians(&input, &out, &["--robot", path(&broken)]), &out, &["broken.urdf"]);
    let missing = dir.path().join("missing.urdf");
    fails(&mut jacobians(&input, &out, &["--robot", path(&missing)]), &out, &["missing.urdf"]);
    fails(
        &mut jacobians(&input, &out, &["--robot", "iiwa7", "--tip", "hand"]),
        &out,
        &["unknown tip link `hand`"],
    );
    fails(
        &mut jacobians(&input, &out, &["--robot", "lwr4", "--base", "world"]),
        &out,
        &["unknown base link `world`"],
    );
    run_err(&mut jacobians(&input, &out, &["--robot", "iiwa7", "--rows", "rotation"]), "frame");
    assert!(!out.exists());
}

#[test]
fn non_finite_positions_are_refused_naming_x() {
    let dir = tempfile::tempdir().unwrap();
    let (input, out) = (dir.path().join("rec.npz"), dir.path().join("out.npz"));
    let mut data = recording(5, 7, 0);
    data.x.row_mut(3)[2] = 1234.5;
    let bytes = with_value_replaced(
        &nullspace_data::to_npz_bytes(&data).unwrap(),
        "x.npy",
        1234.5,
        f64::NAN,
    );
    std::fs::write(&input, bytes).unwrap();
    fails(&mut jacobians(&input, &out, &["--robot", "iiwa7"]), &out, &["`x`", "NaN"]);
}

#[test]
fn an_output_that_is_not_npz_or_is_the_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("rec.npz");
    nullspace_data::write(&input, &recording(5, 7, 0)).unwrap();
    let before = std::fs::read(&input).unwrap();
    run_err(&mut jacobians(&input, &input, &["--robot", "iiwa7"]), "is the input data file");
    assert_eq!(std::fs::read(&input).unwrap(), before, "input overwritten");
    let out = dir.path().join("out.json");
    fails(&mut jacobians(&input, &out, &["--robot", "iiwa7"]), &out, &[".npz"]);
}

/// The `.npz` bytes with the first `old` in member `member` replaced by `new`, and the
/// member's CRC-32 fixed: a file the data crate's writer would refuse to make.
fn with_value_replaced(npz: &[u8], member: &str, old: f64, new: f64) -> Vec<u8> {
    let mut bytes = npz.to_vec();
    let u32_at = |b: &[u8], at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    let u16_at = |b: &[u8], at: usize| usize::from(u16::from_le_bytes([b[at], b[at + 1]]));
    // The local file header of `member`: signature, ..., CRC at 14, size at 18, name at 30.
    let header = (0..bytes.len() - 30)
        .find(|&i| {
            bytes[i..i + 4] == *b"PK\x03\x04"
                && bytes[i + 30..].starts_with(member.as_bytes())
                && u16_at(&bytes, i + 26) == member.len()
        })
        .unwrap();
    let start = header + 30 + u16_at(&bytes, header + 26) + u16_at(&bytes, header + 28);
    let size = u32_at(&bytes, header + 18) as usize;
    let data = start..start + size;
    let at = bytes[data.clone()].windows(8).position(|w| w == old.to_le_bytes()).unwrap();
    bytes[start + at..start + at + 8].copy_from_slice(&new.to_le_bytes());
    let (old_crc, new_crc) = (u32_at(npz, header + 14), crc32(&bytes[data]));
    // The same CRC is in the local header and in the central directory.
    let mut fixed = 0;
    for i in 0..bytes.len() - 4 {
        if u32_at(&bytes, i) == old_crc {
            bytes[i..i + 4].copy_from_slice(&new_crc.to_le_bytes());
            fixed += 1;
        }
    }
    assert_eq!(fixed, 2);
    bytes
}

/// CRC-32 (IEEE), bit by bit: slow and obviously right.
fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &byte in data {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 == 1 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    !crc
}
