//! Reading the per-sample arrays of a data file in blocks of samples, so that a pass over
//! 10^7 samples never holds more than one block of them (`nullspace learn-constraint`).
//!
//! [`SampleFile::open`] reads the `.npy` header of every array of an `.npz` file and applies
//! the shape rules of [`Dataset::validate`] to them, before any value is read; `lambda` and
//! `meta` (small) are read whole. Each [`SampleFile::blocks`] pass then streams the members
//! it asks for side by side, one zip reader per member, through numpy's `np.savez`
//! (stored) and `np.savez_compressed` (deflate) members alike; values are decoded with
//! the dtype rules of the whole-file reader (float64, float32, integers; integer or
//! exactly-integer `group`) and checked as they arrive, with the same errors naming the
//! array (flat indices and sample numbers count from the start of the file). The CRC-32 of
//! a member is verified when the pass reaches its end, so a pass that returns `None` from
//! [`Blocks::next_block`] has read intact data; a consumer that writes results only then
//! never writes anything computed from a corrupt member.
//!
//! Memory is one block per streamed array, plus:
//! - a Fortran-ordered (column-major) member, which cannot be read in rows without the
//!   whole of it: it is read whole (and reordered) at [`SampleFile::open`];
//! - a `.bin` file: its CRC-32 covers the whole payload and must be verified before any
//!   value is used, so it is read whole with [`read`](crate::read) and served in blocks.
//!
//! Arrays a pass does not ask for are checked for shape and dtype only: their values
//! (`x`, `t`, `u_obs`, `ts_u`, `pi_hat`) are never read, so a non-finite value there,
//! which [`read`](crate::read) refuses, goes unnoticed.
//!
//! # Example
//! ```
//! use nullspace_data::stream::{Array, SampleFile};
//! use nullspace_data::{write, Dataset, Matrix, Stack};
//!
//! # fn main() -> Result<(), nullspace_data::Error> {
//! let n = 10;
//! let x = Matrix::zeros(n, 1);
//! let u = Matrix::new(n, 2, (0..2 * n).map(|k| k as f64).collect())?;
//! let jacobian = Stack::new(n, 1, 2, vec![1.0; 2 * n])?;
//! let dir = tempfile::tempdir().map_err(|error| nullspace_data::Error::Io { error })?;
//! let path = dir.path().join("d.npz");
//! write(&path, &Dataset::new(x, u, jacobian)?)?;
//!
//! let mut file = SampleFile::open(&path)?;
//! assert_eq!((file.len(), file.action_dim(), file.task_dim()), (10, 2, Some(1)));
//! let mut blocks = file.blocks(&[Array::U, Array::Jacobian, Array::Group], 4)?;
//! let mut seen = Vec::new();
//! while let Some(block) = blocks.next_block()? {
//!     assert!(block.group.is_none()); // no `group` array: one constraint set
//!     seen.extend_from_slice(block.u);
//! }
//! assert_eq!(seen, (0..20).map(|k| k as f64).collect::<Vec<_>>());
//! # Ok(())
//! # }
//! ```

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use npyz::npz::NpzArchive;
use npyz::zip::read::ZipFile;
use npyz::zip::result::ZipError;

use crate::dataset::{check_group_ids, no_lambda_entry, Shapes};
use crate::error::{Error, Shape};
use crate::npz::{self, npz_err, Elem, Header, RawArray};
use crate::{Dataset, Format};

/// Samples per block that keep a pass's buffers small (4096 samples of a 9 x 7 Jacobian
/// are 2 MB) but the per-block overhead negligible.
pub const BLOCK_ROWS: usize = 4096;

/// A per-sample array a pass can read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Array {
    /// `u`, `(N, q)` (required).
    U,
    /// `jacobian`, `(N, t, q)`.
    Jacobian,
    /// `group`, `(N,)`.
    Group,
    /// `pi`, `(N, q)`.
    Pi,
    /// `ns_u`, `(N, q)`.
    NsU,
}

