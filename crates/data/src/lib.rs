//! Data sets of constrained motion: the arrays of the model
//! `u(x) = A(x)^+ b(x) + N(x) pi(x)`, `N(x) = I - A(x)^+ A(x)`, `A(x) = Lambda J(x)`
//! (Armesto et al., ICRA 2017, eq. 1, 2 and 9), and their files.
//!
//! A [`Dataset`] holds N samples: states `x` (N x n), the actions `u` (N x q) used for
//! learning, the known Jacobians `J(x_n)` (N x t x q), optionally the constraint set of each
//! sample and ground truth (`pi`, `ns_u = N pi`, `Lambda` per set, the raw observed action
//! `u_obs` and its task part `ts_u = A^+ b`), and [`Metadata`]. Arrays are plain row-major
//! [`Matrix`] and [`Stack`] values, rows are samples; view them with faer as
//! `faer::MatRef::from_row_major_slice(m.as_slice(), m.rows(), m.cols())`.
//!
//! Two file formats, chosen by extension in [`read`] and [`write`](fn@crate::write):
//! - `.npz`: numpy's archive of named arrays, readable from Python
//!   (`np.load("data.npz")`) and MATLAB; names, shapes and dtypes are in
//!   `docs/data.md` and on [`Dataset`]'s fields. Other arrays in a file are ignored.
//! - `.bin`: a fast binary form (bincode 2) behind a header with magic bytes, a format
//!   version, the payload length and a CRC-32 (see [`binary`]).
//!
//! Every read checks the data ([`Dataset::validate`]): a missing array, a wrong shape, a
//! non-finite value, a truncated or corrupt file is an [`Error`] naming the file and the
//! array, never a panic. Writes are atomic (temporary file in the same folder, then rename).
//!
//! # Example
//! ```
//! use nullspace_data::{read, write, Dataset, Matrix, Metadata, Stack};
//!
//! # fn main() -> Result<(), nullspace_data::Error> {
//! // Two samples of a 1-D state, 2-D action, one constraint row per sample (t = 1).
//! let x = Matrix::new(2, 1, vec![0.0, 0.5])?;
//! let u = Matrix::new(2, 2, vec![0.0, 1.0, 0.0, 2.0])?;    // N pi, with A = [1 0]
//! let jacobian = Stack::new(2, 1, 2, vec![1.0, 0.0, 1.0, 0.0])?;
//! let mut data = Dataset::new(x, u, jacobian)?;
//! data.lambda = Some(Stack::new(1, 1, 1, vec![1.0])?);   // Lambda = [1]
//! data.meta = Metadata::new("doc example");
//!
//! let dir = tempfile::tempdir().map_err(|error| nullspace_data::Error::Io { error })?;
//! for name in ["demo.npz", "demo.bin"] {
//!     let path = dir.path().join(name);
//!     write(&path, &data)?;
//!     assert_eq!(read(&path)?, data);
//! }
//! assert_eq!(data.groups(), vec![0]);
//! # Ok(())
//! # }
//! ```
#![warn(missing_docs)]

mod array;
mod atomic;
pub mod binary;
pub mod container;
mod dataset;
mod derivative;
mod error;
pub mod npz;
pub mod stream;

use std::path::Path;

pub use array::{Matrix, Stack, StackRef};
pub use binary::{from_bin_bytes, to_bin_bytes};
pub use dataset::{Dataset, Metadata, Split, FORMAT_VERSION};
pub use derivative::{differentiate, Smoothing};
pub use error::{Error, Shape};

/// Seed of sub-stream `index` of `seed` (the SplitMix64 finaliser). Every crate of the
/// workspace derives its random streams (k-means restarts, episodes, trials, the random
/// start of each constraint set) with it, so results do not depend on the order in which
/// threads run.
pub fn derive_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
pub use npz::{from_npz_bytes, to_npz_bytes, write_npz_keeping};

/// A file format of this crate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Format {
    /// numpy `.npz` archive.
    Npz,
    /// The binary form of [`binary`].
    Bin,
}

