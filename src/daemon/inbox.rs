//! What in the inbox is ready to take: complete files, not ones still being written.
//!
//! Events from the file watcher only say "look again"; the decision is made here, from
//! what the folder holds, so a dropped event or a network share without events delays
//! a file by one rescan and never loses it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

/// What a name in the inbox is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A model to process (`.stl`, `.obj`, `.3mf`, any letter case).
    Model,
    /// G-code for the print queue (`.gcode`, `.gco`, any letter case).
    Gcode,
    /// Not ours: moved to `failed/` with the reason.
    Rejected,
    /// Hidden or still being written under a temporary name: left alone.
    Ignored,
}

/// Classifies a file name.
pub fn classify(name: &str) -> Kind {
    let lower = name.to_ascii_lowercase();
    let temporary = [".part", ".tmp", ".crdownload", ".partial", ".swp"];
    if name.starts_with('.')
        || name.starts_with('~')
        || temporary.iter().any(|t| lower.ends_with(t))
    {
        Kind::Ignored
    } else if crate::input::has_model_extension(name) {
        Kind::Model
    } else if (lower.ends_with(".gcode") && lower.len() > 6)
        || (lower.ends_with(".gco") && lower.len() > 4)
    {
        Kind::Gcode
    } else {
        Kind::Rejected
    }
}

/// One file's last seen size and modification time, and since when they held.
#[derive(Clone, Copy, Debug)]
struct Seen {
    len: u64,
    modified: Option<SystemTime>,
    since: Instant,
}

/// Tracks inbox files until each has kept its size and mtime for the settle interval.
#[derive(Debug)]
pub struct Settler {
    settle: Duration,
    seen: HashMap<PathBuf, Seen>,
}

impl Settler {
    /// A tracker that takes a file once it has been unchanged for `settle`.
    pub fn new(settle: Duration) -> Settler {
        Settler {
            settle,
            seen: HashMap::new(),
        }
    }

    /// Looks at every file in `inbox` once and returns those that are ready, sorted by
    /// name (oldest-looking first for names with timestamps); forgets files that went.
    pub fn poll(&mut self, inbox: &Path, now: Instant) -> Vec<(PathBuf, Kind)> {
        let Ok(entries) = std::fs::read_dir(inbox) else {
            return Vec::new();
        };
        let mut present = Vec::new();
        let mut ready = Vec::new();
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let kind = classify(&name);
            if kind == Kind::Ignored {
                continue;
            }
            // Folders dropped in the inbox are not jobs; symlinks are followed.
            let Ok(meta) = std::fs::metadata(entry.path()) else {
                continue;
            };
            if !meta.is_file() {
                continue;
            }
            let path = entry.path();
            present.push(path.clone());
            let (len, modified) = (meta.len(), meta.modified().ok());
            let seen = self.seen.entry(path.clone()).or_insert(Seen {
                len,
                modified,
                since: now,
            });
            if seen.len != len || seen.modified != modified {
                *seen = Seen {
                    len,
                    modified,
                    since: now,
                };
            } else if now.duration_since(seen.since) >= self.settle {
                ready.push((path, kind));
            }
        }
        self.seen.retain(|p, _| present.contains(p));
        ready.sort_by(|a, b| a.0.cmp(&b.0));
        ready
    }

    /// Forgets a file (it was taken).
    pub fn forget(&mut self, path: &Path) {
        self.seen.remove(path);
    }

    /// Files seen but not yet ready.
    pub fn waiting(&self) -> Vec<PathBuf> {
        let mut w: Vec<PathBuf> = self.seen.keys().cloned().collect();
        w.sort();
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_sorted_into_models_rejects_and_ignored() {
        for name in [
            "bunny.stl",
            "BUNNY.STL",
            "a.Stl",
            "x y.stl",
            "model.obj",
            "M.OBJ",
            "benchy.3mf",
            "B.3MF",
        ] {
            assert_eq!(classify(name), Kind::Model, "{name}");
        }
        for name in ["part.gcode", "PART.GCO"] {
            assert_eq!(classify(name), Kind::Gcode, "{name}");
        }
        for name in [
            "notes.txt",
            "3mf",
            "stl",
            "model.stl.zip",
            "README",
            "gcode",
        ] {
            assert_eq!(classify(name), Kind::Rejected, "{name}");
        }
        for name in [
            ".hidden.stl",
            "~lock.stl",
            "a.stl.part",
            "a.stl.tmp",
            "a.stl.crdownload",
            ".a.stl.partial",
        ] {
            assert_eq!(classify(name), Kind::Ignored, "{name}");
        }
    }

    #[test]
    fn a_file_is_ready_only_after_it_stops_changing() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a.stl");
        std::fs::write(&file, b"part one").unwrap();
        let mut s = Settler::new(Duration::from_secs(2));
        let t0 = Instant::now();
        assert!(s.poll(dir.path(), t0).is_empty());
        assert!(s.poll(dir.path(), t0 + Duration::from_secs(1)).is_empty());
        // It grows: the clock starts again.
        std::fs::write(&file, b"part one, part two").unwrap();
        assert!(
            s.poll(dir.path(), t0 + Duration::from_millis(2500))
                .is_empty()
        );
        assert!(s.poll(dir.path(), t0 + Duration::from_secs(4)).is_empty());
        let ready = s.poll(dir.path(), t0 + Duration::from_millis(4600));
        assert_eq!(ready, vec![(file.clone(), Kind::Model)]);
        s.forget(&file);
        std::fs::remove_file(&file).unwrap();
        assert!(s.poll(dir.path(), t0 + Duration::from_secs(10)).is_empty());
        assert!(s.waiting().is_empty());
    }
}