impl Array {
    /// The array's name in files.
    pub fn name(self) -> &'static str {
        match self {
            Array::U => "u",
            Array::Jacobian => "jacobian",
            Array::Group => "group",
            Array::Pi => "pi",
            Array::NsU => "ns_u",
        }
    }

    const ALL: [Array; 5] = [Array::U, Array::Jacobian, Array::Group, Array::Pi, Array::NsU];

    fn slot(self) -> usize {
        match self {
            Array::U => 0,
            Array::Jacobian => 1,
            Array::Group => 2,
            Array::Pi => 3,
            Array::NsU => 4,
        }
    }
}

/// Values held in memory: a Fortran-ordered member, or an array of a `.bin` file.
#[derive(Debug)]
enum Held {
    Floats(Vec<f64>),
    Ints(Vec<i64>),
}

/// Where a pass gets an array's values from.
enum Member {
    /// Streamed from its own reader of the archive.
    Zip {
        archive: Box<NpzArchive<BufReader<File>>>,
        header_len: usize,
        elem: Elem,
        big_endian: bool,
    },
    Held(Held),
}

impl std::fmt::Debug for Member {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Member::Zip { header_len, elem, big_endian, .. } => f
                .debug_struct("Zip")
                .field("header_len", header_len)
                .field("elem", elem)
                .field("big_endian", big_endian)
                .finish_non_exhaustive(),
            Member::Held(h) => f.debug_tuple("Held").field(h).finish(),
        }
    }
}

/// A data file opened for passes over its samples in blocks (see the [module](self) docs).
#[derive(Debug)]
pub struct SampleFile {
    path: PathBuf,
    len: usize,
    q: usize,
    t: Option<usize>,
    /// Matrices in `lambda`, when present: every group id must be below.
    lambda_len: Option<usize>,
    /// Indexed by [`Array::slot`]; `None` for an absent array.
    members: [Option<Member>; 5],
}

fn open_archive(path: &Path) -> Result<NpzArchive<BufReader<File>>, Error> {
    let file = File::open(path)?;
    NpzArchive::new(BufReader::new(file)).map_err(|e| Error::Npz {
        array: None,
        message: format!("not a readable zip archive: {e}"),
    })
}

/// Reads the `.npy` header at the start of a member's stream: magic, version, length,
/// then the header text.
fn read_header_bytes(array: &str, file: &mut ZipFile<'_>) -> Result<Vec<u8>, Error> {
    let mut bytes = Vec::with_capacity(128);
    let take = |bytes: &mut Vec<u8>, n: u64, file: &mut ZipFile<'_>| {
        file.by_ref().take(n).read_to_end(bytes).map(|_| ()).map_err(|e| npz_err(array, e))
    };
    take(&mut bytes, 10, file)?;
    let len = match bytes.get(6) {
        Some(1) if bytes.len() == 10 => u64::from(u16::from_le_bytes([bytes[8], bytes[9]])),
        Some(2 | 3) => {
            take(&mut bytes, 2, file)?;
            if bytes.len() < 12 {
                return Ok(bytes);
            }
            u64::from(u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]))
        }
        // Too short or another version: the header parser says which.
        _ => return Ok(bytes),
    };
    take(&mut bytes, len, file)?;
    Ok(bytes)
}

/// The header of member `array` and its length, or `None` when the archive has no such
/// member.
fn member_header(
    archive: &mut NpzArchive<BufReader<File>>,
    array: &str,
) -> Result<Option<(Header, usize, u64)>, Error> {
    let mut file = match archive.zip_archive().by_name(&npyz::npz::file_name_from_array_name(array))
    {
        Ok(file) => file,
        Err(ZipError::FileNotFound) => return Ok(None),
        Err(e) => return Err(npz_err(array, e)),
    };
    let bytes = read_header_bytes(array, &mut file)?;
    let (header, used) = Header::parse(array, &bytes)?;
    let data_bytes = file.size().saturating_sub(used as u64);
    Ok(Some((header, used, data_bytes)))
}

