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

use super::farm::Farm;
use super::folders::{FolderError, Folders};
use super::inbox::{Kind, Settler};
use super::job::{self, Job, JobError, Outcome, Recovered};
use super::metrics::Metrics;
use super::status::{Queued, Status};
use crate::pipeline::SliceOutcome;
use crate::settings::Config;

/// Why the daemon could not run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The root exists and is not a folder.
    #[error("{} is not a folder", .0.display())]
    NotAFolder(PathBuf),
    /// Another daemon serves the root.
    #[error(transparent)]
    Lock(#[from] super::lock::LockError),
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
    /// The status page cannot listen, or its token cannot be read.
    #[error("the status page cannot start: {0}")]
    Web(String),
    /// The shared queue's settings cannot be used.
    #[error("the shared queue cannot start: {0}")]
    Queue(String),
}

/// How often waiting files are looked at again while they settle.
const SETTLE_TICK: Duration = Duration::from_millis(250);
/// Least time between two writes of `status.json` for progress alone.
const STATUS_EVERY: Duration = Duration::from_secs(1);

/// A job that failed for a reason outside its input is tried this many times before it
/// is parked (kept in `work/`, listed in `status.json` with the reason).
const MAX_ATTEMPTS: u32 = 3;
/// Wait before retrying a job that failed for a reason outside its input; doubled for
/// each further attempt.
const RETRY_AFTER: Duration = Duration::from_secs(2);
/// Wait before retrying a job that stopped on a full disk.
const SPACE_RETRY_AFTER: Duration = Duration::from_secs(10);

/// Runs the daemon until SIGTERM or SIGINT.
pub fn run(config: Config) -> Result<(), DaemonError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(config.workers.max(1) + 4)
        .enable_all()
        .build()?;
    let result = runtime.block_on(async {
        let mut sigterm = signal(SignalKind::terminate())?;
        let mut sigint = signal(SignalKind::interrupt())?;
        let stop = async move {
            tokio::select! {
                _ = sigterm.recv() => {}
                _ = sigint.recv() => {}
            }
        };
        serve(config, stop).await
    });
    // Jobs still running are abandoned, not waited for: their work folders make the
    // next start redo them, exactly as after a crash.
    runtime.shutdown_timeout(Duration::from_millis(200));
    result
}

/// A finished job, as reported back from its thread.
type Finished = (Job, Result<Outcome, JobError>);

