//! `.npz` files (numpy's `np.savez` format: a zip archive of `.npy` arrays).

use std::io::{self, Read, Seek, Write};

use npyz::npz::{NpzArchive, NpzWriter};
use npyz::zip::result::ZipError;
use npyz::zip::write::FileOptions;
use npyz::zip::{CompressionMethod, DateTime};
use npyz::{DType, NpyHeader, Order, TypeChar, WriterBuilder};

use crate::array::{Matrix, Stack};
use crate::dataset::{Dataset, Metadata};
use crate::error::{Error, Shape};

/// Values of one array converted to the widest type of its kind.
pub(crate) enum Values {
    Float(Vec<f64>),
    Int(Vec<i64>),
    Bytes(Vec<u8>),
}

pub(crate) struct RawArray {
    pub(crate) shape: Vec<usize>,
    pub(crate) values: Values,
}

pub(crate) fn npz_err(array: &str, message: impl std::fmt::Display) -> Error {
    Error::Npz { array: Some(array.to_string()), message: message.to_string() }
}

/// The shape stated in an `.npy` header, parsed here (before npyz sees it) so that a
/// corrupt shape whose product overflows `u64` becomes an error, not an arithmetic panic.
fn precheck_header(array: &str, bytes: &[u8]) -> Result<(), Error> {
    const MAGIC: &[u8] = b"\x93NUMPY";
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(npz_err(array, "member is not an .npy array (bad magic)"));
    }
    let (len, start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10usize),
        2 | 3 if bytes.len() < 12 => return Err(npz_err(array, "truncated .npy header")),
        2 | 3 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(npz_err(array, format!("unsupported .npy format version {v}"))),
    };
    let text = bytes
        .get(start..start.saturating_add(len))
        .ok_or_else(|| npz_err(array, "truncated .npy header"))?;
    let text = std::str::from_utf8(text).map_err(|_| npz_err(array, "header is not UTF-8"))?;
    let Some(at) = text.find("'shape'").or_else(|| text.find("\"shape\"")) else {
        // Let npyz report the malformed header in its own words.
        return Ok(());
    };
    let rest = &text[at..];
    let (Some(open), Some(close)) = (rest.find('('), rest.find(')')) else {
        return Err(npz_err(array, "header shape is not a tuple"));
    };
    if close < open {
        return Err(npz_err(array, "header shape is not a tuple"));
    }
    let mut product: u64 = 1;
    for token in rest[open + 1..close].split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let d: u64 = token.trim_end_matches('L').parse().map_err(|_| {
            npz_err(array, format!("header shape entry {token:?} is not an integer"))
        })?;
        product =
            product.checked_mul(d).ok_or_else(|| npz_err(array, "header shape is too large"))?;
    }
    Ok(())
}

/// numpy's descr of a dtype, for messages.
fn descr(dtype: &DType) -> String {
    dtype.descr().trim_matches('\'').to_string()
}

fn unsupported_dtype(array: &str, dtype: &DType) -> Error {
    Error::UnsupportedDtype {
        array: array.to_string(),
        dtype: descr(dtype),
        expected: "float64 or float32 (integers for `group`, uint8 for `meta`)",
    }
}

/// The element type of a member, as this crate reads it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Elem {
    F64,
    F32,
    I64,
    I32,
    I16,
    I8,
    U8,
    U16,
    U32,
    U64,
}

impl Elem {
    pub(crate) fn size(self) -> usize {
        match self {
            Elem::F64 | Elem::I64 | Elem::U64 => 8,
            Elem::F32 | Elem::I32 | Elem::U32 => 4,
            Elem::I16 | Elem::U16 => 2,
            Elem::I8 | Elem::U8 => 1,
        }
    }
}

/// What the `.npy` header of a member says.
#[derive(Clone, Debug)]
pub(crate) struct Header {
    pub(crate) shape: Vec<usize>,
    /// `None` for a dtype this crate does not read (refused after the length check).
    elem: Option<Elem>,
    big_endian: bool,
    /// Bytes per element as the header states them.
    item_bytes: u64,
    count: u64,
    pub(crate) order: Order,
    dtype: DType,
}

