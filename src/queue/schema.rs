//! The queue's tables, created or brought up to date at start, safely when several
//! daemons start at once: each migration runs in one transaction under an advisory
//! lock, and is recorded with its number.

use tokio_postgres::Client;

/// The advisory lock key migrations run under ("cleave" in ASCII).
const MIGRATION_LOCK: i64 = 0x636c_6561_7665;

/// The migrations, in order; the first element is the version each brings.
const MIGRATIONS: &[(i32, &str)] = &[(
    1,
    "
    CREATE TABLE cleave_inputs (
        sha256 bytea PRIMARY KEY,
        bytes bytea NOT NULL,
        stored timestamptz NOT NULL DEFAULT now()
    );
    CREATE TABLE cleave_jobs (
        id bigserial PRIMARY KEY,
        name text NOT NULL,
        input bytea NOT NULL REFERENCES cleave_inputs (sha256),
        state text NOT NULL DEFAULT 'queued'
            CHECK (state IN ('queued', 'running', 'done', 'failed')),
        worker text,
        lease_until timestamptz,
        fence bigint NOT NULL DEFAULT 0,
        attempts integer NOT NULL DEFAULT 0,
        reasons text[] NOT NULL DEFAULT '{}',
        submitted timestamptz NOT NULL DEFAULT now(),
        finished timestamptz,
        result text,
        submit_key text UNIQUE
    );
    CREATE INDEX cleave_jobs_waiting ON cleave_jobs (id) WHERE state IN ('queued', 'running');
    ",
)];

/// Applies the migrations this database has not seen; returns how many ran.
pub async fn migrate(client: &mut Client) -> Result<usize, tokio_postgres::Error> {
    let tx = client.transaction().await?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])
        .await?;
    // Not the notice that the table exists, at every start.
    tx.batch_execute("SET LOCAL client_min_messages = warning")
        .await?;
    tx.batch_execute(
        "CREATE TABLE IF NOT EXISTS cleave_migrations (
            version integer PRIMARY KEY,
            applied timestamptz NOT NULL DEFAULT now()
        )",
    )
    .await?;
    let done: Option<i32> = tx
        .query_one("SELECT max(version) FROM cleave_migrations", &[])
        .await?
        .get(0);
    let mut ran = 0;
    for (version, sql) in MIGRATIONS {
        if done.is_some_and(|d| d >= *version) {
            continue;
        }
        tx.batch_execute(sql).await?;
        tx.execute(
            "INSERT INTO cleave_migrations (version) VALUES ($1)",
            &[version],
        )
        .await?;
        ran += 1;
    }
    tx.commit().await?;
    Ok(ran)
}