fn rank(array: &str, header: &Header, rank: usize, expected: &str) -> Result<(), Error> {
    if header.shape.len() == rank {
        return Ok(());
    }
    Err(Error::ArrayShape {
        array: array.to_string(),
        expected: expected.to_string(),
        found: Shape(header.shape.clone()),
    })
}

fn dims<const R: usize>(shape: &[usize]) -> [usize; R] {
    let mut out = [0; R];
    out.copy_from_slice(&shape[..R]);
    out
}

impl SampleFile {
    /// Opens the data file at `path` (`.npz` streamed, `.bin` read whole, by extension)
    /// and checks the shapes of its arrays.
    ///
    /// # Errors
    /// Every error is an [`Error::File`] naming `path`: those of [`read`](crate::read)
    /// that the headers (and `lambda`, `meta`) reveal.
    pub fn open(path: &Path) -> Result<SampleFile, Error> {
        let inner = || match Format::from_path(path)? {
            Format::Npz => Self::open_npz(path),
            Format::Bin => Ok(Self::from_dataset(path, crate::read(path)?)),
        };
        inner().map_err(|e| e.in_file(path))
    }

    /// A data set already in memory, served in blocks (`path` only names it in errors).
    fn from_dataset(path: &Path, d: Dataset) -> SampleFile {
        let Dataset { u, jacobian, group, pi, ns_u, lambda, x, .. } = d;
        let t = jacobian.as_ref().map(crate::Stack::rows);
        let floats = |v: Vec<f64>| Some(Member::Held(Held::Floats(v)));
        SampleFile {
            path: path.to_path_buf(),
            len: x.rows(),
            q: u.cols(),
            t,
            lambda_len: lambda.as_ref().map(crate::Stack::len),
            members: [
                floats(u.into_vec()),
                jacobian.and_then(|j| floats(j.into_vec())),
                group.map(|g| Member::Held(Held::Ints(g))),
                pi.and_then(|m| floats(m.into_vec())),
                ns_u.and_then(|m| floats(m.into_vec())),
            ],
        }
    }

