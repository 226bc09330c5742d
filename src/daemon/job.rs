//! One job's life: claimed from the inbox into `work/<id>/`, computed there, published
//! into `outbox/` by one rename, the original moved to `done/` (or `failed/` with the
//! reason), the work folder removed.
//!
//! A work folder holds the input under its own name, `out/` while a result is being
//! built, and the marker `.published` once the result has been handed over. Each step
//! is a rename, and [`recover`] reads from what is there which step a crash interrupted:
//!
//! The pipeline builds (and slices) the result under a hidden name in `out/` and
//! renames it to `out/<model>/` once complete, so a complete result is a sliced one.
//! An infeasible result is never published: it goes to `failed/` beside its input.
//!
//! | in `work/<id>/`                     | meaning                     | on restart         |
//! |-------------------------------------|-----------------------------|--------------------|
//! | input, no complete result in `out/` | computing (or not started)  | redo               |
//! | input, `out/<model>/` complete      | computed, not yet published | publish, finish    |
//! | … but its record says infeasible    | computed, not yet failed    | redo (fails again) |
//! | `.published`, `out/` empty          | published                   | finish             |
//! | nothing of the above                | nothing left to do          | remove the folder  |

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use super::claim::{Job, claim, claim_into, reject};
use super::claim::{claimed_folders, crash_point, file_failure};
use super::folders::{FolderError, Folders, at, free_name, move_into, write_atomic};
use crate::pipeline::Progress;
use crate::pipeline::{self, Event, PipelineError, Request, SliceOutcome, SliceWith, Source};
use crate::report::Record;
use crate::settings::Config;

/// The marker left once a result is in the outbox.
const PUBLISHED: &str = ".published";
/// The folder a result is built in.
const OUT: &str = "out";
/// The marker left once the result's prints are queued for the printer.
const QUEUED: &str = ".queued";

/// Where a job's result is built: `out/<result name>/` in its work folder.
fn built(job: &Job) -> PathBuf {
    job.dir.join(OUT).join(job.result_name())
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
    /// A 3MF that places several separate models: each is now a file of its own in
    /// the inbox, to be taken as a job of its own; the original is in `done/`.
    Split {
        /// The files written to the inbox, in build order.
        models: Vec<String>,
        /// Where the original went.
        original: PathBuf,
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
    pub slicing: SliceOutcome,
    /// Prints queued for the printer (`auto_print`), in order.
    pub prints: Vec<Job>,
}

/// Why a job could not be brought to its end; it stays in `work/`.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// The disk is full. Nothing is wrong with the input: the job is worth running
    /// again once space is freed.
    #[error("out of disk space: {0}")]
    OutOfSpace(String),
    /// The daemon's own folders failed (permissions, a vanished folder). `cause` is the
    /// job's own failure that was being recorded when it happened, if any.
    #[error("{error}{}", cause.as_ref().map(|c| format!(" (while recording why it failed: {c})")).unwrap_or_default())]
    Folder {
        /// What failed.
        error: FolderError,
        /// The job's own failure, which the failure note was to say.
        cause: Option<String>,
    },
}

impl From<FolderError> for JobError {
    fn from(error: FolderError) -> Self {
        if crate::pipeline::is_out_of_space(&error.error) {
            JobError::OutOfSpace(error.to_string())
        } else {
            JobError::Folder { error, cause: None }
        }
    }
}

/// Runs a claimed job to its end: the result in the outbox, or the input in `failed/`
/// (with the attempted result beside it when the pieces do not fit the printer).
///
/// `Err` means the job could not be ended (a full disk, the daemon's own folders
/// failing): it stays in `work/`, whole, to be run again.
pub fn run(
    folders: &Folders,
    job: &Job,
    config: &Config,
    progress: &mut dyn FnMut(Progress),
) -> Result<Outcome, JobError> {
    let start = Instant::now();
    crash_point("claimed");
    let out = job.dir.join(OUT);
    for leftover in [out.clone(), job.dir.join(QUEUED)] {
        let removed = if leftover.is_dir() {
            std::fs::remove_dir_all(&leftover)
        } else if leftover.exists() {
            std::fs::remove_file(&leftover)
        } else {
            Ok(())
        };
        removed.map_err(at(&leftover))?;
    }
    if let Some(models) = split_into_inbox(folders, job, config)? {
        let original = finish(folders, job)?;
        return Ok(Outcome::Split { models, original });
    }
    let name = job.result_name();
    let input = job.input();
    let published = build(config, Source::File(&input), &out, &name, progress);
    crash_point("computed");
    let published = match published {
        Ok(published) => published,
        Err(e) if e.is_out_of_space() => return Err(JobError::OutOfSpace(e.to_string())),
        Err(PipelineError::Infeasible { dir, reason }) => {
            let reason = reason.to_string();
            let moved_to = fail_with_result(folders, job, &reason, Some(&dir))?;
            return Ok(Outcome::Failed { reason, moved_to });
        }
        Err(e) => {
            let reason = e.to_string();
            let moved_to = fail(folders, job, &reason)?;
            return Ok(Outcome::Failed { reason, moved_to });
        }
    };
    let prints = match (&published.slicing, config.auto_print()) {
        (SliceOutcome::Done(sliced), true) => queue_prints(folders, job, &sliced.prints())?,
        _ => Vec::new(),
    };
    crash_point("queued");
    let (result, original) = publish(folders, job)?;
    let d = &published.decomposition;
    Ok(Outcome::Done(Done {
        result,
        original,
        pieces: d.pieces.len(),
        cuts: d.cuts.len(),
        overhang_before_mm2: d.source.overhang_best_pose_mm2,
        overhang_after_mm2: d.overhang_mm2,
        seconds: start.elapsed().as_secs_f64(),
        slicing: published.slicing,
        prints,
    }))
}

