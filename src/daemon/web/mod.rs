//! The status page and HTTP API (`[web]`): the queue, jobs, results and printers in a
//! browser; uploads into the inbox; the bed-cleared button; `/metrics`.
//!
//! Bound to loopback unless a token is configured; with one, every request but the
//! page itself needs `Authorization: Bearer <token>` or the page's cookie.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use axum::Router;
use axum::body::Body;
use axum::extract::{Path, Query, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use futures_util::StreamExt;
use serde::Deserialize;
use serde_json::json;
use tokio::io::AsyncWriteExt;
use tokio::sync::mpsc;
use tower_http::services::ServeDir;
use tracing::{info, warn};

use super::claim::{Job, claim_as};
use super::farm::Farm;
use super::folders::Folders;
use super::inbox::{Kind, classify};
use super::metrics::Metrics;
use super::status::Status;
use crate::settings::WebSettings;

/// The page: one file, no network access needed (no CDN, no fonts).
const PAGE: &str = include_str!("page.html");
/// The cookie the page sets once it has the token, so that links (sheets, pictures)
/// carry it too.
const COOKIE: &str = "cleave_token";

/// What the daemon hands the status page.
#[derive(Clone)]
pub struct Parts {
    /// The daemon's folders.
    pub folders: Folders,
    /// The live status.
    pub status: Arc<Mutex<Status>>,
    /// The metrics.
    pub metrics: Arc<Metrics>,
    /// The farm, when there are printers.
    pub farm: Option<Farm>,
    /// Claimed models for the daemon's job queue.
    pub jobs: mpsc::UnboundedSender<Job>,
}

/// Reads the token, binds the address (so a taken port fails the start, not a later
/// request) and serves the page until the daemon stops; why it cannot, in one line.
pub async fn start(web: &WebSettings, parts: Parts) -> Result<(), String> {
    let token = match &web.token_file {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| format!("cannot read the token file {}: {e}", path.display()))?;
            let token = text.trim();
            if token.is_empty() {
                return Err(format!("the token file {} is empty", path.display()));
            }
            Some(Arc::from(token))
        }
        None => None,
    };
    let listener = tokio::net::TcpListener::bind(&web.listen)
        .await
        .map_err(|e| format!("cannot listen on {}: {e}", web.listen))?;
    let address = listener
        .local_addr()
        .map_or_else(|_| web.listen.clone(), |a| a.to_string());
    let app = router(WebState {
        parts,
        token,
        max_upload: web.max_upload_bytes(),
    });
    info!(address = %address, "status page on http://{address}/");
    tokio::spawn(async move {
        if let Err(e) = axum::serve(listener, app).await {
            tracing::error!("the status page stopped: {e}");
        }
    });
    Ok(())
}

/// What the handlers share.
#[derive(Clone)]
pub struct WebState {
    /// What the daemon handed over.
    pub parts: Parts,
    /// The token every request needs, if any.
    pub token: Option<Arc<str>>,
    /// The largest upload (bytes).
    pub max_upload: u64,
}

/// The router of every page and endpoint.
pub fn router(state: WebState) -> Router {
    let outbox = state.parts.folders.outbox.clone();
    let guarded = Router::new()
        .route("/api/status", get(status))
        .route("/api/jobs", post(upload))
        .route("/api/printers/{name}/bed-cleared", post(bed_cleared))
        .route("/metrics", get(metrics))
        .nest_service("/outbox", ServeDir::new(outbox))
        .route_layer(middleware::from_fn_with_state(state.clone(), authorize));
    Router::new()
        .route("/", get(|| async { Html(PAGE) }))
        .merge(guarded)
        .with_state(state)
}

/// An error reply: the status and one line saying why, as JSON.
fn refuse(status: StatusCode, message: impl Into<String>) -> Response {
    (status, axum::Json(json!({ "error": message.into() }))).into_response()
}

