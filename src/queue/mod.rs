//! The shared job queue: PostgreSQL tables that several daemons submit to and work
//! from (`[queue]` in the config). Inputs are stored once by content; jobs are claimed
//! with `FOR UPDATE SKIP LOCKED` under a lease, and each claim raises the job's fence,
//! so that only the last worker to claim a job can end it.

mod publish;
mod schema;

use std::time::Duration;

use tokio_postgres::{Client, NoTls};

pub use publish::{publish, published_dir};
pub use schema::migrate;

/// Why the queue could not be used.
#[derive(Debug, thiserror::Error)]
pub enum QueueError {
    /// The database could not be reached or refused the query.
    #[error("the queue's database: {0}")]
    Database(#[from] tokio_postgres::Error),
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
}

/// A job a worker holds: its input and the fence its claim raised.
#[derive(Clone, Debug)]
pub struct Claimed {
    /// The job's id.
    pub id: i64,
    /// The file name it was submitted under.
    pub name: String,
    /// The input file's bytes.
    pub bytes: Vec<u8>,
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
        let row = self
            .client
            .query_one(
                "WITH stored AS (
                     INSERT INTO cleave_inputs (sha256, bytes) VALUES (sha256($1), $1)
                     ON CONFLICT (sha256) DO NOTHING
                 )
                 INSERT INTO cleave_jobs (name, input) VALUES ($2, sha256($1))
                 RETURNING id",
                &[&bytes, &name],
            )
            .await?;
        Ok(row.get(0))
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
            bytes: r.get(4),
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

    /// How many inputs are stored (each content once).
    pub async fn stored_inputs(&self) -> Result<i64, QueueError> {
        Ok(self
            .client
            .query_one("SELECT count(*) FROM cleave_inputs", &[])
            .await?
            .get(0))
    }
}