impl Header {
    /// Parses the header at the start of `bytes` (which may hold more: the data). Returns
    /// the header and its length in bytes.
    pub(crate) fn parse(array: &str, bytes: &[u8]) -> Result<(Header, usize), Error> {
        precheck_header(array, bytes)?;
        let mut data: &[u8] = bytes;
        let header = NpyHeader::from_reader(&mut data).map_err(|e| npz_err(array, e))?;
        let used = bytes.len() - data.len();
        let dtype = header.dtype();
        let (kind, big_endian) = match &dtype {
            DType::Plain(ts) if !header.uses_pickled_array() => (
                (ts.type_char(), ts.num_bytes().unwrap_or(0)),
                ts.endianness() == npyz::Endianness::Big,
            ),
            _ => ((TypeChar::Object, 0), false),
        };
        let mut shape = Vec::with_capacity(header.shape().len());
        for &d in header.shape() {
            shape.push(
                usize::try_from(d).map_err(|_| npz_err(array, "shape does not fit in memory"))?,
            );
        }
        if kind.0 == TypeChar::Object {
            // Pickled objects and structured (record) dtypes: refuse by dtype, before the
            // length check would blame a (meaningless) size of 0 bytes per element.
            return Err(unsupported_dtype(array, &dtype));
        }
        let elem = match kind {
            (TypeChar::Float, 8) => Some(Elem::F64),
            (TypeChar::Float, 4) => Some(Elem::F32),
            (TypeChar::Int, 8) => Some(Elem::I64),
            (TypeChar::Int, 4) => Some(Elem::I32),
            (TypeChar::Int, 2) => Some(Elem::I16),
            (TypeChar::Int, 1) => Some(Elem::I8),
            (TypeChar::Uint, 1) => Some(Elem::U8),
            (TypeChar::Uint, 2) => Some(Elem::U16),
            (TypeChar::Uint, 4) => Some(Elem::U32),
            (TypeChar::Uint, 8) => Some(Elem::U64),
            _ => None,
        };
        let header = Header {
            shape,
            elem,
            big_endian,
            item_bytes: kind.1 as u64,
            count: header.len(),
            order: header.order(),
            dtype,
        };
        Ok((header, used))
    }

    /// Checks that the member holds `data_bytes` after its header, as many as the shape
    /// and dtype need (before anything is allocated for them), and that the dtype is one
    /// this crate reads.
    pub(crate) fn check_payload(&self, array: &str, data_bytes: u64) -> Result<Elem, Error> {
        let needed = self.count.checked_mul(self.item_bytes);
        if needed != Some(data_bytes) {
            return Err(npz_err(
                array,
                format!(
                    "holds {data_bytes} data bytes, but shape {} of dtype {} needs {}",
                    Shape(self.shape.clone()),
                    descr(&self.dtype),
                    needed.map_or("more than 2^64".to_string(), |n| n.to_string()),
                ),
            ));
        }
        self.elem.ok_or_else(|| unsupported_dtype(array, &self.dtype))
    }

    /// Whether the values must be reordered from column-major.
    pub(crate) fn fortran(&self) -> bool {
        self.order == Order::Fortran && self.shape.len() > 1
    }

    pub(crate) fn big_endian(&self) -> bool {
        self.big_endian
    }
}

