//! The npz side as numpy sees it: a zip of `.npy` members with the documented names,
//! dtypes and shapes; and files numpy or MATLAB users may write (Fortran order, float32,
//! big-endian, int32 groups, extra arrays, no `meta`).

use std::io::{Cursor, Read};

use npyz::zip::write::FileOptions;
use npyz::{DType, Order, TypeStr, WriterBuilder};
use nullspace_data::{from_npz_bytes, to_npz_bytes, write_npz_keeping, Error, Metadata};

use crate::common::fixture;

/// Parse each member's npy header: name -> (descr, fortran_order, shape).
fn members(bytes: &[u8]) -> Vec<(String, String, bool, Vec<u64>)> {
    let mut zip = npyz::zip::ZipArchive::new(Cursor::new(bytes)).unwrap();
    let mut out = Vec::new();
    for i in 0..zip.len() {
        let mut f = zip.by_index(i).unwrap();
        let name = f.name().to_string();
        let mut data = Vec::new();
        f.read_to_end(&mut data).unwrap();
        assert_eq!(&data[..6], b"\x93NUMPY", "{name} is not an npy file");
        let h = npyz::NpyHeader::from_reader(&data[..]).unwrap();
        out.push((name, h.dtype().descr(), h.order() == Order::Fortran, h.shape().to_vec()));
    }
    out
}

#[test]
fn written_npz_is_a_zip_of_npy_members_with_the_documented_layout() {
    let d = fixture();
    let b = to_npz_bytes(&d).unwrap();
    assert_eq!(&b[..4], b"PK\x03\x04");
    let m = members(&b);
    let find = |n: &str| m.iter().find(|(name, ..)| name == n).unwrap_or_else(|| panic!("no {n}"));
    for (name, shape) in [
        ("x.npy", vec![4, 2]),
        ("u.npy", vec![4, 3]),
        ("jacobian.npy", vec![4, 2, 3]),
        ("pi.npy", vec![4, 3]),
        ("ns_u.npy", vec![4, 3]),
        ("u_obs.npy", vec![4, 3]),
        ("ts_u.npy", vec![4, 3]),
        ("pi_hat.npy", vec![4, 3]),
        ("lambda.npy", vec![2, 1, 2]),
        ("t.npy", vec![4]),
    ] {
        let (_, descr, fortran, s) = find(name);
        assert_eq!(descr, "'<f8'", "{name}");
        assert!(!fortran, "{name}");
        assert_eq!(s, &shape, "{name}");
    }
    let (_, descr, _, s) = find("group.npy");
    assert_eq!((descr.as_str(), s.as_slice()), ("'<i8'", &[4u64][..]));
    let (_, descr, _, _) = find("meta.npy");
    assert_eq!(descr, "'|u1'");
    assert_eq!(m.len(), 12);
    // meta decodes as JSON, the way `json.loads(bytes(f["meta"]))` does in numpy.
    let mut zip = npyz::zip::ZipArchive::new(Cursor::new(&b[..])).unwrap();
    let mut raw = Vec::new();
    zip.by_name("meta.npy").unwrap().read_to_end(&mut raw).unwrap();
    let meta: Vec<u8> = npyz::NpyFile::new(&raw[..]).unwrap().into_vec().unwrap();
    let json: serde_json::Value = serde_json::from_slice(&meta).unwrap();
    assert_eq!(json["generator"], "fixture");
    assert_eq!(json["seed"], 42);
}

#[test]
fn absent_optional_arrays_are_not_written() {
    let mut d = fixture();
    d.pi = None;
    d.group = None;
    d.lambda = None;
    let names: Vec<String> = members(&to_npz_bytes(&d).unwrap()).into_iter().map(|m| m.0).collect();
    assert!(!names.iter().any(|n| n == "pi.npy" || n == "group.npy" || n == "lambda.npy"));
    assert!(names.iter().any(|n| n == "ns_u.npy"));
}

/// Build an npz the way a user's numpy script might.
struct UserNpz {
    w: npyz::npz::NpzWriter<Cursor<Vec<u8>>>,
}

impl UserNpz {
    fn new() -> Self {
        UserNpz { w: npyz::npz::NpzWriter::new(Cursor::new(Vec::new())) }
    }
    fn f64(mut self, name: &str, shape: &[u64], v: &[f64], order: Order, descr: &str) -> Self {
        let ts: TypeStr = descr.parse().unwrap();
        let mut a = self
            .w
            .array::<f64>(name, FileOptions::default())
            .unwrap()
            .dtype(DType::Plain(ts))
            .shape(shape)
            .order(order)
            .begin_nd()
            .unwrap();
        a.extend(v.iter().copied()).unwrap();
        a.finish().unwrap();
        self
    }
    fn f32(mut self, name: &str, shape: &[u64], v: &[f32]) -> Self {
        let mut a = self
            .w
            .array::<f32>(name, FileOptions::default())
            .unwrap()
            .default_dtype()
            .shape(shape)
            .begin_nd()
            .unwrap();
        a.extend(v.iter().copied()).unwrap();
        a.finish().unwrap();
        self
    }
    fn i32(mut self, name: &str, v: &[i32]) -> Self {
        let mut a = self
            .w
            .array::<i32>(name, FileOptions::default())
            .unwrap()
            .default_dtype()
            .shape(&[v.len() as u64])
            .begin_nd()
            .unwrap();
        a.extend(v.iter().copied()).unwrap();
        a.finish().unwrap();
        self
    }
    fn finish(mut self) -> Vec<u8> {
        self.w.zip_writer().finish().unwrap().into_inner()
    }
}