/// Runs the pipeline as the daemon does for every job: the config's search, limits
/// and repair, sliced with its slicer if it has one (a failing slicer keeps the
/// result), an earlier half-built result in `out` replaced; search progress reported.
pub(super) fn build(
    config: &Config,
    source: Source<'_>,
    out: &Path,
    name: &str,
    progress: &mut dyn FnMut(Progress),
) -> Result<pipeline::Published, PipelineError> {
    let slicer = config
        .slicer
        .as_ref()
        .map(|s| (s.slicer(config.search.build_volume_mm), s.options()));
    let request = Request {
        source,
        out,
        name,
        configure: &|bytes| config.decompose_config(bytes),
        slicing: slicer.as_ref().map(|(slicer, options)| SliceWith {
            slicer,
            options,
            required: false,
        }),
        replace: true,
        max_input_bytes: config.max_input_bytes(),
        repair: config.repair_mode(),
    };
    pipeline::run(&request, &mut |e| {
        if let Event::Search(p) = e {
            progress(p)
        }
    })
}

/// Why a job whose computation panicked failed: a bug in cleave, not the user's file,
/// which another attempt would not change.
pub(crate) fn internal_error(panic: Box<dyn std::any::Any + Send>) -> String {
    let what = panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_default();
    format!("internal error in cleave ({what}); please report it with this file")
}

/// Writes each model of a 3MF that places several into the inbox as
/// `<file>-<object>.3mf`, and returns their names; `None` for an input that holds one
/// model, or that cannot be read or split (the pipeline then says why).
///
/// A file already there is left as it is, so a job redone after a crash writes only
/// what is missing.
fn split_into_inbox(
    folders: &Folders,
    job: &Job,
    config: &Config,
) -> Result<Option<Vec<String>>, JobError> {
    let input = job.input();
    if !crate::input::is_package(&input) {
        return Ok(None);
    }
    let split = crate::input::read_bytes(&input, config.max_input_bytes())
        .ok()
        .and_then(|bytes| crate::input::split_models(&bytes, &job.name).ok().flatten());
    let Some(models) = split else {
        return Ok(None);
    };
    let mut names = Vec::with_capacity(models.len());
    for model in models {
        let name = crate::names::split_model_file(&job.model(), &model.name);
        let path = folders.inbox.join(&name);
        if !path.exists() {
            crate::atomic::write_with(&path, |f| f.write_all(&model.bytes)).map_err(at(&path))?;
        }
        names.push(name);
    }
    crash_point("split");
    Ok(Some(names))
}

/// Ends a claimed job as failed: the input to `failed/` beside its reason, the work
/// folder removed. Returns where the input went.
pub fn fail(folders: &Folders, job: &Job, reason: &str) -> Result<PathBuf, JobError> {
    fail_with_result(folders, job, reason, None)
}

/// [`fail`], with the attempted result kept beside the input as `<name>.result/`.
fn fail_with_result(
    folders: &Folders,
    job: &Job,
    reason: &str,
    result: Option<&Path>,
) -> Result<PathBuf, JobError> {
    let noted = |error: FolderError| match JobError::from(error) {
        JobError::Folder { error, .. } => JobError::Folder {
            error,
            cause: Some(reason.to_owned()),
        },
        full => full,
    };
    let moved_to = file_failure(folders, &job.input(), &job.name, reason).map_err(noted)?;
    crash_point("failed");
    if let Some(result) = result.filter(|r| r.is_dir()) {
        let mut kept = moved_to.clone().into_os_string();
        kept.push(".result");
        let kept = PathBuf::from(kept);
        std::fs::rename(result, &kept)
            .map_err(at(result))
            .map_err(noted)?;
    }
    remove_work(job).map_err(noted)?;
    Ok(moved_to)
}

