//! Claiming: a file moves by one rename from the inbox into a folder of its own, and
//! a file that cannot be used moves to `failed/` beside a note saying why. Shared by
//! model jobs (`work/`) and prints (`print/`).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use super::folders::{FolderError, Folders, at, free_name, write_atomic};

/// A claimed job.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Job {
    /// Its id, which is also its folder's name in `work/`.
    pub id: String,
    /// Its folder.
    pub dir: PathBuf,
    /// The file's name as dropped.
    pub name: String,
}

impl Job {
    /// The input file inside the work folder.
    pub fn input(&self) -> PathBuf {
        self.dir.join(&self.name)
    }

    /// The model's name: the file name without its extension.
    pub fn model(&self) -> String {
        Path::new(&self.name)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| self.name.clone())
    }

    /// The result folder's name: the model's, shortened to fit what derives from it.
    pub fn result_name(&self) -> String {
        crate::names::result_name(&self.model())
    }
}

/// A fresh job id: time-ordered, unique within the root.
fn new_id() -> String {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let secs = unix_now();
    // Zero-padded so that folders sort in the order they were made.
    format!(
        "{secs}-{}-{:06}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

/// Claims `file` from the inbox by renaming it into a new work folder.
pub fn claim(folders: &Folders, file: &Path) -> Result<Job, FolderError> {
    claim_into(&folders.work, file)
}

/// Claims `file` by renaming it into a new folder under `base` (`work/` or `print/`).
pub fn claim_into(base: &Path, file: &Path) -> Result<Job, FolderError> {
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    claim_as(base, file, name)
}

/// Claims `file` under `base` as `name` (an upload kept under a temporary name).
pub fn claim_as(base: &Path, file: &Path, name: String) -> Result<Job, FolderError> {
    let id = new_id();
    let dir = base.join(&id);
    std::fs::create_dir(&dir).map_err(at(&dir))?;
    if let Err(e) = std::fs::rename(file, dir.join(&name)) {
        let _ = std::fs::remove_dir(&dir);
        return Err(at(file)(e));
    }
    Ok(Job { id, dir, name })
}

/// Moves a file that is not a model from the inbox straight to `failed/`.
pub fn reject(folders: &Folders, file: &Path, reason: &str) -> Result<PathBuf, FolderError> {
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    file_failure(folders, file, &name, reason)
}

/// Writes the reason first, then moves the file beside it: a crash in between leaves
/// the file where it was, to be looked at again.
pub(crate) fn file_failure(
    folders: &Folders,
    file: &Path,
    name: &str,
    reason: &str,
) -> Result<PathBuf, FolderError> {
    let target = free_name(
        &folders.failed,
        &crate::names::file_name_within(name, crate::names::MAX_FAILED_NAME),
    );
    let text = format!(
        "{name} could not be processed:\n{reason}\n\n(cleave {}; the file itself is next to this note, unchanged.)\n",
        env!("CARGO_PKG_VERSION")
    );
    write_atomic(
        &folders.failed.join(format!("{target}.error.txt")),
        text.as_bytes(),
    )?;
    crash_point("noted");
    let to = folders.failed.join(&target);
    std::fs::rename(file, &to).map_err(at(file))?;
    Ok(to)
}

/// Aborts the process at the named step of a job when the test-only variable
/// `CLEAVE_TEST_CRASH_AT` names it, so tests reach every row of the recovery table on
/// purpose instead of by timing a SIGKILL.
pub(crate) fn crash_point(step: &str) {
    if std::env::var_os("CLEAVE_TEST_CRASH_AT").is_some_and(|s| s == step) {
        std::process::abort();
    }
}

/// Aborts the process when the test-only variable `CLEAVE_TEST_CRASH_ON` is part of the
/// name of the input a worker starts on: a model that crashes every worker it meets,
/// for the shared queue's tests.
pub(crate) fn crash_on_input(name: &str) {
    if let Some(poison) = std::env::var_os("CLEAVE_TEST_CRASH_ON")
        && !poison.is_empty()
        && name.contains(&*poison.to_string_lossy())
    {
        std::process::abort();
    }
}

/// The job folders under `base` (`work/` or `print/`), oldest first, each with its id
/// and the input file it holds (the one name not starting with a dot), if any.
pub(crate) fn claimed_folders(
    base: &Path,
) -> Result<Vec<(PathBuf, String, Option<String>)>, FolderError> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(base)
        .map_err(at(base))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    dirs.into_iter()
        .map(|dir| {
            let id = dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let input = std::fs::read_dir(&dir)
                .map_err(at(&dir))?
                .flatten()
                .filter(|e| e.path().is_file())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .find(|n| !n.starts_with('.'));
            Ok((dir, id, input))
        })
        .collect()
}

/// Seconds since the Unix epoch.
pub fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}