/// Decodes whole elements of `elem` from `bytes` (a multiple of its size).
pub(crate) fn decode(
    array: &str,
    elem: Elem,
    big_endian: bool,
    bytes: &[u8],
) -> Result<Values, Error> {
    macro_rules! ints {
        ($t:ty) => {
            Values::Int(
                bytes
                    .chunks_exact(std::mem::size_of::<$t>())
                    .map(|c| {
                        let mut a = [0u8; std::mem::size_of::<$t>()];
                        a.copy_from_slice(c);
                        i64::from(if big_endian {
                            <$t>::from_be_bytes(a)
                        } else {
                            <$t>::from_le_bytes(a)
                        })
                    })
                    .collect(),
            )
        };
    }
    debug_assert!(bytes.len().is_multiple_of(elem.size()));
    Ok(match elem {
        Elem::F64 => Values::Float(decode_f64(bytes, big_endian)),
        Elem::F32 => Values::Float(
            bytes
                .chunks_exact(4)
                .map(|c| {
                    let a = [c[0], c[1], c[2], c[3]];
                    f64::from(if big_endian {
                        f32::from_be_bytes(a)
                    } else {
                        f32::from_le_bytes(a)
                    })
                })
                .collect(),
        ),
        Elem::I64 => ints!(i64),
        Elem::I32 => ints!(i32),
        Elem::I16 => ints!(i16),
        Elem::I8 => ints!(i8),
        Elem::U8 => Values::Bytes(bytes.to_vec()),
        Elem::U16 => ints!(u16),
        Elem::U32 => ints!(u32),
        Elem::U64 => {
            let mut out = Vec::with_capacity(bytes.len() / 8);
            for c in bytes.chunks_exact(8) {
                let mut a = [0u8; 8];
                a.copy_from_slice(c);
                let x = if big_endian { u64::from_be_bytes(a) } else { u64::from_le_bytes(a) };
                out.push(
                    i64::try_from(x).map_err(|_| npz_err(array, "uint64 value exceeds int64"))?,
                );
            }
            Values::Int(out)
        }
    })
}

pub(crate) fn read_member<R: Read + Seek>(
    archive: &mut NpzArchive<R>,
    archive_len: usize,
    array: &str,
) -> Result<Option<RawArray>, Error> {
    let mut bytes = Vec::new();
    match archive.zip_archive().by_name(&npyz::npz::file_name_from_array_name(array)) {
        Ok(mut file) => {
            // The declared size may be corrupt: never reserve more than the archive holds.
            bytes.reserve(usize::try_from(file.size()).unwrap_or(0).min(archive_len));
            file.read_to_end(&mut bytes).map_err(|e| npz_err(array, e))?;
        }
        Err(ZipError::FileNotFound) => return Ok(None),
        Err(e) => return Err(npz_err(array, e)),
    }
    let (header, used) = Header::parse(array, &bytes)?;
    let data = &bytes[used..];
    let elem = header.check_payload(array, data.len() as u64)?;
    let values = decode(array, elem, header.big_endian, data)?;
    let values = if header.fortran() {
        match values {
            Values::Float(v) => Values::Float(fortran_to_c(&v, &header.shape)),
            Values::Int(v) => Values::Int(fortran_to_c(&v, &header.shape)),
            Values::Bytes(v) => Values::Bytes(fortran_to_c(&v, &header.shape)),
        }
    } else {
        values
    };
    Ok(Some(RawArray { shape: header.shape, values }))
}

/// float64 values from their bytes (length already checked to be a multiple of 8).
fn decode_f64(bytes: &[u8], big_endian: bool) -> Vec<f64> {
    let mut out = Vec::with_capacity(bytes.len() / 8);
    for c in bytes.chunks_exact(8) {
        let mut a = [0u8; 8];
        a.copy_from_slice(c);
        out.push(if big_endian { f64::from_be_bytes(a) } else { f64::from_le_bytes(a) });
    }
    out
}

/// Reorder a column-major (Fortran) array of `shape` into row-major (C) order.
fn fortran_to_c<T: Copy>(v: &[T], shape: &[usize]) -> Vec<T> {
    let k = shape.len();
    // Fortran strides: axis 0 is contiguous.
    let mut strides = vec![1usize; k];
    for a in 1..k {
        strides[a] = strides[a - 1] * shape[a - 1];
    }
    let mut out = Vec::with_capacity(v.len());
    let mut idx = vec![0usize; k];
    for _ in 0..v.len() {
        let off: usize = idx.iter().zip(&strides).map(|(i, s)| i * s).sum();
        out.push(v[off]);
        // Advance the C-order multi-index (last axis fastest).
        for a in (0..k).rev() {
            idx[a] += 1;
            if idx[a] < shape[a] {
                break;
            }
            idx[a] = 0;
        }
    }
    out
}

