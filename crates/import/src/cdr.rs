//! A checked, allocation-free reader of CDR-encoded `sensor_msgs/msg/JointState`.
//!
//! Plain CDR (XCDR1) as ROS 2 writes it: a 4-byte encapsulation header (`00 01` little
//! endian, `00 00` big endian, two option bytes), then the fields, each primitive aligned to
//! its size counted from the end of that header. Strings are a `u32` length including the
//! NUL, then the bytes; sequences a `u32` count, then the elements. Every read is bounds
//! checked: a short or corrupt message is a [`CdrProblem`], never a panic.

use crate::error::CdrProblem;

/// Encapsulation header length; alignment counts from its end.
const HEADER: usize = 4;

/// A decoded message, borrowing its arrays from the message bytes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct JointState<'a> {
    pub sec: i32,
    pub nanosec: u32,
    /// The `name` sequence: `count` strings starting at `start` (body offset).
    names: Names<'a>,
    pub position: F64s<'a>,
    pub velocity: F64s<'a>,
}

impl JointState<'_> {
    /// The stamp in nanoseconds (`sec` may be negative, as ROS 2 allows).
    pub fn stamp_ns(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// Number of joint names.
    pub fn name_count(&self) -> usize {
        self.names.count
    }

    /// The bytes of the `name` strings with their lengths and padding. They start 4-byte
    /// aligned whatever `frame_id` is, so equal name lists give equal bytes (unless a writer
    /// pads with garbage): one comparison tells a repeated list.
    pub fn names_raw(&self) -> &[u8] {
        self.names.body.get(self.names.start..self.names.end).unwrap_or(&[])
    }

    /// The joint names (without their NUL), in message order.
    pub fn names(&self) -> impl Iterator<Item = &[u8]> + '_ {
        let mut cursor =
            Cursor { body: self.names.body, pos: self.names.start, big: self.names.big };
        // Already validated by `decode`, so the reads cannot fail; `map_while` keeps it so.
        (0..self.names.count).map_while(move |_| cursor.string().ok())
    }
}

#[derive(Clone, Copy, Debug)]
struct Names<'a> {
    body: &'a [u8],
    start: usize,
    end: usize,
    count: usize,
    big: bool,
}

/// A borrowed `float64[]` in the message's byte order.
#[derive(Clone, Copy, Debug)]
pub(crate) struct F64s<'a> {
    bytes: &'a [u8],
    big: bool,
}

impl F64s<'_> {
    pub fn len(&self) -> usize {
        self.bytes.len() / 8
    }

    /// Element `i`; `None` past the end.
    pub fn get(&self, i: usize) -> Option<f64> {
        let chunk: [u8; 8] = self.bytes.get(i * 8..i * 8 + 8)?.try_into().ok()?;
        Some(if self.big { f64::from_be_bytes(chunk) } else { f64::from_le_bytes(chunk) })
    }
}

struct Cursor<'a> {
    /// The message after the encapsulation header.
    body: &'a [u8],
    pos: usize,
    big: bool,
}

impl<'a> Cursor<'a> {
    fn truncated(&self, needed: usize) -> CdrProblem {
        CdrProblem::Truncated { offset: self.pos + HEADER, needed }
    }

    fn align(&mut self, size: usize) {
        // Past the end is caught by the read that follows.
        self.pos = self.pos.saturating_add(size - 1) & !(size - 1);
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrProblem> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.body.len());
        let Some(end) = end else { return Err(self.truncated(n)) };
        let out = &self.body[self.pos..end];
        self.pos = end;
        Ok(out)
    }

    fn u32(&mut self) -> Result<u32, CdrProblem> {
        self.align(4);
        let bytes: [u8; 4] = self.take(4)?.try_into().map_err(|_| self.truncated(4))?;
        Ok(if self.big { u32::from_be_bytes(bytes) } else { u32::from_le_bytes(bytes) })
    }

    /// A string without its NUL. Not checked for UTF-8 here: names are compared as bytes
    /// and converted (lossily) only when a new name list is matched.
    fn string(&mut self) -> Result<&'a [u8], CdrProblem> {
        let at = self.pos + HEADER;
        let len = self.u32()? as usize;
        let bytes = self.take(len)?;
        match bytes.split_last() {
            // Some writers put a zero length for the empty string.
            None => Ok(bytes),
            Some((0, text)) => Ok(text),
            Some(_) => Err(CdrProblem::BadString { offset: at }),
        }
    }

    /// A `float64[]`: count, then (if any) 8-byte aligned elements.
    fn f64s(&mut self) -> Result<F64s<'a>, CdrProblem> {
        let count = self.u32()? as usize;
        if count == 0 {
            // Writers do not pad for an empty sequence's elements.
            return Ok(F64s { bytes: &[], big: self.big });
        }
        self.align(8);
        let bytes = self.take(count.checked_mul(8).ok_or_else(|| self.truncated(usize::MAX))?)?;
        Ok(F64s { bytes, big: self.big })
    }
}

