//! Files and folders that appear whole or not at all: each is written under a hidden
//! temporary name beside its place and renamed into it, so a crash, a full disk or a
//! failing step leaves the old content or the new, never a part.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A hidden name beside `path` that no other call in any process uses at the same time:
/// `.<name>.<pid>-<n>.<what>`. Beside, so the rename stays on one filesystem.
pub fn temporary_beside(path: &Path, what: &str) -> PathBuf {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.{}-{n}.{what}", std::process::id()))
}

/// Removes what [`temporary_beside`] named beside `path` for `what` and a process that
/// no longer runs left behind (killed half-way); another live process's are its own.
pub fn remove_stale(path: &Path, what: &str) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return;
    };
    let prefix = format!(".{}.", name.to_string_lossy());
    let suffix = format!(".{what}");
    let Ok(entries) = std::fs::read_dir(if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    }) else {
        return;
    };
    for entry in entries.flatten() {
        let file = entry.file_name().to_string_lossy().into_owned();
        let Some(middle) = file
            .strip_prefix(&prefix)
            .and_then(|m| m.strip_suffix(&suffix))
        else {
            continue;
        };
        let Some(pid) = middle.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        let alive = pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists();
        if !alive {
            let p = entry.path();
            let _ = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
        }
    }
}

/// Writes `path` through `write`, synced, then renamed into place.
pub fn write_with(path: &Path, write: impl FnOnce(&mut File) -> io::Result<()>) -> io::Result<()> {
    if path.file_name().is_none() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "the path has no file name",
        ));
    }
    let tmp = temporary_beside(path, "tmp");
    let written = (|| {
        let mut file = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        write(&mut file)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written?;
    // Persist the rename itself; some filesystems cannot sync a directory, which is fine.
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Whether an I/O error means the disk (or the user's quota) is full.
pub fn is_out_of_space(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded
    )
}

/// Writes `bytes` to `path` atomically.
pub fn write_file(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_with(path, |f| f.write_all(bytes))
}

/// Puts the complete folder `complete` at `target`, replacing what was there only once
/// the new one is in place; if that fails the old one is put back.
pub fn replace_dir(complete: &Path, target: &Path) -> io::Result<()> {
    if !target.exists() {
        return std::fs::rename(complete, target);
    }
    let old = temporary_beside(target, "old");
    std::fs::rename(target, &old)?;
    if let Err(e) = std::fs::rename(complete, target) {
        let _ = std::fs::rename(&old, target);
        return Err(e);
    }
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn temporary_names_are_hidden_and_distinct() {
        let a = temporary_beside(Path::new("/x/y.gcode"), "partial");
        let b = temporary_beside(Path::new("/x/y.gcode"), "partial");
        assert_ne!(a, b);
        assert_eq!(a.parent(), Some(Path::new("/x")));
        let name = a.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            name.starts_with(".y.gcode.") && name.ends_with(".partial"),
            "{name}"
        );
    }

    #[test]
    fn a_write_that_fails_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write_file(&path, b"old").unwrap();
        let failed = write_with(&path, |f| {
            f.write_all(b"half")?;
            Err(io::Error::other("disk full"))
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(names(dir.path()), ["a.json"]);
        assert!(write_file(&dir.path().join("no/such/dir/x"), b"").is_err());
    }

    #[test]
    fn leftovers_of_dead_processes_are_removed_and_live_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("gcode");
        let mine = temporary_beside(&target, "partial");
        std::fs::create_dir_all(&mine).unwrap();
        // No process has pid 2^31 - 2 (Linux pids stay below 2^22).
        let dead = dir.path().join(".gcode.2147483646-0.partial");
        std::fs::create_dir_all(dead.join("inner")).unwrap();
        std::fs::write(dir.path().join(".gcode.2147483646-1.other"), b"").unwrap();
        remove_stale(&target, "partial");
        let mut left = names(dir.path());
        left.sort();
        let mine = mine.file_name().unwrap().to_string_lossy().into_owned();
        let mut expected = vec![".gcode.2147483646-1.other".to_owned(), mine];
        expected.sort();
        assert_eq!(left, expected);
    }

    #[test]
    fn a_folder_is_replaced_whole() {
        let dir = tempfile::tempdir().unwrap();
        let (new, target) = (dir.path().join(".new"), dir.path().join("gcode"));
        std::fs::create_dir_all(&target).unwrap();
        std::fs::write(target.join("old.gcode"), b"old").unwrap();
        std::fs::create_dir_all(&new).unwrap();
        std::fs::write(new.join("new.gcode"), b"new").unwrap();
        replace_dir(&new, &target).unwrap();
        assert_eq!(names(&target), ["new.gcode"]);
        assert_eq!(names(dir.path()), ["gcode"]);
        // A missing new folder keeps the old one where it was.
        assert!(replace_dir(&dir.path().join(".gone"), &target).is_err());
        assert_eq!(names(&target), ["new.gcode"]);
    }
}
