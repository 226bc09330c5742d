//! The shared job queue: PostgreSQL tables that several daemons submit to and work
//! from (`[queue]` in the config). Inputs are stored once by content; jobs are claimed
//! with `FOR UPDATE SKIP LOCKED` under a lease, and each claim raises the job's fence,
//! so that only the last worker to claim a job can end it.

mod publish;
mod schema;

use std::time::Duration;

use tokio_postgres::error::SqlState;
use tokio_postgres::{Client, NoTls};

pub use publish::{already_published, publish, published_dir};
pub use schema::migrate;

/// Why the queue could not be used.
#[derive(Debug, thiserror::Error)]
pub enum QueueError {
    /// The database could not be reached or refused the query.
    #[error("the queue's database: {}", with_causes(.0))]
    Database(#[from] tokio_postgres::Error),
}

impl QueueError {
    /// Whether the database answered and refused the statement (as opposed to not
    /// answering): asking again would be refused again.
    pub fn is_refused(&self) -> bool {
        match self {
            QueueError::Database(e) => e.as_db_error().is_some_and(|db| !passes(db.code().code())),
        }
    }

    /// Whether the server said it cannot take connections yet (it is starting,
    /// recovering or stopping): it asks to be asked again in a moment.
    pub fn is_starting_up(&self) -> bool {
        match self {
            QueueError::Database(e) => e.code() == Some(&SqlState::CANNOT_CONNECT_NOW),
        }
    }
}

/// Whether an error the server sent with SQLSTATE `code` goes away by itself: a
/// connection cut or not yet taken (08), a conflict with another transaction (40), a
/// server short of resources (53), an operator stopping or starting it (57) or a
/// failing system (58). Everything else is the statement's own fault and would be
/// refused again: a server stopped mid-submit must not fail the input.
fn passes(code: &str) -> bool {
    matches!(code.get(..2), Some("08" | "40" | "53" | "57" | "58"))
}

/// The error and what caused it, in one line: tokio-postgres keeps the cause (a
/// refused connection, the server's message) out of its own text.
fn with_causes(e: &tokio_postgres::Error) -> String {
    let mut text = e.to_string();
    let mut cause = std::error::Error::source(e);
    while let Some(c) = cause {
        let more = c.to_string();
        if !text.contains(&more) {
            text = format!("{text}: {more}");
        }
        cause = c.source();
    }
    text
}

/// A connection to the queue's database, its tables up to date.
pub struct Queue {
    client: Client,
}

/// One job as `cleave jobs` lists it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct JobRow {
    /// Its id, in order of submission.
    pub id: i64,
    /// The file name it was submitted under.
    pub name: String,
    /// `queued`, `running`, `done` or `failed`.
    pub state: String,
    /// The worker that holds or last held it.
    pub worker: Option<String>,
    /// How many times a worker took it.
    pub attempts: i32,
    /// When it was submitted (UTC, RFC 3339).
    pub submitted: String,
    /// When it ended (UTC, RFC 3339).
    pub finished: Option<String>,
    /// The published result folder.
    pub result: Option<String>,
    /// Why each failed attempt failed, in order.
    pub reasons: Vec<String>,
    /// The same, in one line.
    pub reason: Option<String>,
}

/// The queue at a glance, for `status.json`, the status page and `/metrics`.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Overview {
    /// Jobs waiting for a worker.
    pub queued: i64,
    /// Jobs a worker holds (or held, until its lease lapses).
    pub running: i64,
    /// Jobs done.
    pub done: i64,
    /// Jobs failed.
    pub failed: i64,
    /// Every lease held, oldest job first.
    pub leases: Vec<Lease>,
}

/// A worker's hold on a job.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Lease {
    /// The worker.
    pub worker: String,
    /// The job's id.
    pub job: i64,
    /// The job's file name.
    pub name: String,
    /// Which attempt it is.
    pub attempt: i32,
    /// Until the lease lapses unless renewed (negative once it has).
    pub seconds_left: f64,
}

/// A job a worker holds: its input and the fence its claim raised.
#[derive(Clone, Debug)]
pub struct Claimed {
    /// The job's id.
    pub id: i64,
    /// The file name it was submitted under.
    pub name: String,
    /// The input file's bytes, shared: a claim is handed to several tasks.
    pub bytes: std::sync::Arc<[u8]>,
    /// The fence of this claim: ending the job checks it.
    pub fence: i64,
    /// Which attempt this is (from 1).
    pub attempt: i32,
}

