//! Publishing a job's result into the shared outbox: whole or not at all, and once per
//! job even when two workers ran it (a lease expired under the first). The folder's
//! name is the job's id and name, so the second finds the first's and leaves it.

use std::io;
use std::path::{Path, PathBuf};

/// The result folder of job `id` in the outbox: `<id>-<result name>`.
pub fn published_dir(outbox: &Path, id: i64, result_name: &str) -> PathBuf {
    outbox.join(format!("{id:06}-{result_name}"))
}

/// Copies the finished result in `built` (a local folder) into the outbox as job
/// `id`'s, through a hidden folder beside it renamed into place. Returns where it is;
/// a result already there (another worker's, of the same job) is kept as it is.
pub fn publish(built: &Path, outbox: &Path, id: i64, result_name: &str) -> io::Result<PathBuf> {
    let target = published_dir(outbox, id, result_name);
    if target.is_dir() {
        return Ok(target);
    }
    std::fs::create_dir_all(outbox)?;
    crate::atomic::remove_stale(&target, "partial");
    let staged = crate::atomic::temporary_beside(&target, "partial");
    let copied = copy_tree(built, &staged).and_then(|()| match std::fs::rename(&staged, &target) {
        Ok(()) => Ok(()),
        // Another worker's copy of the same job got there first: keep it.
        Err(_) if target.is_dir() => std::fs::remove_dir_all(&staged),
        Err(e) => Err(e),
    });
    if let Err(e) = copied {
        let _ = std::fs::remove_dir_all(&staged);
        return Err(e);
    }
    Ok(target)
}

/// Copies the folder `from` to the new folder `to`, each file synced.
fn copy_tree(from: &Path, to: &Path) -> io::Result<()> {
    std::fs::create_dir(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let dest = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_tree(&entry.path(), &dest)?;
        } else {
            std::fs::copy(entry.path(), &dest)?;
            std::fs::File::open(&dest)?.sync_all()?;
        }
    }
    std::fs::File::open(to)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_result_is_published_once_whoever_publishes_it() {
        let dir = tempfile::tempdir().unwrap();
        let built = dir.path().join("built");
        std::fs::create_dir_all(built.join("pieces")).unwrap();
        std::fs::write(built.join("assembly.json"), b"{}").unwrap();
        std::fs::write(built.join("pieces/a-01.stl"), b"solid").unwrap();
        let outbox = dir.path().join("outbox");
        let first = publish(&built, &outbox, 7, "a").unwrap();
        assert_eq!(first, outbox.join("000007-a"));
        assert_eq!(
            std::fs::read(first.join("pieces/a-01.stl")).unwrap(),
            b"solid"
        );
        // A second worker's result of the same job leaves the first's in place.
        std::fs::write(built.join("assembly.json"), b"{\"second\": true}").unwrap();
        let second = publish(&built, &outbox, 7, "a").unwrap();
        assert_eq!(second, first);
        assert_eq!(std::fs::read(first.join("assembly.json")).unwrap(), b"{}");
        let names: Vec<_> = std::fs::read_dir(&outbox)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["000007-a"]);
    }

    #[test]
    fn a_result_that_cannot_be_copied_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let outbox = dir.path().join("outbox");
        let e = publish(&dir.path().join("missing"), &outbox, 1, "a");
        assert!(e.is_err());
        assert_eq!(std::fs::read_dir(&outbox).unwrap().count(), 0);
    }
}
