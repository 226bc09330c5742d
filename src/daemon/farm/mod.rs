//! The farm: one queue of plates, many printers. Each plate goes to the first idle
//! printer (in the configuration's order) whose build volume holds it; a printer
//! waiting for its bed to be cleared is not idle.
//!
//! One task owns the queue and which printers are free ([`run_dispatcher`]); each
//! printer runs its own task ([`printer`]) and says when it is free. Neither shares
//! state with the other except through messages and `status.json`'s snapshot, so a
//! plate is handed to exactly one printer.

mod printer;

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use tokio::sync::mpsc;
use tracing::{info, warn};

use super::claim::{Job, file_failure};
use super::folders::{FolderError, Folders};
use super::metrics::Metrics;
use super::printq::{self, Dispatch, Left, Plate};
use super::status::{PrintFailed, PrinterStatus, PrintsStatus, Status};
use crate::settings::{PrinterKind, PrinterSettings};

/// What the dispatcher hears.
enum FarmEvent {
    /// A claimed G-code file to queue.
    Queued(Job),
    /// Printer `i` can take a plate.
    Free(usize),
    /// Printer `i` cannot take one now (offline, in error, busy on its own).
    Unavailable(usize),
    /// A plate printer `i` could not start after all: nothing reached it.
    Returned(usize, Plate),
}

/// What a printer is handed.
enum Assignment {
    /// Print this plate.
    Print(Plate),
}

/// The daemon's handle on the farm.
#[derive(Clone)]
pub struct Farm {
    events: mpsc::UnboundedSender<FarmEvent>,
}

impl Farm {
    /// Queues a claimed G-code file (in `print/`) for the first printer it fits.
    pub fn queue(&self, job: Job) {
        let _ = self.events.send(FarmEvent::Queued(job));
    }
}

/// Starts the farm's tasks for `printers`, after settling what an earlier run left
/// in `print/`.
pub fn start(
    printers: Vec<PrinterSettings>,
    folders: Folders,
    status: Arc<Mutex<Status>>,
    metrics: Arc<Metrics>,
) -> Result<Farm, FolderError> {
    let (events, rx) = mpsc::unbounded_channel();
    if let Ok(mut s) = status.lock() {
        s.printers = printers.iter().map(printer_status).collect();
        s.prints = Some(PrintsStatus::default());
    }
    let mut bed_in_use = vec![false; printers.len()];
    let mut resume: Vec<Option<(Plate, Dispatch)>> = vec![None; printers.len()];
    for left in printq::recover(&folders)? {
        match left {
            Left::Waiting(job) => {
                let _ = events.send(FarmEvent::Queued(job));
            }
            Left::Dispatched(job, dispatch) => {
                let at = dispatch
                    .printer
                    .as_deref()
                    .map(|name| printers.iter().position(|p| p.name == name))
                    .unwrap_or_else(|| (printers.len() == 1).then_some(0));
                let on_host = at.is_some_and(|i| printers[i].kind != PrinterKind::Serial);
                match at {
                    Some(i) if on_host && dispatch.upload.is_some() && resume[i].is_none() => {
                        // A host can be asked what became of it: the printer's task
                        // does that first, and prints nothing before it knows.
                        info!(file = %job.name, printer = %printers[i].name, "asking the host about a plate an earlier run sent");
                        let plate = Plate::read(job.clone()).unwrap_or(Plate {
                            job,
                            extent_mm: [0.0; 3],
                            from_model: false,
                        });
                        resume[i] = Some((plate, dispatch));
                    }
                    _ => {
                        let name = dispatch
                            .printer
                            .clone()
                            .or_else(|| at.map(|i| printers[i].name.clone()));
                        interrupted(&folders, &status, &job, name.as_deref())?;
                        if let Some(i) = at {
                            bed_in_use[i] = true;
                            // Given before the print now on the bed: only a new one counts.
                            drop_bed_confirmation(&folders, &printers[i].name, printers.len() == 1);
                        }
                    }
                }
            }
        }
    }
    let single = printers.len() == 1;
    let mut assign = Vec::with_capacity(printers.len());
    for (i, settings) in printers.iter().enumerate() {
        let (tx, rx) = mpsc::unbounded_channel();
        assign.push(tx);
        tokio::spawn(printer::run(printer::Station {
            index: i,
            settings: settings.clone(),
            single,
            folders: folders.clone(),
            status: Arc::clone(&status),
            metrics: Arc::clone(&metrics),
            events: events.clone(),
            assignments: rx,
            bed_in_use: bed_in_use[i],
            resume: resume[i].take(),
        }));
    }
    tokio::spawn(run_dispatcher(printers, folders, status, rx, assign));
    Ok(Farm { events })
}

/// Removes a bed-cleared confirmation for printer `name` (the plain `bed-cleared` too
/// in a farm of one, where it counts as the printer's).
pub(super) fn drop_bed_confirmation(folders: &Folders, name: &str, single: bool) {
    let _ = std::fs::remove_file(folders.bed_cleared(name));
    if single {
        let _ = std::fs::remove_file(folders.bed_cleared_any());
    }
}