/// `values` as floats, checked finite; `offset` is the row-major flat index of the first
/// value in its array (for the message of a non-finite value).
pub(crate) fn floats_of(array: &str, values: Values, offset: usize) -> Result<Vec<f64>, Error> {
    let v = match values {
        Values::Float(v) => v,
        // Integer arrays are data too (e.g. a state saved as int); convert exactly when possible.
        Values::Int(v) => v.into_iter().map(|x| x as f64).collect(),
        Values::Bytes(v) => v.into_iter().map(f64::from).collect(),
    };
    crate::dataset::check_finite(array, &v).map_err(|e| match e {
        Error::NonFinite { array, index, value } => {
            Error::NonFinite { array, index: index + offset, value }
        }
        e => e,
    })?;
    Ok(v)
}

fn float_values(array: &str, raw: RawArray) -> Result<(Vec<usize>, Vec<f64>), Error> {
    Ok((raw.shape, floats_of(array, raw.values, 0)?))
}

pub(crate) fn to_matrix(
    array: &'static str,
    raw: RawArray,
    expected: &str,
) -> Result<Matrix, Error> {
    let (shape, v) = float_values(array, raw)?;
    if shape.len() != 2 {
        return Err(Error::ArrayShape {
            array: array.into(),
            expected: expected.into(),
            found: Shape(shape),
        });
    }
    Matrix::new(shape[0], shape[1], v)
}

pub(crate) fn to_stack(array: &'static str, raw: RawArray, expected: &str) -> Result<Stack, Error> {
    let (shape, v) = float_values(array, raw)?;
    if shape.len() != 3 {
        return Err(Error::ArrayShape {
            array: array.into(),
            expected: expected.into(),
            found: Shape(shape),
        });
    }
    Stack::new(shape[0], shape[1], shape[2], v)
}

pub(crate) fn to_vector(
    array: &'static str,
    raw: RawArray,
    expected: &str,
) -> Result<Vec<f64>, Error> {
    let (shape, v) = float_values(array, raw)?;
    if shape.len() != 1 {
        return Err(Error::ArrayShape {
            array: array.into(),
            expected: expected.into(),
            found: Shape(shape),
        });
    }
    Ok(v)
}

pub(crate) fn to_group(raw: RawArray) -> Result<Vec<i64>, Error> {
    if raw.shape.len() != 1 {
        return Err(Error::ArrayShape {
            array: "group".into(),
            expected: "(N,)".into(),
            found: Shape(raw.shape),
        });
    }
    groups_of(raw.values, 0)
}

/// `values` of `group` as integer ids; `offset` is the sample of the first value.
pub(crate) fn groups_of(values: Values, offset: usize) -> Result<Vec<i64>, Error> {
    match values {
        Values::Int(v) => Ok(v),
        Values::Bytes(v) => Ok(v.into_iter().map(i64::from).collect()),
        // MATLAB and some numpy code store labels as floats: accept exact integers.
        Values::Float(v) => v
            .iter()
            .enumerate()
            .map(|(index, &x)| {
                if x.fract() == 0.0 && x.abs() < 9.0e15 {
                    Ok(x as i64)
                } else {
                    Err(Error::InvalidGroup {
                        index: index + offset,
                        value: x,
                        reason: "group ids must be integers",
                    })
                }
            })
            .collect(),
    }
}

