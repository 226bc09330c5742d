//! `status.json`: what the daemon is doing, for a print-farm script or a person.

use std::collections::VecDeque;
use std::path::Path;

use serde::Serialize;

use super::claim::unix_now;
use super::folders::{FolderError, write_atomic};
use super::job::Done;
use crate::pipeline::Progress;

/// Finished and failed jobs kept in the file (the logs keep all).
const HISTORY: usize = 100;

/// The whole status file.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Status {
    /// Process id of the daemon writing it.
    pub pid: u32,
    /// Unix time it started (s).
    pub started_unix_s: u64,
    /// Unix time of this snapshot (s).
    pub updated_unix_s: u64,
    /// `running`, or `stopped` once it has stopped (after SIGTERM).
    pub state: &'static str,
    /// Whether it is still taking files (false once it is stopping).
    pub accepting: bool,
    /// Files waiting: in the inbox until complete, or claimed and waiting for a worker.
    pub queued: Vec<Queued>,
    /// Jobs being computed.
    pub running: Vec<Running>,
    /// Jobs kept in `work/` that could not be ended: waiting for disk space, waiting
    /// for a retry, or parked after their last attempt (with the reason).
    pub set_aside: Vec<SetAside>,
    /// Once stopped: the jobs left in `work/`, which the next start runs again.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub redo_on_start: Vec<Queued>,
    /// The most recent finished jobs, newest first.
    pub done: VecDeque<Finished>,
    /// The most recent failed inputs, newest first.
    pub failed: VecDeque<Failed>,
    /// Totals since start.
    pub totals: Totals,
    /// The farm's printers, in the configuration's order (none without a printer).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub printers: Vec<PrinterStatus>,
    /// The print queue, when there are printers.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prints: Option<PrintsStatus>,
    /// The shared queue, with `[queue]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queue: Option<QueueStatus>,
}

/// The shared queue's part of `status.json`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct QueueStatus {
    /// This daemon's name as a worker.
    pub worker: String,
    /// Whether the database answered the last call.
    pub connected: bool,
    /// Why not, in one line.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Inputs taken here that wait for the database to take them, oldest first.
    pub submitting: Vec<String>,
    /// The jobs of every worker, by state, and every lease held.
    #[serde(flatten)]
    pub jobs: crate::queue::Overview,
}

/// One printer of the farm, as `status.json` shows it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PrinterStatus {
    /// Its name.
    pub name: String,
    /// `serial`, `octoprint` or `moonraker`.
    pub kind: &'static str,
    /// Its port or host address.
    pub address: String,
    /// `idle`, `printing`, `waiting for the bed to be cleared`, `offline` or `error`.
    pub state: &'static str,
    /// Why it is offline or in error, in one line.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The file it is printing.
    pub job: Option<String>,
    /// How much of it is done, from 0 to 1, when known.
    #[serde(serialize_with = "thousandths_opt")]
    pub progress: Option<f64>,
    /// Serial: lines acknowledged of the job's lines.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lines: Option<(usize, usize)>,
    /// The build volume it takes plates up to (mm).
    pub build_volume_mm: [f64; 3],
}

impl PrinterStatus {
    /// No plate on it any more.
    pub fn clear_job(&mut self) {
        self.job = None;
        self.progress = None;
        self.lines = None;
    }
}

/// The print queue's part of `status.json`: plates waiting and how prints ended.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PrintsStatus {
    /// Files waiting for a printer, in order.
    pub queued: Vec<String>,
    /// Finished prints, newest first.
    pub done: VecDeque<Printed>,
    /// Failed prints, newest first.
    pub failed: VecDeque<PrintFailed>,
}

/// A finished print.
#[derive(Clone, Debug, Serialize)]
pub struct Printed {
    /// The file.
    pub file: String,
    /// The printer it ran on.
    pub printer: String,
    /// Serial: lines acknowledged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lines: Option<usize>,
    /// Seconds it took.
    #[serde(serialize_with = "hundredths")]
    pub seconds: f64,
}

