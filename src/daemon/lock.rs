//! One daemon per root: an exclusive `flock` on `ROOT/.lock`, which the kernel lets go
//! when the process dies however it dies, so a SIGKILL needs no cleanup.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// The lock file's name in the root.
pub const LOCK_FILE: &str = ".lock";

/// Held while the daemon serves its root; dropping it lets the root go.
#[derive(Debug)]
pub struct RootLock {
    // The lock lives as long as the open file.
    _file: File,
}

/// Why the root could not be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds it.
    #[error("{} is served by another cleave{}", root.display(), pid.map(|p| format!(" (pid {p})")).unwrap_or_default())]
    Held {
        /// The root.
        root: PathBuf,
        /// The holder's pid, as it wrote it.
        pid: Option<u32>,
    },
    /// The lock file could not be opened or locked.
    #[error("cannot lock {}: {error}", path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
}

/// Takes the root's lock without waiting, and writes this process's pid into it.
pub fn lock_root(root: &Path) -> Result<RootLock, LockError> {
    let path = root.join(LOCK_FILE);
    let io = |error| LockError::Io {
        path: path.clone(),
        error,
    };
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(io)?;
    // SAFETY: flock on a file descriptor this function owns; no memory is involved.
    let locked = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if locked != 0 {
        let error = std::io::Error::last_os_error();
        if error.raw_os_error() == Some(libc::EWOULDBLOCK) {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            return Err(LockError::Held {
                root: root.to_path_buf(),
                pid: text.trim().parse().ok(),
            });
        }
        return Err(io(error));
    }
    file.set_len(0).map_err(io)?;
    file.rewind().map_err(io)?;
    writeln!(file, "{}", std::process::id()).map_err(io)?;
    Ok(RootLock { _file: file })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_on_the_root_is_refused_until_the_first_goes() {
        let dir = tempfile::tempdir().unwrap();
        let first = lock_root(dir.path()).unwrap();
        let e = lock_root(dir.path()).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{} is served by another cleave (pid {})",
                dir.path().display(),
                std::process::id()
            )
        );
        drop(first);
        assert!(lock_root(dir.path()).is_ok());
    }
}
