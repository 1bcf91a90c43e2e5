//! The files of `tests/fixtures`, written by `make_fixtures.py` with mcap_ros2, against
//! the arrays the script wrote beside them in `expected.json`.

use std::path::PathBuf;

use nullspace_import::{
    read_csv, read_mcap, Error, ImportParams, JointOrder, VelocityOrigin, VelocitySource,
};
use serde_json::Value;

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn open(name: &str) -> std::io::BufReader<std::fs::File> {
    std::io::BufReader::new(std::fs::File::open(path(name)).unwrap())
}

fn expected(name: &str) -> Value {
    let text = std::fs::read_to_string(path("expected.json")).unwrap();
    let all: Value = serde_json::from_str(&text).unwrap();
    all[name].clone()
}

/// The script writes each float as its IEEE-754 bit pattern, so equality is exact.
fn floats(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(items) => items.iter().flat_map(floats).collect(),
        other => vec![f64::from_bits(other.as_u64().unwrap())],
    }
}

fn lwr4() -> ImportParams {
    let joints = expected("lwr4.mcap")["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_str().unwrap().to_string())
        .collect();
    ImportParams { joints: JointOrder::Names(joints), ..ImportParams::default() }
}

#[test]
fn lwr4_bag_reads_back_what_the_python_writer_wrote() {
    let want = expected("lwr4.mcap");
    let rec = read_mcap(open("lwr4.mcap"), &lwr4()).unwrap();
    assert_eq!(rec.len(), 40);
    assert_eq!(rec.dof(), 7);
    assert_eq!(rec.start_ns, want["stamp_ns"][0].as_i64());
    assert_eq!(rec.t, floats(&want["t"]));
    // float64 through CDR and JSON both round-trip exactly.
    assert_eq!(rec.positions, floats(&want["positions"]));
    assert_eq!(rec.velocities, floats(&want["velocities"]));
    assert_eq!(rec.velocity_source, VelocityOrigin::Recorded);
    assert!(rec.ignored_joints.is_empty());
    assert!(rec.gaps.is_empty());
    let rate = rec.rate_hz().unwrap();
    assert!((80.0..125.0).contains(&rate), "rate {rate}");
}

#[test]
fn differentiated_velocities_of_the_lwr4_bag_match_the_recorded_ones() {
    let want = floats(&expected("lwr4.mcap")["velocities"]);
    let params = ImportParams { velocity: VelocitySource::Differentiate, ..lwr4() };
    let rec = read_mcap(open("lwr4.mcap"), &params).unwrap();
    assert!(matches!(rec.velocity_source, VelocityOrigin::Differentiated(_)));
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = rec.velocities.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    // 100 Hz, +-20% jitter, |q'''| up to 0.9 * 4^3: about h^2 |q'''| / 3 at the ends.
    assert!(worst < 0.02 * scale, "worst {worst} of {scale}");
}

#[test]
fn shuffled_bag_with_extra_joints_and_no_velocity_is_sorted_and_differentiated() {
    let want = expected("shuffled.mcap");
    let rec = read_mcap(open("shuffled.mcap"), &lwr4()).unwrap();
    assert_eq!(rec.len(), 40);
    let stamps: Vec<i64> =
        want["stamp_ns"].as_array().unwrap().iter().map(|s| s.as_i64().unwrap()).collect();
    assert_eq!(rec.start_ns, Some(stamps[0]));
    for (a, s) in rec.t.iter().zip(&stamps) {
        assert!((a - (s - stamps[0]) as f64 * 1e-9).abs() < 1e-12);
    }
    assert_eq!(rec.positions, floats(&want["positions"]));
    assert_eq!(rec.ignored_joints, ["gripper_left", "gripper_right"]);
    assert!(matches!(rec.velocity_source, VelocityOrigin::Differentiated(_)));
    let truth = floats(&want["velocities"]);
    let scale = truth.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = rec.velocities.iter().zip(&truth).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(worst < 0.02 * scale, "worst {worst} of {scale}");

    let recorded = ImportParams { velocity: VelocitySource::Recorded, ..lwr4() };
    let err = read_mcap(open("shuffled.mcap"), &recorded).unwrap_err();
    assert!(matches!(err, Error::NoVelocity { index: 0 }), "{err}");
}

#[test]
fn as_recorded_takes_the_first_message_names() {
    let rec = read_mcap(open("lwr4.mcap"), &ImportParams::default()).unwrap();
    assert_eq!(
        rec.joint_names,
        expected("lwr4.mcap")["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j.as_str().unwrap())
            .collect::<Vec<_>>()
    );
}

#[test]
fn a_missing_topic_lists_the_topics_there() {
    let err = read_mcap(open("other_topic.mcap"), &lwr4()).unwrap_err();
    match &err {
        Error::TopicNotFound { topic, available } => {
            assert_eq!(topic, "/joint_states");
            assert_eq!(available, &[("/chatter".to_string(), "std_msgs/msg/String".to_string())]);
        }
        other => panic!("expected TopicNotFound, got {other:?}"),
    }
    assert!(err.to_string().contains("/chatter (std_msgs/msg/String)"), "{err}");
    // The LWR 4 bag also carries /robot_description: the list names both.
    let params = ImportParams { topic: "/joint_state".into(), ..lwr4() };
    let err = read_mcap(open("lwr4.mcap"), &params).unwrap_err().to_string();
    assert!(err.contains("/joint_states (sensor_msgs/msg/JointState)"), "{err}");
    assert!(err.contains("/robot_description (std_msgs/msg/String)"), "{err}");
}

#[test]
fn a_topic_of_another_type_is_refused() {
    let params = ImportParams { topic: "/chatter".into(), ..lwr4() };
    let err = read_mcap(open("other_topic.mcap"), &params).unwrap_err();
    assert!(
        matches!(&err, Error::WrongSchema { topic, found, .. } if topic == "/chatter" && found == "std_msgs/msg/String"),
        "{err:?}"
    );
}

#[test]
fn a_truncated_bag_is_an_error_naming_the_offset() {
    let want = expected("truncated.mcap");
    let err = read_mcap(open("truncated.mcap"), &lwr4()).unwrap_err();
    match err {
        Error::Mcap { messages, offset, .. } => {
            assert!(messages < 40, "{messages} messages before the cut");
            assert!(messages > 0, "the chunks before the cut read");
            assert_eq!(offset, want["cut_at"].as_u64().unwrap());
        }
        other => panic!("expected Mcap, got {other:?}"),
    }
}

#[test]
fn wrong_joint_names_name_both_lists() {
    let params = ImportParams {
        joints: JointOrder::Names(vec!["lwr4_joint_1".into(), "iiwa_joint_2".into()]),
        ..ImportParams::default()
    };
    let err = read_mcap(open("lwr4.mcap"), &params).unwrap_err();
    match &err {
        Error::MissingJoints { at, missing, found } => {
            assert_eq!(at, "message 0");
            assert_eq!(missing, &["iiwa_joint_2"]);
            assert_eq!(found.len(), 7);
        }
        other => panic!("expected MissingJoints, got {other:?}"),
    }
}

#[test]
fn lwr4_csv_with_permuted_columns() {
    let want = expected("lwr4.csv");
    let rec = read_csv(open("lwr4.csv"), &lwr4()).unwrap();
    assert_eq!(rec.t, floats(&want["t"]));
    assert_eq!(rec.positions, floats(&want["positions"]));
    assert_eq!(rec.start_ns, None);
    let truth = floats(&want["velocities"]);
    let scale = truth.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = rec.velocities.iter().zip(&truth).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(worst < 0.02 * scale, "worst {worst} of {scale}");
    // As recorded: the file's column order.
    let rec = read_csv(open("lwr4.csv"), &ImportParams::default()).unwrap();
    assert_eq!(rec.joint_names[..2], ["lwr4_joint_4", "lwr4_joint_1"]);
}