    fn open_npz(path: &Path) -> Result<SampleFile, Error> {
        let mut archive = open_archive(path)?;
        // What a member read whole may reserve: never more than the file holds.
        let file_len = usize::try_from(std::fs::metadata(path)?.len()).unwrap_or(usize::MAX);
        // The arrays in the order the whole-file reader converts them, with their ranks.
        let mut headers = Vec::new();
        for (array, r, expected) in [
            ("x", 2, "(N, n)"),
            ("u", 2, "(N, q)"),
            ("jacobian", 3, "(N, t, q)"),
            ("t", 1, "(N,)"),
            ("pi", 2, "(N, q)"),
            ("ns_u", 2, "(N, q)"),
            ("u_obs", 2, "(N, q)"),
            ("ts_u", 2, "(N, q)"),
            ("pi_hat", 2, "(N, q)"),
            ("group", 1, "(N,)"),
        ] {
            let Some((header, used, data_bytes)) = member_header(&mut archive, array)? else {
                if array == "x" || array == "u" {
                    return Err(Error::MissingArray { array: array.into() });
                }
                headers.push((array, None));
                continue;
            };
            let elem = header.check_payload(array, data_bytes)?;
            rank(array, &header, r, expected)?;
            headers.push((array, Some((header, used, elem))));
        }
        let lambda = npz::read_member(&mut archive, file_len, "lambda")?
            .map(|r| npz::to_stack("lambda", r, "(G, s, t)"))
            .transpose()?;
        npz::to_meta(npz::read_member(&mut archive, file_len, "meta")?)?;
        let shape_of = |name: &str| {
            headers
                .iter()
                .find(|(a, _)| *a == name)
                .and_then(|(_, h)| h.as_ref().map(|(h, ..)| h.shape.clone()))
        };
        let (Some(x), Some(u)) = (shape_of("x"), shape_of("u")) else {
            return Err(Error::MissingArray { array: "x".into() });
        };
        let optional = ["pi", "ns_u", "u_obs", "ts_u", "pi_hat"]
            .map(|name| (name, shape_of(name).map(|s| dims::<2>(&s))));
        Shapes {
            x: dims(&x),
            u: dims(&u),
            jacobian: shape_of("jacobian").map(|s| dims(&s)),
            t: shape_of("t").map(|s| s[0]),
            optional,
            group: shape_of("group").map(|s| s[0]),
            lambda: lambda.as_ref().map(crate::Stack::shape),
        }
        .check()?;
        let mut members: [Option<Member>; 5] = Default::default();
        for array in Array::ALL {
            let name = array.name();
            let Some((header, used, elem)) =
                headers.iter().find(|(a, _)| *a == name).and_then(|(_, h)| h.clone())
            else {
                continue;
            };
            members[array.slot()] = Some(if header.fortran() {
                // Column-major: a block of rows is spread over the whole member.
                let raw = npz::read_member(&mut archive, file_len, name)?
                    .ok_or(Error::MissingArray { array: name.into() })?;
                Member::Held(held(array, raw)?)
            } else {
                Member::Zip {
                    archive: Box::new(open_archive(path)?),
                    header_len: used,
                    elem,
                    big_endian: header.big_endian(),
                }
            });
        }
        Ok(SampleFile {
            path: path.to_path_buf(),
            len: x[0],
            q: u[1],
            t: shape_of("jacobian").map(|s| s[1]),
            lambda_len: lambda.as_ref().map(crate::Stack::len),
            members,
        })
    }

    /// Number of samples N.
    pub fn len(&self) -> usize {
        self.len
    }

    /// `true` if there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Dimension `q` of the action.
    pub fn action_dim(&self) -> usize {
        self.q
    }

    /// Rows `t` of each Jacobian, `None` when the file has no `jacobian`.
    pub fn task_dim(&self) -> Option<usize> {
        self.t
    }

    /// Whether the file holds `array`.
    pub fn has(&self, array: Array) -> bool {
        self.members[array.slot()].is_some()
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A pass over the samples in blocks of `rows` (at least 1), reading `arrays`; those
    /// of them the file lacks other than `u` and `jacobian` (`group`, `pi`, `ns_u`) are
    /// `None` in every block.
    ///
    /// # Errors
    /// [`Error::MissingArray`] for a missing `jacobian` asked for; an error opening a
    /// member. All are [`Error::File`] naming the file.
    pub fn blocks(&mut self, arrays: &[Array], rows: usize) -> Result<Blocks<'_>, Error> {
        let path = self.path.clone();
        self.open_blocks(arrays, rows, path.clone()).map_err(|e| e.in_file(&path))
    }

    fn open_blocks(
        &mut self,
        arrays: &[Array],
        rows: usize,
        path: PathBuf,
    ) -> Result<Blocks<'_>, Error> {
        {
            let mut columns = Vec::new();
            let q = self.q;
            let t = self.t.unwrap_or(0);
            for (slot, member) in self.members.iter_mut().enumerate() {
                let array = Array::ALL[slot];
                if !arrays.contains(&array) {
                    continue;
                }
                let Some(member) = member else {
                    if array == Array::Jacobian {
                        return Err(Error::MissingArray { array: "jacobian".into() });
                    }
                    continue;
                };
                let width = match array {
                    Array::Jacobian => t * q,
                    Array::Group => 1,
                    _ => q,
                };
                let source = match member {
                    Member::Held(Held::Floats(v)) => Source::Floats(v),
                    Member::Held(Held::Ints(v)) => Source::Ints(v),
                    Member::Zip { archive, header_len, elem, big_endian } => {
                        let name = npyz::npz::file_name_from_array_name(array.name());
                        let mut file = archive
                            .zip_archive()
                            .by_name(&name)
                            .map_err(|e| npz_err(array.name(), e))?;
                        std::io::copy(
                            &mut file.by_ref().take(*header_len as u64),
                            &mut std::io::sink(),
                        )
                        .map_err(|e| npz_err(array.name(), e))?;
                        Source::Zip { file: Box::new(file), elem: *elem, big_endian: *big_endian }
                    }
                };
                columns.push(Column { array, width, source });
            }
            Ok(Blocks {
                path,
                len: self.len,
                q,
                t,
                rows: rows.max(1),
                start: 0,
                done: false,
                lambda_len: self.lambda_len,
                max_group: None,
                columns,
                floats: Default::default(),
                ints: Vec::new(),
                bytes: Vec::new(),
            })
        }
    }
}