/// Fails a plate an earlier run sent to a printer that cannot be asked about it.
fn interrupted(
    folders: &Folders,
    status: &Mutex<Status>,
    job: &Job,
    printer: Option<&str>,
) -> Result<(), FolderError> {
    let on = printer
        .map(|p| format!(" on printer {p}"))
        .unwrap_or_default();
    let reason = format!(
        "the daemon stopped while this was printing{on}; the print may be partly done, so it \
         is not sent again on its own. Clear the bed and drop the file in again to reprint it."
    );
    warn!(file = %job.name, printer = printer.unwrap_or("?"), "interrupted print not resent");
    fail_plate(folders, status, job, printer, reason)
}

/// Moves a plate's file to `failed/` beside its reason and records it. Its folder in
/// `print/` goes only once the file is out of it: after a failed move the file stays
/// where the next start looks at it again.
pub(super) fn fail_plate(
    folders: &Folders,
    status: &Mutex<Status>,
    job: &Job,
    printer: Option<&str>,
    reason: String,
) -> Result<(), FolderError> {
    let moved = file_failure(folders, &job.input(), &job.name, &reason)
        .and_then(|_| std::fs::remove_dir_all(&job.dir).map_err(super::folders::at(&job.dir)));
    if let Ok(mut s) = status.lock() {
        s.print_failed(PrintFailed {
            file: job.name.clone(),
            printer: printer.map(str::to_owned),
            reason,
        });
    }
    moved
}

/// The status entry of a printer before its task has said anything.
fn printer_status(p: &PrinterSettings) -> PrinterStatus {
    PrinterStatus {
        name: p.name.clone(),
        kind: p.kind.name(),
        address: p.address(),
        state: "starting",
        build_volume_mm: p.build_volume(),
        ..PrinterStatus::default()
    }
}

/// Whether printer `p` takes `plate` at all (free or not).
fn takes(p: &PrinterSettings, plate: &Plate) -> bool {
    (!plate.from_model || p.auto_print) && plate.fits(p.build_volume())
}

/// Owns the queue: hands each plate to the first free printer that takes it.
async fn run_dispatcher(
    printers: Vec<PrinterSettings>,
    folders: Folders,
    status: Arc<Mutex<Status>>,
    mut events: mpsc::UnboundedReceiver<FarmEvent>,
    assign: Vec<mpsc::UnboundedSender<Assignment>>,
) {
    let mut free = vec![false; printers.len()];
    let mut queue: VecDeque<Plate> = VecDeque::new();
    while let Some(event) = events.recv().await {
        match event {
            FarmEvent::Queued(job) => {
                let read = tokio::task::spawn_blocking({
                    let job = job.clone();
                    move || Plate::read(job)
                })
                .await
                .unwrap_or_else(|e| Err(format!("internal error reading it ({e})")));
                match read.and_then(|plate| placeable(&printers, plate)) {
                    Ok(plate) => {
                        info!(file = %plate.job.name, size = %plate.size(), "queued for the farm");
                        queue.push_back(plate);
                    }
                    Err(reason) => unprintable(&folders, &status, &job, &reason),
                }
            }
            FarmEvent::Free(i) => free[i] = true,
            FarmEvent::Unavailable(i) => free[i] = false,
            FarmEvent::Returned(i, plate) => {
                free[i] = false;
                queue.push_front(plate);
            }
        }
        let mut k = 0;
        while k < queue.len() {
            let plate = &queue[k];
            let Some(i) = (0..printers.len()).find(|&i| free[i] && takes(&printers[i], plate))
            else {
                k += 1;
                continue;
            };
            let Some(plate) = queue.remove(k) else { break };
            free[i] = false;
            info!(file = %plate.job.name, printer = %printers[i].name, "dispatched");
            if let Err(mpsc::error::SendError(Assignment::Print(plate))) =
                assign[i].send(Assignment::Print(plate))
            {
                // The printer's task is gone (it cannot be, short of a bug): keep the plate.
                queue.insert(k, plate);
                k += 1;
            }
        }
        if let Ok(mut s) = status.lock()
            && let Some(prints) = s.prints.as_mut()
        {
            prints.queued = queue.iter().map(|p| p.job.name.clone()).collect();
        }
    }
}

/// The plate, or why no printer of the farm can ever take it.
fn placeable(printers: &[PrinterSettings], plate: Plate) -> Result<Plate, String> {
    if printers.iter().any(|p| takes(p, &plate)) {
        return Ok(plate);
    }
    let candidates: Vec<&PrinterSettings> = printers
        .iter()
        .filter(|p| !plate.from_model || p.auto_print)
        .collect();
    let volumes: Vec<String> = candidates
        .iter()
        .map(|p| {
            let [x, y, z] = p.build_volume();
            format!("{} {x:.0} × {y:.0} × {z:.0} mm", p.name)
        })
        .collect();
    Err(format!(
        "it needs a printer of {} and none of the farm's is that large ({})",
        plate.size(),
        volumes.join(", ")
    ))
}

/// Fails a queued file no printer can print.
fn unprintable(folders: &Folders, status: &Mutex<Status>, job: &Job, reason: &str) {
    let reason = format!("cannot be printed: {reason}");
    warn!(file = %job.name, reason = %reason, "print failed");
    if let Err(e) = fail_plate(folders, status, job, None, reason) {
        warn!(file = %job.name, "cannot move it to failed/: {e}");
    }
}
