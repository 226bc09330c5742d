//! Submitting: each input the daemon took (from its inbox, an upload or an earlier
//! run) goes to the database under a key of its root and claim, then its original
//! moves to `done/`. What the database cannot take yet waits in `work/`, in order.

use std::collections::VecDeque;
use std::sync::Arc;

use tokio::sync::{mpsc, watch};
use tracing::{error, info, warn};

use super::link::Failure;
use super::{Context, RETRY_EVERY};
use crate::daemon::job::{self, Job};

/// The largest input submitted: PostgreSQL holds at most 1 GB in one value.
const MAX_STORED_BYTES: usize = 1000 << 20;

/// Sends each claimed input to the database, oldest first, and moves its original to
/// `done/`; what the database cannot take yet waits in `work/` and is tried again.
pub(super) async fn submit_loop(
    ctx: Arc<Context>,
    mut incoming: mpsc::UnboundedReceiver<Job>,
    mut stop: watch::Receiver<bool>,
) {
    let mut waiting: VecDeque<Job> = VecDeque::new();
    let mut retry = tokio::time::interval(RETRY_EVERY);
    let mut held_up = false;
    loop {
        tokio::select! {
            Some(job) = incoming.recv() => waiting.push_back(job),
            _ = retry.tick() => {}
            _ = stop.changed() => return,
        }
        // Not the whole file read again each second of an outage: the claimer asks the
        // database at least every few seconds and says when it answers again.
        if !held_up || ctx.link.health().connected {
            held_up = false;
            while let Some(job) = waiting.front().cloned() {
                if !submit_one(&ctx, &job).await {
                    held_up = true;
                    break;
                }
                waiting.pop_front();
            }
        }
        ctx.with_queue_status(|q| {
            q.submitting = waiting.iter().map(|j| j.name.clone()).collect();
        });
    }
}

/// Submits one claimed input; `false` when the database did not take it (it stays).
async fn submit_one(ctx: &Context, job: &Job) -> bool {
    let max = ctx.config.max_input_bytes();
    let input = job.input();
    let bytes =
        match tokio::task::spawn_blocking(move || crate::input::read_bytes(&input, max)).await {
            Ok(Ok(bytes)) => bytes,
            // Too large or unreadable here: no worker could do better with it.
            Ok(Err(e)) => return fail_input(ctx, job, e.to_string()),
            Err(_) => return false,
        };
    if bytes.len() > MAX_STORED_BYTES {
        return fail_input(
            ctx,
            job,
            format!(
                "the file is {} MB, more than the {} MB the queue's database stores in one value",
                bytes.len() >> 20,
                MAX_STORED_BYTES >> 20
            ),
        );
    }
    let key = format!("{}/{}", ctx.origin, job.id);
    let submitted = ctx
        .link
        .call(|q| async move { q.submit_once(&job.name, &bytes, &key).await })
        .await;
    let id = match submitted {
        Ok(id) => id,
        // Asking again would be refused again, and hold up every file behind it.
        Err(Failure::Refused(why)) => {
            return fail_input(ctx, job, format!("the queue refused it: {why}"));
        }
        Err(Failure::Unreachable(_)) => return false,
    };
    info!(job = %job.id, file = %job.name, queue_job = id, "submitted to the queue");
    if let Err(e) = job::finish(&ctx.folders, job) {
        // Submitted under its key: moving it again after a restart submits nothing new.
        warn!(job = %job.id, file = %job.name, "submitted, but the original stays in work/: {e}");
    }
    true
}

/// Moves an input that cannot be submitted to `failed/` with the reason; `true`: it
/// is out of the way of the others.
fn fail_input(ctx: &Context, job: &Job, reason: String) -> bool {
    match job::fail(&ctx.folders, job, &reason) {
        Ok(to) => {
            warn!(job = %job.id, file = %job.name, reason = %reason, "failed");
            ctx.with_status(|s| s.fail(None, &job.name, &reason, &to));
        }
        Err(e) => error!(job = %job.id, file = %job.name, "cannot move to failed/: {e}"),
    }
    true
}
