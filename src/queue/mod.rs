//! The shared job queue: PostgreSQL tables that several daemons submit to and work
//! from (`[queue]` in the config). Inputs are stored once by content; jobs are claimed
//! with `FOR UPDATE SKIP LOCKED` under a lease, and each claim raises the job's fence,
//! so that only the last worker to claim a job can end it.

mod schema;

use tokio_postgres::{Client, NoTls};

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

    /// How many inputs are stored (each content once).
    pub async fn stored_inputs(&self) -> Result<i64, QueueError> {
        Ok(self
            .client
            .query_one("SELECT count(*) FROM cleave_inputs", &[])
            .await?
            .get(0))
    }
}
