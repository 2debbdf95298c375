//! Atomic file writes: a temp file in the same folder, fsync, then rename, so a
//! crash or a failed write never leaves a half-written file or loses the old one.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |file| file.write_all(bytes))
}

/// Streams the content through `write` into a temp file beside `path`, then renames it over
/// `path`. Missing parent folders are created. The file gets the permissions of the file it
/// replaces, or `rw-r--r--` when new (a temp file is private to its owner).
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<()> {
    StagedFile::write(path, write)?.commit()
}

/// Writes several files all or nothing: every file is written to its temp file first, and
/// the renames follow only when all of them succeeded, so a failure on one (a full disk, a
/// read-only folder) leaves every destination as it was.
pub fn write_all_atomic(files: &[(&Path, &[u8])]) -> Result<()> {
    let staged = files
        .iter()
        .map(|&(path, bytes)| StagedFile::write(path, |file| file.write_all(bytes)))
        .collect::<Result<Vec<_>>>()?;
    staged.into_iter().try_for_each(StagedFile::commit)
}

/// A file written and synced to a temp file beside its destination, not yet renamed over
/// it. Dropped without `commit`, the temp file is removed.
struct StagedFile {
    path: PathBuf,
    dir: PathBuf,
    temp: tempfile::NamedTempFile,
}

impl StagedFile {
    fn write(path: &Path, write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>) -> Result<Self> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        create_dir(dir)?;
        // Checked before anything is written: a rename over a folder fails only at commit,
        // after the other files of an all-or-nothing set were already replaced.
        if path.is_dir() {
            return Err(Error::invalid(path, "is a folder, not a file"));
        }
        let mut temp = tempfile::Builder::new()
            .prefix(".psvmark-")
            .suffix(".tmp")
            .tempfile_in(dir)
            .map_err(|e| Error::io(path, e))?;
        write(temp.as_file_mut()).map_err(|e| Error::io(path, e))?;
        if let Some(permissions) = permissions_for(path) {
            temp.as_file().set_permissions(permissions).map_err(|e| Error::io(path, e))?;
        }
        temp.as_file().sync_all().map_err(|e| Error::io(path, e))?;
        Ok(Self { path: path.to_path_buf(), dir: dir.to_path_buf(), temp })
    }

    fn commit(self) -> Result<()> {
        self.temp.persist(&self.path).map_err(|e| Error::io(&self.path, e.error))?;
        // Make the rename itself durable.
        if let Ok(d) = std::fs::File::open(&self.dir) {
            let _ = d.sync_all();
        }
        Ok(())
    }
}

/// The permissions a file written to `path` gets, when they must be set: those of the
/// file it replaces, or `rw-r--r--` for a new one.
pub fn permissions_for(path: &Path) -> Option<std::fs::Permissions> {
    match std::fs::metadata(path) {
        Ok(existing) => Some(existing.permissions()),
        Err(_) => new_file_permissions(),
    }
}

#[cfg(unix)]
fn new_file_permissions() -> Option<std::fs::Permissions> {
    use std::os::unix::fs::PermissionsExt;
    Some(std::fs::Permissions::from_mode(0o644))
}

/// Elsewhere a temp file is an ordinary writable file already.
#[cfg(not(unix))]
fn new_file_permissions() -> Option<std::fs::Permissions> {
    None
}

/// Creates `dir` (and parents), naming it on failure.
pub fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_content_and_leaves_no_temp_files() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn creates_missing_folders_and_files_others_can_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("new/sub/a.json");
        write_atomic(&path, b"x").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"x");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode(&path), 0o644);
            // A replaced file keeps its own permissions.
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
            write_atomic(&path, b"y").unwrap();
            assert_eq!(mode(&path), 0o600);
        }
    }

    #[test]
    fn a_failure_on_one_of_several_files_writes_none() {
        let dir = tempfile::tempdir().unwrap();
        let first = dir.path().join("report.json");
        write_atomic(&first, b"old").unwrap();
        // A folder cannot be made below a regular file.
        let blocked = dir.path().join("report.json/report.csv");
        let result = write_all_atomic(&[(&first, b"new"), (&blocked, b"csv")]);
        assert!(result.unwrap_err().to_string().contains("report.json"));
        assert_eq!(std::fs::read(&first).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

        // A destination that is a folder fails before any file is replaced.
        let folder = dir.path().join("report.html");
        std::fs::create_dir(&folder).unwrap();
        let message = write_all_atomic(&[(&first, b"new"), (&folder, b"html")]).unwrap_err().to_string();
        assert!(message.contains("report.html") && message.contains("is a folder"), "{message}");
        assert_eq!(std::fs::read(&first).unwrap(), b"old");
        std::fs::remove_dir(&folder).unwrap();

        let second = dir.path().join("report.csv");
        write_all_atomic(&[(&first, b"new"), (&second, b"csv")]).unwrap();
        assert_eq!(std::fs::read(&first).unwrap(), b"new");
        assert_eq!(std::fs::read(&second).unwrap(), b"csv");
    }

    #[test]
    fn failed_write_keeps_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write_atomic(&path, b"old").unwrap();
        let result = write_atomic_with(&path, |_| Err(std::io::Error::other("disk full")));
        assert!(result.unwrap_err().to_string().contains("disk full"));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
