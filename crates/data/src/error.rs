//! The crate's error type.

use std::fmt;
use std::path::PathBuf;

/// Shape of an array as found in a file or in memory, printed numpy-style: `(3, 7)`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Shape(pub Vec<usize>);

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "(")?;
        for (i, d) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, ", ")?;
            }
            write!(f, "{d}")?;
        }
        if self.0.len() == 1 {
            write!(f, ",")?;
        }
        write!(f, ")")
    }
}

/// Everything that can go wrong building, checking, reading or writing a [`Dataset`](crate::Dataset).
///
/// Errors raised while reading or writing a file are wrapped in [`Error::File`], which names
/// the file; [`Error::problem`] strips that wrapper so callers can match on the cause.
/// Messages already include the message of the wrapped cause, so [`std::error::Error::source`]
/// returns `None` (the chain is not printed twice).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A problem with the file at `path`.
    #[error("{}: {problem}", path.display())]
    File {
        /// The file being read or written.
        path: PathBuf,
        /// What was wrong.
        problem: Box<Error>,
    },
    /// An argument of [`differentiate`](crate::differentiate) is unusable.
    #[error("differentiating: `{what}`: {problem}")]
    InvalidDerivativeInput {
        /// The argument at fault (`t`, `values`, `smoothing`).
        what: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// The operating system refused a read or write.
    #[error("I/O error: {error}")]
    Io {
        /// The error reported by the operating system.
        error: std::io::Error,
    },
    /// The file name's extension does not say which format to use.
    #[error("unsupported file extension {extension:?}: expected .npz or .bin")]
    UnsupportedExtension {
        /// The extension found (empty if there was none).
        extension: String,
    },
    /// A flat buffer does not hold as many values as the shape asks for.
    #[error("{what}: shape {shape} needs {expected} values, found {found}")]
    DataLength {
        /// Which value was being built (`"Matrix"`, `"Stack"`, or an array name).
        what: String,
        /// The requested shape.
        shape: Shape,
        /// Product of the shape.
        expected: usize,
        /// Length of the buffer given.
        found: usize,
    },
    /// The product of a shape does not fit in memory addresses.
    #[error("{what}: shape {shape} is too large")]
    ShapeOverflow {
        /// Which value was being built.
        what: String,
        /// The requested shape.
        shape: Shape,
    },
    /// A required array is absent from a file.
    #[error("required array `{array}` is missing")]
    MissingArray {
        /// Name of the array (`docs/data.md`).
        array: String,
    },
    /// An array has the wrong rank or a dimension inconsistent with the others.
    #[error("array `{array}` has shape {found}, expected {expected}")]
    ArrayShape {
        /// Name of the array.
        array: String,
        /// The shape that was required, in words and numbers, e.g. `(N, q) = (600, 7)`.
        expected: String,
        /// The shape found.
        found: Shape,
    },
    /// An array holds NaN or an infinity.
    #[error("array `{array}` holds a non-finite value {value} at flat index {index} (row-major)")]
    NonFinite {
        /// Name of the array.
        array: String,
        /// Row-major flat index of the first offending value.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A `group` entry is negative, not an integer, or has no `lambda` entry.
    #[error("array `group` holds {value} at sample {index}: {reason}")]
    InvalidGroup {
        /// Sample index.
        index: usize,
        /// The offending value.
        value: f64,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// A sample index passed to [`Dataset::try_subset`](crate::Dataset::try_subset) is out of range.
    #[error("sample index {index} out of range for a data set of {len} samples")]
    IndexOutOfRange {
        /// The offending index.
        index: usize,
        /// Number of samples.
        len: usize,
    },
    /// A train/test split by constraint set asks for no test set or no training set.
    #[error("cannot hold out {held_out} of {groups} constraint sets: both the training and the test part need at least one")]
    InvalidSplit {
        /// Distinct groups in the data set.
        groups: usize,
        /// Groups asked for the test part.
        held_out: usize,
    },
    /// An array is stored with a dtype this crate cannot read.
    #[error("array `{array}` has unsupported dtype {dtype}: expected {expected}")]
    UnsupportedDtype {
        /// Name of the array.
        array: String,
        /// The dtype in numpy notation (e.g. `<c16`).
        dtype: String,
        /// What would have been accepted.
        expected: &'static str,
    },
    /// The file is not a readable zip archive, or a member is not a valid `.npy` array.
    #[error("malformed npz{}: {message}", array.as_ref().map(|a| format!(" (array `{a}`)")).unwrap_or_default())]
    Npz {
        /// The array being read, if the problem is inside one member.
        array: Option<String>,
        /// What the zip or npy reader reported.
        message: String,
    },
    /// The `meta` array is not UTF-8 JSON of the [`Metadata`](crate::Metadata) shape.
    #[error("array `meta` is not valid metadata JSON: {message}")]
    Meta {
        /// What the JSON parser reported.
        message: String,
    },
    /// A binary file does not start with the magic bytes of its kind.
    #[error("not a {kind} file (magic bytes {found:02x?}, expected {expected:02x?})")]
    BadMagic {
        /// The kind of file expected (`nullspace binary data`, `nullspace policy`).
        kind: &'static str,
        /// The first bytes of the file (up to 8).
        found: Vec<u8>,
        /// The magic this crate writes.
        expected: [u8; 8],
    },
    /// A binary file was written in a format version this build cannot read.
    #[error(
        "{kind} format version {found} is not supported (this build reads version {supported})"
    )]
    UnsupportedVersion {
        /// The kind of file.
        kind: &'static str,
        /// Version in the file header.
        found: u32,
        /// Version this build reads and writes.
        supported: u32,
    },
    /// A file ends before its header says it should.
    #[error("file is truncated: expected {expected} bytes, found {found}")]
    Truncated {
        /// Bytes the header (or the format) requires.
        expected: u64,
        /// Bytes present.
        found: u64,
    },
    /// A binary file is longer than its header says.
    #[error("file has {extra} unexpected bytes after the payload")]
    TrailingBytes {
        /// Number of bytes beyond the declared payload.
        extra: u64,
    },
    /// The payload's checksum does not match the header: the file is corrupt.
    #[error("checksum mismatch (CRC-32 in header {expected:#010x}, of payload {found:#010x}): the file is corrupt")]
    Checksum {
        /// CRC-32 stored in the header.
        expected: u32,
        /// CRC-32 of the payload read.
        found: u32,
    },
    /// The binary payload passed its checksum but could not be decoded.
    #[error("cannot decode binary payload: {message}")]
    Decode {
        /// What the decoder reported.
        message: String,
    },
    /// The data set could not be encoded.
    #[error("cannot encode data set: {message}")]
    Encode {
        /// What the encoder reported.
        message: String,
    },
}