/// The values of a Fortran-ordered member, reordered to rows and checked.
fn held(array: Array, raw: RawArray) -> Result<Held, Error> {
    if array == Array::Group {
        let g = npz::to_group(raw)?;
        check_group_ids(&g, 0)?;
        Ok(Held::Ints(g))
    } else {
        Ok(Held::Floats(npz::floats_of(array.name(), raw.values, 0)?))
    }
}

enum Source<'a> {
    Zip { file: Box<ZipFile<'a>>, elem: Elem, big_endian: bool },
    Floats(&'a [f64]),
    Ints(&'a [i64]),
}

struct Column<'a> {
    array: Array,
    /// Values per sample.
    width: usize,
    source: Source<'a>,
}

/// One pass of [`SampleFile::blocks`].
pub struct Blocks<'a> {
    path: PathBuf,
    len: usize,
    q: usize,
    t: usize,
    rows: usize,
    start: usize,
    done: bool,
    lambda_len: Option<usize>,
    /// Largest group id so far and its first sample.
    max_group: Option<(i64, usize)>,
    columns: Vec<Column<'a>>,
    /// The current block of each streamed float array, by [`Array::slot`].
    floats: [Vec<f64>; 5],
    ints: Vec<i64>,
    bytes: Vec<u8>,
}

impl std::fmt::Debug for Blocks<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Blocks")
            .field("path", &self.path)
            .field("len", &self.len)
            .field("rows", &self.rows)
            .field("start", &self.start)
            .finish_non_exhaustive()
    }
}

/// `rows` consecutive samples of a pass, from sample `start` on. Slices are row-major,
/// `len` samples each.
#[derive(Clone, Copy, Debug)]
pub struct Block<'a> {
    /// Index of the block's first sample in the file.
    pub start: usize,
    /// Samples in the block.
    pub len: usize,
    /// Action dimension `q`.
    pub q: usize,
    /// Rows `t` of each Jacobian (0 when the pass does not read them).
    pub t: usize,
    /// `len x q` actions (empty when the pass does not read them).
    pub u: &'a [f64],
    /// `len x t x q` Jacobians (empty when the pass does not read them).
    pub jacobian: &'a [f64],
    /// Group ids, when the pass reads them and the file has them.
    pub group: Option<&'a [i64]>,
    /// `len x q` ground truth `pi`, when read and present.
    pub pi: Option<&'a [f64]>,
    /// `len x q` ground truth `ns_u`, when read and present.
    pub ns_u: Option<&'a [f64]>,
}