async fn authorize(State(state): State<WebState>, request: Request, next: Next) -> Response {
    let Some(token) = &state.token else {
        return next.run(request).await;
    };
    if presented(request.headers()).is_some_and(|t| same(t.as_bytes(), token.as_bytes())) {
        return next.run(request).await;
    }
    let mut reply = refuse(
        StatusCode::UNAUTHORIZED,
        "a token is needed: Authorization: Bearer <token>",
    );
    reply
        .headers_mut()
        .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
    reply
}

/// The token a request brings: the bearer header, else the page's cookie.
fn presented(headers: &HeaderMap) -> Option<&str> {
    if let Some(bearer) = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
    {
        return Some(bearer.trim());
    }
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|c| c.trim().split_once('='))
        .find(|(k, _)| *k == COOKIE)
        .map(|(_, v)| v)
}

/// Compares without stopping at the first difference, so the time taken says nothing
/// about how much of a guess was right.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

async fn status(State(state): State<WebState>) -> Response {
    let snapshot = state.parts.status.lock().map(|s| s.clone());
    match snapshot {
        Ok(s) => axum::Json(s).into_response(),
        Err(_) => refuse(
            StatusCode::INTERNAL_SERVER_ERROR,
            "the status is unavailable",
        ),
    }
}

async fn metrics(State(state): State<WebState>) -> Response {
    let snapshot = state
        .parts
        .status
        .lock()
        .map(|s| s.clone())
        .unwrap_or_default();
    let text = state.parts.metrics.encode(&snapshot);
    (
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        text,
    )
        .into_response()
}

#[derive(Deserialize)]
struct UploadQuery {
    name: String,
}

/// Whether `name` may be an uploaded file's name: a plain name of a kind the inbox
/// takes, so that it cannot point outside the inbox.
fn upload_kind(name: &str) -> Result<Kind, String> {
    let plain = !name.is_empty()
        && name.len() <= 255
        && !name.starts_with('.')
        && !name.contains(['/', '\\'])
        && !name.chars().any(char::is_control);
    if !plain {
        return Err(format!("{name:?} is not a plain file name"));
    }
    match classify(name) {
        kind @ (Kind::Model | Kind::Gcode) => Ok(kind),
        _ => Err(format!(
            "{name:?}: cleave takes .stl, .obj and .3mf files (and .gcode for the printers)"
        )),
    }
}

