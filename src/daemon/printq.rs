//! The print queue: G-code claimed into `print/<id>/` is streamed to the printer one
//! file after another; after each print the queue waits until the operator says the
//! bed is clear (unless configured otherwise).
//!
//! A print folder gets the marker `.started` before the first byte goes to the
//! printer. A restart never sends a started print again: the printer may have laid
//! down part of it, so it goes to `failed/` saying so, and the queue waits for the bed
//! to be cleared. Prints not yet started are queued again.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tracing::{info, warn};

use super::claim::{Job, claimed_folders, file_failure};
use super::folders::{FolderError, Folders, at, move_into, write_atomic};
use super::status::{PrintFailed, Printed, PrinterStatus, Printing, Status};
use crate::printer::transport::{self, TransportError};
use crate::printer::{Event, Host};
use crate::settings::PrinterSettings;

/// The marker of a print that may have reached the printer.
const STARTED: &str = ".started";
/// How often the queue looks for the bed-cleared confirmation.
const BED_POLL: Duration = Duration::from_millis(250);
/// Prints kept in the status file's history.
const HISTORY: usize = 50;

/// Finds the prints an earlier run left in `print/`: started ones fail (returned
/// `true`: the bed may not be clear), the others come back in order.
///
/// After an interrupted print a bed-cleared confirmation already there is dropped: it
/// was given before the print that is now on the bed, so only a new one counts.
pub fn recover(folders: &Folders) -> Result<(Vec<Job>, bool), FolderError> {
    let mut again = Vec::new();
    let mut bed_in_use = false;
    for (dir, id, name) in claimed_folders(&folders.print)? {
        let Some(name) = name else {
            std::fs::remove_dir_all(&dir).map_err(at(&dir))?;
            continue;
        };
        let job = Job { id, dir, name };
        if job.dir.join(STARTED).exists() {
            let reason = "the daemon stopped while this was printing; the print may be partly done, so it \
                          is not sent again on its own. Clear the bed and drop the file in again to reprint it.";
            file_failure(folders, &job.input(), &job.name, reason)?;
            std::fs::remove_dir_all(&job.dir).map_err(at(&job.dir))?;
            warn!(file = %job.name, "interrupted print not resent");
            bed_in_use = true;
        } else {
            again.push(job);
        }
    }
    if bed_in_use {
        match std::fs::remove_file(folders.bed_cleared()) {
            Ok(()) => {
                warn!("a bed-cleared confirmation from before the interrupted print was dropped")
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(at(&folders.bed_cleared())(e)),
        }
    }
    Ok((again, bed_in_use))
}

/// Runs the queue: takes claimed prints from `jobs` in order, forever.
pub async fn run(
    settings: PrinterSettings,
    folders: Folders,
    status: Arc<Mutex<Status>>,
    mut jobs: mpsc::UnboundedReceiver<Job>,
    mut bed_in_use: bool,
) {
    let port = settings.port.display().to_string();
    let set = |f: &dyn Fn(&mut PrinterStatus)| {
        if let Ok(mut s) = status.lock() {
            let p = s.printer.get_or_insert_with(PrinterStatus::default);
            p.port = port.clone();
            f(p);
        }
    };
    let mut waiting: VecDeque<Job> = VecDeque::new();
    loop {
        set(&|p| {
            p.queued = waiting.iter().map(|j| j.name.clone()).collect();
            p.state = if bed_in_use {
                "waiting for the bed to be cleared"
            } else {
                "idle"
            }
            .into();
        });
        if bed_in_use {
            // The operator's word that the last print is off the bed.
            tokio::select! {
                Some(job) = jobs.recv() => { waiting.push_back(job); continue; }
                _ = tokio::time::sleep(BED_POLL) => {}
            }
            if std::fs::remove_file(folders.bed_cleared()).is_ok() {
                info!("bed cleared: the next print may start");
                bed_in_use = false;
            }
            continue;
        }
        let job = match waiting.pop_front() {
            Some(job) => job,
            None => match jobs.recv().await {
                Some(job) => job,
                None => return,
            },
        };
        // A confirmation left over from before is not one for the print to come.
        let _ = std::fs::remove_file(folders.bed_cleared());
        set(&|p| {
            p.state = "printing".into();
            p.printing = Some(Printing {
                file: job.name.clone(),
                acked: 0,
                total: 0,
            });
        });
        info!(file = %job.name, port = %port, "printing");
        let started = Instant::now();
        let outcome = print_one(&settings, &job, &status).await;
        let seconds = started.elapsed().as_secs_f64();
        match outcome {
            Ok(lines) => {
                let moved = move_into(&job.input(), &folders.done, &job.name);
                let _ = std::fs::remove_dir_all(&job.dir);
                info!(file = %job.name, lines, seconds = %format!("{seconds:.1}"), "printed");
                if let Err(e) = moved {
                    warn!(file = %job.name, "printed, but cannot move it to done/: {e}");
                }
                set(&|p| {
                    p.done.push_front(Printed {
                        file: job.name.clone(),
                        lines,
                        seconds,
                    });
                    p.done.truncate(HISTORY);
                });
            }
            Err(reason) => {
                warn!(file = %job.name, reason = %reason, "print failed");
                if let Err(e) = file_failure(&folders, &job.input(), &job.name, &reason) {
                    warn!(file = %job.name, "cannot move it to failed/: {e}");
                }
                let _ = std::fs::remove_dir_all(&job.dir);
                set(&|p| {
                    p.failed.push_front(PrintFailed {
                        file: job.name.clone(),
                        reason: reason.clone(),
                    });
                    p.failed.truncate(HISTORY);
                });
            }
        }
        set(&|p| p.printing = None);
        bed_in_use = settings.confirm_bed_clear;
    }
}

/// Streams one claimed file; the lines acknowledged, or why it failed.
async fn print_one(
    settings: &PrinterSettings,
    job: &Job,
    status: &Mutex<Status>,
) -> Result<usize, String> {
    let bytes = std::fs::read(job.input()).map_err(|e| format!("cannot read the file: {e}"))?;
    let text = String::from_utf8_lossy(&bytes).into_owned();
    write_atomic(&job.dir.join(STARTED), b"").map_err(|e| e.to_string())?;
    let port = transport::open(&settings.port, settings.baud).map_err(|e| e.to_string())?;
    let (_control, rx) = mpsc::unbounded_channel();
    let mut on_event = |e: &Event| {
        if let Event::Progress { acked, total } = e
            && let Ok(mut s) = status.lock()
            && let Some(p) = s.printer.as_mut().and_then(|p| p.printing.as_mut())
        {
            p.acked = *acked;
            p.total = *total;
        }
    };
    match transport::run(
        port,
        Host::new(settings.host_config()),
        Some(&text),
        rx,
        &mut on_event,
    )
    .await
    {
        Ok(done) => Ok(done.lines),
        Err(TransportError::Cancelled) => Err("cancelled".into()),
        Err(e) => Err(e.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A daemon root with these prints claimed in `print/`, oldest first; `started`
    /// marks which had begun.
    fn root_with(prints: &[(&str, bool)]) -> (tempfile::TempDir, Folders) {
        let dir = tempfile::tempdir().unwrap();
        let folders = Folders::new(dir.path());
        folders.create().unwrap();
        for (i, (name, started)) in prints.iter().enumerate() {
            let job = folders.print.join(format!("0000{i}-job"));
            std::fs::create_dir(&job).unwrap();
            std::fs::write(job.join(name), format!("G1 X{i}\n")).unwrap();
            if *started {
                std::fs::write(job.join(STARTED), b"").unwrap();
            }
        }
        (dir, folders)
    }

    #[test]
    fn unstarted_prints_come_back_in_the_order_they_were_claimed() {
        let (_dir, folders) =
            root_with(&[("c.gcode", false), ("a.gcode", false), ("b.gcode", false)]);
        write_atomic(&folders.bed_cleared(), b"").unwrap();
        let (again, bed_in_use) = recover(&folders).unwrap();
        let names: Vec<&str> = again.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["c.gcode", "a.gcode", "b.gcode"]);
        assert!(!bed_in_use);
        assert!(
            again.iter().all(|j| j.input().is_file()),
            "left in place to print"
        );
        assert!(
            folders.bed_cleared().exists(),
            "nothing was interrupted: the operator's word stands"
        );
    }

    #[test]
    fn a_started_print_fails_and_a_confirmation_from_before_it_is_dropped() {
        let (_dir, folders) = root_with(&[("a.gcode", true), ("b.gcode", false)]);
        // Given while `a` was printing: it does not cover what `a` left on the bed.
        write_atomic(&folders.bed_cleared(), b"").unwrap();
        let (again, bed_in_use) = recover(&folders).unwrap();
        assert!(bed_in_use);
        assert_eq!(again.len(), 1);
        assert_eq!(again[0].name, "b.gcode");
        assert!(
            !folders.bed_cleared().exists(),
            "the stale confirmation is gone"
        );
        assert!(folders.failed.join("a.gcode").is_file());
        let note = std::fs::read_to_string(folders.failed.join("a.gcode.error.txt")).unwrap();
        assert!(note.contains("partly done"), "{note}");
        let left: Vec<_> = std::fs::read_dir(&folders.print).unwrap().collect();
        assert_eq!(left.len(), 1, "only b's folder is left");
    }

    #[test]
    fn an_empty_print_folder_is_removed() {
        let (_dir, folders) = root_with(&[]);
        std::fs::create_dir(folders.print.join("00000-empty")).unwrap();
        let (again, bed_in_use) = recover(&folders).unwrap();
        assert!(again.is_empty() && !bed_in_use);
        assert_eq!(std::fs::read_dir(&folders.print).unwrap().count(), 0);
    }
}
