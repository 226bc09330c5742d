//! The daemon's part in the shared queue (`[queue]`): what its inbox takes is
//! submitted to the database, and its workers claim jobs from there, whoever
//! submitted them, and publish their results into the shared outbox.
//!
//! Three kinds of task, talking only through the database and the status:
//! - the submitter (see [`submit`]) sends each claimed input to the database, then
//!   moves the original to `done/`; while the database is away, inputs wait in `work/`;
//! - the claimer takes jobs while a worker is free and the database answers, and
//!   fails jobs whose last attempt's worker stopped renewing;
//! - each claimed job runs on a blocking thread (see [`work`]) while a task renews
//!   its lease, and is then ended in the database, as often as it takes for the
//!   database to answer. A claim lost meanwhile (its lease lapsed and another worker
//!   took the job) cannot end the job: the fence says so.

mod link;
mod submit;
mod work;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tracing::{error, info, warn};

use self::link::{Failure, Link};
use self::work::Worked;
use super::folders::{Folders, at};
use super::job::Job;
use super::metrics::Metrics;
use super::status::{QueueStatus, Status};
use crate::queue::Claimed;
use crate::settings::{Config, QueueSettings};

/// How often a free worker asks for a job.
const CLAIM_EVERY: Duration = Duration::from_secs(1);
/// How often jobs out of attempts are failed, and the queue's counts and leases read
/// for the status (they count the whole table): not at every claim.
const OVERVIEW_EVERY: Duration = Duration::from_secs(5);
/// How long to wait before asking an absent database again.
pub(super) const RETRY_EVERY: Duration = Duration::from_secs(1);
/// Longest wait at stop for the database to take back the jobs held.
const GIVE_BACK_WITHIN: Duration = Duration::from_secs(3);

/// The running queue tasks of one daemon.
pub struct Shared {
    submit: mpsc::UnboundedSender<Job>,
    stop: watch::Sender<bool>,
    ctx: Arc<Context>,
}

/// What the tasks share.
struct Context {
    link: Link,
    settings: QueueSettings,
    config: Arc<Config>,
    folders: Folders,
    status: Arc<Mutex<Status>>,
    metrics: Arc<Metrics>,
    /// This worker's name in the database.
    worker: String,
    /// What makes this daemon's inbox submissions unique: its host and root.
    origin: String,
    /// Where claimed jobs are built, one folder each.
    scratch: PathBuf,
    /// The claims being worked on.
    held: Mutex<Vec<Claimed>>,
    /// Becomes `true` when the daemon stops.
    stopped: watch::Receiver<bool>,
}

/// Starts submitting and working for the queue of `settings`; why it cannot, in one
/// line. A database that does not answer yet is not an error: the tasks wait for it.
pub fn start(
    config: Arc<Config>,
    settings: &QueueSettings,
    folders: Folders,
    status: Arc<Mutex<Status>>,
    metrics: Arc<Metrics>,
) -> Result<Shared, String> {
    let url = settings
        .connection_url()
        .map_err(|e| format!("cannot read queue.url_file: {e}"))?;
    url.parse::<tokio_postgres::Config>()
        .map_err(|e| format!("queue.url is not a PostgreSQL URL: {e}"))?;
    // Whatever an earlier run left half built is redone by whoever takes its job.
    let scratch = folders.root.join("building");
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).map_err(|e| at(&scratch)(e).to_string())?;
    }
    std::fs::create_dir_all(&scratch).map_err(|e| at(&scratch)(e).to_string())?;
    let (submit, submitted) = mpsc::unbounded_channel();
    let (stop, stopped) = watch::channel(false);
    let host = host_name();
    let root = std::fs::canonicalize(&folders.root).unwrap_or_else(|_| folders.root.clone());
    let ctx = Arc::new(Context {
        link: Link::new(url),
        worker: settings
            .worker
            .clone()
            .unwrap_or_else(|| format!("{host}:{}", std::process::id())),
        origin: format!("{host}:{}", root.display()),
        settings: settings.clone(),
        config,
        folders,
        status,
        metrics,
        scratch,
        held: Mutex::new(Vec::new()),
        stopped: stopped.clone(),
    });
    if let Ok(mut s) = ctx.status.lock() {
        s.queue = Some(QueueStatus {
            worker: ctx.worker.clone(),
            ..QueueStatus::default()
        });
    }
    tokio::spawn(submit::submit_loop(
        Arc::clone(&ctx),
        submitted,
        stopped.clone(),
    ));
    tokio::spawn(claim_loop(Arc::clone(&ctx), stopped));
    info!(worker = %ctx.worker, outbox = %ctx.settings.outbox.display(), "working for the shared queue");
    Ok(Shared { submit, stop, ctx })
}