/// Decodes one message (its bytes from the encapsulation header on). Trailing bytes
/// (padding) are ignored; `effort` is checked for bounds and otherwise skipped.
pub(crate) fn decode(message: &[u8]) -> Result<JointState<'_>, CdrProblem> {
    let Some((head, body)) = message.split_first_chunk::<HEADER>() else {
        return Err(CdrProblem::Truncated { offset: 0, needed: HEADER });
    };
    let big = match [head[0], head[1]] {
        [0, 0] => true,
        [0, 1] => false,
        id => return Err(CdrProblem::Encapsulation { id }),
    };
    let mut c = Cursor { body, pos: 0, big };
    let sec = c.u32()? as i32;
    let nanosec = c.u32()?;
    if nanosec >= 1_000_000_000 {
        return Err(CdrProblem::Nanoseconds { value: nanosec });
    }
    c.string()?; // frame_id
    let count = c.u32()? as usize;
    let start = c.pos;
    for _ in 0..count {
        c.string()?;
    }
    let names = Names { body, start, end: c.pos, count, big };
    let position = c.f64s()?;
    let velocity = c.f64s()?;
    c.f64s()?; // effort
    Ok(JointState { sec, nanosec, names, position, velocity })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample() -> Vec<u8> {
        let names = ["a", "bb", "ccc"];
        crate::writer::joint_state(
            12_000_000_345,
            &names,
            &[1.0, 2.0, 3.0],
            &[0.5, -0.5, 0.25],
            &[],
        )
    }

    #[test]
    fn decodes_what_was_encoded() {
        let bytes = sample();
        let m = decode(&bytes).unwrap();
        assert_eq!(m.stamp_ns(), 12_000_000_345);
        assert_eq!(m.names().collect::<Vec<_>>(), vec![&b"a"[..], b"bb", b"ccc"]);
        assert_eq!((0..3).map(|i| m.position.get(i).unwrap()).collect::<Vec<_>>(), [1.0, 2.0, 3.0]);
        assert_eq!(m.velocity.len(), 3);
        assert_eq!(m.velocity.get(2), Some(0.25));
        assert_eq!(m.velocity.get(3), None);
    }

    #[test]
    fn big_endian() {
        // Hand-made: stamp (1, 2), frame "", one name "j", position [1.5], no velocity/effort.
        let mut b = vec![0u8, 0, 0, 0];
        b.extend_from_slice(&1u32.to_be_bytes());
        b.extend_from_slice(&2u32.to_be_bytes());
        b.extend_from_slice(&1u32.to_be_bytes()); // frame_id length 1: "\0"
        b.extend_from_slice(&[0, 0, 0, 0]); // NUL, then padding to 4
        b.extend_from_slice(&1u32.to_be_bytes());
        b.extend_from_slice(&2u32.to_be_bytes());
        b.extend_from_slice(b"j\0\0\0");
        b.extend_from_slice(&1u32.to_be_bytes()); // count at body offset 28
        b.extend_from_slice(&1.5f64.to_be_bytes()); // at 32, already 8-aligned
        b.extend_from_slice(&0u32.to_be_bytes());
        b.extend_from_slice(&0u32.to_be_bytes());
        let m = decode(&b).unwrap();
        assert_eq!(m.stamp_ns(), 1_000_000_002);
        assert_eq!(m.names().collect::<Vec<_>>(), vec![&b"j"[..]]);
        assert_eq!(m.position.get(0), Some(1.5));
        assert_eq!(m.velocity.len(), 0);
    }

    #[test]
    fn problems_name_the_offset() {
        let bytes = sample();
        assert!(matches!(decode(&bytes[..2]), Err(CdrProblem::Truncated { offset: 0, .. })));
        let mut other = bytes.clone();
        other[1] = 7;
        assert!(matches!(decode(&other), Err(CdrProblem::Encapsulation { id: [0, 7] })));
        // Cut inside the position array (after the 3 names): the offset is where it ends.
        let cut = bytes.len() - 8 * 3 - 4 - 4 - 8;
        match decode(&bytes[..cut]) {
            Err(CdrProblem::Truncated { offset, needed }) => assert!(offset + needed > cut),
            other => panic!("expected Truncated, got {other:?}"),
        }
        let mut nanos = bytes.clone();
        nanos[8..12].copy_from_slice(&1_000_000_000u32.to_le_bytes());
        assert!(matches!(decode(&nanos), Err(CdrProblem::Nanoseconds { .. })));
    }

    proptest! {
        #[test]
        fn every_truncation_is_an_error(cut in 0usize..1000) {
            let bytes = sample();
            let cut = cut % bytes.len();
            // The only complete prefixes end after the (empty) effort count.
            prop_assert!(decode(&bytes[..cut]).is_err());
        }

        #[test]
        fn byte_flips_never_panic(flips in proptest::collection::vec((0usize..1000, any::<u8>()), 1..8)) {
            let mut bytes = sample();
            let n = bytes.len();
            for (i, v) in flips {
                bytes[i % n] ^= v;
            }
            if let Ok(m) = decode(&bytes) {
                // A decodable result stays within its buffer.
                prop_assert!(m.position.len() * 8 <= n);
                prop_assert!(m.names().count() <= m.name_count());
            }
        }
    }
}