impl Error {
    /// The underlying problem, with any [`Error::File`] wrappers removed.
    pub fn problem(&self) -> &Error {
        match self {
            Error::File { problem, .. } => problem.problem(),
            other => other,
        }
    }

    /// Wrap `self` with the file it concerns (no double wrapping).
    pub(crate) fn in_file(self, path: &std::path::Path) -> Error {
        match self {
            e @ Error::File { .. } => e,
            e => Error::File { path: path.to_path_buf(), problem: Box::new(e) },
        }
    }
}

impl From<std::io::Error> for Error {
    fn from(error: std::io::Error) -> Self {
        Error::Io { error }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_prints_like_numpy() {
        assert_eq!(Shape(vec![]).to_string(), "()");
        assert_eq!(Shape(vec![5]).to_string(), "(5,)");
        assert_eq!(Shape(vec![5, 7]).to_string(), "(5, 7)");
    }

    #[test]
    fn file_wrapper_names_the_file_and_unwraps() {
        let e = Error::MissingArray { array: "x".into() }.in_file(std::path::Path::new("d.npz"));
        assert_eq!(e.to_string(), "d.npz: required array `x` is missing");
        assert!(matches!(e.problem(), Error::MissingArray { array } if array == "x"));
        // Wrapping twice keeps the innermost file.
        let e = e.in_file(std::path::Path::new("other.npz"));
        assert!(e.to_string().starts_with("d.npz:"));
    }
}
