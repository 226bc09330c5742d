//! Moonraker's API (Klipper's host): upload to `gcodes`, add to its job queue, follow
//! `print_stats`, and read how a print ended from its history.

use serde_json::{Value, json};

use super::http::Http;
use super::octoprint::encode;
use super::{HostError, HostJob, HostOptions, HostVersion, Readiness};

/// One Moonraker server.
#[derive(Debug)]
pub struct Moonraker {
    http: Http,
}

impl Moonraker {
    /// A client for the server at `options.url`.
    pub fn new(options: &HostOptions) -> Result<Moonraker, HostError> {
        Ok(Moonraker {
            http: Http::new(options)?,
        })
    }

    /// The server's version and whether Klipper is ready.
    pub async fn version(&self) -> Result<HostVersion, HostError> {
        let info = self.result(
            self.http.get("/server/info", "the version query").await?,
            "the version query",
        )?;
        let version = info
            .get("moonraker_version")
            .and_then(Value::as_str)
            .unwrap_or("?");
        Ok(HostVersion {
            text: format!("Moonraker {version}"),
            readiness: self.readiness_from(&info).await?,
        })
    }

    /// Whether Klipper is ready and not printing.
    pub async fn readiness(&self) -> Result<Readiness, HostError> {
        let info = self.result(
            self.http.get("/server/info", "the status query").await?,
            "the status query",
        )?;
        self.readiness_from(&info).await
    }

    async fn readiness_from(&self, info: &Value) -> Result<Readiness, HostError> {
        let klippy = info
            .get("klippy_state")
            .and_then(Value::as_str)
            .unwrap_or("unknown");
        if klippy != "ready" {
            return Ok(Readiness::NotReady(format!(
                "Klipper is not ready ({klippy})"
            )));
        }
        let (state, file) = self.print_stats().await?;
        Ok(match state.as_str() {
            "printing" | "paused" => Readiness::Busy(file),
            _ if !self.queued().await?.is_empty() => Readiness::Busy(None),
            _ => Readiness::Ready,
        })
    }

    /// Uploads G-code as `name` into `gcodes` (replacing a file of that name).
    pub async fn upload(&self, name: &str, gcode: &[u8]) -> Result<(), HostError> {
        self.http
            .upload("/server/files/upload", name, gcode, &[("root", "gcodes")])
            .await
            .map(drop)
    }

    /// Adds the uploaded `name` to Moonraker's job queue and starts the queue.
    pub async fn start(&self, name: &str) -> Result<(), HostError> {
        let added = self
            .http
            .post(
                "/server/job_queue/job",
                &json!({"filenames": [name], "reset": false}),
                "the job queue entry",
            )
            .await?;
        let paused = added
            .as_ref()
            .and_then(|v| v.pointer("/result/queue_state"))
            .and_then(Value::as_str)
            == Some("paused");
        if paused {
            self.http
                .post("/server/job_queue/start", &json!({}), "the job queue start")
                .await?;
        }
        Ok(())
    }

    /// What Moonraker knows of `name` since `since_unix_s`.
    pub async fn job(&self, name: &str, since_unix_s: f64) -> Result<HostJob, HostError> {
        // Without Klipper, print_stats cannot be asked; the history and queue can.
        if let Ok((state, Some(file))) = self.print_stats().await
            && file == name
            && matches!(state.as_str(), "printing" | "paused")
        {
            return Ok(HostJob::Printing(self.progress().await));
        }
        let history = self
            .http
            .get(
                &format!("/server/history/list?limit=50&since={}", since_unix_s - 1.0),
                "the history query",
            )
            .await?;
        let jobs = history
            .as_ref()
            .and_then(|v| v.pointer("/result/jobs"))
            .and_then(Value::as_array)
            .cloned()
            .unwrap_or_default();
        let ours = jobs.iter().find(|j| {
            j.get("filename").and_then(Value::as_str) == Some(name)
                && j.get("start_time").and_then(Value::as_f64).unwrap_or(0.0) + 1.0 >= since_unix_s
        });
        if let Some(job) = ours {
            let status = job
                .get("status")
                .and_then(Value::as_str)
                .unwrap_or("unknown");
            return Ok(match status {
                "in_progress" => HostJob::Printing(None),
                "completed" => HostJob::Finished {
                    success: true,
                    how: "completed".into(),
                },
                other => HostJob::Finished {
                    success: false,
                    how: other.replace('_', " "),
                },
            });
        }
        if self.queued().await?.iter().any(|f| f == name) {
            return Ok(HostJob::Waiting);
        }
        let path = format!("/server/files/metadata?filename={}", encode(name));
        Ok(match self.http.get(&path, "the file query").await {
            Ok(Some(_)) => HostJob::Waiting,
            Ok(None) => HostJob::Absent,
            // Moonraker answers 400 for a file it has never seen.
            Err(HostError::Refused { status: 400, .. }) => HostJob::Absent,
            Err(e) => return Err(e),
        })
    }

    /// Cancels the running print.
    pub async fn cancel(&self) -> Result<(), HostError> {
        self.http
            .post("/printer/print/cancel", &json!({}), "the cancel")
            .await
            .map(drop)
    }

    /// The files in Moonraker's job queue, in order.
    pub async fn queued(&self) -> Result<Vec<String>, HostError> {
        let status = self.result(
            self.http
                .get("/server/job_queue/status", "the job queue query")
                .await?,
            "the job queue query",
        )?;
        Ok(status
            .get("queued_jobs")
            .and_then(Value::as_array)
            .map(|jobs| {
                jobs.iter()
                    .filter_map(|j| j.get("filename").and_then(Value::as_str).map(str::to_owned))
                    .collect()
            })
            .unwrap_or_default())
    }

    /// `print_stats`: Klipper's state and file.
    async fn print_stats(&self) -> Result<(String, Option<String>), HostError> {
        let v = self.result(
            self.http
                .get("/printer/objects/query?print_stats", "the print query")
                .await?,
            "the print query",
        )?;
        let stats = v.pointer("/status/print_stats");
        let state = stats
            .and_then(|s| s.get("state"))
            .and_then(Value::as_str)
            .unwrap_or("unknown")
            .to_owned();
        let file = stats
            .and_then(|s| s.get("filename"))
            .and_then(Value::as_str)
            .filter(|f| !f.is_empty())
            .map(str::to_owned);
        Ok((state, file))
    }

    /// The fraction of the file printed, when Klipper says.
    async fn progress(&self) -> Option<f64> {
        let v = self
            .http
            .get(
                "/printer/objects/query?virtual_sdcard",
                "the progress query",
            )
            .await
            .ok()??;
        v.pointer("/result/status/virtual_sdcard/progress")
            .and_then(Value::as_f64)
    }

    /// Moonraker wraps every answer in `{"result": …}`.
    fn result(&self, answer: Option<Value>, what: &'static str) -> Result<Value, HostError> {
        answer
            .and_then(|mut v| v.get_mut("result").map(Value::take))
            .ok_or_else(|| HostError::Unexpected {
                host: self.http.host().to_owned(),
                what,
                reason: "no result: is this a Moonraker server?".into(),
            })
    }
}
