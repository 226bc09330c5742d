//! One job's life: claimed from the inbox into `work/<id>/`, computed there, published
//! into `outbox/` by one rename, the original moved to `done/` (or `failed/` with the
//! reason), the work folder removed.
//!
//! A work folder holds the input under its own name, `out/` while a result is being
//! built, and the marker `.published` once the result has been handed over. Each step
//! is a rename, and [`recover`] reads from what is there which step a crash interrupted:
//!
//! With a slicer configured, the result is built and sliced in `stage/` and renamed
//! into `out/` once sliced, so a complete `out/<model>/` is always a sliced one.
//!
//! | in `work/<id>/`                     | meaning                     | on restart         |
//! |-------------------------------------|-----------------------------|--------------------|
//! | input, no complete result in `out/` | computing (or not started)  | redo               |
//! | input, `out/<model>/` complete      | computed, not yet published | publish, finish    |
//! | `.published`, `out/` empty          | published                   | finish             |
//! | nothing of the above                | nothing left to do          | remove the folder  |

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use super::config::Config;
use super::folders::{FolderError, Folders, at, free_name, move_into, write_atomic};
use crate::decompose::decompose;
use crate::mesh::{into_solid, parse_stl};
use crate::report::write_result;
use crate::search::Progress;

/// The marker left once a result is in the outbox.
const PUBLISHED: &str = ".published";
/// The folder a result is built in.
const OUT: &str = "out";
/// The folder a result is sliced in before it moves to [`OUT`].
const STAGE: &str = "stage";
/// The marker left once the result's prints are queued for the printer.
const QUEUED: &str = ".queued";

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
}

/// How a job ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// The result is in the outbox.
    Done(Done),
    /// The input is in `failed/` with its `.error.txt`.
    Failed {
        /// Why, in plain words.
        reason: String,
        /// Where the input went.
        moved_to: PathBuf,
    },
}

/// A finished job's facts, for the log and the status file.
#[derive(Clone, Debug, PartialEq)]
pub struct Done {
    /// The result folder in the outbox.
    pub result: PathBuf,
    /// Where the original went.
    pub original: PathBuf,
    /// Pieces.
    pub pieces: usize,
    /// Effective cuts.
    pub cuts: usize,
    /// The uncut model's overhang in its best pose (mm²).
    pub overhang_before_mm2: f64,
    /// The pieces' overhang (mm²).
    pub overhang_after_mm2: f64,
    /// Time the job took (s).
    pub seconds: f64,
    /// How slicing went.
    pub slicing: Slicing,
    /// Prints queued for the printer (`auto_print`), in order.
    pub prints: Vec<Job>,
}

/// How slicing a result went.
#[derive(Clone, Debug, PartialEq)]
pub enum Slicing {
    /// No slicer is configured.
    Off,
    /// Every piece (and plate) has its G-code.
    Sliced {
        /// The support saved, when verified.
        saving: Option<crate::slicing::SupportSaving>,
    },
    /// The slicer failed; the pieces are there without G-code.
    Failed(String),
}

impl Slicing {
    /// `off`, `ok` or `failed (reason)`, as the status file and the log say it.
    pub fn summary(&self) -> String {
        match self {
            Slicing::Off => "off".to_owned(),
            Slicing::Sliced { .. } => "ok".to_owned(),
            Slicing::Failed(reason) => format!("failed ({reason})"),
        }
    }
}

/// A fresh job id: time-ordered, unique within the root.
fn new_id() -> String {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let secs = super::status::unix_now();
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
    let target = free_name(&folders.failed, name);
    let text = format!(
        "{name} could not be processed:\n{reason}\n\n(cleave {}; the file itself is next to this note, unchanged.)\n",
        env!("CARGO_PKG_VERSION")
    );
    write_atomic(
        &folders.failed.join(format!("{target}.error.txt")),
        text.as_bytes(),
    )?;
    let to = folders.failed.join(&target);
    std::fs::rename(file, &to).map_err(at(file))?;
    Ok(to)
}

