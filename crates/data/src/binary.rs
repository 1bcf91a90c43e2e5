//! The fast binary form (`.bin`): the shared [`container`](crate::container) header
//! (magic `89 4E 53 44 0D 0A 1A 0A`, i.e. `\x89NSD\r\n\x1a\n`, format version
//! [`FORMAT_VERSION`], CRC-32, payload length), then the [`Dataset`] encoded with
//! `bincode::serde`, `config::standard()`.
//!
//! In the payload every float array is one length-prefixed block of little-endian `f64`
//! bytes (not a sequence of varint-framed elements), so encoding is a copy.

use crate::container::Kind;
use crate::dataset::{Dataset, FORMAT_VERSION};
use crate::error::Error;

/// First 8 bytes of every binary data file. Like PNG's, the magic catches text-mode
/// transfers (`\r\n`, `\x1a`) and is not valid UTF-8 (`\x89`).
pub const MAGIC: [u8; 8] = *b"\x89NSD\r\n\x1a\n";

pub use crate::container::HEADER_LEN;

/// The framing of data files in the shared [`container`](crate::container) layout.
const KIND: Kind = Kind { name: "nullspace binary data", magic: MAGIC, version: FORMAT_VERSION };

/// Upper bound the decoder may claim for containers: a corrupt length can never make it
/// reserve more than this (the payload itself is bounded by the file size).
const DECODE_LIMIT: usize = 1 << 40;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<DECODE_LIMIT>()
}

/// The bytes of the `.bin` file [`write`](fn@crate::write) would write for `d`.
///
/// # Errors
/// [`Dataset::validate`] errors, [`Error::Encode`].
pub fn to_bin_bytes(d: &Dataset) -> Result<Vec<u8>, Error> {
    d.validate()?;
    // Encode straight after a placeholder header into a buffer of about the right size.
    let floats = d.x.as_slice().len()
        + d.u.as_slice().len()
        + d.jacobian.as_ref().map_or(0, |j| j.as_slice().len())
        + d.t.as_ref().map_or(0, Vec::len)
        + d.optional_matrices()
            .iter()
            .filter_map(|(_, m)| *m)
            .map(|m| m.as_slice().len())
            .sum::<usize>()
        + d.lambda.as_ref().map_or(0, |l| l.as_slice().len());
    let groups = d.group.as_ref().map_or(0, Vec::len);
    let mut out = KIND.begin(8 * floats + 9 * groups + 1024);
    bincode::serde::encode_into_std_write(d, &mut out, bincode::config::standard())
        .map_err(|e| Error::Encode { message: e.to_string() })?;
    Ok(KIND.seal(out))
}

/// Decode a data set from the bytes of a `.bin` file and [`validate`](Dataset::validate) it.
///
/// Checks, in order: magic, version, length, checksum, then decodes.
///
/// # Errors
/// [`Error::BadMagic`], [`Error::UnsupportedVersion`], [`Error::Truncated`],
/// [`Error::TrailingBytes`], [`Error::Checksum`], [`Error::Decode`], or any error of
/// [`Dataset::validate`].
pub fn from_bin_bytes(bytes: &[u8]) -> Result<Dataset, Error> {
    let payload = KIND.open(bytes)?;
    let (d, used): (Dataset, usize) = bincode::serde::borrow_decode_from_slice(payload, config())
        .map_err(|e| Error::Decode { message: e.to_string() })?;
    if used != payload.len() {
        return Err(Error::Decode {
            message: format!("payload has {} bytes left over after decoding", payload.len() - used),
        });
    }
    d.validate()?;
    Ok(d)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::container::{le_u32, le_u64};
    use crate::{Matrix, Stack};

    fn tiny() -> Dataset {
        Dataset::new(Matrix::zeros(2, 1), Matrix::zeros(2, 1), Stack::zeros(2, 1, 1)).unwrap()
    }

    /// Re-seal a payload with a correct header, so only the decoder can object.
    fn seal(payload: &[u8]) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(payload);
        out
    }

    #[test]
    fn header_fields_are_where_the_docs_say() {
        let b = to_bin_bytes(&tiny()).unwrap();
        assert_eq!(&b[..8], &MAGIC);
        assert_eq!(le_u32(&b[8..]), FORMAT_VERSION);
        assert_eq!(le_u32(&b[12..]), crc32fast::hash(&b[HEADER_LEN..]));
        assert_eq!(le_u64(&b[16..]) as usize, b.len() - HEADER_LEN);
        assert_eq!(from_bin_bytes(&b).unwrap(), tiny());
    }

    #[test]
    fn each_header_problem_has_its_error() {
        let good = to_bin_bytes(&tiny()).unwrap();
        let mut b = good.clone();
        b[0] = b'P';
        assert!(matches!(from_bin_bytes(&b), Err(Error::BadMagic { .. })));
        assert!(matches!(from_bin_bytes(&[]), Err(Error::BadMagic { .. })));
        let mut b = good.clone();
        b[8] = 9;
        assert!(matches!(from_bin_bytes(&b), Err(Error::UnsupportedVersion { found: 9, .. })));
        assert!(matches!(from_bin_bytes(&good[..5]), Err(Error::Truncated { .. })));
        assert!(matches!(from_bin_bytes(&good[..20]), Err(Error::Truncated { .. })));
        assert!(matches!(from_bin_bytes(&good[..good.len() - 1]), Err(Error::Truncated { .. })));
        let mut b = good.clone();
        b.push(0);
        assert!(matches!(from_bin_bytes(&b), Err(Error::TrailingBytes { extra: 1 })));
        let mut b = good.clone();
        let last = b.len() - 1;
        b[last] ^= 1;
        assert!(matches!(from_bin_bytes(&b), Err(Error::Checksum { .. })));
    }

    #[test]
    fn a_huge_length_with_a_valid_checksum_is_an_error_not_an_allocation() {
        // Matrix { rows: 2^40, cols: 2^40, data: <2^62 bytes> }: varint u64 is 0xFD + 8 bytes.
        let mut p = vec![0xFD];
        p.extend_from_slice(&(1u64 << 40).to_le_bytes());
        p.push(0xFD);
        p.extend_from_slice(&(1u64 << 40).to_le_bytes());
        p.push(0xFD);
        p.extend_from_slice(&(1u64 << 62).to_le_bytes());
        p.extend_from_slice(&[0u8; 64]);
        assert!(matches!(from_bin_bytes(&seal(&p)), Err(Error::Decode { .. })));
    }

    #[test]
    fn inconsistent_matrix_in_a_valid_container_is_rejected() {
        // rows 2, cols 2, but 3 values (24 bytes).
        let mut p = vec![2u8, 2, 24];
        p.extend_from_slice(&[0u8; 24]);
        assert!(matches!(from_bin_bytes(&seal(&p)), Err(Error::Decode { .. })));
    }
}
