//! The one HTTP client both hosts use: JSON in and out, the API key in a header,
//! errors that name the host, and retries with backoff where a retry is harmless.

use std::time::Duration;

use reqwest::{Method, RequestBuilder, StatusCode};
use serde_json::Value;

use super::{HostError, HostOptions};

/// Attempts of a request that is safe to repeat, when the host does not answer.
const ATTEMPTS: u32 = 3;
/// Wait before the second attempt; doubled before each further one.
const BACKOFF: Duration = Duration::from_millis(500);

/// A connection to one host.
pub(super) struct Http {
    client: reqwest::Client,
    base: String,
    /// Sent as `X-Api-Key` (both hosts' header); never logged or displayed.
    api_key: Option<String>,
}

impl std::fmt::Debug for Http {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Http")
            .field("base", &self.base)
            .finish_non_exhaustive()
    }
}

impl Http {
    pub(super) fn new(options: &HostOptions) -> Result<Http, HostError> {
        // reqwest is built without a default TLS provider (see Cargo.toml): ring, once
        // per process. A second install is refused, which is the same provider.
        static PROVIDER: std::sync::Once = std::sync::Once::new();
        PROVIDER.call_once(|| {
            // rustls deprecates ring's provider for its lack of post-quantum key
            // exchange; for a print host on the farm's own network that is an accepted
            // trade against building aws-lc.
            #[allow(deprecated)]
            let provider = rustls::crypto::ring::default_provider();
            let _ = provider.install_default();
        });
        let client = reqwest::Client::builder()
            .timeout(options.timeout)
            .connect_timeout(options.timeout.min(Duration::from_secs(5)))
            .build()
            .map_err(|e| HostError::Unexpected {
                host: options.url.clone(),
                what: "the connection setup",
                reason: e.to_string(),
            })?;
        Ok(Http {
            client,
            base: options.url.trim_end_matches('/').to_owned(),
            api_key: options.api_key.clone(),
        })
    }

    /// The host's address, for messages.
    pub(super) fn host(&self) -> &str {
        &self.base
    }

    fn request(&self, method: Method, path: &str) -> RequestBuilder {
        let r = self.client.request(method, format!("{}{path}", self.base));
        match &self.api_key {
            Some(key) => r.header("X-Api-Key", key),
            None => r,
        }
    }

    /// GET `path` as JSON; `None` when the host says 404. Retried when unanswered.
    pub(super) async fn get(
        &self,
        path: &str,
        what: &'static str,
    ) -> Result<Option<Value>, HostError> {
        self.send_retrying(|| Ok(self.request(Method::GET, path)), what)
            .await
    }

    /// POST `body` as JSON to `path`, once: a start or a cancel is not repeated blindly.
    pub(super) async fn post(
        &self,
        path: &str,
        body: &Value,
        what: &'static str,
    ) -> Result<Option<Value>, HostError> {
        self.send(self.request(Method::POST, path).json(body), what)
            .await
    }

    /// Uploads `bytes` as the multipart field `file` named `name`, with `fields`
    /// beside it. Retried when unanswered: uploading the same name again replaces it.
    pub(super) async fn upload(
        &self,
        path: &str,
        name: &str,
        bytes: &[u8],
        fields: &[(&'static str, &'static str)],
    ) -> Result<Option<Value>, HostError> {
        let request = || {
            // A form is consumed by its request: each attempt builds its own.
            let part = reqwest::multipart::Part::bytes(bytes.to_vec())
                .file_name(name.to_owned())
                .mime_str("application/octet-stream")
                .map_err(|e| HostError::Unexpected {
                    host: self.base.clone(),
                    what: "the upload",
                    reason: e.to_string(),
                })?;
            let form = fields.iter().fold(
                reqwest::multipart::Form::new().part("file", part),
                |form, (k, v)| form.text(*k, *v),
            );
            Ok(self.request(Method::POST, path).multipart(form))
        };
        self.send_retrying(request, "the upload").await
    }