impl Queue {
    /// Connects to `url` (`postgres://user@host/db`) and brings the tables up to date.
    pub async fn connect(url: &str) -> Result<Queue, QueueError> {
        let (mut client, connection) = tokio_postgres::connect(url, NoTls).await?;
        tokio::spawn(async move {
            // Ends when the client is dropped or the server goes; the next query says so.
            let _ = connection.await;
        });
        migrate(&mut client).await?;
        Ok(Queue { client })
    }

    /// Queues the file `bytes` named `name`; the same content is stored once however
    /// often it is submitted. Returns the job's id.
    pub async fn submit(&self, name: &str, bytes: &[u8]) -> Result<i64, QueueError> {
        submit(&self.client, name, bytes, None).await
    }

    /// [`Queue::submit`], once per `key`: submitting again under a key already used
    /// returns that job's id and adds nothing. A daemon's inbox submits under a key
    /// made of its root and its claim, so a crash between submitting a file and moving
    /// it to `done/` cannot queue the file twice.
    pub async fn submit_once(
        &self,
        name: &str,
        bytes: &[u8],
        key: &str,
    ) -> Result<i64, QueueError> {
        submit(&self.client, name, bytes, Some(key)).await
    }

    /// Whether the connection is gone (the server stopped or the network broke).
    pub fn is_closed(&self) -> bool {
        self.client.is_closed()
    }

    /// Every job in order of submission, or those in `state`.
    pub async fn jobs(&self, state: Option<&str>) -> Result<Vec<JobRow>, QueueError> {
        const UTC: &str = "'YYYY-MM-DD\"T\"HH24:MI:SS\"Z\"'";
        let sql = format!(
            "SELECT id, name, state, worker, attempts,
                    to_char(submitted AT TIME ZONE 'UTC', {UTC}),
                    to_char(finished AT TIME ZONE 'UTC', {UTC}),
                    result, reasons
             FROM cleave_jobs WHERE $1::text IS NULL OR state = $1 ORDER BY id"
        );
        let rows = self.client.query(&sql, &[&state]).await?;
        Ok(rows
            .iter()
            .map(|r| JobRow {
                id: r.get(0),
                name: r.get(1),
                state: r.get(2),
                worker: r.get(3),
                attempts: r.get(4),
                submitted: r.get(5),
                finished: r.get(6),
                result: r.get(7),
                reason: {
                    let reasons: Vec<String> = r.get(8);
                    (!reasons.is_empty()).then(|| reasons.join("; "))
                },
                reasons: r.get(8),
            })
            .collect())
    }

    /// Takes the oldest job that is queued, or whose worker stopped renewing its lease
    /// (that attempt's reason is recorded), for `worker`, holding it for `lease`. Each
    /// claim raises the job's fence: only the holder of the latest one can end it.
    /// Jobs that used up `max_attempts` are never taken (see [`Queue::expire`]).
    pub async fn claim(
        &self,
        worker: &str,
        lease: Duration,
        max_attempts: i32,
    ) -> Result<Option<Claimed>, QueueError> {
        let row = self
            .client
            .query_opt(
                "UPDATE cleave_jobs j SET
                     reasons = CASE WHEN j.state = 'running'
                         THEN j.reasons || format('attempt %s: %s stopped renewing its lease',
                                                  j.attempts, j.worker)
                         ELSE j.reasons END,
                     state = 'running', worker = $1,
                     lease_until = now() + make_interval(secs => $2),
                     fence = j.fence + 1, attempts = j.attempts + 1
                 FROM (SELECT id FROM cleave_jobs
                       WHERE (state = 'queued' OR (state = 'running' AND lease_until < now()))
                         AND attempts < $3
                       ORDER BY id LIMIT 1 FOR UPDATE SKIP LOCKED) next
                 WHERE j.id = next.id
                 RETURNING j.id, j.name, j.fence, j.attempts,
                           (SELECT bytes FROM cleave_inputs WHERE sha256 = j.input)",
                &[&worker, &lease.as_secs_f64(), &max_attempts],
            )
            .await?;
        Ok(row.map(|r| Claimed {
            id: r.get(0),
            name: r.get(1),
            fence: r.get(2),
            attempt: r.get(3),
            bytes: r.get::<_, Vec<u8>>(4).into(),
        }))
    }

