//! The running daemon: watches the inbox, claims complete files, runs jobs on a bounded
//! pool of blocking threads, keeps `status.json`, stops on SIGTERM/SIGINT.
//!
//! The tokio runtime only waits (for file events, timers, finished jobs and signals);
//! every job runs on a blocking thread, so a long search never delays the others.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use notify::RecursiveMode;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc;
use tracing::{error, info, warn};

use super::folders::{FolderError, Folders};
use super::inbox::{Kind, Settler};
use super::job::{self, Job, Outcome, Recovered, Slicing};
use super::printq;
use super::status::{Queued, Status};
use crate::settings::Config;

/// Why the daemon could not run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A daemon folder is missing, unwritable or broken.
    #[error(transparent)]
    Folder(#[from] FolderError),
    /// The inbox cannot be watched.
    #[error("cannot watch {}: {error}", path.display())]
    Watch {
        /// The inbox.
        path: PathBuf,
        /// Why.
        error: notify::Error,
    },
    /// The runtime or signal handlers could not be set up.
    #[error("cannot start: {0}")]
    Runtime(#[from] std::io::Error),
}

/// How often waiting files are looked at again while they settle.
const SETTLE_TICK: Duration = Duration::from_millis(250);
/// Least time between two writes of `status.json` for progress alone.
const STATUS_EVERY: Duration = Duration::from_secs(1);

/// Runs the daemon until SIGTERM or SIGINT.
pub fn run(config: Config) -> Result<(), DaemonError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(config.workers.max(1) + 4)
        .enable_all()
        .build()?;
    let result = runtime.block_on(serve(config));
    // Jobs still running are abandoned, not waited for: their work folders make the
    // next start redo them, exactly as after a crash.
    runtime.shutdown_timeout(Duration::from_millis(200));
    result
}

/// A finished job, as reported back from its thread.
type Finished = (Job, Result<Outcome, String>);

