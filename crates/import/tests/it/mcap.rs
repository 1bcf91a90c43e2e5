//! Bags written with the mcap crate: the corner cases, corrupt files, streaming.

use std::io::Read;

use nullspace_import::{read_mcap, Error, ImportParams, JointOrder, VelocityOrigin};
use proptest::prelude::*;

use crate::writer::{bag, joint_state, lwr4_messages, BagOptions, LWR4};

fn lwr4() -> ImportParams {
    ImportParams {
        joints: JointOrder::Names(LWR4.iter().map(|s| s.to_string()).collect()),
        ..ImportParams::default()
    }
}

#[test]
fn zstd_lz4_plain_and_unchunked_files_read_the_same() {
    let messages = lwr4_messages(500, 250.0);
    let plain = read_mcap(&bag(BagOptions::default(), &messages)[..], &lwr4()).unwrap();
    let zstd = BagOptions { zstd: true, chunk_size: 4096, ..BagOptions::default() };
    let packed = read_mcap(&bag(zstd, &messages)[..], &lwr4()).unwrap();
    assert_eq!(plain, packed);
    let lz4 = BagOptions { lz4: true, chunk_size: 4096, ..BagOptions::default() };
    assert_eq!(read_mcap(&bag(lz4, &messages)[..], &lwr4()).unwrap(), plain);
    let flat = BagOptions { chunked: false, ..BagOptions::default() };
    assert_eq!(read_mcap(&bag(flat, &messages)[..], &lwr4()).unwrap(), plain);
    assert_eq!(plain.len(), 500);
    assert!((plain.rate_hz().unwrap() - 250.0).abs() < 1e-6);
    // sin(t + j) and cos(t + j) at t = i / 250.
    let (i, j) = (123, 4);
    let t = i as f64 / 250.0;
    assert!((plain.positions[i * 7 + j] - (t + j as f64).sin()).abs() < 1e-6);
    assert_eq!(plain.velocity_source, VelocityOrigin::Recorded);
}

/// A reader that hands over one byte per call, to exercise the streaming state machine.
struct Trickle<'a>(&'a [u8]);

impl Read for Trickle<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match (self.0.split_first(), buf.first_mut()) {
            (Some((&b, rest)), Some(slot)) => {
                *slot = b;
                self.0 = rest;
                Ok(1)
            }
            _ => Ok(0),
        }
    }
}

#[test]
fn one_byte_reads_give_the_same_recording() {
    let bytes = bag(
        BagOptions { zstd: true, chunk_size: 2048, ..BagOptions::default() },
        &lwr4_messages(50, 100.0),
    );
    assert_eq!(
        read_mcap(Trickle(&bytes), &lwr4()).unwrap(),
        read_mcap(&bytes[..], &lwr4()).unwrap()
    );
}

#[test]
fn repeated_stamps_name_both_messages() {
    let mut messages = lwr4_messages(10, 100.0);
    messages[7] = messages[3].clone();
    let err = read_mcap(&bag(BagOptions::default(), &messages)[..], &lwr4()).unwrap_err();
    assert!(matches!(err, Error::DuplicateStamp { first: 3, second: 7, .. }), "{err:?}");
}

#[test]
fn gaps_are_refused_unless_allowed() {
    let mut messages = lwr4_messages(40, 100.0);
    messages.drain(20..35); // 16 periods missing between samples 19 and 20
    let bytes = bag(BagOptions::default(), &messages);
    match read_mcap(&bytes[..], &lwr4()).unwrap_err() {
        Error::Gap { at, step, median, .. } => {
            assert!((at - 0.19).abs() < 1e-9, "at {at}");
            assert!((step - 0.16).abs() < 1e-9, "step {step}");
            assert!((median - 0.01).abs() < 1e-9, "median {median}");
        }
        other => panic!("expected Gap, got {other:?}"),
    }
    let allowed = ImportParams { allow_gaps: true, ..lwr4() };
    let rec = read_mcap(&bytes[..], &allowed).unwrap();
    assert_eq!(rec.gaps.len(), 1);
    assert!((rec.gaps[0].step - 0.16).abs() < 1e-9);
    let tolerant = ImportParams { gap_factor: 20.0, ..lwr4() };
    assert!(read_mcap(&bytes[..], &tolerant).unwrap().gaps.is_empty());
}

#[test]
fn one_message_without_velocity_makes_auto_differentiate() {
    let mut messages = lwr4_messages(30, 100.0);
    let (stamp, _) = messages[12];
    let q: Vec<f64> = (0..7).map(|j| (0.12 + j as f64).sin()).collect();
    messages[12].1 = joint_state(stamp as i64, &LWR4, &q, &[], &[]);
    let rec = read_mcap(&bag(BagOptions::default(), &messages)[..], &lwr4()).unwrap();
    assert!(matches!(rec.velocity_source, VelocityOrigin::Differentiated(_)));
    // Three-point differences of sin at 100 Hz: error about h^2 / 6.
    for (i, row) in rec.velocities.chunks(7).enumerate() {
        let t = i as f64 / 100.0;
        for (j, v) in row.iter().enumerate() {
            assert!((v - (t + j as f64).cos()).abs() < 1e-4, "sample {i} joint {j}: {v}");
        }
    }
}