/// Serves `config.root` until `shutdown` completes (the signals, in [`run`]).
pub async fn serve(
    config: Config,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<(), DaemonError> {
    let mut folders = Folders::new(&config.root);
    // With a shared queue, results are published into its outbox (and the status page
    // shows them from there).
    if let Some(queue) = &config.queue {
        folders.outbox = queue.outbox.clone();
    }
    if folders.root.exists() && !folders.root.is_dir() {
        return Err(DaemonError::NotAFolder(folders.root.clone()));
    }
    std::fs::create_dir_all(&folders.root).map_err(super::folders::at(&folders.root))?;
    // Held until this function returns; the kernel lets it go if the process dies.
    let _lock = super::lock::lock_root(&folders.root)?;
    folders.create()?;
    let status = Arc::new(Mutex::new(Status::new()));
    let mut queue: VecDeque<Job> = VecDeque::new();
    let auto_print = config.auto_print();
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

    // The farm, when there are printers: it settles what an earlier run left in
    // print/ before it takes anything new.
    let metrics = Arc::new(Metrics::new());
    let farm = config.farm();
    let prints = if farm.is_empty() {
        None
    } else {
        Some(super::farm::start(
            farm,
            folders.clone(),
            Arc::clone(&status),
            Arc::clone(&metrics),
        )?)
    };
    let config = Arc::new(config);
    let shared = match &config.queue {
        Some(settings) => Some(
            super::shared::start(
                Arc::clone(&config),
                settings,
                folders.clone(),
                Arc::clone(&status),
                Arc::clone(&metrics),
            )
            .map_err(DaemonError::Queue)?,
        ),
        None => None,
    };
    // Models uploaded through the HTTP API, already claimed.
    let (upload_tx, mut upload_rx) = mpsc::unbounded_channel::<Job>();
    if let Some(web) = &config.web {
        let parts = super::web::Parts {
            folders: folders.clone(),
            status: Arc::clone(&status),
            metrics: Arc::clone(&metrics),
            farm: prints.clone(),
            jobs: upload_tx,
        };
        super::web::start(web, parts)
            .await
            .map_err(DaemonError::Web)?;
    }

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

    tokio::pin!(shutdown);
    let (done_tx, mut done_rx) = mpsc::unbounded_channel::<Finished>();
    let mut settler = Settler::new(config.settle());
    let mut settle_tick = tokio::time::interval(SETTLE_TICK);
    let mut rescan = tokio::time::interval(config.rescan());
    let mut running: Vec<Job> = Vec::new();
    // Jobs to run again later (a full disk, a failing folder), with when.
    let mut deferred: Vec<(Instant, Job)> = Vec::new();
    let mut attempts: std::collections::HashMap<String, u32> = Default::default();
    let mut last_status = Instant::now() - STATUS_EVERY;
    let workers = config.workers.max(1);
    info!(root = %folders.root.display(), workers, "watching {}", folders.inbox.display());
    let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);

    loop {
        let mut look = false;
        let mut changed = false;
        tokio::select! {
            Some(()) = poke_rx.recv() => look = true,
            _ = rescan.tick() => look = true,
            _ = settle_tick.tick() => look = !settler.waiting().is_empty(),
            Some(job) = upload_rx.recv() => {
                queue.push_back(job);
                changed = true;
            }
            Some((job, result)) = done_rx.recv() => {
                running.retain(|j| j.id != job.id);
                changed = true;
                if let Ok(Outcome::Done(d)) = &result {
                    metrics.job_finished(d.seconds);
                }
                if let Some(retry) = report(&status, &job, result, prints.as_ref(), &mut attempts) {
                    deferred.push((Instant::now() + retry, job));
                }
            }
            _ = &mut shutdown => break,
        }
        let now = Instant::now();
        let (due, later): (Vec<_>, Vec<_>) = deferred.drain(..).partition(|(at, _)| *at <= now);
        deferred = later;
        for (_, job) in due {
            changed = true;
            queue.push_back(job);
        }
        if look {
            for (path, kind) in settler.poll(&folders.inbox, Instant::now()) {
                settler.forget(&path);
                changed = true;
                take(&folders, &status, &mut queue, prints.as_ref(), &path, kind);
            }
        }
        if let Some(shared) = &shared {
            // The queue's workers take them, here or on another machine.
            for job in queue.drain(..) {
                changed = true;
                shared.submit(job);
            }
        }
        while running.len() < workers {
            let Some(job) = queue.pop_front() else { break };
            running.push(job.clone());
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
            write_status(&folders, &status, &settler, &queue, &deferred);
        }
    }

    if let Some(shared) = &shared {
        shared.stop().await;
    }
    let abandoned = running.len();
    // Their slicers go now; the jobs are redone on the next start anyway.
    crate::slicer::stop_all();
    info!(
        abandoned,
        "stopping; jobs still running are redone on the next start"
    );
    let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
    if let Ok(mut s) = status.lock() {
        s.accepting = false;
        s.state = "stopped";
        // What is left in work/ is redone on the next start, in this order.
        s.running.clear();
        s.redo_on_start = running
            .iter()
            .chain(deferred.iter().map(|(_, j)| j))
            .chain(queue.iter())
            .map(|j| Queued {
                file: j.name.clone(),
                state: "claimed",
                reason: None,
            })
            .collect();
    }
    queue.clear();
    deferred.clear();
    write_status(&folders, &status, &settler, &queue, &deferred);
    Ok(())
}

/// Claims a complete model into `work/` (queued for a worker) or moves anything else
/// to `failed/`.
fn take(
    folders: &Folders,
    status: &Mutex<Status>,
    queue: &mut VecDeque<Job>,
    prints: Option<&Farm>,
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
            Some(farm) => match job::claim_into(&folders.print, path) {
                Ok(j) => {
                    info!(job = %j.id, file = %j.name, "claimed for the printers");
                    farm.queue(j);
                }
                Err(e) => warn!(file = %name, "could not claim: {e}"),
            },
            None => reject(
                "G-code, but no printer is configured ([printer] or [[printers]] in the config)"
                    .into(),
            ),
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
                "not a model file ({ext}); cleave takes .stl, .obj and .3mf files (and .gcode for the printer)"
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
            Ok(result) => result,
            Err(panic) => {
                // A bug, not the user's file: still take the file out of the loop so it
                // cannot crash every restart, and say so.
                let reason = job::internal_error(panic);
                job::fail(&folders, &job, &reason)
                    .map(|moved_to| Outcome::Failed { reason, moved_to })
            }
        };
        let _ = done.send((job, result));
    });
}