impl Format {
    /// The format named by `path`'s extension (`.npz` or `.bin`, case-insensitive).
    ///
    /// # Errors
    /// [`Error::UnsupportedExtension`] (wrapped in [`Error::File`]) for anything else.
    pub fn from_path(path: &Path) -> Result<Format, Error> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        match ext.to_ascii_lowercase().as_str() {
            "npz" => Ok(Format::Npz),
            "bin" => Ok(Format::Bin),
            _ => Err(Error::UnsupportedExtension { extension: ext.to_string() }.in_file(path)),
        }
    }
}

/// Read a data set, choosing the format by extension (`.npz` or `.bin`), and validate it.
///
/// # Errors
/// Every error is an [`Error::File`] naming `path`; [`Error::problem`] gives the cause.
pub fn read(path: &Path) -> Result<Dataset, Error> {
    read_as(path, Format::from_path(path)?)
}

/// Read a data set in `format` whatever the file's extension.
///
/// # Errors
/// As [`read`].
pub fn read_as(path: &Path, format: Format) -> Result<Dataset, Error> {
    let inner = || -> Result<Dataset, Error> {
        let bytes = std::fs::read(path)?;
        match format {
            Format::Npz => from_npz_bytes(&bytes),
            Format::Bin => from_bin_bytes(&bytes),
        }
    };
    inner().map_err(|e| e.in_file(path))
}

/// Write a data set atomically, choosing the format by extension (`.npz` or `.bin`).
///
/// The data are validated first; an invalid data set writes nothing. The file appears
/// complete or not at all: a failure leaves an existing file at `path` intact.
///
/// # Errors
/// Every error is an [`Error::File`] naming `path`.
pub fn write(path: &Path, data: &Dataset) -> Result<(), Error> {
    write_as(path, data, Format::from_path(path)?)
}

/// Write a data set derived from the file `source` (as [`write`](fn@crate::write) does),
/// keeping the source's arrays that are not [`Dataset`]'s: when both files are `.npz`,
/// the user's own arrays pass through commands such as `nullspace predict` unchanged
/// (docs/data.md: anything else in a file is kept and ignored). A `.bin` file holds only a
/// [`Dataset`], so with either side `.bin` this is [`write`](fn@crate::write).
///
/// `path` may equal `source`: the source is read before the new file replaces it.
///
/// # Errors
/// An [`Error::File`] naming `path`, or naming `source` when it cannot be opened.
pub fn write_keeping(path: &Path, data: &Dataset, source: &Path) -> Result<(), Error> {
    let both_npz = Format::from_path(path)? == Format::Npz
        && Format::from_path(source).is_ok_and(|f| f == Format::Npz);
    if !both_npz {
        return write(path, data);
    }
    let file = std::fs::File::open(source).map_err(|e| Error::from(e).in_file(source))?;
    let inner = || -> Result<(), Error> {
        data.validate()?;
        atomic::write_atomic(path, |w| {
            npz::write_npz_keeping(w, data, std::io::BufReader::new(&file)).map(|_| ())
        })
    };
    inner().map_err(|e| e.in_file(path))
}

/// Write any bytes to `path` atomically, the way [`write`](fn@crate::write) writes data
/// sets: a uniquely named temporary file in the target's folder (permissions as
/// `File::create` gives them, or those of the file it replaces), then a rename. For other
/// outputs next to the data (model JSON, results, figures).
///
/// # Errors
/// An [`Error::File`] naming `path`.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    atomic::write_atomic(path, |w| {
        use std::io::Write;
        w.write_all(bytes)?;
        Ok(())
    })
    .map_err(|e| e.in_file(path))
}

/// Write a data set atomically in `format` whatever the file's extension.
///
/// # Errors
/// As [`write`](fn@crate::write).
pub fn write_as(path: &Path, data: &Dataset, format: Format) -> Result<(), Error> {
    let inner = || -> Result<(), Error> {
        data.validate()?;
        atomic::write_atomic(path, |w| match format {
            Format::Npz => npz::write_npz_to(w, data).map(|_| ()),
            Format::Bin => {
                use std::io::Write;
                let bytes = to_bin_bytes(data)?;
                w.write_all(&bytes)?;
                Ok(())
            }
        })
    };
    inner().map_err(|e| e.in_file(path))
}