#[test]
fn user_files_in_fortran_order_float32_big_endian_with_extras_load() {
    // x (2, 3) = [[1,2,3],[4,5,6]] in Fortran order; u (2, 1) big-endian; jacobian (2, 1, 1)
    // float32; group int32; an extra array and no meta (deflate-compressed, the default).
    let b = UserNpz::new()
        .f64("x", &[2, 3], &[1., 4., 2., 5., 3., 6.], Order::Fortran, "<f8")
        .f64("u", &[2, 1], &[0.5, -0.5], Order::C, ">f8")
        .f32("jacobian", &[2, 1, 1], &[1.5, 2.5])
        .i32("group", &[1, 0])
        .f64("lambda", &[2, 1, 1], &[1.0, -1.0], Order::C, "<f8")
        .f64("notes", &[3], &[9., 9., 9.], Order::C, "<f8")
        .finish();
    let d = from_npz_bytes(&b).unwrap();
    assert_eq!(d.x.as_slice(), &[1., 2., 3., 4., 5., 6.]);
    assert_eq!(d.u.as_slice(), &[0.5, -0.5]);
    assert_eq!(d.jacobian.as_ref().unwrap().as_slice(), &[1.5, 2.5]);
    assert_eq!(d.group, Some(vec![1, 0]));
    assert_eq!(d.meta, Metadata::default());
}

/// The bytes of member `name` of an archive, uncompressed.
fn member_bytes(archive: &[u8], name: &str) -> Option<Vec<u8>> {
    let mut zip = npyz::zip::ZipArchive::new(Cursor::new(archive)).unwrap();
    let mut f = zip.by_name(name).ok()?;
    let mut data = Vec::new();
    f.read_to_end(&mut data).unwrap();
    Some(data)
}

#[test]
fn writing_from_a_user_file_keeps_its_other_arrays_byte_for_byte() {
    let source = UserNpz::new()
        .f64("x", &[2, 3], &[1., 4., 2., 5., 3., 6.], Order::Fortran, "<f8")
        .f64("u", &[2, 1], &[0.5, -0.5], Order::C, ">f8")
        .f64("pi_hat", &[2, 1], &[7.0, 7.0], Order::C, "<f8")
        .f64("notes", &[3], &[9., 8., 7.], Order::C, "<f8")
        .i32("trial", &[4, 5])
        .finish();
    let mut d = from_npz_bytes(&source).unwrap();
    d.u.as_mut_slice()[0] = 2.0;
    d.pi_hat = None;
    let out = write_npz_keeping(Cursor::new(Vec::new()), &d, Cursor::new(&source[..]))
        .unwrap()
        .into_inner();
    for extra in ["notes.npy", "trial.npy"] {
        assert_eq!(member_bytes(&out, extra), member_bytes(&source, extra), "{extra}");
    }
    // The data set's own arrays come from `d`: the changed u, and no stale pi_hat.
    let back = from_npz_bytes(&out).unwrap();
    assert_eq!(back.u.as_slice(), &[2.0, -0.5]);
    assert_eq!(back.pi_hat, None);
    assert!(member_bytes(&out, "pi_hat.npy").is_none());
    assert_eq!(members(&out).len(), members(&to_npz_bytes(&d).unwrap()).len() + 2);
}

#[test]
fn writing_keeping_extras_of_our_own_file_adds_nothing() {
    // Every array this crate writes counts as the data set's, so nothing is copied twice.
    let ours = to_npz_bytes(&fixture()).unwrap();
    let again = write_npz_keeping(Cursor::new(Vec::new()), &fixture(), Cursor::new(&ours[..]))
        .unwrap()
        .into_inner();
    assert_eq!(again, ours);
}

#[test]
fn keeping_extras_of_a_file_that_is_not_a_zip_names_the_problem() {
    let e = write_npz_keeping(Cursor::new(Vec::new()), &fixture(), Cursor::new(&b"PK junk"[..]))
        .unwrap_err();
    assert!(matches!(e, Error::Npz { .. }), "{e}");
}

#[test]
fn fortran_order_stack_is_reordered() {
    // jacobian (2, 2, 2) with element (n, i, j) = 100 n + 10 i + j, stored column-major.
    let mut f = Vec::new();
    for j in 0..2 {
        for i in 0..2 {
            for n in 0..2 {
                f.push((100 * n + 10 * i + j) as f64);
            }
        }
    }
    let b = UserNpz::new()
        .f64("x", &[2, 1], &[0., 0.], Order::C, "<f8")
        .f64("u", &[2, 2], &[0.; 4], Order::C, "<f8")
        .f64("jacobian", &[2, 2, 2], &f, Order::Fortran, "<f8")
        .finish();
    let d = from_npz_bytes(&b).unwrap();
    assert_eq!(d.jacobian.as_ref().unwrap().matrix(1), &[100., 101., 110., 111.]);
}