/// The metadata of the member `meta` (default when absent).
pub(crate) fn to_meta(raw: Option<RawArray>) -> Result<Metadata, Error> {
    match raw {
        None => Ok(Metadata::default()),
        Some(RawArray { values: Values::Bytes(b), shape }) if shape.len() == 1 => {
            serde_json::from_slice(&b).map_err(|e| Error::Meta { message: e.to_string() })
        }
        Some(raw) => Err(Error::ArrayShape {
            array: "meta".into(),
            expected: "(bytes,) of dtype uint8 holding UTF-8 JSON".into(),
            found: Shape(raw.shape),
        }),
    }
}

/// Decode a data set from the bytes of an `.npz` file and [`validate`](Dataset::validate) it.
///
/// Arrays other than those of [`Dataset`] and `meta` are ignored (and carried over by
/// [`write_npz_keeping`]). A missing `meta` gives
/// [`Metadata::default`].
///
/// # Errors
/// [`Error::Npz`] for a malformed archive or member, [`Error::MissingArray`],
/// [`Error::ArrayShape`], [`Error::UnsupportedDtype`], [`Error::NonFinite`],
/// [`Error::Meta`], or any error of [`Dataset::validate`].
pub fn from_npz_bytes(bytes: &[u8]) -> Result<Dataset, Error> {
    let mut archive = NpzArchive::new(io::Cursor::new(bytes)).map_err(|e| Error::Npz {
        array: None,
        message: format!("not a readable zip archive: {e}"),
    })?;
    let mut required = |name: &'static str| -> Result<RawArray, Error> {
        read_member(&mut archive, bytes.len(), name)?
            .ok_or(Error::MissingArray { array: name.into() })
    };
    let x = to_matrix("x", required("x")?, "(N, n)")?;
    let u = to_matrix("u", required("u")?, "(N, q)")?;
    let jacobian = read_member(&mut archive, bytes.len(), "jacobian")?
        .map(|r| to_stack("jacobian", r, "(N, t, q)"))
        .transpose()?;
    let t = read_member(&mut archive, bytes.len(), "t")?
        .map(|r| to_vector("t", r, "(N,)"))
        .transpose()?;
    let mut optional_matrix = |name: &'static str| -> Result<Option<Matrix>, Error> {
        read_member(&mut archive, bytes.len(), name)?
            .map(|raw| to_matrix(name, raw, "(N, q)"))
            .transpose()
    };
    let pi = optional_matrix("pi")?;
    let ns_u = optional_matrix("ns_u")?;
    let u_obs = optional_matrix("u_obs")?;
    let ts_u = optional_matrix("ts_u")?;
    let pi_hat = optional_matrix("pi_hat")?;
    let group = read_member(&mut archive, bytes.len(), "group")?.map(to_group).transpose()?;
    let lambda = read_member(&mut archive, bytes.len(), "lambda")?
        .map(|r| to_stack("lambda", r, "(G, s, t)"))
        .transpose()?;
    let meta = to_meta(read_member(&mut archive, bytes.len(), "meta")?)?;
    let d = Dataset { x, u, jacobian, t, group, pi, ns_u, lambda, u_obs, ts_u, pi_hat, meta };
    d.validate()?;
    Ok(d)
}

fn member_options(bytes: u64) -> FileOptions {
    FileOptions::default()
        .compression_method(CompressionMethod::Stored)
        // A fixed timestamp keeps files byte-identical for identical data.
        .last_modified_time(DateTime::default())
        .large_file(bytes > u64::from(u32::MAX) - 65536)
}

fn write_f64<W: Write + Seek>(
    npz: &mut NpzWriter<W>,
    name: &str,
    shape: &[usize],
    values: &[f64],
) -> Result<(), Error> {
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let zip = npz.zip_writer();
    zip.start_file(
        npyz::npz::file_name_from_array_name(name),
        member_options(values.len() as u64 * 8),
    )
    .map_err(zip_err)?;
    // npyz writes one element at a time through the zip writer and its CRC; a buffered
    // block of little-endian bytes is several times faster and the same file.
    let mut buf = io::BufWriter::with_capacity(1 << 16, zip);
    npyz::WriteOptions::<f64>::new()
        .default_dtype()
        .shape(&shape)
        .writer(&mut buf)
        .write_header_only()?;
    for x in values {
        buf.write_all(&x.to_le_bytes())?;
    }
    buf.flush()?;
    Ok(())
}