async fn serve(config: Config) -> Result<(), DaemonError> {
    let folders = Folders::new(&config.root);
    folders.create()?;
    let status = Arc::new(Mutex::new(Status::new()));
    let mut queue: VecDeque<Job> = VecDeque::new();
    let auto_print = config.printer.as_ref().is_some_and(|p| p.auto_print);
    for r in job::recover(&folders, auto_print)? {
        match r {
            Recovered::Finished(j) => {
                info!(job = %j.id, file = %j.name, "finished a job an earlier run had computed")
            }
            Recovered::Redo(j) => {
                info!(job = %j.id, file = %j.name, "resuming a job an earlier run left unfinished");
                queue.push_back(j);
            }
            Recovered::Removed(dir) => info!(dir = %dir.display(), "removed an empty work folder"),
        }
    }

    // The print queue, when there is a printer: prints an earlier run left unstarted
    // go first; a started one is not resent and the bed must be cleared first.
    let prints = match &config.printer {
        Some(settings) => {
            let (again, bed_in_use) = printq::recover(&folders)?;
            let (tx, rx) = mpsc::unbounded_channel();
            for j in again {
                let _ = tx.send(j);
            }
            if let Ok(mut s) = status.lock() {
                s.printer = Some(printq::PrinterStatus::default());
            }
            tokio::spawn(printq::run(
                settings.clone(),
                folders.clone(),
                Arc::clone(&status),
                rx,
                bed_in_use,
            ));
            Some(tx)
        }
        None => None,
    };

    // File events only mean "look again"; what to take is decided from the folder.
    let (poke_tx, mut poke_rx) = mpsc::unbounded_channel::<()>();
    let mut watcher = notify_debouncer_full::new_debouncer(
        Duration::from_millis(200),
        None,
        move |_events: notify_debouncer_full::DebounceEventResult| {
            let _ = poke_tx.send(());
        },
    )
    .map_err(|error| DaemonError::Watch {
        path: folders.inbox.clone(),
        error,
    })?;
    watcher
        .watch(&folders.inbox, RecursiveMode::NonRecursive)
        .map_err(|error| DaemonError::Watch {
            path: folders.inbox.clone(),
            error,
        })?;

    let mut sigterm = signal(SignalKind::terminate())?;
    let mut sigint = signal(SignalKind::interrupt())?;
    let (done_tx, mut done_rx) = mpsc::unbounded_channel::<Finished>();
    let mut settler = Settler::new(config.settle());
    let mut settle_tick = tokio::time::interval(SETTLE_TICK);
    let mut rescan = tokio::time::interval(config.rescan());
    let mut running = 0usize;
    let mut last_status = Instant::now() - STATUS_EVERY;
    let workers = config.workers.max(1);
    let config = Arc::new(config);
    info!(root = %folders.root.display(), workers, "watching {}", folders.inbox.display());
    let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);

    loop {
        let mut look = false;
        let mut changed = false;
        tokio::select! {
            Some(()) = poke_rx.recv() => look = true,
            _ = rescan.tick() => look = true,
            _ = settle_tick.tick() => look = !settler.waiting().is_empty(),
            Some((job, result)) = done_rx.recv() => {
                running -= 1;
                changed = true;
                report(&status, &job, result, prints.as_ref());
            }
            _ = sigterm.recv() => break,
            _ = sigint.recv() => break,
        }
        if look {
            for (path, kind) in settler.poll(&folders.inbox, Instant::now()) {
                settler.forget(&path);
                changed = true;
                take(&folders, &status, &mut queue, prints.as_ref(), &path, kind);
            }
        }
        while running < workers {
            let Some(job) = queue.pop_front() else { break };
            running += 1;
            changed = true;
            spawn_job(
                job,
                folders.clone(),
                Arc::clone(&config),
                Arc::clone(&status),
                done_tx.clone(),
            );
        }
        if changed || last_status.elapsed() >= STATUS_EVERY {
            last_status = Instant::now();
            write_status(&folders, &status, &settler, &queue);
        }
    }

    let abandoned = running;
    // Their slicers go now; the jobs are redone on the next start anyway.
    crate::slicer::stop_all();
    info!(
        abandoned,
        "stopping; jobs still running are redone on the next start"
    );
    let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
    if let Ok(mut s) = status.lock() {
        s.accepting = false;
    }
    write_status(&folders, &status, &settler, &queue);
    Ok(())
}

/// Claims a complete model into `work/` (queued for a worker) or moves anything else
/// to `failed/`.
fn take(
    folders: &Folders,
    status: &Mutex<Status>,
    queue: &mut VecDeque<Job>,
    prints: Option<&mpsc::UnboundedSender<Job>>,
    path: &std::path::Path,
    kind: Kind,
) {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let reject = |reason: String| match job::reject(folders, path, &reason) {
        Ok(to) => {
            warn!(file = %name, reason = %reason, "failed");
            if let Ok(mut s) = status.lock() {
                s.fail(None, &name, &reason, &to);
            }
        }
        Err(e) => warn!(file = %name, "could not move to failed/: {e}"),
    };
    match kind {
        Kind::Gcode => match prints {
            Some(tx) => match job::claim_into(&folders.print, path) {
                Ok(j) => {
                    info!(job = %j.id, file = %j.name, "queued for the printer");
                    let _ = tx.send(j);
                }
                Err(e) => warn!(file = %name, "could not claim: {e}"),
            },
            None => reject("G-code, but no printer is configured ([printer] in the config)".into()),
        },
        Kind::Model => match job::claim(folders, path) {
            Ok(j) => {
                info!(job = %j.id, file = %j.name, "claimed");
                queue.push_back(j);
            }
            // Gone meanwhile (taken back by the user): nothing to do.
            Err(e) => warn!(file = %name, "could not claim: {e}"),
        },
        Kind::Rejected => {
            let ext = std::path::Path::new(&name)
                .extension()
                .map(|e| format!(".{}", e.to_string_lossy()))
                .unwrap_or_else(|| "no extension".to_owned());
            reject(format!(
                "not an STL file ({ext}); cleave takes .stl files (and .gcode for the printer)"
            ));
        }
        Kind::Ignored => {}
    }
}

