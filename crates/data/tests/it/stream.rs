//! The block reader (`stream`) on files numpy wrote (`tests/fixtures/make_fixtures.py`:
//! `np.savez`, `np.savez_compressed`, float32, Fortran order, a truncated file, a cut-off
//! member, a damaged one) and on our own files: the values numpy was given, in blocks of
//! every size, and the whole-file reader's errors.

use std::path::{Path, PathBuf};

use nullspace_data::stream::{Array, SampleFile};
use nullspace_data::{read, write, Error};

use crate::common::fixture;

const ALL: [Array; 5] = [Array::U, Array::Jacobian, Array::Group, Array::Pi, Array::NsU];
const N: usize = 200;

fn numpy(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// `make_fixtures.py`'s `values`: ((k * 7 + salt) % 13 - 6) / 4 at flat index k.
fn values(len: usize, salt: usize) -> Vec<f64> {
    (0..len).map(|k| ((k * 7 + salt) % 13) as f64 / 4.0 - 1.5).collect()
}

/// Every array of one pass, concatenated: (u, jacobian, group, pi, ns_u).
type Pass = (Vec<f64>, Vec<f64>, Vec<i64>, Vec<f64>, Vec<f64>);

fn pass(path: &Path, rows: usize) -> Result<Pass, Error> {
    let mut file = SampleFile::open(path)?;
    let mut blocks = file.blocks(&ALL, rows)?;
    let mut out: Pass = Default::default();
    let mut next = 0;
    while let Some(b) = blocks.next_block()? {
        assert_eq!(b.start, next);
        assert!(b.len <= rows && b.len > 0);
        next += b.len;
        out.0.extend_from_slice(b.u);
        out.1.extend_from_slice(b.jacobian);
        out.2.extend_from_slice(b.group.unwrap());
        out.3.extend_from_slice(b.pi.unwrap());
        out.4.extend_from_slice(b.ns_u.unwrap());
    }
    // After the end the pass stays over.
    assert!(blocks.next_block()?.is_none());
    Ok(out)
}

#[test]
fn numpy_files_stream_the_values_numpy_wrote_in_blocks_of_every_size() {
    let expected: Pass = (
        values(N * 3, 2),
        values(N * 4 * 3, 3),
        (0..N as i64).map(|i| (i / 37) % 3).collect(),
        values(N * 3, 4),
        values(N * 3, 5),
    );
    for name in ["savez_f64.npz", "savez_compressed_f32.npz", "fortran.npz"] {
        let path = numpy(name);
        let file = SampleFile::open(&path).unwrap();
        assert_eq!((file.len(), file.action_dim(), file.task_dim()), (N, 3, Some(4)), "{name}");
        // 1, a block that splits the runs of 37 samples of a group, one of all but one, all
        for rows in [1, 7, 37, 128, N - 1, N, 4096] {
            assert_eq!(pass(&path, rows).unwrap(), expected, "{name}, blocks of {rows}");
        }
        // the same values as the whole-file reader
        let d = read(&path).unwrap();
        assert_eq!(d.u.as_slice(), &expected.0[..], "{name}");
        assert_eq!(d.jacobian.as_ref().unwrap().as_slice(), &expected.1[..], "{name}");
    }
}

#[test]
fn a_pass_reads_only_what_it_asks_for() {
    let mut file = SampleFile::open(&numpy("savez_compressed_f32.npz")).unwrap();
    assert!(file.has(Array::Pi) && file.has(Array::Group));
    let mut blocks = file.blocks(&[Array::U, Array::Jacobian], 64).unwrap();
    let b = blocks.next_block().unwrap().unwrap();
    assert_eq!((b.len, b.t, b.u.len(), b.jacobian.len()), (64, 4, 64 * 3, 64 * 12));
    assert!(b.group.is_none() && b.pi.is_none() && b.ns_u.is_none());
    drop(blocks);
    // a second pass starts again from the first sample
    let mut blocks = file.blocks(&[Array::Pi], 500).unwrap();
    let b = blocks.next_block().unwrap().unwrap();
    assert_eq!((b.start, b.len, b.pi.unwrap()), (0, N, &values(N * 3, 4)[..]));
    assert!(b.u.is_empty());
}

/// The problem of `e` as text, without the file name.
fn problem(e: &Error) -> String {
    e.problem().to_string()
}

#[test]
fn broken_numpy_files_give_the_whole_file_readers_errors() {
    for name in ["truncated.npz", "short_member.npz"] {
        let path = numpy(name);
        let whole = read(&path).unwrap_err();
        let streamed = SampleFile::open(&path).unwrap_err();
        assert_eq!(problem(&streamed), problem(&whole), "{name}");
        assert!(streamed.to_string().starts_with(&path.display().to_string()), "{streamed}");
    }
    let cut = problem(&read(&numpy("short_member.npz")).unwrap_err());
    assert!(cut.contains("`jacobian`") && cut.contains("holds 19160 data bytes"), "{cut}");
    // A damaged value: only the member's CRC tells, at the end of the pass; every block
    // before arrives, then the error names the array.
    let path = numpy("crc.npz");
    let whole = problem(&read(&path).unwrap_err());
    assert!(whole.contains("`jacobian`") && whole.contains("checksum"), "{whole}");
    let mut file = SampleFile::open(&path).unwrap();
    let mut blocks = file.blocks(&ALL, 50).unwrap();
    let mut seen = 0;
    let err = loop {
        match blocks.next_block() {
            Ok(Some(b)) => seen += b.len,
            Ok(None) => panic!("a damaged member passed"),
            Err(e) => break e,
        }
    };
    assert_eq!(seen, N);
    assert_eq!(problem(&err), whole);
    assert!(blocks.next_block().unwrap().is_none());
}

#[test]
fn bad_values_are_named_with_their_place_in_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.npz");
    let mut d = fixture();
    let at = d.jacobian.as_ref().unwrap().as_slice().len() - 2;
    d.jacobian.as_mut().unwrap().as_mut_slice()[at] = 0.0;
    write(&path, &d).unwrap();
    let good = pass(&path, 1).unwrap();
    assert_eq!(good.1, d.jacobian.as_ref().unwrap().as_slice());
    // Write the bad values straight into the archive's bytes (our writer refuses them).
    let bytes = std::fs::read(&path).unwrap();
    let zero = 0.0f64.to_le_bytes();
    let mut bad = bytes.clone();
    let needle: Vec<u8> = d.jacobian.as_ref().unwrap().as_slice()[at - 1..]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let pos = bytes.windows(needle.len()).position(|w| w == needle).unwrap() + 8;
    assert_eq!(bad[pos..pos + 8], zero);
    bad[pos..pos + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    // keep the CRC right, so that the value itself is the problem
    let crc_ok = fix_crc(&bad, "jacobian.npy");
    std::fs::write(&path, crc_ok).unwrap();
    let whole = problem(&read(&path).unwrap_err());
    assert!(whole.contains(&format!("flat index {at}")), "{whole}");
    for rows in [1, 2, 3] {
        let streamed = pass(&path, rows).unwrap_err();
        assert_eq!(problem(&streamed), whole, "blocks of {rows}");
    }
    // Group ids: negative, and beyond `lambda`.
    for (groups, message) in [
        (vec![0, 1, -1, 0], "at sample 2: group ids are 0-based"),
        (vec![0, 1, 2, 0], "at sample 2: no `lambda` entry"),
    ] {
        let mut d = fixture();
        d.group = Some(vec![0, 1, 1, 0]);
        if !groups.contains(&-1) {
            d.lambda = Some(nullspace_data::Stack::new(2, 1, 2, vec![1.0, 0.0, 0.0, 1.0]).unwrap());
        }
        let bytes = with_groups(nullspace_data::to_npz_bytes(&d).unwrap(), &groups);
        std::fs::write(&path, bytes).unwrap();
        let whole = problem(&read(&path).unwrap_err());
        assert!(whole.contains(message), "{whole}");
        for rows in [1, 3] {
            assert_eq!(problem(&pass(&path, rows).unwrap_err()), whole, "{message}, {rows}");
        }
    }
}

/// An npz whose `group` is `[0, 1, 1, 0]`, with those values overwritten by `groups` (the
/// writer refuses invalid groups, a reader must still name them).
fn with_groups(mut bytes: Vec<u8>, groups: &[i64]) -> Vec<u8> {
    let from: Vec<u8> = [0i64, 1, 1, 0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let to: Vec<u8> = groups.iter().flat_map(|v| v.to_le_bytes()).collect();
    let pos = bytes.windows(from.len()).position(|w| w == from).unwrap();
    bytes[pos..pos + to.len()].copy_from_slice(&to);
    fix_crc(&bytes, "group.npy")
}

/// `bytes` with the CRC-32 of the stored member `name` recomputed, in its local header and
/// in the central directory.
fn fix_crc(bytes: &[u8], name: &str) -> Vec<u8> {
    let mut zip = npyz::zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    let (start, len, header, old) = {
        let f = zip.by_name(name).unwrap();
        (
            f.data_start() as usize,
            f.compressed_size() as usize,
            f.header_start() as usize,
            f.crc32(),
        )
    };
    let crc = crc32fast::hash(&bytes[start..start + len]);
    let mut out = bytes.to_vec();
    // local header: CRC at offset 14
    assert_eq!(out[header + 14..header + 18], old.to_le_bytes());
    out[header + 14..header + 18].copy_from_slice(&crc.to_le_bytes());
    // central directory entries: CRC at offset 16, local header offset at 42
    let mut i = 0;
    while let Some(k) = out[i..].windows(4).position(|w| w == b"PK\x01\x02") {
        let at = i + k;
        let offset = u32::from_le_bytes(out[at + 42..at + 46].try_into().unwrap()) as usize;
        if offset == header {
            out[at + 16..at + 20].copy_from_slice(&crc.to_le_bytes());
        }
        i = at + 4;
    }
    out
}

#[test]
fn bin_files_are_read_whole_and_served_in_blocks() {
    let dir = tempfile::tempdir().unwrap();
    let d = fixture();
    let (npz, bin) = (dir.path().join("d.npz"), dir.path().join("d.bin"));
    write(&npz, &d).unwrap();
    write(&bin, &d).unwrap();
    for rows in [1, 3, 100] {
        assert_eq!(pass(&npz, rows).unwrap(), pass(&bin, rows).unwrap());
    }
    let mut bytes = std::fs::read(&bin).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&bin, &bytes).unwrap();
    // the checksum is verified before any block
    assert!(matches!(SampleFile::open(&bin).unwrap_err().problem(), Error::Checksum { .. }));
}

#[test]
fn missing_arrays_and_shapes_are_refused_at_open() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.npz");
    let mut d = fixture();
    d.jacobian = None;
    write(&path, &d).unwrap();
    let mut file = SampleFile::open(&path).unwrap();
    assert_eq!(file.task_dim(), None);
    let e = file.blocks(&[Array::U, Array::Jacobian], 8).unwrap_err();
    assert!(matches!(e.problem(), Error::MissingArray { array } if array == "jacobian"));
    // a wrong shape, written by numpy's rules into an otherwise valid file
    let mut d = fixture();
    d.pi = None;
    let bytes = nullspace_data::to_npz_bytes(&d).unwrap();
    let mut zip = npyz::zip::ZipArchive::new(std::io::Cursor::new(&bytes[..])).unwrap();
    let out = std::io::Cursor::new(Vec::new());
    let mut w = npyz::zip::ZipWriter::new(out);
    for i in 0..zip.len() {
        w.raw_copy_file(zip.by_index(i).unwrap()).unwrap();
    }
    w.start_file("pi.npy", npyz::zip::write::FileOptions::default()).unwrap();
    {
        use npyz::WriterBuilder;
        let mut npy = npyz::WriteOptions::<f64>::new()
            .default_dtype()
            .shape(&[3, 3])
            .writer(&mut w)
            .begin_nd()
            .unwrap();
        npy.extend([0.0; 9]).unwrap();
        npy.finish().unwrap();
    }
    std::fs::write(&path, w.finish().unwrap().into_inner()).unwrap();
    let whole = problem(&read(&path).unwrap_err());
    assert!(whole.contains("`pi` has shape (3, 3)"), "{whole}");
    assert_eq!(problem(&SampleFile::open(&path).unwrap_err()), whole);
}
