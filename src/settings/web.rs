//! The daemon's status page and HTTP API (`[web]`).

use std::net::SocketAddr;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Where the status page and the API listen, and who may use them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WebSettings {
    /// The address and port (`127.0.0.1:8765`). Anything but loopback needs
    /// `token_file`.
    pub listen: String,
    /// A file holding the token every request must bring (`Authorization: Bearer`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub token_file: Option<PathBuf>,
    /// A larger upload is refused with 413 and leaves nothing behind (MB).
    pub max_upload_mb: u64,
}

impl Default for WebSettings {
    fn default() -> Self {
        WebSettings {
            listen: "127.0.0.1:8765".into(),
            token_file: None,
            max_upload_mb: crate::input::DEFAULT_MAX_INPUT_BYTES >> 20,
        }
    }
}

impl WebSettings {
    /// The address, when `listen` is one.
    pub fn address(&self) -> Option<SocketAddr> {
        self.listen.parse().ok()
    }

    /// The largest upload taken (bytes).
    pub fn max_upload_bytes(&self) -> u64 {
        self.max_upload_mb.saturating_mul(1 << 20)
    }
}