fn write_array<W: Write + Seek, T: npyz::AutoSerialize + Copy>(
    npz: &mut NpzWriter<W>,
    name: &str,
    shape: &[usize],
    values: &[T],
) -> Result<(), Error> {
    let options = member_options(values.len() as u64 * std::mem::size_of::<T>() as u64);
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let zip = npz.zip_writer();
    zip.start_file(npyz::npz::file_name_from_array_name(name), options).map_err(zip_err)?;
    let mut buf = io::BufWriter::with_capacity(1 << 16, zip);
    let mut w =
        npyz::WriteOptions::new().default_dtype().shape(&shape).writer(&mut buf).begin_nd()?;
    w.extend(values.iter().copied())?;
    w.finish()?;
    buf.flush()?;
    Ok(())
}

fn zip_err(e: ZipError) -> Error {
    match e {
        ZipError::Io(error) => Error::Io { error },
        e => Error::Encode { message: e.to_string() },
    }
}

/// Write `d` as an `.npz` archive to `w` (arrays uncompressed, C order, little-endian).
///
/// Absent optional arrays are not written. `meta` is a `uint8` array of UTF-8 JSON.
///
/// # Errors
/// [`Dataset::validate`] errors, [`Error::Io`].
pub fn write_npz_to<W: Write + Seek>(w: W, d: &Dataset) -> Result<W, Error> {
    d.validate()?;
    let mut npz = NpzWriter::new(w);
    write_members(&mut npz, d)?;
    npz.zip_writer().finish().map_err(zip_err)
}

/// Array names of [`Dataset`] in `.npz` files. A member of an input file with any other
/// name is the user's: [`write_npz_keeping`] carries it over unread.
const DATASET_ARRAYS: [&str; 12] =
    ["x", "u", "jacobian", "t", "group", "pi", "ns_u", "lambda", "u_obs", "ts_u", "pi_hat", "meta"];

/// As [`write_npz_to`], then every member of the `.npz` archive `source` that is not one
/// of [`Dataset`]'s arrays, copied byte for byte (docs/data.md: anything else in a file is
/// kept). `d`'s arrays replace the source's arrays of the same name, and an array of the
/// source that `d` lacks (say an old `pi_hat`) is not carried over.
///
/// # Errors
/// As [`write_npz_to`]; [`Error::Npz`] when `source` is not a readable zip archive.
pub fn write_npz_keeping<W: Write + Seek, R: Read + Seek>(
    w: W,
    d: &Dataset,
    source: R,
) -> Result<W, Error> {
    d.validate()?;
    let mut source = npyz::zip::ZipArchive::new(source).map_err(|e| Error::Npz {
        array: None,
        message: format!("not a readable zip archive: {e}"),
    })?;
    let mut npz = NpzWriter::new(w);
    write_members(&mut npz, d)?;
    for i in 0..source.len() {
        let member = source.by_index_raw(i).map_err(|e| Error::Npz {
            array: None,
            message: format!("member {i} of the source archive: {e}"),
        })?;
        let ours = npyz::npz::array_name_from_file_name(member.name())
            .is_some_and(|name| DATASET_ARRAYS.contains(&name));
        if !ours {
            npz.zip_writer().raw_copy_file(member).map_err(zip_err)?;
        }
    }
    npz.zip_writer().finish().map_err(zip_err)
}

