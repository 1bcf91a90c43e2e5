//! Truncated and bit-flipped files: always an error (or, for npz metadata bytes that no
//! reader checks, the same numbers), never a panic and never different numbers.

use nullspace_data::{from_bin_bytes, from_npz_bytes, to_bin_bytes, to_npz_bytes, Error};
use proptest::prelude::*;

use crate::common::{dataset, equal_or_lost_optional};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn truncated_bin_is_an_error(d in dataset(), cut in any::<prop::sample::Index>()) {
        let b = to_bin_bytes(&d).unwrap();
        let n = cut.index(b.len());
        let r = from_bin_bytes(&b[..n]);
        prop_assert!(matches!(r, Err(Error::Truncated { .. } | Error::BadMagic { .. })), "{r:?}");
    }

    #[test]
    fn bit_flipped_bin_is_an_error(d in dataset(), at in any::<prop::sample::Index>(), bit in 0u8..8) {
        let mut b = to_bin_bytes(&d).unwrap();
        let i = at.index(b.len());
        b[i] ^= 1 << bit;
        let r = from_bin_bytes(&b);
        prop_assert!(r.is_err(), "flip at byte {i} bit {bit} was accepted");
    }

    #[test]
    fn random_payload_behind_a_valid_bin_header_never_panics_or_passes_invalid_data(payload in prop::collection::vec(any::<u8>(), 0..200)) {
        // Correct header and checksum: only the decoder and validation stand in the way.
        let mut b = nullspace_data::binary::MAGIC.to_vec();
        b.extend_from_slice(&nullspace_data::FORMAT_VERSION.to_le_bytes());
        b.extend_from_slice(&crc32fast_hash(&payload).to_le_bytes());
        b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        b.extend_from_slice(&payload);
        // Must not panic; random bytes are essentially never a valid data set, and if they
        // were it would have passed validation.
        if let Ok(d) = from_bin_bytes(&b) {
            prop_assert!(d.validate().is_ok());
        }
    }

    #[test]
    fn truncated_npz_is_an_error(d in dataset(), cut in any::<prop::sample::Index>()) {
        let b = to_npz_bytes(&d).unwrap();
        let n = cut.index(b.len());
        let r = from_npz_bytes(&b[..n]);
        prop_assert!(r.is_err(), "npz truncated to {n} of {} bytes was accepted", b.len());
    }

    #[test]
    fn bit_flipped_npz_never_gives_wrong_numbers(d in dataset(), at in any::<prop::sample::Index>(), bit in 0u8..8) {
        let mut b = to_npz_bytes(&d).unwrap();
        let i = at.index(b.len());
        b[i] ^= 1 << bit;
        match from_npz_bytes(&b) {
            Err(_) => {}
            // Zip fields nobody reads (timestamps, local copies of names) may flip
            // harmlessly; a flipped central-directory name can hide an optional array.
            Ok(got) => prop_assert!(equal_or_lost_optional(&d, &got), "flip at byte {i} bit {bit} changed the data"),
        }
    }
}

#[test]
fn bit_flips_in_npz_array_data_are_all_caught() {
    // Exhaustive over every bit of every byte of a small file's member data: the zip CRC-32
    // must catch each one.
    let d = crate::common::fixture();
    let b = to_npz_bytes(&d).unwrap();
    // x.npy is the first member: a 128-byte npy header then 4 x 2 float64 values.
    let start = b.windows(6).position(|w| w == b"\x93NUMPY").unwrap();
    let member = 128 + 4 * 2 * 8;
    assert_eq!(&b[start + member..start + member + 4], b"PK\x03\x04", "member ends where expected");
    let mut caught = 0;
    for i in start..start + member {
        for bit in 0..8 {
            let mut m = b.clone();
            m[i] ^= 1 << bit;
            assert!(from_npz_bytes(&m).is_err(), "flip at byte {i} bit {bit} not caught");
            caught += 1;
        }
    }
    assert_eq!(caught, member * 8);
}

/// CRC-32 (IEEE), bitwise: an independent implementation checks the crate's header.
fn crc32fast_hash(data: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &byte in data {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

#[test]
fn independent_crc_matches_the_header() {
    let d = crate::common::fixture();
    let b = to_bin_bytes(&d).unwrap();
    let stored = u32::from_le_bytes(b[12..16].try_into().unwrap());
    assert_eq!(stored, crc32fast_hash(&b[24..]));
    assert_eq!(crc32fast_hash(b"123456789"), 0xCBF4_3926); // the standard check value
}

/// A small data set with every array present, to mangle exhaustively.
fn small() -> nullspace_data::Dataset {
    let mut d = crate::common::fixture();
    d.meta.config = None;
    d.subset(&[1, 2])
}

#[test]
fn every_truncation_of_small_files_is_an_error() {
    let d = small();
    let bin = to_bin_bytes(&d).unwrap();
    for n in 0..bin.len() {
        assert!(from_bin_bytes(&bin[..n]).is_err(), ".bin truncated to {n} accepted");
    }
    let npz = to_npz_bytes(&d).unwrap();
    for n in 0..npz.len() {
        assert!(from_npz_bytes(&npz[..n]).is_err(), ".npz truncated to {n} accepted");
    }
}

#[test]
fn bit_flips_of_small_files_are_caught_or_harmless() {
    let d = small();
    let bin = to_bin_bytes(&d).unwrap();
    for i in 0..bin.len() {
        for bit in 0..8 {
            let mut m = bin.clone();
            m[i] ^= 1 << bit;
            assert!(from_bin_bytes(&m).is_err(), ".bin flip at {i}.{bit} accepted");
        }
    }
    // npz parsing is slow in debug builds: one bit per byte (rotating) of a file with
    // only the required arrays, `group` and `meta`.
    let mut d = small();
    (d.pi, d.ns_u, d.u_obs, d.ts_u, d.pi_hat, d.lambda) = (None, None, None, None, None, None);
    let d = d.subset(&[0]);
    let npz = to_npz_bytes(&d).unwrap();
    let mut harmless = 0;
    for i in 0..npz.len() {
        let bit = i % 8;
        let mut m = npz.clone();
        m[i] ^= 1 << bit;
        if let Ok(got) = from_npz_bytes(&m) {
            assert!(equal_or_lost_optional(&d, &got), ".npz flip at {i}.{bit} changed the data");
            harmless += 1;
        }
    }
    // Only zip bookkeeping no reader checks may flip unnoticed: well under a third.
    assert!(harmless * 3 < npz.len(), "{harmless} of {} flips unnoticed", npz.len());
}