/// Queues a copy of each print of the computed result for the printer, before the
/// result is published: `print/<job id>-NN/`, so doing it again after a crash finds
/// what was already queued instead of queueing it twice. The marker [`QUEUED`] says
/// it is done. The result keeps its G-code whatever the queue does with its copies.
fn queue_prints(folders: &Folders, job: &Job, prints: &[String]) -> Result<Vec<Job>, FolderError> {
    let built = built(job);
    let marker = job.dir.join(QUEUED);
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
            // Before the file: only printers with `auto_print` take it.
            super::printq::mark_from_model(&dir)?;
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
    let built = built(job);
    let marker = job.dir.join(PUBLISHED);
    // The marker first: once the rename below happened, it is what says so.
    let name = free_name(&folders.outbox, &job.result_name());
    write_atomic(&marker, name.as_bytes())?;
    crash_point("marked");
    let result = folders.outbox.join(&name);
    std::fs::rename(&built, &result).map_err(at(&built))?;
    crash_point("published");
    let original = finish(folders, job)?;
    Ok((result, original))
}

/// Moves the original to `done/` and removes the work folder.
pub fn finish(folders: &Folders, job: &Job) -> Result<PathBuf, FolderError> {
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
        let built = built(&job);
        // An infeasible result is never published: running it again fails it properly.
        if !job.name.is_empty() && is_complete(&built) && !published && is_feasible(&built) {
            if auto_print {
                queue_prints(folders, &job, &recorded_prints(&built))?;
            }
            publish(folders, &job)?;
            recovered.push(Recovered::Finished(job));
        } else if published {
            if is_complete(&built) {
                // Crashed between the marker and the rename: the rename is still to do.
                let name = std::fs::read_to_string(job.dir.join(PUBLISHED)).unwrap_or_default();
                let name = if name.is_empty() || folders.outbox.join(&name).exists() {
                    free_name(&folders.outbox, &job.result_name())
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

/// A result folder the pipeline finished: it renames the folder into place only when
/// complete, so existing with its record means complete.
fn is_complete(dir: &Path) -> bool {
    dir.join("assembly.json").is_file()
}

/// Whether a complete result's record says its pieces keep every constraint.
fn is_feasible(dir: &Path) -> bool {
    Record::read(dir).is_ok_and(|r| r.feasible)
}

/// The G-code a complete result's record says to print, in order (none when its
/// record cannot be read: nothing was sliced that could be printed).
fn recorded_prints(dir: &Path) -> Vec<String> {
    Record::read(dir)
        .map(|r| r.prints().into_iter().map(str::to_owned).collect())
        .unwrap_or_default()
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
        // Computing: the input and a half-built result under its hidden name.
        let computing = f.work.join("1-1-0");
        std::fs::create_dir_all(computing.join("out/.m.1-0.partial/gcode")).unwrap();
        std::fs::write(computing.join("out/.m.1-0.partial/assembly.json"), b"{}").unwrap();
        std::fs::write(computing.join("m.stl"), b"x").unwrap();
        // Computed: a complete result not yet published.
        let computed = f.work.join("1-1-1");
        std::fs::create_dir_all(computed.join("out/n")).unwrap();
        crate::report::tests::sliced_record(&[])
            .write(&computed.join("out/n"))
            .unwrap();
        std::fs::write(computed.join("n.stl"), b"y").unwrap();
        // Published, the original not yet moved.
        let published = f.work.join("1-1-2");
        std::fs::create_dir_all(published.join("out")).unwrap();
        std::fs::write(published.join(PUBLISHED), b"p").unwrap();
        std::fs::write(published.join("p.stl"), b"z").unwrap();
        std::fs::create_dir_all(f.outbox.join("p")).unwrap();
        // Claimed into a folder, crashed before the rename.
        std::fs::create_dir_all(f.work.join("1-1-3")).unwrap();
        // Computed, but its pieces do not fit: never published, run again to fail.
        let infeasible = f.work.join("1-1-4");
        let mut record = crate::report::tests::sliced_record(&[]);
        record.feasible = false;
        std::fs::create_dir_all(infeasible.join("out/q")).unwrap();
        record.write(&infeasible.join("out/q")).unwrap();
        std::fs::write(infeasible.join("q.stl"), b"w").unwrap();

        let r = recover(&f, false).unwrap();
        assert!(matches!(&r[0], Recovered::Redo(j) if j.name == "m.stl"));
        assert!(matches!(&r[1], Recovered::Finished(j) if j.name == "n.stl"));
        assert!(matches!(&r[2], Recovered::Finished(j) if j.name == "p.stl"));
        assert!(matches!(&r[3], Recovered::Removed(_)));
        assert!(matches!(&r[4], Recovered::Redo(j) if j.name == "q.stl"));
        assert_eq!(names(&f.outbox), vec!["n", "p"]);
        assert_eq!(names(&f.done), vec!["n.stl", "p.stl"]);
        assert_eq!(names(&f.work), vec!["1-1-0", "1-1-4"]);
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
        // Marked as a model's plate, which only `auto_print` printers take.
        assert_eq!(
            names(&f.print.join("1-1-000007-02")),
            [".plate", "m-plate-2.gcode"]
        );
        assert_eq!(
            std::fs::read_to_string(f.print.join("1-1-000007-02/m-plate-2.gcode")).unwrap(),
            "G1 X2\n"
        );
        assert_eq!(names(&f.outbox), ["m"]);
        assert!(names(&f.work).is_empty());
    }
}