/// A failed print.
#[derive(Clone, Debug, Serialize)]
pub struct PrintFailed {
    /// The file.
    pub file: String,
    /// The printer it was sent to, if it got that far.
    pub printer: Option<String>,
    /// Why.
    pub reason: String,
}

/// A file not yet running.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Queued {
    /// The file's name.
    pub file: String,
    /// `"arriving"` (in the inbox, waiting to be complete) or `"claimed"`.
    pub state: &'static str,
    /// Why it waits, when it waits for something other than its turn.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// A job kept in `work/` that could not be ended.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SetAside {
    /// Job id (its folder in `work/`).
    pub job: String,
    /// The file's name.
    pub file: String,
    /// `"waiting for disk space"`, `"retrying"` or `"parked"` (not tried again before
    /// the next start).
    pub state: &'static str,
    /// Why.
    pub reason: String,
}

/// A job being computed.
#[derive(Clone, Debug, Serialize)]
pub struct Running {
    /// Job id (its folder in `work/`).
    pub job: String,
    /// The file's name.
    pub file: String,
    /// Unix time it started (s).
    pub started_unix_s: u64,
    /// Search generations done, of how many planned.
    pub generation: usize,
    /// Planned generations (an upper bound for CMA-ES).
    pub planned: usize,
    /// Fitness evaluations so far.
    pub evaluations: u64,
    /// Least overhang found so far (mm²).
    #[serde(serialize_with = "tenths_opt")]
    pub best_overhang_mm2: Option<f64>,
}

/// A finished job.
#[derive(Clone, Debug, Serialize)]
pub struct Finished {
    /// The file's name.
    pub file: String,
    /// The result folder.
    pub result: String,
    /// Its name in the outbox (`/outbox/NAME/` on the status page).
    pub folder: String,
    /// Pieces.
    pub pieces: usize,
    /// Cuts.
    pub cuts: usize,
    /// Overhang of the uncut model in its best pose (mm²).
    #[serde(serialize_with = "tenths")]
    pub overhang_before_mm2: f64,
    /// Overhang of the pieces (mm²).
    #[serde(serialize_with = "tenths")]
    pub overhang_after_mm2: f64,
    /// Seconds it took.
    #[serde(serialize_with = "hundredths")]
    pub seconds: f64,
    /// `off`, `ok`, or `failed (reason)`.
    pub sliced: String,
    /// The support the slicer says the cut saves (% of the original's), when verified.
    #[serde(skip_serializing_if = "Option::is_none", serialize_with = "tenths_opt")]
    pub support_saving_pct: Option<f64>,
    /// G-code queued for the printers (`auto_print`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub queued_for_printer: Vec<String>,
}

/// A failed input.
#[derive(Clone, Debug, Serialize)]
pub struct Failed {
    /// The file's name.
    pub file: String,
    /// Why.
    pub reason: String,
    /// Where it went.
    pub moved_to: String,
}

/// Counts since the daemon started.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Totals {
    /// Jobs finished.
    pub done: u64,
    /// Inputs failed.
    pub failed: u64,
}

/// Figures in the file carry the digits they mean: areas to 0.1 mm², times to 0.01 s.
fn rounded(x: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    let v = (x * k).round() / k;
    if v == 0.0 { 0.0 } else { v }
}

fn tenths<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(rounded(*x, 1))
}

fn tenths_opt<S: serde::Serializer>(x: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match x {
        Some(x) => s.serialize_some(&rounded(*x, 1)),
        None => s.serialize_none(),
    }
}

fn thousandths_opt<S: serde::Serializer>(x: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match x {
        Some(x) => s.serialize_some(&rounded(*x, 3)),
        None => s.serialize_none(),
    }
}

fn hundredths<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(rounded(*x, 2))
}

impl Status {
    /// A fresh status for this process.
    pub fn new() -> Status {
        Status {
            pid: std::process::id(),
            started_unix_s: unix_now(),
            state: "running",
            accepting: true,
            ..Status::default()
        }
    }