impl Blocks<'_> {
    /// The next block, or `None` after the last one, once every streamed member's CRC-32
    /// has been verified (and every group id has a `lambda` entry, when there is
    /// `lambda`).
    ///
    /// # Errors
    /// [`Error::NonFinite`], [`Error::InvalidGroup`], [`Error::UnsupportedDtype`] or
    /// [`Error::Npz`] (a truncated or corrupt member), each naming the array, wrapped in
    /// [`Error::File`]. After an error the pass is over.
    pub fn next_block(&mut self) -> Result<Option<Block<'_>>, Error> {
        if self.done {
            return Ok(None);
        }
        let path = self.path.clone();
        match self.advance() {
            Ok(None) => {
                self.done = true;
                Ok(None)
            }
            Ok(Some(n)) => Ok(Some(self.block(n))),
            Err(e) => {
                self.done = true;
                Err(e.in_file(&path))
            }
        }
    }

    /// Reads the next block into the buffers; its length, or `None` at the end.
    fn advance(&mut self) -> Result<Option<usize>, Error> {
        if self.start >= self.len {
            self.finish()?;
            return Ok(None);
        }
        let n = self.rows.min(self.len - self.start);
        let start = self.start;
        for column in &mut self.columns {
            let name = column.array.name();
            let (offset, count) = (start * column.width, n * column.width);
            let (file, elem, big_endian) = match &mut column.source {
                Source::Zip { file, elem, big_endian } => (file, *elem, *big_endian),
                Source::Ints(g) => {
                    track_groups(&mut self.max_group, &g[offset..offset + count], start)?;
                    continue;
                }
                Source::Floats(_) => continue,
            };
            self.bytes.resize(count * elem.size(), 0);
            file.read_exact(&mut self.bytes).map_err(|e| {
                npz_err(
                    name,
                    format!("truncated member (reading samples {start}..{}): {e}", start + n),
                )
            })?;
            let values = npz::decode(name, elem, big_endian, &self.bytes)?;
            if column.array == Array::Group {
                let g = npz::groups_of(values, start)?;
                track_groups(&mut self.max_group, &g, start)?;
                self.ints = g;
            } else {
                self.floats[column.array.slot()] = npz::floats_of(name, values, offset)?;
            }
        }
        self.start += n;
        Ok(Some(n))
    }

    /// End of the pass: every streamed member ends where its shape says (reading its end
    /// verifies its CRC-32), and `lambda` covers every group id.
    fn finish(&mut self) -> Result<(), Error> {
        for column in &mut self.columns {
            if let Source::Zip { file, .. } = &mut column.source {
                let name = column.array.name();
                let mut extra = [0u8; 1];
                match file.read(&mut extra) {
                    Ok(0) => {}
                    Ok(_) => return Err(npz_err(name, "member holds more data than its shape")),
                    Err(e) => return Err(npz_err(name, e)),
                }
            }
        }
        if let (Some(lambda), Some((value, index))) = (self.lambda_len, self.max_group) {
            if (lambda as u64) <= value as u64 {
                return Err(no_lambda_entry(index, value));
            }
        }
        Ok(())
    }

    fn block(&self, n: usize) -> Block<'_> {
        let start = self.start - n;
        let mut block = Block {
            start,
            len: n,
            q: self.q,
            t: 0,
            u: &[],
            jacobian: &[],
            group: None,
            pi: None,
            ns_u: None,
        };
        for column in &self.columns {
            let range = start * column.width..(start + n) * column.width;
            match (&column.source, column.array) {
                (Source::Ints(g), _) => block.group = Some(&g[range]),
                (Source::Zip { .. }, Array::Group) => block.group = Some(&self.ints),
                (source, array) => {
                    let values: &[f64] = match source {
                        Source::Floats(v) => &v[range],
                        _ => &self.floats[array.slot()],
                    };
                    match array {
                        Array::U => block.u = values,
                        Array::Jacobian => {
                            block.jacobian = values;
                            block.t = self.t;
                        }
                        Array::Pi => block.pi = Some(values),
                        Array::NsU => block.ns_u = Some(values),
                        Array::Group => {}
                    }
                }
            }
        }
        block
    }
}

fn track_groups(max: &mut Option<(i64, usize)>, g: &[i64], start: usize) -> Result<(), Error> {
    if let Some((value, index)) = check_group_ids(g, start)? {
        if max.is_none_or(|(m, _)| value > m) {
            *max = Some((value, index));
        }
    }
    Ok(())
}
