//! CSV input: header matching and every malformed line.

use nullspace_import::{read_csv, Error, ImportParams, JointOrder, Smoothing};

fn names(list: &[&str]) -> ImportParams {
    ImportParams {
        joints: JointOrder::Names(list.iter().map(|s| s.to_string()).collect()),
        ..ImportParams::default()
    }
}

fn err(text: &str, params: &ImportParams) -> Error {
    read_csv(text.as_bytes(), params).unwrap_err()
}

#[test]
fn generic_columns_take_the_given_names_in_order() {
    let text = "# recorded by hand\nt,q1,q2\n0,1,2\n\n0.5,2,2\n1,3,2\n";
    let rec = read_csv(text.as_bytes(), &names(&["a", "b"])).unwrap();
    assert_eq!(rec.joint_names, ["a", "b"]);
    assert_eq!(rec.positions, [1.0, 2.0, 2.0, 2.0, 3.0, 2.0]);
    for row in rec.velocities.chunks(2) {
        assert!((row[0] - 2.0).abs() < 1e-12 && row[1].abs() < 1e-12, "{row:?}");
    }
    // A byte order mark and CRLF line ends, as spreadsheets write them.
    let windows = "\u{feff}t,q1,q2\r\n0,1,2\r\n0.5,2,2\r\n1,3,2\r\n";
    assert_eq!(read_csv(windows.as_bytes(), &names(&["a", "b"])).unwrap(), rec);
    let e = err(text, &names(&["a", "b", "c"]));
    assert!(matches!(e, Error::Csv { line: 2, .. }), "{e:?}");
}

#[test]
fn named_columns_are_matched_and_extra_ones_ignored() {
    let text = "t,b,extra,a\n0,1,9,2\n1,3,9,4\n2,5,9,6\n";
    let params = ImportParams {
        smoothing: Smoothing::LocalQuadratic { half_width: 2 },
        ..names(&["a", "b"])
    };
    let rec = read_csv(text.as_bytes(), &params).unwrap();
    assert_eq!(rec.positions, [2.0, 1.0, 4.0, 3.0, 6.0, 5.0]);
    assert_eq!(rec.ignored_joints, ["extra"]);
    match err(text, &names(&["a", "c"])) {
        Error::MissingJoints { at, missing, found } => {
            assert_eq!(at, "the CSV header");
            assert_eq!(missing, ["c"]);
            assert_eq!(found, ["b", "extra", "a"]);
        }
        other => panic!("expected MissingJoints, got {other:?}"),
    }
}

#[test]
fn every_malformed_line_is_named() {
    let p = ImportParams::default();
    let cases: [(&str, &str); 9] = [
        ("", "the CSV file has no header line"),
        ("t,a\n", "the CSV file has a header but no rows"),
        ("time,a\n0,1\n", "line 1: the first column is \"time\", not t"),
        ("t\n0\n", "line 1: no joint columns after t"),
        ("t,a,b\n0,1,2\n1,x,2\n", "line 3: column a: \"x\" is not a number"),
        ("t,a,b\n0,1,2\n1,2\n", "line 3: 2 columns, the header has 3"),
        ("t,a\n0,1\n1,2,3\n", "line 3: more than the header's 2 columns"),
        ("t,a\n0,1\n1,2\n1,3\n", "line 4: t = 1 is not after t = 1 on the line before"),
        ("t,a\n0,1\n1,inf\n", "line 3: a is inf"),
    ];
    for (text, message) in cases {
        assert_eq!(err(text, &p).to_string(), message, "{text:?}");
    }
    let e = err("t,a,a\n0,1,1\n", &names(&["a"]));
    assert!(matches!(e, Error::DuplicateJoint { .. }), "{e:?}");
}

#[test]
fn one_row_cannot_be_differentiated_and_csv_has_no_recorded_velocity() {
    let e = err("t,a\n0,1\n", &ImportParams::default());
    assert!(matches!(e, Error::TooFewSamples { found: 1 }), "{e:?}");
    let recorded = ImportParams {
        velocity: nullspace_import::VelocitySource::Recorded,
        ..ImportParams::default()
    };
    let e = err("t,a\n0,1\n1,2\n", &recorded);
    assert!(matches!(e, Error::Param { name: "velocity", .. }), "{e:?}");
}

#[test]
fn gaps_in_csv() {
    let mut text = String::from("t,a\n");
    for t in (0..20).chain(40..50) {
        text += &format!("{},{}\n", t as f64 * 0.1, t);
    }
    match err(&text, &ImportParams::default()) {
        Error::Gap { at, step, .. } => {
            assert!((at - 1.9).abs() < 1e-9 && (step - 2.1).abs() < 1e-9, "{at} {step}");
        }
        other => panic!("expected Gap, got {other:?}"),
    }
}