/// Runs a claimed job to its end: the result in the outbox, or the input in `failed/`.
///
/// `Err` means the daemon's own folders failed (disk full, permissions): the job stays
/// in `work/` and is tried again on the next start.
pub fn run(
    folders: &Folders,
    job: &Job,
    config: &Config,
    progress: &mut dyn FnMut(Progress),
) -> Result<Outcome, FolderError> {
    let start = Instant::now();
    for leftover in [job.dir.join(OUT), job.dir.join(STAGE)] {
        if leftover.exists() {
            std::fs::remove_dir_all(&leftover).map_err(at(&leftover))?;
        }
    }
    if job.dir.join(QUEUED).exists() {
        std::fs::remove_file(job.dir.join(QUEUED)).map_err(at(&job.dir))?;
    }
    match compute(job, config, progress) {
        Ok(mut done) => {
            if auto_print(config) {
                done.prints = queue_prints(folders, job)?;
            }
            (done.result, done.original) = publish(folders, job)?;
            done.seconds = start.elapsed().as_secs_f64();
            Ok(Outcome::Done(done))
        }
        Err(reason) => {
            let moved_to = fail(folders, job, &reason)?;
            Ok(Outcome::Failed { reason, moved_to })
        }
    }
}

/// Ends a claimed job as failed: the input to `failed/` beside its reason, the work
/// folder removed. Returns where the input went.
pub fn fail(folders: &Folders, job: &Job, reason: &str) -> Result<PathBuf, FolderError> {
    let moved_to = file_failure(folders, &job.input(), &job.name, reason)?;
    remove_work(job)?;
    Ok(moved_to)
}

/// Decomposes the input and writes the result into `out/<model>/`, sliced when a
/// slicer is configured; the reason on failure. The paths of the facts returned are
/// filled in by publishing.
fn compute(job: &Job, config: &Config, progress: &mut dyn FnMut(Progress)) -> Result<Done, String> {
    let out = job.dir.join(OUT);
    let stage = job.dir.join(STAGE);
    let input = job.input();
    let bytes = std::fs::read(&input).map_err(|e| format!("cannot read the file: {e}"))?;
    let decompose_config = config.decompose_config(&bytes);
    let file = parse_stl(&bytes).map_err(|e| format!("not a usable STL file: {e}"))?;
    let mesh = into_solid(file.mesh).map_err(|e| format!("not a solid: {e}"))?;
    let d = decompose(&mesh, &decompose_config, progress).map_err(|e| e.to_string())?;
    let model = job.model();
    let built = write_result(&stage, &model, &input, &d, &decompose_config, false)
        .map_err(|e| format!("cannot write the result: {e}"))?;
    let slicing = match &config.slicer {
        None => Slicing::Off,
        Some(settings) => slice(
            &built,
            &model,
            &d,
            &mesh,
            &decompose_config,
            config,
            settings,
        )?,
    };
    std::fs::create_dir_all(&out).map_err(|e| format!("cannot write the result: {e}"))?;
    std::fs::rename(&built, out.join(&model))
        .map_err(|e| format!("cannot write the result: {e}"))?;
    Ok(Done {
        result: PathBuf::new(),
        original: PathBuf::new(),
        pieces: d.pieces.len(),
        cuts: d.cuts.len(),
        overhang_before_mm2: d.source.overhang_best_pose_mm2,
        overhang_after_mm2: d.overhang_mm2,
        seconds: 0.0,
        slicing,
        prints: Vec::new(),
    })
}