impl Shared {
    /// Submits a model claimed into `work/` (from the inbox, an upload or an earlier
    /// run); the original moves to `done/` once the database has it.
    pub fn submit(&self, job: Job) {
        let _ = self.submit.send(job);
    }

    /// Stops claiming and hands the jobs being worked on back to the queue, so that
    /// other workers take them now rather than when their leases lapse.
    pub async fn stop(&self) {
        let _ = self.stop.send(true);
        let held: Vec<Claimed> = self
            .ctx
            .held
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        let max = self.ctx.max_attempts();
        let give_back = async {
            for job in &held {
                let back = self
                    .ctx
                    .link
                    .call(|q| async move { q.give_back(job, None, max).await })
                    .await;
                if back.is_ok() {
                    info!(job = job.id, file = %job.name, "handed back to the queue");
                }
            }
        };
        let _ = tokio::time::timeout(GIVE_BACK_WITHIN, give_back).await;
    }
}

impl Context {
    fn max_attempts(&self) -> i32 {
        i32::try_from(self.settings.max_attempts).unwrap_or(i32::MAX)
    }

    fn with_status(&self, f: impl FnOnce(&mut Status)) {
        f(&mut self.status.lock().unwrap_or_else(|p| p.into_inner()));
    }

    fn with_queue_status(&self, f: impl FnOnce(&mut QueueStatus)) {
        self.with_status(|s| {
            if let Some(q) = s.queue.as_mut() {
                f(q)
            }
        });
    }
}

/// Claims jobs while a worker is free and the database answers; sweeps jobs out of
/// attempts; refreshes the queue's part of the status.
async fn claim_loop(ctx: Arc<Context>, mut stop: watch::Receiver<bool>) {
    let workers = ctx.config.workers.max(1);
    let (ended_tx, mut ended) = mpsc::unbounded_channel::<()>();
    let mut tick = tokio::time::interval(CLAIM_EVERY);
    let mut overview = tokio::time::interval(OVERVIEW_EVERY);
    let mut running = 0usize;
    let max = ctx.max_attempts();
    let lease = ctx.settings.lease();
    loop {
        tokio::select! {
            _ = tick.tick() => refresh(&ctx, false).await,
            _ = overview.tick() => {
                if let Ok(n @ 1..) = ctx.link.call(|q| async move { q.expire(max).await }).await {
                    warn!(jobs = n, "failed jobs whose every attempt stopped its worker");
                }
                refresh(&ctx, true).await;
            }
            Some(()) = ended.recv() => running -= 1,
            _ = stop.changed() => return,
        }
        while running < workers {
            let worker = &ctx.worker;
            let claimed = ctx
                .link
                .call(|q| async move { q.claim(worker, lease, max).await })
                .await;
            let Ok(Some(job)) = claimed else { break };
            running += 1;
            tokio::spawn(work_on(Arc::clone(&ctx), job, ended_tx.clone()));
        }
    }
}

/// Puts whether the database answers into the status, and with `read` the queue's
/// counts and leases.
async fn refresh(ctx: &Context, read: bool) {
    let overview = if read {
        ctx.link
            .call(|q| async move { q.overview().await })
            .await
            .ok()
    } else {
        None
    };
    let health = ctx.link.health();
    ctx.with_queue_status(|q| {
        q.connected = health.connected;
        q.reason = health.reason;
        if let Some(overview) = overview {
            q.jobs = overview;
        }
    });
}

/// Works on one claimed job and ends it in the database.
async fn work_on(ctx: Arc<Context>, job: Claimed, ended: mpsc::UnboundedSender<()>) {
    let key = format!("queue-{}", job.id);
    info!(queue_job = job.id, file = %job.name, attempt = job.attempt, "claimed from the queue");
    ctx.held
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .push(job.clone());
    ctx.with_status(|s| s.start(&key, &job.name));
    let renewing = tokio::spawn(renew_loop(Arc::clone(&ctx), job.clone()));
    let worked = {
        let (ctx, job, key) = (Arc::clone(&ctx), job.clone(), key.clone());
        tokio::task::spawn_blocking(move || work_blocking(&ctx, &job, &key)).await
    };
    renewing.abort();
    let worked =
        worked.unwrap_or_else(|e| Worked::Failed(format!("internal error in cleave ({e})")));
    end(&ctx, &job, &key, worked).await;
    ctx.held
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .retain(|h| h.id != job.id || h.fence != job.fence);
    let _ = ended.send(());
}

