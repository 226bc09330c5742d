//! The shared job queue (`[queue]`): a PostgreSQL database several daemons submit to
//! and work from, and the shared folder results are published into.

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Where the queue is and how jobs are held.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QueueSettings {
    /// `postgres://user@host/db`; or give `url_file`, which keeps a password out of
    /// the config.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub url: Option<String>,
    /// A file holding the URL.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub url_file: Option<PathBuf>,
    /// A job whose worker stops renewing its lease this long is taken again (s).
    pub lease_seconds: f64,
    /// Attempts before a job fails with every attempt's reason.
    pub max_attempts: u32,
    /// Shared storage results are published into, whole or not at all.
    pub outbox: PathBuf,
    /// This daemon's name as a worker (default: `<host>:<process id>`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub worker: Option<String>,
}

impl Default for QueueSettings {
    fn default() -> Self {
        QueueSettings {
            url: None,
            url_file: None,
            lease_seconds: 60.0,
            max_attempts: 3,
            outbox: PathBuf::new(),
            worker: None,
        }
    }
}

impl QueueSettings {
    /// The lease a worker holds and renews.
    pub fn lease(&self) -> Duration {
        Duration::from_secs_f64(self.lease_seconds)
    }

    /// The URL, from `url` or read from `url_file` (trimmed).
    pub fn connection_url(&self) -> std::io::Result<String> {
        match (&self.url, &self.url_file) {
            (Some(url), _) => Ok(url.clone()),
            (None, Some(file)) => Ok(std::fs::read_to_string(file)?.trim().to_owned()),
            (None, None) => Err(std::io::Error::other("no url or url_file in [queue]")),
        }
    }
}