async fn upload(
    State(state): State<WebState>,
    query: Query<UploadQuery>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    let name = query.name.clone();
    let kind = match upload_kind(&name) {
        Ok(kind) => kind,
        Err(why) => return refuse(StatusCode::BAD_REQUEST, why),
    };
    if kind == Kind::Gcode && state.parts.farm.is_none() {
        return refuse(
            StatusCode::BAD_REQUEST,
            "G-code, but no printer is configured ([printer] or [[printers]] in the config)",
        );
    }
    let too_large = || {
        refuse(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!(
                "larger than the limit of {} MB (web.max_upload_mb)",
                state.max_upload >> 20
            ),
        )
    };
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if declared.is_some_and(|n| n > state.max_upload) {
        return too_large();
    }
    // Hidden while it arrives, so the inbox's watcher never takes half a file.
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let temp: PathBuf = state.parts.folders.inbox.join(format!(
        ".upload-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    let written = receive(body, &temp, state.max_upload).await;
    let fail = |reply: Response| {
        let _ = std::fs::remove_file(&temp);
        reply
    };
    match written {
        Ok(_) => {}
        Err(Received::TooLarge) => return fail(too_large()),
        Err(Received::Failed(why)) => {
            warn!(file = %name, "upload failed: {why}");
            return fail(refuse(
                StatusCode::INTERNAL_SERVER_ERROR,
                format!("cannot store it: {why}"),
            ));
        }
        Err(Received::Broken(why)) => {
            return fail(refuse(
                StatusCode::BAD_REQUEST,
                format!("the upload broke off: {why}"),
            ));
        }
    }
    let base = match kind {
        Kind::Gcode => &state.parts.folders.print,
        _ => &state.parts.folders.work,
    };
    let job = match claim_as(base, &temp, name.clone()) {
        Ok(job) => job,
        Err(e) => return fail(refuse(StatusCode::INTERNAL_SERVER_ERROR, e.to_string())),
    };
    info!(job = %job.id, file = %job.name, "uploaded");
    let id = job.id.clone();
    match (kind, &state.parts.farm) {
        (Kind::Gcode, Some(farm)) => farm.queue(job),
        _ => {
            let _ = state.parts.jobs.send(job);
        }
    }
    (
        StatusCode::ACCEPTED,
        axum::Json(json!({ "id": id, "file": name })),
    )
        .into_response()
}

/// How receiving an upload ended, when it did not.
enum Received {
    /// Over the limit.
    TooLarge,
    /// The client's stream failed.
    Broken(String),
    /// The file could not be written.
    Failed(String),
}

/// Streams the body into `path`, never holding more than a chunk in memory.
async fn receive(body: Body, path: &std::path::Path, limit: u64) -> Result<u64, Received> {
    let mut file = tokio::fs::File::create(path)
        .await
        .map_err(|e| Received::Failed(e.to_string()))?;
    let mut stream = body.into_data_stream();
    let mut total = 0u64;
    while let Some(chunk) = stream.next().await {
        let chunk = chunk.map_err(|e| Received::Broken(e.to_string()))?;
        total += chunk.len() as u64;
        if total > limit {
            return Err(Received::TooLarge);
        }
        file.write_all(&chunk)
            .await
            .map_err(|e| Received::Failed(e.to_string()))?;
    }
    file.sync_all()
        .await
        .map_err(|e| Received::Failed(e.to_string()))?;
    Ok(total)
}

async fn bed_cleared(State(state): State<WebState>, Path(name): Path<String>) -> Response {
    let printer_state = state
        .parts
        .status
        .lock()
        .ok()
        .and_then(|mut s| s.printer(&name).map(|p| p.state));
    match printer_state {
        None => refuse(
            StatusCode::NOT_FOUND,
            format!("the farm has no printer named {name:?}"),
        ),
        Some("waiting for the bed to be cleared") => {
            match super::folders::write_atomic(&state.parts.folders.bed_cleared(&name), b"") {
                Ok(()) => {
                    info!(printer = %name, "bed marked clear from the status page");
                    (StatusCode::ACCEPTED, axum::Json(json!({ "printer": name }))).into_response()
                }
                Err(e) => refuse(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
            }
        }
        Some(other) => refuse(
            StatusCode::CONFLICT,
            format!("printer {name} is not waiting for its bed to be cleared (it is {other})"),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_names_of_files_the_inbox_takes_are_uploaded() {
        assert_eq!(upload_kind("cube.stl"), Ok(Kind::Model));
        assert_eq!(upload_kind("plate 1.GCODE"), Ok(Kind::Gcode));
        for bad in [
            "../x.stl",
            "a/b.stl",
            "..\\x.stl",
            ".hidden.stl",
            "",
            "x\n.stl",
            "notes.txt",
        ] {
            assert!(upload_kind(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn the_token_comes_from_the_header_or_the_cookie() {
        let mut h = HeaderMap::new();
        assert_eq!(presented(&h), None);
        h.insert(
            header::COOKIE,
            HeaderValue::from_static("a=1; cleave_token=s3cret"),
        );
        assert_eq!(presented(&h), Some("s3cret"));
        h.insert(
            header::AUTHORIZATION,
            HeaderValue::from_static("Bearer tok"),
        );
        assert_eq!(presented(&h), Some("tok"));
        assert!(same(b"abc", b"abc") && !same(b"abc", b"abd") && !same(b"abc", b"ab"));
    }
}