/// Slices the result built in `dir` and records how it went in it. A slicer that
/// fails costs only the G-code: the result keeps its pieces and says why.
fn slice(
    dir: &Path,
    model: &str,
    d: &crate::decompose::Decomposition,
    mesh: &crate::mesh::Mesh,
    decompose_config: &crate::decompose::DecomposeConfig,
    config: &Config,
    settings: &super::config::SlicerSettings,
) -> Result<Slicing, String> {
    use crate::report::{piece_file, record_slicing};
    use crate::slicing::{Original, slice_result};
    let files: Vec<String> = (0..d.pieces.len()).map(|i| piece_file(model, i)).collect();
    let original = Original {
        mesh,
        pose: &decompose_config.objective.pose,
    };
    let slicer = settings.slicer(config.search.build_volume_mm);
    let outcome = slice_result(
        dir,
        model,
        &files,
        Some(original),
        &slicer,
        &settings.options(),
    )
    .map_err(|e| e.to_string());
    record_slicing(dir, outcome.as_ref().map_err(String::as_str))
        .map_err(|e| format!("cannot write the result: {e}"))?;
    Ok(match outcome {
        Ok(sliced) => Slicing::Sliced {
            saving: sliced.saving(),
        },
        Err(reason) => Slicing::Failed(reason),
    })
}

/// Whether sliced plates go to the printer on their own.
fn auto_print(config: &Config) -> bool {
    config.printer.as_ref().is_some_and(|p| p.auto_print)
}

/// Queues a copy of each print of the computed result for the printer, before the
/// result is published: `print/<job id>-NN/`, so doing it again after a crash finds
/// what was already queued instead of queueing it twice. The marker [`QUEUED`] says
/// it is done. The result keeps its G-code whatever the queue does with its copies.
fn queue_prints(folders: &Folders, job: &Job) -> Result<Vec<Job>, FolderError> {
    let built = job.dir.join(OUT).join(job.model());
    let marker = job.dir.join(QUEUED);
    // No readable record: nothing was sliced that could be printed.
    let record = crate::report::Record::read(&built).ok();
    let prints = record.as_ref().map(|r| r.prints()).unwrap_or_default();
    let mut queued = Vec::with_capacity(prints.len());
    for (k, file) in prints.iter().enumerate() {
        let id = format!("{}-{:02}", job.id, k + 1);
        let dir = folders.print.join(&id);
        let from = built.join(file);
        let name = from
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !marker.exists() && !dir.join(&name).exists() {
            // A folder without its file is one a crash interrupted: start it again.
            if dir.exists() {
                std::fs::remove_dir_all(&dir).map_err(at(&dir))?;
            }
            std::fs::create_dir(&dir).map_err(at(&dir))?;
            // Atomically: recovery takes a folder without a visible file for an empty one.
            crate::atomic::write_with(&dir.join(&name), |f| {
                std::io::copy(&mut std::fs::File::open(&from)?, f).map(|_| ())
            })
            .map_err(at(&from))?;
        }
        queued.push(Job { id, dir, name });
    }
    write_atomic(&marker, b"")?;
    Ok(queued)
}

/// Hands the computed result to the outbox and the original to `done/`; returns where
/// each went.
fn publish(folders: &Folders, job: &Job) -> Result<(PathBuf, PathBuf), FolderError> {
    let built = job.dir.join(OUT).join(job.model());
    let marker = job.dir.join(PUBLISHED);
    // The marker first: once the rename below happened, it is what says so.
    let name = free_name(&folders.outbox, &job.model());
    write_atomic(&marker, name.as_bytes())?;
    let result = folders.outbox.join(&name);
    std::fs::rename(&built, &result).map_err(at(&built))?;
    let original = finish(folders, job)?;
    Ok((result, original))
}

/// Moves the original to `done/` and removes the work folder.
fn finish(folders: &Folders, job: &Job) -> Result<PathBuf, FolderError> {
    let input = job.input();
    let original = if input.exists() {
        move_into(&input, &folders.done, &job.name)?
    } else {
        folders.done.join(&job.name)
    };
    remove_work(job)?;
    Ok(original)
}