/// Runs one job on a blocking thread and reports back, also if it panics.
fn spawn_job(
    job: Job,
    folders: Folders,
    config: Arc<Config>,
    status: Arc<Mutex<Status>>,
    done: mpsc::UnboundedSender<Finished>,
) {
    if let Ok(mut s) = status.lock() {
        s.start(&job.id, &job.name);
    }
    tokio::task::spawn_blocking(move || {
        let id = job.id.clone();
        let progress_status = Arc::clone(&status);
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            job::run(&folders, &job, &config, &mut |p| {
                if let Ok(mut s) = progress_status.lock() {
                    s.progress(&id, &p);
                }
            })
        }));
        let result = match result {
            Ok(Ok(outcome)) => Ok(outcome),
            Ok(Err(e)) => Err(e.to_string()),
            Err(panic) => {
                let what = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                // A bug, not the user's file: still take the file out of the loop so it
                // cannot crash every restart, and say so.
                let reason =
                    format!("internal error in cleave ({what}); please report it with this file");
                match job::fail(&folders, &job, &reason) {
                    Ok(moved_to) => Ok(Outcome::Failed { reason, moved_to }),
                    Err(e) => Err(e.to_string()),
                }
            }
        };
        let _ = done.send((job, result));
    });
}

/// Logs a finished job and records it in the status.
fn report(
    status: &Mutex<Status>,
    job: &Job,
    result: Result<Outcome, String>,
    prints: Option<&mpsc::UnboundedSender<Job>>,
) {
    // The prints first: they are on disk already, and a status lock poisoned by a
    // panic elsewhere must not keep them from the printer.
    if let Ok(Outcome::Done(d)) = &result {
        for print in &d.prints {
            info!(job = %print.id, file = %print.name, "queued for the printer");
            if let Some(tx) = prints {
                let _ = tx.send(print.clone());
            }
        }
    }
    let Ok(mut s) = status.lock() else { return };
    match result {
        Ok(Outcome::Done(d)) => {
            if let Slicing::Failed(reason) = &d.slicing {
                warn!(job = %job.id, file = %job.name, reason = %reason, "sliced: failed; the pieces are in the result without G-code");
            }
            info!(
                job = %job.id,
                file = %job.name,
                pieces = d.pieces,
                cuts = d.cuts,
                overhang_before_mm2 = %format!("{:.1}", d.overhang_before_mm2),
                overhang_after_mm2 = %format!("{:.1}", d.overhang_after_mm2),
                seconds = %format!("{:.1}", d.seconds),
                sliced = %d.slicing.summary(),
                result = %d.result.display(),
                "done"
            );
            s.finish(&job.id, &job.name, &d);
        }
        Ok(Outcome::Failed { reason, moved_to }) => {
            warn!(job = %job.id, file = %job.name, reason = %reason, "failed");
            s.fail(Some(&job.id), &job.name, &reason, &moved_to);
        }
        Err(e) => {
            // The daemon's own folders failed: the job stays in work/ for the next start.
            error!(job = %job.id, file = %job.name, "job interrupted, kept in work/: {e}");
            s.running.retain(|r| r.job != job.id);
        }
    }
}

fn write_status(
    folders: &Folders,
    status: &Mutex<Status>,
    settler: &Settler,
    queue: &VecDeque<Job>,
) {
    let Ok(mut s) = status.lock() else { return };
    s.queued = settler
        .waiting()
        .iter()
        .map(|p| Queued {
            file: p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            state: "arriving",
        })
        .chain(queue.iter().map(|j| Queued {
            file: j.name.clone(),
            state: "claimed",
        }))
        .collect();
    if let Err(e) = s.write(&folders.status_file()) {
        warn!("cannot write status.json: {e}");
    }
}
