//! The daemon's connection to the queue's database: made when first needed, made
//! again once the database is back after going away, and every call bounded in time,
//! so that a silent network stalls no task of the daemon.
//!
//! One connection per daemon, shared by its tasks: tokio-postgres pipelines their
//! queries over it, and a daemon asks a few small queries per job, so a pool would
//! only multiply the connections the database holds for each machine.

use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tracing::{info, warn};

use crate::queue::{Queue, QueueError};

/// Longest wait for the database to answer one call.
const CALL_TIMEOUT: Duration = Duration::from_secs(10);

/// Whether the database answers, as the status shows it.
#[derive(Clone, Debug, Default)]
pub struct Health {
    /// Whether the last call was answered.
    pub connected: bool,
    /// Why not, in one line.
    pub reason: Option<String>,
}

/// Why a call did not return.
#[derive(Clone, Debug, thiserror::Error)]
pub enum Failure {
    /// The database did not answer (down, unreachable, too slow): worth asking again.
    #[error("{0}")]
    Unreachable(String),
    /// The database answered and refused the statement: it would refuse it again.
    #[error("{0}")]
    Refused(String),
}

/// A connection that is made again when it breaks.
pub struct Link {
    url: String,
    current: tokio::sync::Mutex<Option<Arc<Queue>>>,
    health: Mutex<Health>,
}

impl Link {
    /// A link to `url`; nothing is connected yet.
    pub fn new(url: String) -> Link {
        Link {
            url,
            current: tokio::sync::Mutex::new(None),
            health: Mutex::new(Health::default()),
        }
    }

    /// Whether the database answered the last call, and why not.
    pub fn health(&self) -> Health {
        self.health
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Runs `call` on the connection (made first if there is none), within
    /// [`CALL_TIMEOUT`]; why it could not, in one line.
    pub async fn call<T, F, Fut>(&self, call: F) -> Result<T, Failure>
    where
        F: FnOnce(Arc<Queue>) -> Fut,
        Fut: Future<Output = Result<T, QueueError>>,
    {
        let queue = match self.queue().await {
            Ok(queue) => queue,
            Err(why) => return Err(self.down(why)),
        };
        match tokio::time::timeout(CALL_TIMEOUT, call(queue)).await {
            Ok(Ok(value)) => {
                self.up();
                Ok(value)
            }
            Ok(Err(e)) if e.is_refused() => {
                self.up();
                Err(Failure::Refused(e.to_string()))
            }
            Ok(Err(e)) => Err(self.down(e.to_string())),
            Err(_) => {
                // An answer may still come on it, to a question nobody waits for.
                *self.current.lock().await = None;
                Err(self.down(format!(
                    "the queue's database did not answer within {} s",
                    CALL_TIMEOUT.as_secs()
                )))
            }
        }
    }

    async fn queue(&self) -> Result<Arc<Queue>, String> {
        let mut current = self.current.lock().await;
        if let Some(queue) = current.as_ref().filter(|q| !q.is_closed()) {
            return Ok(Arc::clone(queue));
        }
        *current = None;
        let queue = match tokio::time::timeout(CALL_TIMEOUT, Queue::connect(&self.url)).await {
            Ok(Ok(queue)) => Arc::new(queue),
            Ok(Err(e)) => return Err(e.to_string()),
            Err(_) => {
                return Err(format!(
                    "the queue's database did not answer within {} s",
                    CALL_TIMEOUT.as_secs()
                ));
            }
        };
        *current = Some(Arc::clone(&queue));
        Ok(queue)
    }

    fn up(&self) {
        let mut health = self.health.lock().unwrap_or_else(|p| p.into_inner());
        if !health.connected {
            info!("connected to the queue's database");
        }
        *health = Health {
            connected: true,
            reason: None,
        };
    }

    /// Notes that the database did not answer; returns why.
    fn down(&self, why: String) -> Failure {
        let mut health = self.health.lock().unwrap_or_else(|p| p.into_inner());
        if health.connected || health.reason.is_none() {
            warn!(
                "the queue's database cannot be reached, no job is taken until it is back: {why}"
            );
        }
        *health = Health {
            connected: false,
            reason: Some(why.clone()),
        };
        Failure::Unreachable(why)
    }
}
