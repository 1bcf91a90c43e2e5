//! The framing every binary file of this project shares (data `.bin` files and policy
//! files): a 24-byte header, then the payload.
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic bytes, one per kind of file |
//! | 8 | 4 | format version of that kind (`u32`, little-endian) |
//! | 12 | 4 | CRC-32 (IEEE) of the payload |
//! | 16 | 8 | payload length in bytes (`u64`, little-endian) |
//! | 24 | ... | payload |
//!
//! [`Kind::open`] checks the fields in that order, so a file of another kind, a newer version,
//! a cut-off copy and a flipped bit each get their own error.

use crate::error::Error;

/// Bytes before the payload.
pub const HEADER_LEN: usize = 24;

/// The kind of a file: its magic bytes and the one format version this build reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kind {
    /// What the file is, for error messages (`nullspace policy`).
    pub name: &'static str,
    /// First 8 bytes of every file of this kind.
    pub magic: [u8; 8],
    /// Format version written, and the only one read.
    pub version: u32,
}

impl Kind {
    /// An empty file of this kind with room for `payload` bytes: the header's place, to be
    /// filled by [`Kind::seal`] once the payload has been appended.
    pub fn begin(&self, payload: usize) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + payload);
        out.resize(HEADER_LEN, 0);
        out
    }

    /// Writes the header of `file` (made by [`Kind::begin`], payload appended) in place.
    ///
    /// # Panics
    /// If `file` is shorter than the header, which [`Kind::begin`] rules out.
    pub fn seal(&self, mut file: Vec<u8>) -> Vec<u8> {
        let payload = &file[HEADER_LEN..];
        let crc = crc32fast::hash(payload);
        let len = payload.len() as u64;
        file[..8].copy_from_slice(&self.magic);
        file[8..12].copy_from_slice(&self.version.to_le_bytes());
        file[12..16].copy_from_slice(&crc.to_le_bytes());
        file[16..24].copy_from_slice(&len.to_le_bytes());
        file
    }

    /// The payload of `bytes` after checking magic, version, length and checksum.
    ///
    /// # Errors
    /// [`Error::BadMagic`], [`Error::UnsupportedVersion`], [`Error::Truncated`],
    /// [`Error::TrailingBytes`] or [`Error::Checksum`].
    pub fn open<'a>(&self, bytes: &'a [u8]) -> Result<&'a [u8], Error> {
        let head = &bytes[..bytes.len().min(8)];
        if bytes.is_empty() || head != &self.magic[..head.len()] {
            return Err(Error::BadMagic {
                kind: self.name,
                found: head.to_vec(),
                expected: self.magic,
            });
        }
        if bytes.len() < 12 {
            return Err(Error::Truncated {
                expected: HEADER_LEN as u64,
                found: bytes.len() as u64,
            });
        }
        let version = le_u32(&bytes[8..12]);
        if version != self.version {
            return Err(Error::UnsupportedVersion {
                kind: self.name,
                found: version,
                supported: self.version,
            });
        }
        if bytes.len() < HEADER_LEN {
            return Err(Error::Truncated {
                expected: HEADER_LEN as u64,
                found: bytes.len() as u64,
            });
        }
        let crc = le_u32(&bytes[12..16]);
        let declared = le_u64(&bytes[16..24]);
        let payload = &bytes[HEADER_LEN..];
        let found = payload.len() as u64;
        if found < declared {
            return Err(Error::Truncated {
                expected: (HEADER_LEN as u64).saturating_add(declared),
                found: bytes.len() as u64,
            });
        }
        if found > declared {
            return Err(Error::TrailingBytes { extra: found - declared });
        }
        let actual = crc32fast::hash(payload);
        if actual != crc {
            return Err(Error::Checksum { expected: crc, found: actual });
        }
        Ok(payload)
    }
}

pub(crate) fn le_u32(b: &[u8]) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[..4]);
    u32::from_le_bytes(a)
}

pub(crate) fn le_u64(b: &[u8]) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    u64::from_le_bytes(a)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const KIND: Kind = Kind { name: "test", magic: *b"TESTKIND", version: 3 };

    fn file(payload: &[u8]) -> Vec<u8> {
        let mut f = KIND.begin(payload.len());
        f.extend_from_slice(payload);
        KIND.seal(f)
    }

    #[test]
    fn a_sealed_file_opens_to_its_payload() {
        let f = file(b"hello");
        assert_eq!(f.len(), HEADER_LEN + 5);
        assert_eq!(KIND.open(&f).unwrap(), b"hello");
        assert_eq!(KIND.open(&file(b"")).unwrap(), b"");
    }

    #[test]
    fn every_damage_has_its_own_error() {
        let f = file(b"payload bytes");
        assert!(matches!(KIND.open(b""), Err(Error::BadMagic { .. })));
        assert!(matches!(KIND.open(b"TESTKINX"), Err(Error::BadMagic { .. })));
        let other = Kind { name: "other", magic: *b"OTHERKND", version: 3 };
        assert!(matches!(other.open(&f), Err(Error::BadMagic { .. })));
        let newer = Kind { version: 4, ..KIND };
        assert!(matches!(
            newer.open(&f),
            Err(Error::UnsupportedVersion { found: 3, supported: 4, .. })
        ));
        for cut in [5, 11, 20, f.len() - 1] {
            assert!(matches!(KIND.open(&f[..cut]), Err(Error::Truncated { .. })), "cut {cut}");
        }
        let mut longer = f.clone();
        longer.push(0);
        assert!(matches!(KIND.open(&longer), Err(Error::TrailingBytes { extra: 1 })));
        let mut flipped = f.clone();
        flipped[HEADER_LEN + 2] ^= 0x10;
        assert!(matches!(KIND.open(&flipped), Err(Error::Checksum { .. })));
    }
}