    /// Sends what `request` builds, and again (up to [`ATTEMPTS`] in all, waiting
    /// longer each time) while the host does not answer.
    async fn send_retrying(
        &self,
        request: impl Fn() -> Result<RequestBuilder, HostError>,
        what: &'static str,
    ) -> Result<Option<Value>, HostError> {
        let mut wait = BACKOFF;
        let mut attempt = 1;
        loop {
            match self.send(request()?, what).await {
                Err(e) if e.is_unreachable() && attempt < ATTEMPTS => {
                    tokio::time::sleep(wait).await;
                    wait *= 2;
                    attempt += 1;
                }
                other => return other,
            }
        }
    }

    async fn send(
        &self,
        request: RequestBuilder,
        what: &'static str,
    ) -> Result<Option<Value>, HostError> {
        let response = request.send().await.map_err(|e| HostError::Unreachable {
            host: self.base.clone(),
            reason: plain(&e),
        })?;
        let status = response.status();
        let text = response.text().await.map_err(|e| HostError::Unreachable {
            host: self.base.clone(),
            reason: plain(&e),
        })?;
        if status == StatusCode::NOT_FOUND {
            return Ok(None);
        }
        if !status.is_success() {
            let mut message = message_of(&text)
                .unwrap_or_else(|| status.canonical_reason().unwrap_or("").to_owned());
            if matches!(status.as_u16(), 401 | 403) {
                message = format!("the API key was not accepted ({message})");
            }
            return Err(HostError::Refused {
                host: self.base.clone(),
                what,
                status: status.as_u16(),
                message,
            });
        }
        if text.trim().is_empty() {
            return Ok(Some(Value::Null));
        }
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| HostError::Unexpected {
                host: self.base.clone(),
                what,
                reason: format!("not JSON ({e})"),
            })
    }
}

/// The host's own words in an error body: OctoPrint's `{"error": "…"}`, Moonraker's
/// `{"error": {"message": "…"}}`, or a short plain-text body.
fn message_of(body: &str) -> Option<String> {
    let value: Value = match serde_json::from_str(body) {
        Ok(v) => v,
        Err(_) => {
            let text = body.trim();
            // An HTML error page says nothing a person wants in one line.
            return (!text.is_empty() && text.len() < 200 && !text.starts_with('<'))
                .then(|| text.to_owned());
        }
    };
    let error = value.get("error")?;
    error
        .as_str()
        .or_else(|| error.get("message").and_then(Value::as_str))
        .map(str::to_owned)
}

/// A connection error in one line: reqwest's chain of causes, without the URL (the
/// message names the host already) and without repeating itself.
fn plain(e: &reqwest::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut source: Option<&dyn std::error::Error> = Some(e);
    while let Some(s) = source {
        let text = s.to_string();
        if !parts.iter().any(|p| p.contains(&text)) {
            parts.push(text);
        }
        source = s.source();
    }
    if e.is_timeout() {
        return "timed out".to_owned();
    }
    parts
        .last()
        .cloned()
        .unwrap_or_else(|| "connection failed".to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_client_for_an_https_host_can_be_built() {
        // Without a TLS provider reqwest panics here; with ring it builds.
        let options = HostOptions {
            url: "https://octopi.local".into(),
            api_key: Some("secret-key".into()),
            timeout: Duration::from_secs(1),
        };
        let http = Http::new(&options).unwrap();
        assert_eq!(http.host(), "https://octopi.local");
        assert!(!format!("{http:?}").contains("secret-key"));
    }

    #[test]
    fn the_hosts_own_message_is_found_in_either_shape() {
        assert_eq!(
            message_of(r#"{"error": "Invalid API key"}"#).as_deref(),
            Some("Invalid API key")
        );
        assert_eq!(
            message_of(r#"{"error": {"code": 503, "message": "Klippy Host not connected"}}"#)
                .as_deref(),
            Some("Klippy Host not connected")
        );
        assert_eq!(message_of("Forbidden").as_deref(), Some("Forbidden"));
        assert_eq!(message_of("<html><body>403</body></html>"), None);
    }
}