fn minimal() -> UserNpz {
    UserNpz::new()
        .f64("x", &[2, 1], &[0., 1.], Order::C, "<f8")
        .f64("u", &[2, 1], &[0., 1.], Order::C, "<f8")
        .f64("jacobian", &[2, 1, 1], &[1., 1.], Order::C, "<f8")
}

#[test]
fn problems_name_the_array() {
    let missing = UserNpz::new().f64("x", &[2, 1], &[0., 1.], Order::C, "<f8").finish();
    assert!(matches!(from_npz_bytes(&missing), Err(Error::MissingArray { array }) if array == "u"));

    let rank = UserNpz::new()
        .f64("x", &[2], &[0., 1.], Order::C, "<f8")
        .f64("u", &[2, 1], &[0., 1.], Order::C, "<f8")
        .finish();
    assert!(matches!(from_npz_bytes(&rank), Err(Error::ArrayShape { array, .. }) if array == "x"));

    let short_n = minimal().f64("pi", &[1, 1], &[0.], Order::C, "<f8").finish();
    let e = from_npz_bytes(&short_n).unwrap_err();
    assert!(matches!(&e, Error::ArrayShape { array, .. } if array == "pi"), "{e}");
    assert!(e.to_string().contains("(1, 1)"), "{e}");

    let nan = minimal().f64("ns_u", &[2, 1], &[0., f64::NAN], Order::C, "<f8").finish();
    assert!(
        matches!(from_npz_bytes(&nan), Err(Error::NonFinite { array, index: 1, .. }) if array == "ns_u")
    );

    let inf = minimal().f32("u_obs", &[2, 1], &[f32::INFINITY, 0.]).finish();
    assert!(
        matches!(from_npz_bytes(&inf), Err(Error::NonFinite { array, index: 0, .. }) if array == "u_obs")
    );

    let frac = minimal().f64("group", &[2], &[0., 0.5], Order::C, "<f8").finish();
    assert!(matches!(from_npz_bytes(&frac), Err(Error::InvalidGroup { index: 1, .. })));

    let neg = minimal().i32("group", &[0, -2]).finish();
    assert!(matches!(from_npz_bytes(&neg), Err(Error::InvalidGroup { index: 1, .. })));

    // complex64 has the byte size of a float64: the dtype, not the size, must be refused.
    let complex = raw_npz("x", "<c8", "(1, 1)", &[0u8; 8]);
    assert!(
        matches!(from_npz_bytes(&complex), Err(Error::UnsupportedDtype { array, .. }) if array == "x")
    );

    // Pickled objects are refused by dtype (not blamed on their byte count).
    let object = raw_npz("x", "|O", "(1, 1)", &[0u8; 8]);
    assert!(
        matches!(from_npz_bytes(&object), Err(Error::UnsupportedDtype { array, .. }) if array == "x"),
        "{:?}",
        from_npz_bytes(&object)
    );

    let bad_meta = {
        let mut w = minimal();
        let mut a =
            w.w.array::<u8>("meta", FileOptions::default())
                .unwrap()
                .default_dtype()
                .shape(&[3])
                .begin_nd()
                .unwrap();
        a.extend(b"{no".iter().copied()).unwrap();
        a.finish().unwrap();
        w.finish()
    };
    assert!(matches!(from_npz_bytes(&bad_meta), Err(Error::Meta { .. })));

    assert!(matches!(from_npz_bytes(b"not a zip"), Err(Error::Npz { array: None, .. })));
}

/// An npz with one hand-made member `name` (npy format 1.0).
fn raw_npz(name: &str, descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let text = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&(text.len() as u16).to_le_bytes());
    npy.extend_from_slice(text.as_bytes());
    npy.extend_from_slice(data);
    let mut z = npyz::zip::ZipWriter::new(Cursor::new(Vec::new()));
    z.start_file(format!("{name}.npy"), FileOptions::default()).unwrap();
    std::io::Write::write_all(&mut z, &npy).unwrap();
    z.finish().unwrap().into_inner()
}

#[test]
fn a_header_claiming_more_data_than_present_is_an_error() {
    let b = raw_npz("x", "<f8", "(1000000, 1000000)", &[0u8; 16]);
    assert!(matches!(from_npz_bytes(&b), Err(Error::Npz { array: Some(a), .. }) if a == "x"));
    // A shape whose product overflows u64: an error, not an arithmetic panic.
    let b = raw_npz("x", "<f8", "(4294967296, 4294967296, 4294967296)", &[0u8; 16]);
    assert!(matches!(from_npz_bytes(&b), Err(Error::Npz { array: Some(a), .. }) if a == "x"));
    // One value too few.
    let b = raw_npz("x", "<f8", "(2, 1)", &[0u8; 8]);
    assert!(matches!(from_npz_bytes(&b), Err(Error::Npz { array: Some(a), .. }) if a == "x"));
}