    /// A job started.
    pub fn start(&mut self, job: &str, file: &str) {
        self.running.push(Running {
            job: job.to_owned(),
            file: file.to_owned(),
            started_unix_s: unix_now(),
            generation: 0,
            planned: 0,
            evaluations: 0,
            best_overhang_mm2: None,
        });
    }

    /// A running job made progress.
    pub fn progress(&mut self, job: &str, p: &Progress) {
        if let Some(r) = self.running.iter_mut().find(|r| r.job == job) {
            r.generation = p.generation;
            r.planned = p.planned;
            r.evaluations = p.evaluations;
            r.best_overhang_mm2 = p.best_overhang_mm2;
        }
    }

    /// A job ended or was set aside: it is no longer running, nor set aside from an
    /// earlier attempt.
    pub fn forget(&mut self, job: &str) {
        self.running.retain(|r| r.job != job);
        self.set_aside.retain(|r| r.job != job);
    }

    /// A job finished.
    pub fn finish(&mut self, job: &str, file: &str, done: &Done) {
        self.forget(job);
        self.done.push_front(Finished {
            file: file.to_owned(),
            result: done.result.display().to_string(),
            folder: done
                .result
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            pieces: done.pieces,
            cuts: done.cuts,
            overhang_before_mm2: done.overhang_before_mm2,
            overhang_after_mm2: done.overhang_after_mm2,
            seconds: done.seconds,
            sliced: done.slicing.summary(),
            support_saving_pct: match &done.slicing {
                crate::pipeline::SliceOutcome::Done(sliced) => {
                    sliced.saving().map(|s| s.saving_pct)
                }
                _ => None,
            },
            queued_for_printer: done.prints.iter().map(|j| j.name.clone()).collect(),
        });
        self.done.truncate(HISTORY);
        self.totals.done += 1;
    }

    /// A job's file was split into one file per model, which run as jobs of their own.
    pub fn split(&mut self, job: &str) {
        self.forget(job);
    }

    /// A job could not be ended and stays in `work/` (see [`SetAside`]).
    pub fn set_aside(&mut self, job: &str, file: &str, state: &'static str, reason: &str) {
        self.forget(job);
        self.set_aside.push(SetAside {
            job: job.to_owned(),
            file: file.to_owned(),
            state,
            reason: reason.to_owned(),
        });
    }

    /// An input failed (a job, or a file rejected from the inbox).
    pub fn fail(&mut self, job: Option<&str>, file: &str, reason: &str, moved_to: &Path) {
        if let Some(job) = job {
            self.forget(job);
        }
        self.failed.push_front(Failed {
            file: file.to_owned(),
            reason: reason.to_owned(),
            moved_to: moved_to.display().to_string(),
        });
        self.failed.truncate(HISTORY);
        self.totals.failed += 1;
    }

    /// The printer named `name`, as the farm listed it at start.
    pub fn printer(&mut self, name: &str) -> Option<&mut PrinterStatus> {
        self.printers.iter_mut().find(|p| p.name == name)
    }

    /// A print finished.
    pub fn printed(&mut self, printed: Printed) {
        let prints = self.prints.get_or_insert_with(PrintsStatus::default);
        prints.done.push_front(printed);
        prints.done.truncate(HISTORY);
    }

    /// A print failed, or a file could not be printed at all.
    pub fn print_failed(&mut self, failed: PrintFailed) {
        let prints = self.prints.get_or_insert_with(PrintsStatus::default);
        prints.failed.push_front(failed);
        prints.failed.truncate(HISTORY);
    }

    /// Writes the snapshot atomically.
    pub fn write(&mut self, path: &Path) -> Result<(), FolderError> {
        self.updated_unix_s = unix_now();
        let text = serde_json::to_string_pretty(self).unwrap_or_default() + "\n";
        write_atomic(path, text.as_bytes())
    }
}