#[test]
fn malformed_messages_name_their_index() {
    let mut messages = lwr4_messages(10, 100.0);
    let (stamp, _) = messages[4];
    messages[4].1 = joint_state(stamp as i64, &LWR4, &[0.0; 6], &[], &[]);
    let bytes = bag(BagOptions::default(), &messages);
    let err = read_mcap(&bytes[..], &lwr4()).unwrap_err();
    assert!(
        matches!(err, Error::FieldLength { index: 4, field: "position", len: 6, names: 7 }),
        "{err:?}"
    );
    let mut cut = lwr4_messages(10, 100.0);
    let len = cut[6].1.len();
    cut[6].1.truncate(len - 3);
    let err = read_mcap(&bag(BagOptions::default(), &cut)[..], &lwr4()).unwrap_err();
    assert!(matches!(err, Error::Cdr { index: 6, .. }), "{err:?}");
    assert!(err.to_string().starts_with("message 6 on the topic: truncated"), "{err}");
    let mut nan = lwr4_messages(10, 100.0);
    nan[2].1 = joint_state(stamp as i64 - 30_000_000, &LWR4, &[f64::NAN; 7], &[], &[]);
    let err = read_mcap(&bag(BagOptions::default(), &nan)[..], &lwr4()).unwrap_err();
    assert_eq!(err.to_string(), "message 2: position of lwr4_joint_1 is NaN");
}

#[test]
fn empty_topics_and_encodings() {
    let none = bag(BagOptions::default(), &[]);
    let err = read_mcap(&none[..], &lwr4()).unwrap_err();
    assert!(matches!(err, Error::Empty { .. }), "{err:?}");
    assert_eq!(err.to_string(), "topic /joint_states has no messages");
    let json = BagOptions { encoding: "json", ..BagOptions::default() };
    let err = read_mcap(&bag(json, &lwr4_messages(3, 10.0))[..], &lwr4()).unwrap_err();
    assert!(matches!(err, Error::WrongSchema { .. }), "{err:?}");
    let err = read_mcap(&b"not an mcap file"[..], &lwr4()).unwrap_err();
    assert!(matches!(err, Error::Mcap { messages: 0, .. }), "{err:?}");
}

#[test]
fn bad_params_are_refused_before_reading() {
    let bytes = bag(BagOptions::default(), &lwr4_messages(3, 10.0));
    let cases = [
        (ImportParams { topic: String::new(), ..lwr4() }, "topic"),
        (ImportParams { joints: JointOrder::Names(vec![]), ..lwr4() }, "joints"),
        (
            ImportParams { joints: JointOrder::Names(vec!["a".into(), "a".into()]), ..lwr4() },
            "joints",
        ),
        (ImportParams { gap_factor: f64::NAN, ..lwr4() }, "gap_factor"),
        (
            ImportParams {
                smoothing: nullspace_import::Smoothing::LocalQuadratic { half_width: 0 },
                ..lwr4()
            },
            "smoothing",
        ),
    ];
    for (params, field) in cases {
        let err = read_mcap(&bytes[..], &params).unwrap_err();
        assert!(matches!(err, Error::Param { name, .. } if name == field), "{field}: {err:?}");
    }
}

fn small_bag(zstd: bool) -> Vec<u8> {
    bag(BagOptions { zstd, chunk_size: 512, ..BagOptions::default() }, &lwr4_messages(12, 50.0))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn every_truncated_bag_is_an_error(zstd in any::<bool>(), cut in 0.0f64..1.0) {
        let bytes = small_bag(zstd);
        let cut = (cut * bytes.len() as f64) as usize;
        prop_assert!(read_mcap(&bytes[..cut], &lwr4()).is_err());
    }

    #[test]
    fn corrupt_bags_never_panic(
        zstd in any::<bool>(),
        flips in proptest::collection::vec((0.0f64..1.0, 1u8..=255), 1..6),
    ) {
        let mut bytes = small_bag(zstd);
        let n = bytes.len();
        for (at, mask) in flips {
            bytes[((at * n as f64) as usize).min(n - 1)] ^= mask;
        }
        // Flipped value bytes may still decode; then the result keeps its shape.
        if let Ok(rec) = read_mcap(&bytes[..], &ImportParams { allow_gaps: true, ..lwr4() }) {
            prop_assert!(rec.len() <= 12);
            prop_assert_eq!(rec.positions.len(), rec.len() * 7);
            prop_assert_eq!(rec.velocities.len(), rec.len() * 7);
        }
    }
}

#[test]
fn a_flipped_value_byte_fails_the_chunk_crc() {
    let messages = lwr4_messages(50, 100.0);
    let mut bytes = bag(BagOptions::default(), &messages);
    // Position of joint 3 at sample 20, as stored in the uncompressed chunk.
    let needle = (0.2f64 + 3.0).sin().to_le_bytes();
    let at = bytes.windows(8).position(|w| w == needle).unwrap();
    bytes[at + 3] ^= 0x10;
    let err = read_mcap(&bytes[..], &lwr4()).unwrap_err();
    assert!(matches!(err, Error::Mcap { .. }), "{err:?}");
    assert!(err.to_string().to_lowercase().contains("crc"), "{err}");
}
