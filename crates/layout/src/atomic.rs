//! Crash-safe file writes: the one helper every crate uses for a file that must survive a crash.
//!
//! A file is written to `<name>.tmp` beside its target, flushed to disk (`fsync`), renamed over the
//! target, and the directory is synced so that the rename itself is durable. A crash at any point
//! leaves either the old file or the new one, never a mix; at worst a stray `<name>.tmp`, which the
//! next write replaces.
//!
//! ```
//! use causarm_layout::atomic::{AtomicFile, write_atomic};
//! use std::io::Write;
//!
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("sub").join("report.md");
//! write_atomic(&path, b"# first\n")?;
//!
//! // Or write through a file handle (e.g. into a streaming encoder), then commit.
//! let mut f = AtomicFile::create(&path)?;
//! f.file().write_all(b"# second\n").unwrap();
//! f.commit()?;
//! assert_eq!(std::fs::read_to_string(&path).unwrap(), "# second\n");
//! # Ok::<(), causarm_layout::atomic::WriteError>(())
//! ```

use std::ffi::OsString;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A failed write, naming the file that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {}: {source}", path.display())]
pub struct WriteError {
    /// The file (the target, its temporary file or its directory) that failed.
    pub path: PathBuf,
    /// The operating system's error.
    #[source]
    pub source: std::io::Error,
}

fn err(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |source| WriteError { path: path.to_owned(), source }
}

/// The temporary file a write to `path` goes through: `<file name>.tmp` in the same directory (a
/// rename is atomic only within one file system).
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut name: OsString = path.file_name().map(|n| n.to_owned()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// A file being written atomically: write through [`AtomicFile::file`], then
/// [`AtomicFile::commit`]. Dropped without a commit, it removes its temporary file and the target
/// is untouched.
#[derive(Debug)]
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<File>,
}

impl AtomicFile {
    /// Starts writing `path` (its parent directories are created).
    pub fn create(path: impl AsRef<Path>) -> Result<Self, WriteError> {
        let path = path.as_ref().to_owned();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(err(dir))?;
        }
        let tmp = tmp_path(&path);
        let file = File::create(&tmp).map_err(err(&tmp))?;
        Ok(AtomicFile { path, tmp, file: Some(file) })
    }

    /// The temporary file to write into.
    pub fn file(&mut self) -> &mut File {
        self.file.as_mut().expect("the file is only taken by commit")
    }

    /// The target path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Syncs the temporary file, renames it over the target and syncs the directory.
    pub fn commit(mut self) -> Result<(), WriteError> {
        let file = self.file.take().expect("commit runs once");
        file.sync_all().map_err(err(&self.tmp))?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path).map_err(err(&self.path))?;
        sync_dir(&self.path)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically (see the module docs); parent directories are created.
pub fn write_atomic(path: impl AsRef<Path>, bytes: impl AsRef<[u8]>) -> Result<(), WriteError> {
    let mut f = AtomicFile::create(path)?;
    let tmp = f.tmp.clone();
    f.file().write_all(bytes.as_ref()).map_err(err(&tmp))?;
    f.commit()
}

/// Renames a file already written and synced by the caller over `path`, then syncs the directory.
/// For writers that must own their temporary file (name it with [`tmp_path`]).
pub fn commit_rename(tmp: &Path, path: &Path) -> Result<(), WriteError> {
    std::fs::rename(tmp, path).map_err(err(path))?;
    sync_dir(path)
}

fn sync_dir(path: &Path) -> Result<(), WriteError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    // Not every platform can open a directory to sync it; where it cannot, the rename is as
    // durable as the platform makes it.
    if let Ok(d) = File::open(dir) {
        d.sync_all().map_err(err(dir))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A temporary folder (removed on drop) and a path `name` in it that does not exist yet.
    fn dir(name: &str) -> (tempfile::TempDir, PathBuf) {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path().join(name);
        (tmp, d)
    }

    #[test]
    fn a_write_replaces_the_file_and_leaves_no_temporary() {
        let (_tmp, d) = dir("replace");
        let p = d.join("a.json");
        write_atomic(&p, "1").unwrap();
        write_atomic(&p, "22").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "22");
        assert!(!tmp_path(&p).exists());
    }

    #[test]
    fn an_uncommitted_file_leaves_the_old_one_and_no_temporary() {
        let (_tmp, d) = dir("abort");
        let p = d.join("a.txt");
        write_atomic(&p, "old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.file().write_all(b"half").unwrap();
        }
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert!(!tmp_path(&p).exists());
    }

    #[test]
    fn an_unwritable_place_names_the_file() {
        let (_tmp, d) = dir("unwritable");
        std::fs::create_dir_all(&d).unwrap();
        // A regular file where a directory should be.
        std::fs::write(d.join("blocker"), "").unwrap();
        let e = write_atomic(d.join("blocker").join("x.txt"), "1").unwrap_err();
        assert!(e.to_string().contains("blocker"), "{e}");
    }
}
