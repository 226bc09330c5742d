//! OctoPrint's REST API: `/api/files/local` to upload and start, `/api/job` for what
//! is printing, the file's `prints` record for how a print ended.

use serde_json::{Value, json};

use super::http::Http;
use super::{HostError, HostJob, HostOptions, HostVersion, Readiness};

/// One OctoPrint server.
#[derive(Debug)]
pub struct OctoPrint {
    http: Http,
}

/// OctoPrint's printer states while a job is on the printer.
const ACTIVE: [&str; 7] = [
    "Printing",
    "Pausing",
    "Paused",
    "Resuming",
    "Finishing",
    "Cancelling",
    "Starting",
];

impl OctoPrint {
    /// A client for the server at `options.url`.
    pub fn new(options: &HostOptions) -> Result<OctoPrint, HostError> {
        Ok(OctoPrint {
            http: Http::new(options)?,
        })
    }

    /// The server's version and its printer's state; a wrong key is an error here.
    pub async fn version(&self) -> Result<HostVersion, HostError> {
        let v = self.expect(
            self.http.get("/api/version", "the version query").await?,
            "the version query",
        )?;
        let text = v
            .get("text")
            .and_then(Value::as_str)
            .unwrap_or("OctoPrint")
            .to_owned();
        Ok(HostVersion {
            text,
            readiness: self.readiness().await?,
        })
    }

    /// Whether its printer can take a print now.
    pub async fn readiness(&self) -> Result<Readiness, HostError> {
        let (state, file, _) = self.job_state().await?;
        Ok(match state.as_str() {
            "Operational" => Readiness::Ready,
            s if ACTIVE.contains(&s) => Readiness::Busy(file),
            s => Readiness::NotReady(format!("OctoPrint's printer is {}", s.to_lowercase())),
        })
    }

    /// Uploads G-code as `name` (replacing a file of that name), without starting it.
    pub async fn upload(&self, name: &str, gcode: &[u8]) -> Result<(), HostError> {
        self.http
            .upload("/api/files/local", name, gcode, &[])
            .await
            .map(drop)
    }

    /// Selects the uploaded `name` and starts printing it.
    pub async fn start(&self, name: &str) -> Result<(), HostError> {
        let path = format!("/api/files/local/{}", encode(name));
        let answer = self
            .http
            .post(
                &path,
                &json!({"command": "select", "print": true}),
                "the start",
            )
            .await?;
        match answer {
            Some(_) => Ok(()),
            None => Err(HostError::Refused {
                host: self.http.host().to_owned(),
                what: "the start",
                status: 404,
                message: format!("{name} is not on the host"),
            }),
        }
    }

    /// What OctoPrint knows of `name` since `since_unix_s`.
    pub async fn job(&self, name: &str, since_unix_s: f64) -> Result<HostJob, HostError> {
        let (state, file, completion) = self.job_state().await?;
        if file.as_deref() == Some(name) && ACTIVE.contains(&state.as_str()) {
            return Ok(HostJob::Printing(completion.map(|c| c / 100.0)));
        }
        let path = format!("/api/files/local/{}", encode(name));
        let Some(info) = self.http.get(&path, "the file query").await? else {
            return Ok(HostJob::Absent);
        };
        let last = info.pointer("/prints/last");
        let date = last.and_then(|l| l.get("date")).and_then(Value::as_f64);
        match (
            date,
            last.and_then(|l| l.get("success")).and_then(Value::as_bool),
        ) {
            // A second of slack: OctoPrint and cleave read the same clock, in whole
            // seconds on one side.
            (Some(date), Some(success)) if date + 1.0 >= since_unix_s => Ok(HostJob::Finished {
                success,
                how: if success {
                    "finished"
                } else {
                    "failed or cancelled on OctoPrint"
                }
                .to_owned(),
            }),
            _ => Ok(HostJob::Waiting),
        }
    }

    /// Cancels the running print.
    pub async fn cancel(&self) -> Result<(), HostError> {
        self.http
            .post("/api/job", &json!({"command": "cancel"}), "the cancel")
            .await
            .map(drop)
    }

    /// The printer's state, the selected file and the completion (0–100).
    async fn job_state(&self) -> Result<(String, Option<String>, Option<f64>), HostError> {
        let v = self.expect(
            self.http.get("/api/job", "the job query").await?,
            "the job query",
        )?;
        let state = v
            .get("state")
            .and_then(Value::as_str)
            .ok_or_else(|| self.unexpected("the job query", "no state"))?
            .to_owned();
        let file = v
            .pointer("/job/file/name")
            .and_then(Value::as_str)
            .map(str::to_owned);
        let completion = v.pointer("/progress/completion").and_then(Value::as_f64);
        Ok((state, file, completion))
    }

    fn expect(&self, answer: Option<Value>, what: &'static str) -> Result<Value, HostError> {
        answer.ok_or_else(|| self.unexpected(what, "404: is this an OctoPrint server?"))
    }

    fn unexpected(&self, what: &'static str, reason: &str) -> HostError {
        HostError::Unexpected {
            host: self.http.host().to_owned(),
            what,
            reason: reason.to_owned(),
        }
    }
}

/// A file name as one URL path segment.
pub(super) fn encode(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    for b in name.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.' | b'~') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}