    /// Extends the lease on a claimed job; `false` when it is no longer this claim's
    /// (it expired and another worker took the job, or it ended).
    pub async fn renew(&self, job: &Claimed, lease: Duration) -> Result<bool, QueueError> {
        let n = self
            .client
            .execute(
                "UPDATE cleave_jobs SET lease_until = now() + make_interval(secs => $3)
                 WHERE id = $1 AND fence = $2 AND state = 'running'",
                &[&job.id, &job.fence, &lease.as_secs_f64()],
            )
            .await?;
        Ok(n == 1)
    }

    /// Ends a claimed job as done with its published `result`, if the claim is still
    /// the latest; `false` when another worker holds it now.
    pub async fn done(&self, job: &Claimed, result: &str) -> Result<bool, QueueError> {
        let n = self
            .client
            .execute(
                "UPDATE cleave_jobs SET state = 'done', result = $3, finished = now(),
                        lease_until = NULL
                 WHERE id = $1 AND fence = $2 AND state = 'running'",
                &[&job.id, &job.fence, &result],
            )
            .await?;
        Ok(n == 1)
    }

    /// Ends a claimed job as failed for `reason` (the input cannot be used: running it
    /// again would fail the same way), if the claim is still the latest.
    pub async fn failed(&self, job: &Claimed, reason: &str) -> Result<bool, QueueError> {
        let n = self
            .client
            .execute(
                "UPDATE cleave_jobs SET state = 'failed', finished = now(), lease_until = NULL,
                        reasons = reasons || format('attempt %s: %s', attempts, $3::text)
                 WHERE id = $1 AND fence = $2 AND state = 'running'",
                &[&job.id, &job.fence, &reason],
            )
            .await?;
        Ok(n == 1)
    }

    /// Fails the jobs whose last allowed attempt's worker stopped renewing its lease:
    /// a job that crashes every worker it meets ends instead of looping. Returns how
    /// many.
    pub async fn expire(&self, max_attempts: i32) -> Result<u64, QueueError> {
        Ok(self
            .client
            .execute(
                "UPDATE cleave_jobs SET state = 'failed', finished = now(), lease_until = NULL,
                        reasons = reasons || format('attempt %s: %s stopped renewing its lease',
                                                    attempts, worker)
                 WHERE state = 'running' AND lease_until < now() AND attempts >= $1",
                &[&max_attempts],
            )
            .await?)
    }

