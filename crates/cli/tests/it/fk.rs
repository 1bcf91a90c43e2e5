//! `nullspace fk`: the JSON against the DH table, the text form, and bad input.

use nullspace_kinematics::models::{IIWA7_DH, LWR4_DH};
use nullspace_kinematics::{dh_forward, Chain, Jacobians};

use crate::common::{nullspace, run_failed, stdout_ok, text};

fn json_fk(args: &[&str]) -> serde_json::Value {
    serde_json::from_str(&json_text(args)).unwrap()
}

fn json_text(args: &[&str]) -> String {
    stdout_ok(nullspace().args(args))
}

/// Every number in a JSON text, in order, read with Rust's correctly rounded parser
/// (serde_json's default float parser may be off by an ulp).
fn numbers_in(text: &str) -> Vec<f64> {
    text.split(|c: char| !(c.is_ascii_digit() || "+-.eE".contains(c)))
        .filter(|t| t.starts_with(|c: char| c.is_ascii_digit() || c == '-'))
        .map(|t| t.parse().unwrap())
        .collect()
}

fn matrix(value: &serde_json::Value, rows: usize, cols: usize) -> Vec<Vec<f64>> {
    let m: Vec<Vec<f64>> = serde_json::from_value(value.clone()).unwrap();
    assert_eq!(m.len(), rows);
    assert!(m.iter().all(|r| r.len() == cols));
    m
}

const Q: [f64; 7] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
const Q_ARG: &str = "0.1,0.2,0.3,0.4,0.5,0.6,0.7";

#[test]
fn fk_json_matches_the_dh_tables() {
    for (robot, table) in [("iiwa7", &IIWA7_DH), ("lwr4", &LWR4_DH)] {
        let v = json_fk(&["fk", "--robot", robot, "--q", Q_ARG, "--json"]);
        let object = v.as_object().unwrap();
        let mut keys: Vec<&str> = object.keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(keys, ["frame_jacobian", "geometric_jacobian", "position", "rotation"]);

        let reference = dh_forward(table, &Q).unwrap();
        let position: Vec<f64> = serde_json::from_value(v["position"].clone()).unwrap();
        let rotation = matrix(&v["rotation"], 3, 3);
        for (k, (row, want)) in rotation.iter().zip(&reference.rotation).enumerate() {
            assert!((position[k] - reference.position[k]).abs() < 1e-12, "{robot} p[{k}]");
            for (got, want) in row.iter().zip(want) {
                assert!((got - want).abs() < 1e-12, "{robot} R[{k}]: {got} vs {want}");
            }
        }

        // The printed numbers read back to exactly the library's values (field order:
        // position, rotation, geometric_jacobian, frame_jacobian) ...
        let chain = if robot == "iiwa7" { Chain::iiwa7() } else { Chain::lwr4() };
        let mut expected = Jacobians::new(7);
        chain.jacobians_into(&Q, &mut expected).unwrap();
        let pose = expected.pose();
        let mut all = pose.position.to_vec();
        all.extend(pose.rotation.concat());
        all.extend(expected.geometric());
        all.extend(expected.frame());
        let printed = numbers_in(&json_text(&["fk", "--robot", robot, "--q", Q_ARG, "--json"]));
        assert_eq!(printed.len(), all.len());
        for (p, e) in printed.iter().zip(&all) {
            assert_eq!(p.to_bits(), e.to_bits(), "{p} printed for {e}");
        }
        // ... and the Jacobians agree with central differences of the DH product.
        let frame = matrix(&v["frame_jacobian"], 9, 7);
        assert_eq!(matrix(&v["geometric_jacobian"], 6, 7)[..3], frame[..3]);
        let h = 1e-6;
        for i in 0..7 {
            let (mut plus, mut minus) = (Q, Q);
            plus[i] += h;
            minus[i] -= h;
            let (p, m) = (dh_forward(table, &plus).unwrap(), dh_forward(table, &minus).unwrap());
            for k in 0..3 {
                let fd = (p.position[k] - m.position[k]) / (2.0 * h);
                assert!((frame[k][i] - fd).abs() < 1e-8, "{robot} J_pos[{k}][{i}]");
                let fd_x = (p.rotation[k][0] - m.rotation[k][0]) / (2.0 * h);
                assert!((frame[3 + k][i] - fd_x).abs() < 1e-8, "{robot} dx[{k}][{i}]");
            }
        }
    }
}

#[test]
fn fk_reads_a_urdf_file_and_sub_chains() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../kinematics/models/kuka_iiwa7_r800.urdf");
    let from_file = json_fk(&["fk", "--robot", path, "--q", Q_ARG, "--json"]);
    let shipped = json_fk(&["fk", "--robot", "iiwa7", "--q", Q_ARG, "--json"]);
    assert_eq!(from_file, shipped);

    let v = json_fk(&[
        "fk",
        "--robot",
        "iiwa7",
        "--tip",
        "iiwa7_link_4",
        "--q=-0.1,0.2,0.3,0.4",
        "--json",
    ]);
    assert_eq!(matrix(&v["geometric_jacobian"], 6, 4).len(), 6);
}

#[test]
fn fk_text_form_is_labelled() {
    let text = stdout_ok(nullspace().args(["fk", "--robot", "lwr4", "--q", Q_ARG]));
    for label in
        ["position", "rotation", "geometric jacobian (6 x 7)", "frame jacobian", "wz", "y_z"]
    {
        assert!(text.contains(label), "missing {label:?} in\n{text}");
    }
}

fn fails_with(args: &[&str], needle: &str) {
    let out = run_failed(nullspace().args(args), needle);
    let stderr = text(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "one line: {stderr}");
    assert!(stderr.starts_with("error: "), "{args:?}: {stderr}");
    assert!(out.stdout.is_empty());
}

#[test]
fn fk_bad_input_fails_with_one_clear_line() {
    fails_with(
        &["fk", "--robot", "iiwa7", "--q", "0.1,0.2"],
        "configuration has 2 values but the chain has 7",
    );
    fails_with(&["fk", "--robot", "iiwa7", "--q", "0,0,0,NaN,0,0,0"], "q[3]");
    fails_with(
        &["fk", "--robot", "iiwa7", "--q", "0,0,zero,0,0,0,0"],
        "entry 3 (\"zero\") is not a number",
    );
    fails_with(
        &["fk", "--robot", "iiwa7", "--tip", "hand", "--q", Q_ARG],
        "unknown tip link `hand`",
    );
    fails_with(
        &["fk", "--robot", "/nonexistent/robot.urdf", "--q", Q_ARG],
        "/nonexistent/robot.urdf",
    );
}

#[test]
fn fk_reports_a_malformed_urdf_by_joint() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.urdf");
    std::fs::write(
        &path,
        r#"<robot name="bad"><link name="a"/><link name="b"/>
           <joint name="elbow" type="revolute"><parent link="a"/><child link="b"/>
           <axis xyz="0 0 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>"#,
    )
    .unwrap();
    fails_with(
        &["fk", "--robot", path.to_str().unwrap(), "--q", "0"],
        "joint `elbow` has a zero axis",
    );
}