fn write_members<W: Write + Seek>(npz: &mut NpzWriter<W>, d: &Dataset) -> Result<(), Error> {
    write_f64(npz, "x", &d.x.shape(), d.x.as_slice())?;
    write_f64(npz, "u", &d.u.shape(), d.u.as_slice())?;
    if let Some(j) = &d.jacobian {
        write_f64(npz, "jacobian", &j.shape(), j.as_slice())?;
    }
    if let Some(t) = &d.t {
        write_f64(npz, "t", &[t.len()], t)?;
    }
    if let Some(g) = &d.group {
        write_array::<_, i64>(npz, "group", &[g.len()], g)?;
    }
    for (name, m) in d.optional_matrices() {
        if let Some(m) = m {
            write_f64(npz, name, &m.shape(), m.as_slice())?;
        }
    }
    if let Some(l) = &d.lambda {
        write_f64(npz, "lambda", &l.shape(), l.as_slice())?;
    }
    let meta = serde_json::to_vec(&d.meta).map_err(|e| Error::Encode { message: e.to_string() })?;
    write_array::<_, u8>(npz, "meta", &[meta.len()], &meta)
}

/// The bytes of the `.npz` file [`write`](fn@crate::write) would write for `d`.
///
/// # Errors
/// As [`write_npz_to`].
pub fn to_npz_bytes(d: &Dataset) -> Result<Vec<u8>, Error> {
    Ok(write_npz_to(io::Cursor::new(Vec::new()), d)?.into_inner())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn fortran_order_is_transposed_to_c() {
        // 2 x 3 matrix [[1,2,3],[4,5,6]] stored column-major.
        let f = [1, 4, 2, 5, 3, 6];
        assert_eq!(fortran_to_c(&f, &[2, 3]), vec![1, 2, 3, 4, 5, 6]);
        // (2, 2, 2): element (i, j, k) at i + 2 j + 4 k in Fortran order.
        let f: Vec<usize> = (0..8).collect();
        let c = fortran_to_c(&f, &[2, 2, 2]);
        let mut expect = Vec::new();
        for i in 0..2 {
            for j in 0..2 {
                for k in 0..2 {
                    expect.push(i + 2 * j + 4 * k);
                }
            }
        }
        assert_eq!(c, expect);
    }

    proptest::proptest! {
        #[test]
        fn fortran_to_c_matches_the_index_formulas(shape in proptest::collection::vec(1usize..5, 1..5)) {
            // Value at Fortran offset f is f; in C order element (i_0..i_k) must hold
            // sum_a i_a * prod_{b<a} d_b.
            let len: usize = shape.iter().product();
            let f: Vec<usize> = (0..len).collect();
            let c = fortran_to_c(&f, &shape);
            for (flat, &v) in c.iter().enumerate() {
                let mut rem = flat;
                let mut idx = vec![0; shape.len()];
                for a in (0..shape.len()).rev() {
                    idx[a] = rem % shape[a];
                    rem /= shape[a];
                }
                let mut expect = 0;
                let mut stride = 1;
                for a in 0..shape.len() {
                    expect += idx[a] * stride;
                    stride *= shape[a];
                }
                proptest::prop_assert_eq!(v, expect);
            }
        }
    }

    #[test]
    fn header_precheck_rejects_overflowing_shape() {
        let text =
            "{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296, 2), }";
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(text.len() as u16).to_le_bytes());
        b.extend_from_slice(text.as_bytes());
        assert!(matches!(precheck_header("x", &b), Err(Error::Npz { .. })));
        let ok = "{'descr': '<f8', 'fortran_order': False, 'shape': (3, 2), }";
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(ok.len() as u16).to_le_bytes());
        b.extend_from_slice(ok.as_bytes());
        precheck_header("x", &b).unwrap();
        // Double-quoted keys (other writers) are checked too.
        let dq =
            r#"{"descr": "<f8", "fortran_order": False, "shape": (18446744073709551615, 2), }"#;
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(dq.len() as u16).to_le_bytes());
        b.extend_from_slice(dq.as_bytes());
        assert!(matches!(precheck_header("x", &b), Err(Error::Npz { .. })));
        // A version 2 header cut before its 4-byte length is truncated, not "unsupported".
        let e = precheck_header("x", b"\x93NUMPY\x02\x00\x10\x00").unwrap_err();
        assert!(e.to_string().contains("truncated"), "{e}");
    }
}