/// [`work::run`] in a scratch folder of the job's own, a panic turned into a failure.
fn work_blocking(ctx: &Context, job: &Claimed, key: &str) -> Worked {
    let scratch = ctx.scratch.join(format!("{}-{}", job.id, job.fence));
    if let Err(e) = std::fs::create_dir_all(&scratch) {
        return Worked::Retry(at(&scratch)(e).to_string());
    }
    let status = Arc::clone(&ctx.status);
    let worked = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        work::run(job, &scratch, &ctx.settings.outbox, &ctx.config, &mut |p| {
            if let Ok(mut s) = status.lock() {
                s.progress(key, &p);
            }
        })
    }));
    let _ = std::fs::remove_dir_all(&scratch);
    worked.unwrap_or_else(|panic| Worked::Failed(super::job::internal_error(panic)))
}

/// Renews the lease at a third of its length until aborted or lost.
async fn renew_loop(ctx: Arc<Context>, job: Claimed) {
    let lease = ctx.settings.lease();
    let job = &job;
    loop {
        tokio::time::sleep(lease / 3).await;
        let renewed = ctx
            .link
            .call(|q| async move { q.renew(job, lease).await })
            .await;
        if let Ok(false) = renewed {
            warn!(queue_job = job.id, file = %job.name, "lost the lease: another worker took the job; the first result published is kept");
            return;
        }
    }
}

/// Records how a job's work ended, trying again while the database does not answer;
/// gives up at stop (the result, if any, is already in the outbox, where whoever takes
/// the job next finds it).
async fn end(ctx: &Context, job: &Claimed, key: &str, worked: Worked) {
    let mut stop = ctx.stopped.clone();
    let max = ctx.max_attempts();
    loop {
        let ended = match &worked {
            Worked::Done(d) => {
                let result = d.result.display().to_string();
                ctx.link
                    .call(|q| async move { q.done(job, &result).await })
                    .await
            }
            Worked::Published(dir) => {
                let result = dir.display().to_string();
                ctx.link
                    .call(|q| async move { q.done(job, &result).await })
                    .await
            }
            Worked::Split(models) => ctx
                .link
                .call(|q| async move { q.split(job, models).await })
                .await
                .map(|ids| ids.is_some()),
            Worked::Failed(reason) => {
                ctx.link
                    .call(|q| async move { q.failed(job, reason).await })
                    .await
            }
            Worked::Retry(reason) => {
                ctx.link
                    .call(|q| async move { q.give_back(job, Some(reason), max).await })
                    .await
            }
        };
        match ended {
            Ok(true) => return recorded(ctx, job, key, &worked),
            Ok(false) => {
                warn!(queue_job = job.id, file = %job.name, "another worker holds this job now; its end is theirs to record");
                ctx.with_status(|s| s.forget(key));
                return;
            }
            Err(Failure::Refused(why)) => {
                // Not a question of waiting: leave the job to its lease and the others.
                error!(queue_job = job.id, file = %job.name, "the queue refused to record how the job ended: {why}");
                ctx.with_status(|s| s.forget(key));
                return;
            }
            Err(Failure::Unreachable(_)) => {}
        }
        tokio::select! {
            _ = tokio::time::sleep(RETRY_EVERY) => {}
            _ = stop.changed() => return,
        }
    }
}

/// Logs a job's recorded end and shows it in the status.
fn recorded(ctx: &Context, job: &Claimed, key: &str, worked: &Worked) {
    match worked {
        Worked::Done(d) => {
            ctx.metrics.job_finished(d.seconds);
            info!(
                queue_job = job.id,
                file = %job.name,
                pieces = d.pieces,
                cuts = d.cuts,
                seconds = %format!("{:.1}", d.seconds),
                sliced = %d.slicing.summary(),
                result = %d.result.display(),
                "done"
            );
            ctx.with_status(|s| s.finish(key, &job.name, d));
        }
        Worked::Published(dir) => {
            info!(queue_job = job.id, file = %job.name, result = %dir.display(), "done: an earlier attempt had published the result");
            ctx.with_status(|s| s.forget(key));
        }
        Worked::Split(models) => {
            info!(queue_job = job.id, file = %job.name, models = models.len(), "split: each model is now a job of its own");
            ctx.with_status(|s| s.forget(key));
        }
        Worked::Failed(reason) => {
            warn!(queue_job = job.id, file = %job.name, reason = %reason, "failed");
            let place = PathBuf::from(format!("queue job {}", job.id));
            ctx.with_status(|s| s.fail(Some(key), &job.name, reason, &place));
        }
        Worked::Retry(reason) => {
            warn!(queue_job = job.id, file = %job.name, reason = %reason, "handed back to the queue for another attempt");
            ctx.with_status(|s| s.forget(key));
        }
    }
}

/// This machine's name, for worker names and submission keys.
fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname writes at most that.
    let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0;
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    match std::str::from_utf8(&buf[..end]) {
        Ok(name) if ok && !name.is_empty() => name.to_owned(),
        _ => "localhost".to_owned(),
    }
}