fn remove_work(job: &Job) -> Result<(), FolderError> {
    std::fs::remove_dir_all(&job.dir).map_err(at(&job.dir))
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

/// What [`recover`] did with one work folder.
#[derive(Clone, Debug, PartialEq)]
pub enum Recovered {
    /// Its result was complete: now published, or already published and now finished.
    Finished(Job),
    /// It must run again.
    Redo(Job),
    /// It held nothing to do and was removed.
    Removed(PathBuf),
}

/// Looks at every folder left in `work/` by an earlier run and finishes what was
/// computed; returns the jobs to run again, oldest first.
///
/// With `auto_print`, a computed result's prints are queued (if a crash came before)
/// ahead of publishing it; the print queue's own recovery then finds them.
pub fn recover(folders: &Folders, auto_print: bool) -> Result<Vec<Recovered>, FolderError> {
    let mut recovered = Vec::new();
    for (dir, id, input) in claimed_folders(&folders.work)? {
        let published = dir.join(PUBLISHED).exists();
        let name = match input {
            Some(name) => name,
            None if published => String::new(),
            None => {
                std::fs::remove_dir_all(&dir).map_err(at(&dir))?;
                recovered.push(Recovered::Removed(dir));
                continue;
            }
        };
        let job = Job { id, dir, name };
        let built = job.dir.join(OUT).join(job.model());
        if !job.name.is_empty() && is_complete(&built) && !published {
            if auto_print {
                queue_prints(folders, &job)?;
            }
            publish(folders, &job)?;
            recovered.push(Recovered::Finished(job));
        } else if published {
            if is_complete(&built) {
                // Crashed between the marker and the rename: the rename is still to do.
                let name = std::fs::read_to_string(job.dir.join(PUBLISHED)).unwrap_or_default();
                let name = if name.is_empty() || folders.outbox.join(&name).exists() {
                    free_name(&folders.outbox, &job.model())
                } else {
                    name
                };
                std::fs::rename(&built, folders.outbox.join(name)).map_err(at(&built))?;
            }
            finish(folders, &job)?;
            recovered.push(Recovered::Finished(job));
        } else {
            recovered.push(Recovered::Redo(job));
        }
    }
    Ok(recovered)
}

/// A result folder that `write_result` finished: it renames the folder into place
/// only when complete, so existing with its record means complete.
fn is_complete(dir: &Path) -> bool {
    dir.join("assembly.json").is_file()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folders() -> (tempfile::TempDir, Folders) {
        let dir = tempfile::tempdir().unwrap();
        let f = Folders::new(dir.path());
        f.create().unwrap();
        (dir, f)
    }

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
    fn a_claimed_file_moves_into_its_own_work_folder() {
        let (_d, f) = folders();
        std::fs::write(f.inbox.join("a.stl"), b"x").unwrap();
        let job = claim(&f, &f.inbox.join("a.stl")).unwrap();
        assert!(names(&f.inbox).is_empty());
        assert_eq!(std::fs::read(job.input()).unwrap(), b"x");
        assert_eq!(job.model(), "a");
        assert!(claim(&f, &f.inbox.join("gone.stl")).is_err());
        assert_eq!(
            names(&f.work),
            vec![job.id.clone()],
            "no empty folder left by a failed claim"
        );
    }

    #[test]
    fn a_broken_file_ends_in_failed_with_its_reason() {
        let (_d, f) = folders();
        std::fs::write(f.inbox.join("bad.stl"), b"solid x\nfacet nonsense\n").unwrap();
        let job = claim(&f, &f.inbox.join("bad.stl")).unwrap();
        let outcome = run(&f, &job, &Config::default(), &mut |_| {}).unwrap();
        let Outcome::Failed { reason, moved_to } = outcome else {
            panic!("{outcome:?}")
        };
        assert_eq!(moved_to, f.failed.join("bad.stl"));
        let note = std::fs::read_to_string(f.failed.join("bad.stl.error.txt")).unwrap();
        assert!(note.contains(&reason) && reason.contains("STL"), "{note}");
        assert!(names(&f.work).is_empty());
        assert!(names(&f.outbox).is_empty());
    }

    #[test]
    fn recovery_finishes_what_was_computed_and_redoes_the_rest() {
        let (_d, f) = folders();
        // Computing: the input and a half-built result, one built but still slicing.
        let computing = f.work.join("1-1-0");
        std::fs::create_dir_all(computing.join("out/.m.partial-1")).unwrap();
        std::fs::create_dir_all(computing.join("stage/m/.gcode.partial-1")).unwrap();
        std::fs::write(computing.join("stage/m/assembly.json"), b"{}").unwrap();
        std::fs::write(computing.join("m.stl"), b"x").unwrap();
        // Computed: a complete result not yet published.
        let computed = f.work.join("1-1-1");
        std::fs::create_dir_all(computed.join("out/n")).unwrap();
        std::fs::write(computed.join("out/n/assembly.json"), b"{}").unwrap();
        std::fs::write(computed.join("n.stl"), b"y").unwrap();
        // Published, the original not yet moved.
        let published = f.work.join("1-1-2");
        std::fs::create_dir_all(published.join("out")).unwrap();
        std::fs::write(published.join(PUBLISHED), b"p").unwrap();
        std::fs::write(published.join("p.stl"), b"z").unwrap();
        std::fs::create_dir_all(f.outbox.join("p")).unwrap();
        // Claimed into a folder, crashed before the rename.
        std::fs::create_dir_all(f.work.join("1-1-3")).unwrap();

        let r = recover(&f, false).unwrap();
        assert!(matches!(&r[0], Recovered::Redo(j) if j.name == "m.stl"));
        assert!(matches!(&r[1], Recovered::Finished(j) if j.name == "n.stl"));
        assert!(matches!(&r[2], Recovered::Finished(j) if j.name == "p.stl"));
        assert!(matches!(&r[3], Recovered::Removed(_)));
        assert_eq!(names(&f.outbox), vec!["n", "p"]);
        assert_eq!(names(&f.done), vec!["n.stl", "p.stl"]);
        assert_eq!(names(&f.work), vec!["1-1-0"]);
    }

    #[test]
    fn recovery_queues_the_plates_a_crash_kept_from_the_printer_once() {
        let (_d, f) = folders();
        let job = f.work.join("1-1-000007");
        let built = job.join("out/m");
        std::fs::create_dir_all(built.join("gcode")).unwrap();
        std::fs::write(job.join("m.stl"), b"x").unwrap();
        for k in 1..=2 {
            std::fs::write(
                built.join(format!("gcode/m-plate-{k}.gcode")),
                format!("G1 X{k}\n"),
            )
            .unwrap();
        }
        crate::report::tests::sliced_record(&["gcode/m-plate-1.gcode", "gcode/m-plate-2.gcode"])
            .write(&built)
            .unwrap();
        // The crash came while the second plate was being copied.
        std::fs::create_dir_all(f.print.join("1-1-000007-01")).unwrap();
        std::fs::write(f.print.join("1-1-000007-01/m-plate-1.gcode"), b"G1 X1\n").unwrap();
        std::fs::create_dir_all(f.print.join("1-1-000007-02")).unwrap();
        std::fs::write(
            f.print.join("1-1-000007-02/.m-plate-2.gcode.partial"),
            b"G1",
        )
        .unwrap();

        let r = recover(&f, true).unwrap();
        assert!(matches!(&r[0], Recovered::Finished(j) if j.name == "m.stl"));
        assert_eq!(names(&f.print), ["1-1-000007-01", "1-1-000007-02"]);
        assert_eq!(names(&f.print.join("1-1-000007-01")), ["m-plate-1.gcode"]);
        assert_eq!(names(&f.print.join("1-1-000007-02")), ["m-plate-2.gcode"]);
        assert_eq!(
            std::fs::read_to_string(f.print.join("1-1-000007-02/m-plate-2.gcode")).unwrap(),
            "G1 X2\n"
        );
        assert_eq!(names(&f.outbox), ["m"]);
        assert!(names(&f.work).is_empty());
    }
}
