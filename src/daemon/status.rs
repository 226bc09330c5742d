//! `status.json`: what the daemon is doing, for a print-farm script or a person.

use std::collections::VecDeque;
use std::path::Path;

use serde::Serialize;

use super::folders::{FolderError, write_atomic};
use super::job::Done;
use crate::search::Progress;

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
    /// Whether it is still taking files (false once it is stopping).
    pub accepting: bool,
    /// Files waiting: in the inbox until complete, or claimed and waiting for a worker.
    pub queued: Vec<Queued>,
    /// Jobs being computed.
    pub running: Vec<Running>,
    /// The most recent finished jobs, newest first.
    pub done: VecDeque<Finished>,
    /// The most recent failed inputs, newest first.
    pub failed: VecDeque<Failed>,
    /// Totals since start.
    pub totals: Totals,
    /// The print queue, when a printer is configured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub printer: Option<super::printq::PrinterStatus>,
}

/// A file not yet running.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Queued {
    /// The file's name.
    pub file: String,
    /// `"arriving"` (in the inbox, waiting to be complete) or `"claimed"`.
    pub state: &'static str,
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
    pub best_overhang_mm2: Option<f64>,
}

/// A finished job.
#[derive(Clone, Debug, Serialize)]
pub struct Finished {
    /// The file's name.
    pub file: String,
    /// The result folder.
    pub result: String,
    /// Pieces.
    pub pieces: usize,
    /// Cuts.
    pub cuts: usize,
    /// Overhang of the uncut model in its best pose (mm²).
    pub overhang_before_mm2: f64,
    /// Overhang of the pieces (mm²).
    pub overhang_after_mm2: f64,
    /// Seconds it took.
    pub seconds: f64,
    /// `off`, `ok`, or `failed (reason)`.
    pub sliced: String,
    /// The support the slicer says the cut saves (% of the original's), when verified.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub support_saving_pct: Option<f64>,
    /// G-code queued for the printer (`auto_print`).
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

/// Seconds since the Unix epoch.
pub fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

impl Status {
    /// A fresh status for this process.
    pub fn new() -> Status {
        Status {
            pid: std::process::id(),
            started_unix_s: unix_now(),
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

    /// A job finished.
    pub fn finish(&mut self, job: &str, file: &str, done: &Done) {
        self.running.retain(|r| r.job != job);
        self.done.push_front(Finished {
            file: file.to_owned(),
            result: done.result.display().to_string(),
            pieces: done.pieces,
            cuts: done.cuts,
            overhang_before_mm2: done.overhang_before_mm2,
            overhang_after_mm2: done.overhang_after_mm2,
            seconds: done.seconds,
            sliced: done.slicing.summary(),
            support_saving_pct: match &done.slicing {
                super::job::Slicing::Sliced { saving, .. } => saving.map(|s| s.saving_pct),
                _ => None,
            },
            queued_for_printer: done.prints.iter().map(|j| j.name.clone()).collect(),
        });
        self.done.truncate(HISTORY);
        self.totals.done += 1;
    }

    /// An input failed (a job, or a file rejected from the inbox).
    pub fn fail(&mut self, job: Option<&str>, file: &str, reason: &str, moved_to: &Path) {
        if let Some(job) = job {
            self.running.retain(|r| r.job != job);
        }
        self.failed.push_front(Failed {
            file: file.to_owned(),
            reason: reason.to_owned(),
            moved_to: moved_to.display().to_string(),
        });
        self.failed.truncate(HISTORY);
        self.totals.failed += 1;
    }

    /// Writes the snapshot atomically.
    pub fn write(&mut self, path: &Path) -> Result<(), FolderError> {
        self.updated_unix_s = unix_now();
        let text = serde_json::to_string_pretty(self).unwrap_or_default() + "\n";
        write_atomic(path, text.as_bytes())
    }
}
