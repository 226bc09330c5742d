//! Publishing a job's result into the shared outbox: whole or not at all, and once per
//! job even when two workers ran it (a lease expired under the first). The folder's
//! name is the job's id and name, so the second finds the first's and leaves it.
//!
//! A result is copied into a hidden folder named with the claim's fence, then renamed
//! into place. The outbox is shared by machines, so a half-copied folder cannot be
//! told dead by its process id; by its fence it can: one below the current claim's
//! belongs to a claim that was lost, and the current holder removes it. (Should the
//! lost claim's worker still be copying, its copy fails, which costs nothing: its end
//! cannot be recorded anyway.)

use std::io;
use std::path::{Path, PathBuf};

/// The result folder of job `id` in the outbox: `<id>-<result name>`.
pub fn published_dir(outbox: &Path, id: i64, result_name: &str) -> PathBuf {
    outbox.join(format!("{id:06}-{result_name}"))
}

/// Job `id`'s result if one is published already, after removing what earlier claims
/// than `fence` left half copied.
pub fn already_published(outbox: &Path, id: i64, result_name: &str, fence: i64) -> Option<PathBuf> {
    let target = published_dir(outbox, id, result_name);
    remove_lost_copies(&target, fence);
    target.is_dir().then_some(target)
}

/// Copies the finished result in `built` (a local folder) into the outbox as job
/// `id`'s, for the claim with `fence`, through a hidden folder beside it renamed into
/// place. Returns where it is; a result already there (another worker's, of the same
/// job) is kept as it is.
pub fn publish(
    built: &Path,
    outbox: &Path,
    id: i64,
    result_name: &str,
    fence: i64,
) -> io::Result<PathBuf> {
    if let Some(target) = already_published(outbox, id, result_name, fence) {
        return Ok(target);
    }
    let target = published_dir(outbox, id, result_name);
    std::fs::create_dir_all(outbox)?;
    let staged = copy_name(&target, fence);
    if staged.exists() {
        // This claim's own, from a try that failed half-way.
        std::fs::remove_dir_all(&staged)?;
    }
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

/// The hidden folder the claim with `fence` copies `target` into.
fn copy_name(target: &Path, fence: i64) -> PathBuf {
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    target.with_file_name(format!(".{name}.{fence}.partial"))
}

/// Removes the hidden copies of `target` that claims before `fence` left.
fn remove_lost_copies(target: &Path, fence: i64) {
    for earlier in 1..fence {
        let copy = copy_name(target, earlier);
        if copy.exists() {
            let _ = std::fs::remove_dir_all(&copy);
        }
    }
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
        let first = publish(&built, &outbox, 7, "a", 1).unwrap();
        assert_eq!(first, outbox.join("000007-a"));
        assert_eq!(
            std::fs::read(first.join("pieces/a-01.stl")).unwrap(),
            b"solid"
        );
        // A second worker's result of the same job leaves the first's in place.
        std::fs::write(built.join("assembly.json"), b"{\"second\": true}").unwrap();
        let second = publish(&built, &outbox, 7, "a", 2).unwrap();
        assert_eq!(second, first);
        assert_eq!(std::fs::read(first.join("assembly.json")).unwrap(), b"{}");
        let names: Vec<_> = std::fs::read_dir(&outbox)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["000007-a"]);
    }

    #[test]
    fn a_lost_claims_half_copy_is_removed_and_a_newer_claims_is_left() {
        let dir = tempfile::tempdir().unwrap();
        let built = dir.path().join("built");
        std::fs::create_dir_all(&built).unwrap();
        std::fs::write(built.join("assembly.json"), b"{}").unwrap();
        let outbox = dir.path().join("outbox");
        let target = published_dir(&outbox, 3, "m");
        // Claim 1 was killed while copying; claim 3 is copying now.
        std::fs::create_dir_all(copy_name(&target, 1)).unwrap();
        std::fs::create_dir_all(copy_name(&target, 3)).unwrap();
        publish(&built, &outbox, 3, "m", 2).unwrap();
        let mut names: Vec<_> = std::fs::read_dir(&outbox)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, [".000003-m.3.partial", "000003-m"]);
    }

    #[test]
    fn a_result_that_cannot_be_copied_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let outbox = dir.path().join("outbox");
        let e = publish(&dir.path().join("missing"), &outbox, 1, "a", 1);
        assert!(e.is_err());
        assert_eq!(std::fs::read_dir(&outbox).unwrap().count(), 0);
    }
}
