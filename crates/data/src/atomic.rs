//! Atomic file replacement: write a temporary file in the target's folder, sync it, rename
//! it over the target, then sync the folder.

use std::io::Write;
use std::path::Path;

use crate::error::Error;

/// The folder holding `path` (`.` for a bare file name).
fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Write `path` through `fill`, atomically: readers see the old file or the complete new
/// one, never a partial file. On any error the temporary file is removed and an existing
/// file at `path` is left untouched.
pub(crate) fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut std::io::BufWriter<&mut std::fs::File>) -> Result<(), Error>,
) -> Result<(), Error> {
    // Same folder as the target, so the final rename never crosses file systems.
    let mut builder = tempfile::Builder::new();
    builder.prefix(".nullspace-data-").suffix(".tmp");
    // Temporary files are private (0600); the data file should get the permissions
    // `File::create` would give (0666 less the umask), or keep those of the file it replaces.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(folder_of(path))?;
    if let Ok(old) = std::fs::metadata(path) {
        tmp.as_file().set_permissions(old.permissions())?;
    }
    {
        let mut w = std::io::BufWriter::new(tmp.as_file_mut());
        fill(&mut w)?;
        w.flush()?;
    }
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| Error::Io { error: e.error })?;
    sync_folder(folder_of(path))
}

/// Makes the rename itself durable: until the folder's entry is on disk, a power cut can
/// leave the old file (or none) although the new one's bytes were synced.
#[cfg(unix)]
fn sync_folder(folder: &Path) -> Result<(), Error> {
    std::fs::File::open(folder)?.sync_all()?;
    Ok(())
}

/// Folders cannot be opened as files here; the rename is as durable as the platform makes it.
#[cfg(not(unix))]
fn sync_folder(_folder: &Path) -> Result<(), Error> {
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn bare_names_use_the_current_folder() {
        assert_eq!(folder_of(Path::new("d.npz")), Path::new("."));
        assert_eq!(folder_of(Path::new("a/b/d.npz")), Path::new("a/b"));
    }

    #[test]
    fn failure_mid_write_keeps_old_file_and_removes_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.bin");
        std::fs::write(&p, b"old").unwrap();
        let r = write_atomic(&p, |w| {
            w.write_all(&[7u8; 100_000])?; // more than the buffer: reaches the temp file
            Err(Error::Encode { message: "injected".into() })
        });
        assert!(matches!(r, Err(Error::Encode { .. })));
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_atomic(&p, |w| Ok(w.write_all(b"new")?)).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[cfg(unix)]
    #[test]
    fn new_files_are_not_private_and_replaced_files_keep_their_mode() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.bin");
        write_atomic(&p, |w| Ok(w.write_all(b"a")?)).unwrap();
        // Like File::create: 0666 less the umask; group/other read survive any usual umask.
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        let plain = dir.path().join("plain");
        std::fs::File::create(&plain).unwrap();
        assert_eq!(mode, std::fs::metadata(&plain).unwrap().permissions().mode() & 0o777);
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
        write_atomic(&p, |w| Ok(w.write_all(b"b")?)).unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o640);
    }
}
