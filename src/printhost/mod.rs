//! Print hosts over HTTP: OctoPrint and Moonraker, the servers farms already run in
//! front of their printers. cleave uploads a plate, starts it and follows it; the host
//! streams the G-code.
//!
//! Owns the hosts' HTTP APIs and what their answers mean for one uploaded file
//! ([`HostJob`]); knows nothing of folders or queues. The daemon's farm decides what to
//! do with each answer, so that a plate is never printed twice.

mod http;
pub mod moonraker;
pub mod octoprint;

use std::time::Duration;

pub use moonraker::Moonraker;
pub use octoprint::OctoPrint;

/// Why a request to a print host failed.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// The API key file cannot be read.
    #[error("cannot read the API key file {}: {reason}", path.display())]
    ApiKey {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        reason: String,
    },
    /// No answer: the host is down, unreachable or too slow. Worth trying again.
    #[error("{host} does not answer: {reason}")]
    Unreachable {
        /// The host's address.
        host: String,
        /// What the connection said.
        reason: String,
    },
    /// The host answered with an error status (a wrong API key, a busy printer).
    #[error("{host} refused {what}: {status} {message}")]
    Refused {
        /// The host's address.
        host: String,
        /// The request, in words ("the upload").
        what: &'static str,
        /// The HTTP status.
        status: u16,
        /// The host's own message, or the status's reason.
        message: String,
    },
    /// The host answered something this version of cleave does not understand.
    #[error("{host} sent an unexpected answer to {what}: {reason}")]
    Unexpected {
        /// The host's address.
        host: String,
        /// The request, in words.
        what: &'static str,
        /// What was wrong with it.
        reason: String,
    },
}

impl HostError {
    /// Whether the host could not be reached at all (as opposed to a refusal).
    pub fn is_unreachable(&self) -> bool {
        matches!(self, HostError::Unreachable { .. })
    }

    /// Whether the host refused the API key.
    pub fn is_auth(&self) -> bool {
        matches!(
            self,
            HostError::Refused {
                status: 401 | 403,
                ..
            }
        )
    }
}

/// Whether a host's printer can take a print now.
#[derive(Clone, Debug, PartialEq)]
pub enum Readiness {
    /// Connected and idle.
    Ready,
    /// Printing something (its file name, when known).
    Busy(Option<String>),
    /// Up, but its printer is not (disconnected, in error, Klipper not ready): why.
    NotReady(String),
}

/// What a host knows of one file cleave uploaded, since cleave dispatched it.
#[derive(Clone, Debug, PartialEq)]
pub enum HostJob {
    /// Not on the host: it was never uploaded, so it never printed.
    Absent,
    /// On the host, and not printed since it was dispatched (possibly queued there).
    Waiting,
    /// Printing now; the fraction done, when the host says.
    Printing(Option<f64>),
    /// Its print ended: successfully or not (with the host's word for it).
    Finished {
        /// Whether the host counts it a success.
        success: bool,
        /// The host's own description ("cancelled", "error: …").
        how: String,
    },
}

/// A host's name and version, for `check-config`.
#[derive(Clone, Debug, PartialEq)]
pub struct HostVersion {
    /// "OctoPrint 1.11.8", "Moonraker v0.11.0".
    pub text: String,
    /// The printer's state as the host reports it.
    pub readiness: Readiness,
}

/// The settings of one host connection.
#[derive(Clone, Debug)]
pub struct HostOptions {
    /// The host's address (`http://octopi.local`).
    pub url: String,
    /// The API key, when the host needs one.
    pub api_key: Option<String>,
    /// How long one request may take.
    pub timeout: Duration,
}

/// Either host, behind one set of calls.
#[derive(Debug)]
pub enum PrintHost {
    /// An OctoPrint server.
    OctoPrint(OctoPrint),
    /// A Moonraker server.
    Moonraker(Moonraker),
}

impl PrintHost {
    /// The server's version and its printer's state.
    pub async fn version(&self) -> Result<HostVersion, HostError> {
        match self {
            PrintHost::OctoPrint(h) => h.version().await,
            PrintHost::Moonraker(h) => h.version().await,
        }
    }

    /// Whether its printer can take a print now.
    pub async fn readiness(&self) -> Result<Readiness, HostError> {
        match self {
            PrintHost::OctoPrint(h) => h.readiness().await,
            PrintHost::Moonraker(h) => h.readiness().await,
        }
    }

    /// Uploads G-code as `name`, without starting it.
    pub async fn upload(&self, name: &str, gcode: &[u8]) -> Result<(), HostError> {
        match self {
            PrintHost::OctoPrint(h) => h.upload(name, gcode).await,
            PrintHost::Moonraker(h) => h.upload(name, gcode).await,
        }
    }

    /// Starts the uploaded `name`.
    pub async fn start(&self, name: &str) -> Result<(), HostError> {
        match self {
            PrintHost::OctoPrint(h) => h.start(name).await,
            PrintHost::Moonraker(h) => h.start(name).await,
        }
    }

    /// What the host knows of `name` since `since_unix_s`.
    pub async fn job(&self, name: &str, since_unix_s: f64) -> Result<HostJob, HostError> {
        match self {
            PrintHost::OctoPrint(h) => h.job(name, since_unix_s).await,
            PrintHost::Moonraker(h) => h.job(name, since_unix_s).await,
        }
    }

    /// Cancels the running print.
    pub async fn cancel(&self) -> Result<(), HostError> {
        match self {
            PrintHost::OctoPrint(h) => h.cancel().await,
            PrintHost::Moonraker(h) => h.cancel().await,
        }
    }
}