/// Logs a finished job and records it in the status; returns when to run it again
/// if it could not be ended.
fn report(
    status: &Mutex<Status>,
    job: &Job,
    result: Result<Outcome, JobError>,
    prints: Option<&Farm>,
    attempts: &mut std::collections::HashMap<String, u32>,
) -> Option<Duration> {
    // The prints first: they are on disk already, and a status lock poisoned by a
    // panic elsewhere must not keep them from the printer.
    if let Ok(Outcome::Done(d)) = &result {
        for print in &d.prints {
            info!(job = %print.id, file = %print.name, "claimed for the printers");
            if let Some(farm) = prints {
                farm.queue(print.clone());
            }
        }
    }
    let mut s = status
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    match result {
        Ok(Outcome::Done(d)) => {
            attempts.remove(&job.id);
            if let SliceOutcome::Failed(reason) = &d.slicing {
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
            None
        }
        Ok(Outcome::Split { models, original }) => {
            attempts.remove(&job.id);
            info!(job = %job.id, file = %job.name, models = %models.join(", "), original = %original.display(), "split: each model is now a file of its own in the inbox");
            s.split(&job.id);
            None
        }
        Ok(Outcome::Failed { reason, moved_to }) => {
            attempts.remove(&job.id);
            warn!(job = %job.id, file = %job.name, reason = %reason, "failed");
            s.fail(Some(&job.id), &job.name, &reason, &moved_to);
            None
        }
        Err(JobError::OutOfSpace(why)) => {
            // Nothing is wrong with the file: it waits, whole, for space to be freed.
            warn!(job = %job.id, file = %job.name, "out of disk space, kept in work/ and tried again in {} s: {why}", SPACE_RETRY_AFTER.as_secs());
            s.set_aside(&job.id, &job.name, "waiting for disk space", &why);
            Some(SPACE_RETRY_AFTER)
        }
        Err(e) => {
            let n = attempts.entry(job.id.clone()).or_insert(0);
            *n += 1;
            let reason = e.to_string();
            if *n < MAX_ATTEMPTS {
                let wait = RETRY_AFTER * 2u32.pow(*n - 1);
                error!(job = %job.id, file = %job.name, attempt = *n, "job could not be ended, kept in work/ and tried again in {} s: {reason}", wait.as_secs());
                s.set_aside(&job.id, &job.name, "retrying", &reason);
                Some(wait)
            } else {
                error!(job = %job.id, file = %job.name, attempts = *n, "job could not be ended, parked in work/ until the next start: {reason}");
                s.set_aside(&job.id, &job.name, "parked", &reason);
                None
            }
        }
    }
}

fn write_status(
    folders: &Folders,
    status: &Mutex<Status>,
    settler: &Settler,
    queue: &VecDeque<Job>,
    deferred: &[(Instant, Job)],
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
            reason: None,
        })
        .chain(queue.iter().map(|j| Queued {
            file: j.name.clone(),
            state: "claimed",
            reason: None,
        }))
        .collect();
    let waiting: Vec<&str> = deferred.iter().map(|(_, j)| j.id.as_str()).collect();
    // Parked jobs stay listed; the others only while they wait for their retry.
    s.set_aside
        .retain(|a| a.state == "parked" || waiting.contains(&a.job.as_str()));
    if let Err(e) = s.write(&folders.status_file()) {
        warn!("cannot write status.json: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_service_runs_until_its_shutdown_future_completes_and_lets_the_root_go() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        let config = Config {
            root: root.clone(),
            settle_seconds: 0.0,
            rescan_seconds: 0.2,
            ..Config::default()
        };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let served = runtime.spawn(serve(config, async {
            let _ = stopped.await;
        }));
        let cube = crate::mesh::cuboid(glam::DVec3::ZERO, glam::DVec3::splat(10.0));
        let inbox = root.join("inbox");
        let start = Instant::now();
        while !inbox.is_dir() {
            assert!(start.elapsed() < Duration::from_secs(10), "no inbox");
            std::thread::sleep(Duration::from_millis(10));
        }
        crate::mesh::write_stl(&inbox.join("cube.stl"), &cube).unwrap();
        while !root.join("done/cube.stl").exists() {
            assert!(start.elapsed() < Duration::from_secs(120), "no result");
            std::thread::sleep(Duration::from_millis(20));
        }
        stop.send(()).unwrap();
        runtime.block_on(served).unwrap().unwrap();
        let status = std::fs::read_to_string(root.join("status.json")).unwrap();
        assert!(status.contains("\"state\": \"stopped\""), "{status}");
        assert!(root.join("outbox/cube/assembly.json").is_file());
        // The lock went with the service.
        assert!(super::super::lock::lock_root(&root).is_ok());
    }
}