    /// Ends a claimed job whose file places several separate models: each model is
    /// queued as a job of its own (named as given), and the job is done, in one
    /// statement, so the models are queued once however often the job was claimed.
    /// Returns the new jobs' ids; `None` when the claim is no longer the latest.
    pub async fn split(
        &self,
        job: &Claimed,
        models: &[(String, Vec<u8>)],
    ) -> Result<Option<Vec<i64>>, QueueError> {
        let names: Vec<&str> = models.iter().map(|(n, _)| n.as_str()).collect();
        let bytes: Vec<&[u8]> = models.iter().map(|(_, b)| b.as_slice()).collect();
        let result = format!("split into {} models, one job each", models.len());
        let rows = self
            .client
            .query(
                "WITH parent AS (
                     UPDATE cleave_jobs SET state = 'done', result = $3, finished = now(),
                            lease_until = NULL
                     WHERE id = $1 AND fence = $2 AND state = 'running'
                     RETURNING id
                 ), stored AS (
                     INSERT INTO cleave_inputs (sha256, bytes)
                     SELECT sha256(b), b FROM unnest($5::bytea[]) AS m(b)
                     WHERE EXISTS (SELECT 1 FROM parent)
                     ON CONFLICT (sha256) DO NOTHING
                 ), added AS (
                     INSERT INTO cleave_jobs (name, input, submit_key)
                     SELECT n, sha256(b), format('split:%s:%s', $1, k)
                     FROM unnest($4::text[], $5::bytea[]) WITH ORDINALITY AS m(n, b, k)
                     WHERE EXISTS (SELECT 1 FROM parent)
                     ON CONFLICT (submit_key) DO NOTHING
                     RETURNING id
                 )
                 SELECT id FROM added ORDER BY id",
                &[&job.id, &job.fence, &result, &names, &bytes],
            )
            .await?;
        // Models are added only with the job's end, and a job ends once: no rows means
        // the claim did not hold.
        Ok((!rows.is_empty()).then(|| rows.iter().map(|r| r.get(0)).collect()))
    }

    /// Hands a claimed job back to the queue, if the claim is still the latest. Without
    /// a reason (the worker is stopping) the attempt does not count; with one (the
    /// worker could not end it for a cause outside its input, like a full disk) it does,
    /// and a job out of attempts fails.
    pub async fn give_back(
        &self,
        job: &Claimed,
        reason: Option<&str>,
        max_attempts: i32,
    ) -> Result<bool, QueueError> {
        let n = self
            .client
            .execute(
                "UPDATE cleave_jobs SET
                     state = CASE WHEN $3::text IS NOT NULL AND attempts >= $4
                                  THEN 'failed' ELSE 'queued' END,
                     finished = CASE WHEN $3::text IS NOT NULL AND attempts >= $4
                                     THEN now() END,
                     reasons = CASE WHEN $3::text IS NULL THEN reasons
                                    ELSE reasons || format('attempt %s: %s', attempts, $3) END,
                     attempts = CASE WHEN $3::text IS NULL THEN attempts - 1 ELSE attempts END,
                     lease_until = NULL
                 WHERE id = $1 AND fence = $2 AND state = 'running'",
                &[&job.id, &job.fence, &reason, &max_attempts],
            )
            .await?;
        Ok(n == 1)
    }

    /// How many jobs are in each state, and the leases held now.
    pub async fn overview(&self) -> Result<Overview, QueueError> {
        let counts = self
            .client
            .query(
                "SELECT state, count(*) FROM cleave_jobs GROUP BY state",
                &[],
            )
            .await?;
        let mut overview = Overview::default();
        for row in counts {
            let n: i64 = row.get(1);
            match row.get::<_, &str>(0) {
                "queued" => overview.queued = n,
                "running" => overview.running = n,
                "done" => overview.done = n,
                _ => overview.failed = n,
            }
        }
        let leases = self
            .client
            .query(
                "SELECT worker, id, name, attempts,
                        extract(epoch FROM lease_until - now())::float8
                 FROM cleave_jobs WHERE state = 'running' ORDER BY id",
                &[],
            )
            .await?;
        overview.leases = leases
            .iter()
            .map(|r| Lease {
                worker: r.get::<_, Option<String>>(0).unwrap_or_default(),
                job: r.get(1),
                name: r.get(2),
                attempt: r.get(3),
                seconds_left: r.get::<_, Option<f64>>(4).unwrap_or(0.0),
            })
            .collect();
        Ok(overview)
    }

    /// The server's version, as `SHOW server_version` gives it.
    pub async fn server_version(&self) -> Result<String, QueueError> {
        Ok(self
            .client
            .query_one("SHOW server_version", &[])
            .await?
            .get(0))
    }

    /// How many inputs are stored (each content once).
    pub async fn stored_inputs(&self) -> Result<i64, QueueError> {
        Ok(self
            .client
            .query_one("SELECT count(*) FROM cleave_inputs", &[])
            .await?
            .get(0))
    }
}

/// Stores `bytes` once by content and adds a job for them, unless `key` names a job
/// already added (whose id is returned).
async fn submit(
    client: &impl tokio_postgres::GenericClient,
    name: &str,
    bytes: &[u8],
    key: Option<&str>,
) -> Result<i64, QueueError> {
    // The last SELECT sees the table as it was before this statement: it finds the
    // job only when the key was used by an earlier submission.
    let row = client
        .query_one(
            "WITH stored AS (
                 INSERT INTO cleave_inputs (sha256, bytes) VALUES (sha256($1), $1)
                 ON CONFLICT (sha256) DO NOTHING
             ), added AS (
                 INSERT INTO cleave_jobs (name, input, submit_key) VALUES ($2, sha256($1), $3)
                 ON CONFLICT (submit_key) DO NOTHING
                 RETURNING id
             )
             SELECT id FROM added
             UNION ALL SELECT id FROM cleave_jobs WHERE $3::text IS NOT NULL AND submit_key = $3
             LIMIT 1",
            &[&bytes, &name, &key],
        )
        .await?;
    Ok(row.get(0))
}

#[cfg(test)]
mod tests {
    use super::passes;

    #[test]
    fn a_server_stopping_or_starting_passes_and_a_bad_statement_does_not() {
        for code in [
            "57P01", "57P03", "08006", "40001", "40P01", "53300", "58030",
        ] {
            assert!(passes(code), "{code}");
        }
        for code in ["P0001", "23505", "42P01", "22001", "54000", ""] {
            assert!(!passes(code), "{code}");
        }
    }
}
