//! File-level behaviour: extension dispatch, errors naming the file, atomic writes.

use nullspace_data::{read, read_as, write, write_as, Error, Format, Matrix};

use crate::common::fixture;

fn leftovers(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

#[test]
fn unknown_extension_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("data.csv");
    let e = write(&p, &fixture()).unwrap_err();
    assert!(matches!(e.problem(), Error::UnsupportedExtension { extension } if extension == "csv"));
    assert!(e.to_string().contains("data.csv"), "{e}");
    assert!(leftovers(dir.path()).is_empty());
    assert!(matches!(
        Format::from_path(std::path::Path::new("noext")).unwrap_err().problem(),
        Error::UnsupportedExtension { extension } if extension.is_empty()
    ));
}

#[test]
fn explicit_format_ignores_extension() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("data.dat");
    write_as(&p, &fixture(), Format::Bin).unwrap();
    assert_eq!(read_as(&p, Format::Bin).unwrap(), fixture());
    // Read as the wrong format: an error, not garbage.
    assert!(matches!(read_as(&p, Format::Npz).unwrap_err().problem(), Error::Npz { .. }));
}

#[test]
fn read_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("missing.npz");
    let e = read(&p).unwrap_err();
    assert!(
        matches!(&e, Error::File { path, problem } if path == &p && matches!(**problem, Error::Io { .. }))
    );
    assert!(e.to_string().contains("missing.npz"));

    let p = dir.path().join("junk.bin");
    std::fs::write(&p, b"hello world, this is not a data set").unwrap();
    let e = read(&p).unwrap_err();
    assert!(matches!(e.problem(), Error::BadMagic { .. }));
    assert!(e.to_string().starts_with(&p.display().to_string()), "{e}");
}

#[test]
fn a_failed_write_leaves_the_old_file_intact_and_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["keep.npz", "keep.bin"] {
        let p = dir.path().join(name);
        write(&p, &fixture()).unwrap();
        let before = std::fs::read(&p).unwrap();
        let mut bad = fixture();
        bad.u = Matrix::zeros(1, 3); // wrong N
        let e = write(&p, &bad).unwrap_err();
        assert!(matches!(e.problem(), Error::ArrayShape { array, .. } if array == "u"), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), before);
    }
    let mut names = leftovers(dir.path());
    names.sort();
    assert_eq!(names, vec!["keep.bin".to_string(), "keep.npz".to_string()]);
}

#[test]
fn writing_into_a_missing_folder_is_an_io_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("no/such/folder/d.bin");
    let e = write(&p, &fixture()).unwrap_err();
    assert!(matches!(e.problem(), Error::Io { .. }));
    assert!(e.to_string().contains("d.bin"));
}

#[test]
fn byte_outputs_are_written_atomically_and_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.json");
    nullspace_data::write_bytes_atomic(&path, b"{}\n").unwrap();
    nullspace_data::write_bytes_atomic(&path, b"{\"a\": 1}\n").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"{\"a\": 1}\n");
    assert_eq!(leftovers(dir.path()), vec!["model.json".to_owned()]);
    let missing = dir.path().join("no-such-folder/x.json");
    let err = nullspace_data::write_bytes_atomic(&missing, b"x").unwrap_err();
    assert!(matches!(err, Error::File { .. }), "{err:?}");
    assert!(err.to_string().contains("x.json"), "{err}");
}
