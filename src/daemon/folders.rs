//! The daemon's folders and the two file operations everything else is built from:
//! a rename that never overwrites, and a write that is never seen half done.

use std::path::{Path, PathBuf};

/// Why a daemon folder could not be used.
#[derive(Debug, thiserror::Error)]
#[error("{}: {error}", path.display())]
pub struct FolderError {
    /// The file or folder.
    pub path: PathBuf,
    /// What went wrong (part of the message, so not also a `source`).
    pub error: std::io::Error,
}

/// Attaches the path to an I/O error.
pub(crate) fn at(path: &Path) -> impl FnOnce(std::io::Error) -> FolderError + '_ {
    move |error| FolderError {
        path: path.to_path_buf(),
        error,
    }
}

/// Whether a file can be written in `dir` (a short-lived hidden one is): a folder can
/// exist and be listed yet refuse writes (read-only mounts, permissions).
pub fn takes_files(dir: &Path) -> std::io::Result<()> {
    let probe = dir.join(format!(".cleave-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"")?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// The folders under a daemon root.
#[derive(Clone, Debug)]
pub struct Folders {
    /// The root itself (holds `status.json`).
    pub root: PathBuf,
    /// Where users drop files.
    pub inbox: PathBuf,
    /// Claimed jobs, one folder each.
    pub work: PathBuf,
    /// Finished results, one folder per model.
    pub outbox: PathBuf,
    /// Originals that were processed.
    pub done: PathBuf,
    /// Originals that could not be processed, each with `<name>.error.txt`.
    pub failed: PathBuf,
    /// G-code claimed for the printer, one folder per print.
    pub print: PathBuf,
}

impl Folders {
    /// The folders under `root` (nothing is created).
    pub fn new(root: &Path) -> Folders {
        Folders {
            root: root.to_path_buf(),
            inbox: root.join("inbox"),
            work: root.join("work"),
            outbox: root.join("outbox"),
            done: root.join("done"),
            failed: root.join("failed"),
            print: root.join("print"),
        }
    }

    /// Creates every folder that is missing and checks that the root is writable, so
    /// a read-only or mistyped root fails at start, not at the first job.
    pub fn create(&self) -> Result<(), FolderError> {
        for dir in [
            &self.root,
            &self.inbox,
            &self.work,
            &self.outbox,
            &self.done,
            &self.failed,
            &self.print,
        ] {
            std::fs::create_dir_all(dir).map_err(at(dir))?;
        }
        takes_files(&self.root).map_err(at(&self.root))
    }

    /// The file an operator creates (or `cleave queue continue --printer NAME` or
    /// the status page writes) once printer `name`'s bed is clear for the next print.
    pub fn bed_cleared(&self, name: &str) -> PathBuf {
        self.root.join(format!("bed-cleared.{name}"))
    }

    /// The bed-cleared file of a farm of one, which needs no printer's name.
    pub fn bed_cleared_any(&self) -> PathBuf {
        self.root.join("bed-cleared")
    }

    /// `status.json` in the root.
    pub fn status_file(&self) -> PathBuf {
        self.root.join("status.json")
    }
}

/// A name in `dir` that nothing uses yet: `name`, else `stem-2.ext`, `stem-3.ext`, …
/// A name counts as used if it or its `.error.txt` companion exists.
pub fn free_name(dir: &Path, name: &str) -> String {
    let (stem, ext) = match name.rfind('.') {
        Some(i) if i > 0 => (&name[..i], &name[i..]),
        _ => (name, ""),
    };
    let used = |n: &str| dir.join(n).exists() || dir.join(format!("{n}.error.txt")).exists();
    if !used(name) {
        return name.to_owned();
    }
    (2u64..)
        .map(|k| format!("{stem}-{k}{ext}"))
        .find(|n| !used(n))
        .expect("some suffix is free")
}

/// Renames `from` to a free name in `dir` (see [`free_name`]) and returns the new path.
///
/// Between choosing the name and renaming, another process could take it; the daemon
/// is the only writer of these folders, and a single one runs per root.
pub fn move_into(from: &Path, dir: &Path, name: &str) -> Result<PathBuf, FolderError> {
    let to = dir.join(free_name(dir, name));
    std::fs::rename(from, &to).map_err(at(from))?;
    Ok(to)
}

/// Writes `bytes` to `path` through a hidden temporary file and a rename, so readers
/// see the old content or the new, never a part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FolderError> {
    crate::atomic::write_file(path, bytes).map_err(at(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_in_use_get_a_numbered_suffix() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        assert_eq!(free_name(d, "part.stl"), "part.stl");
        std::fs::write(d.join("part.stl"), b"").unwrap();
        assert_eq!(free_name(d, "part.stl"), "part-2.stl");
        std::fs::write(d.join("part-2.stl.error.txt"), b"").unwrap();
        assert_eq!(free_name(d, "part.stl"), "part-3.stl");
        std::fs::create_dir(d.join("bunny")).unwrap();
        assert_eq!(free_name(d, "bunny"), "bunny-2");
        assert_eq!(free_name(d, ".hidden"), ".hidden");
    }

    #[test]
    fn moving_never_overwrites() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::create_dir_all(&b).unwrap();
        std::fs::create_dir_all(&a).unwrap();
        for content in ["first", "second"] {
            std::fs::write(a.join("x.stl"), content).unwrap();
            move_into(&a.join("x.stl"), &b, "x.stl").unwrap();
        }
        assert_eq!(std::fs::read_to_string(b.join("x.stl")).unwrap(), "first");
        assert_eq!(
            std::fs::read_to_string(b.join("x-2.stl")).unwrap(),
            "second"
        );
    }

    #[test]
    fn an_atomic_write_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("status.json");
        write_atomic(&path, b"{}").unwrap();
        write_atomic(&path, b"{\"a\":1}").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "{\"a\":1}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        let missing = dir.path().join("no/such/dir/x");
        assert!(write_atomic(&missing, b"").is_err());
    }
}
