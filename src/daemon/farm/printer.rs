//! One printer's task: waits for its bed, says when it is free, prints what it is
//! handed (streaming it over serial, or through its print host) and ends each plate
//! in `done/` or `failed/`, or hands it back when nothing reached the printer.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tracing::{info, warn};

use super::{Assignment, FarmEvent, drop_bed_confirmation, fail_plate};
use crate::daemon::folders::{Folders, move_into};
use crate::daemon::metrics::Metrics;
use crate::daemon::printq::{self, Dispatch, Plate};
use crate::daemon::status::{Printed, PrinterStatus, Status};
use crate::printer::transport::{self, TransportError};
use crate::printer::{Event, Host};
use crate::printhost::{HostJob, PrintHost, Readiness};
use crate::settings::PrinterSettings;

/// How often the task looks for the bed-cleared confirmation.
const BED_POLL: Duration = Duration::from_millis(250);
/// How often an idle print host is asked whether it is still ready.
const PROBE_EVERY: Duration = Duration::from_secs(5);
/// How often a running print is asked about on its host.
const FOLLOW_EVERY: Duration = Duration::from_secs(1);
/// Wait before trying an unavailable printer again; doubled up to [`RETRY_MAX`].
const RETRY_FIRST: Duration = Duration::from_secs(2);
const RETRY_MAX: Duration = Duration::from_secs(30);
/// A host that has the file but shows no print of it this long after the start
/// did not start it.
const START_GRACE: Duration = Duration::from_secs(60);

/// Everything one printer's task owns.
pub(super) struct Station {
    pub(super) index: usize,
    pub(super) settings: PrinterSettings,
    /// The farm has this one printer: the plain `bed-cleared` file counts too.
    pub(super) single: bool,
    pub(super) folders: Folders,
    pub(super) status: Arc<Mutex<Status>>,
    pub(super) metrics: Arc<Metrics>,
    pub(super) events: mpsc::UnboundedSender<FarmEvent>,
    pub(super) assignments: mpsc::UnboundedReceiver<Assignment>,
    /// Its bed holds a print an earlier run left.
    pub(super) bed_in_use: bool,
    /// A plate an earlier run sent to this printer's host, to ask about first.
    pub(super) resume: Option<(Plate, Dispatch)>,
}

/// How one plate ended on this printer.
enum Outcome {
    /// Printed (serial: the lines acknowledged).
    Printed(Option<usize>),
    /// It may have reached the printer and did not print whole.
    Failed(String),
    /// Nothing reached the printer: the plate goes back to the queue.
    NotStarted(String),
}

/// Runs the printer until the daemon stops.
pub(super) async fn run(mut st: Station) {
    let host = match st.settings.print_host() {
        Ok(h) => h,
        Err(e) => {
            let reason = e.to_string();
            // Nothing this printer can do until the configuration is fixed.
            warn!(printer = %st.settings.name, "{reason}");
            st.set(|p| {
                p.state = "error";
                p.reason = Some(reason.clone());
            });
            let _ = st.events.send(FarmEvent::Unavailable(st.index));
            return;
        }
    };
    let mut retry = RETRY_FIRST;
    if let Some((plate, dispatch)) = st.resume.take()
        && let Some(host) = &host
    {
        st.set(|p| {
            p.state = "printing";
            p.job = Some(plate.job.name.clone());
        });
        let upload = dispatch.upload.clone().unwrap_or_default();
        let outcome = follow(&st, host, &upload, dispatch.unix_s, Instant::now()).await;
        st.settle(plate, outcome, &mut retry).await;
    }
    loop {
        if st.bed_in_use {
            st.wait_for_bed().await;
        }
        if let Err((state, reason)) = st.availability(host.as_ref()).await {
            st.set(|p| {
                p.state = state;
                p.reason = Some(reason.clone());
            });
            let _ = st.events.send(FarmEvent::Unavailable(st.index));
            tokio::time::sleep(retry).await;
            retry = (retry * 2).min(RETRY_MAX);
            continue;
        }
        retry = RETRY_FIRST;
        st.set(|p| {
            p.state = "idle";
            p.reason = None;
            p.clear_job();
        });
        let _ = st.events.send(FarmEvent::Free(st.index));
        let assignment = tokio::select! {
            a = st.assignments.recv() => a,
            _ = tokio::time::sleep(PROBE_EVERY) => continue,
        };
        let Some(Assignment::Print(plate)) = assignment else {
            return;
        };
        st.set(|p| {
            p.state = "printing";
            p.job = Some(plate.job.name.clone());
            p.progress = Some(0.0);
        });
        info!(file = %plate.job.name, printer = %st.settings.name, "printing");
        let outcome = match (std::fs::read(plate.job.input()), &host) {
            (Err(e), _) => Outcome::Failed(format!("cannot read the file: {e}")),
            (Ok(bytes), None) => st.print_serial(&plate, &bytes).await,
            (Ok(bytes), Some(host)) => st.print_on_host(host, &plate, &bytes).await,
        };
        st.settle(plate, outcome, &mut retry).await;
    }
}

impl Station {
    fn name(&self) -> &str {
        &self.settings.name
    }

    fn set(&self, f: impl FnOnce(&mut PrinterStatus)) {
        if let Ok(mut s) = self.status.lock()
            && let Some(p) = s.printer(&self.settings.name)
        {
            f(p);
        }
    }

    /// Waits for the operator's word that the bed is clear.
    async fn wait_for_bed(&mut self) {
        self.set(|p| {
            p.state = "waiting for the bed to be cleared";
            p.reason = None;
        });
        let mine = self.folders.bed_cleared(self.name());
        let any = self.folders.bed_cleared_any();
        loop {
            if std::fs::remove_file(&mine).is_ok()
                || (self.single && std::fs::remove_file(&any).is_ok())
            {
                info!(printer = %self.name(), "bed cleared: the next print may start");
                self.bed_in_use = false;
                return;
            }
            tokio::time::sleep(BED_POLL).await;
        }
    }

    /// Whether the printer can take a plate now; its state and why not.
    async fn availability(&self, host: Option<&PrintHost>) -> Result<(), (&'static str, String)> {
        let Some(host) = host else {
            // Opening the port would reset a Marlin board: its device node is all
            // there is to look at.
            return match self.settings.port.exists() {
                true => Ok(()),
                false => Err((
                    "offline",
                    format!("no device at {}", self.settings.port.display()),
                )),
            };
        };
        match host.readiness().await {
            Ok(Readiness::Ready) => Ok(()),
            Ok(Readiness::Busy(file)) => Err((
                "offline",
                format!(
                    "busy with {} started on the host",
                    file.as_deref().unwrap_or("a print")
                ),
            )),
            Ok(Readiness::NotReady(why)) => Err(("offline", why)),
            Err(e) if e.is_unreachable() => Err(("offline", e.to_string())),
            Err(e) => Err(("error", e.to_string())),
        }
    }

    /// Streams the plate over the serial port.
    async fn print_serial(&self, plate: &Plate, bytes: &[u8]) -> Outcome {
        let text = String::from_utf8_lossy(bytes);
        if let Err(e) = printq::mark_started(&plate.job, &Dispatch::now(self.name(), None)) {
            return Outcome::NotStarted(e.to_string());
        }
        let port = match transport::open(&self.settings.port, self.settings.baud) {
            Ok(port) => port,
            Err(e) => return Outcome::NotStarted(e.to_string()),
        };
        let (_control, rx) = mpsc::unbounded_channel();
        let mut counted = 0;
        let mut on_event = |e: &Event| match e {
            Event::Progress { acked, total } => {
                let (acked, total) = (*acked, *total);
                self.metrics
                    .lines_acked(self.name(), acked.saturating_sub(counted) as u64);
                counted = counted.max(acked);
                self.set(|p| {
                    p.lines = Some((acked, total));
                    p.progress = (total > 0).then(|| acked as f64 / total as f64);
                });
            }
            Event::Resent { .. } => self.metrics.resent(self.name()),
            _ => {}
        };
        let host = Host::new(self.settings.host_config());
        match transport::run(port, host, Some(&text), rx, &mut on_event).await {
            Ok(done) => Outcome::Printed(Some(done.lines)),
            Err(TransportError::Cancelled) => Outcome::Failed("cancelled".into()),
            Err(e) => Outcome::Failed(e.to_string()),
        }
    }

    /// Uploads the plate to the host, starts it there and follows it to its end.
    async fn print_on_host(&self, host: &PrintHost, plate: &Plate, bytes: &[u8]) -> Outcome {
        // The job id makes the name unique on the host, so what the host says of this
        // name is about this plate.
        let upload = format!("{}-{}", plate.job.id, plate.job.name);
        let dispatch = Dispatch::now(self.name(), Some(upload.clone()));
        if let Err(e) = printq::mark_started(&plate.job, &dispatch) {
            return Outcome::NotStarted(e.to_string());
        }
        if let Err(e) = host.upload(&upload, bytes).await {
            return Outcome::NotStarted(format!("upload failed: {e}"));
        }
        let started = Instant::now();
        if let Err(e) = host.start(&upload).await {
            // Whether it started is the host's to say: follow it, which hands the
            // plate back when the host shows no print of it.
            warn!(printer = %self.name(), file = %plate.job.name, "start: {e}");
        }
        follow(self, host, &upload, dispatch.unix_s, started).await
    }

    /// Ends a plate, or hands it back to the queue when nothing reached the printer
    /// (and waits a while before this printer takes another).
    async fn settle(&mut self, plate: Plate, outcome: Outcome, retry: &mut Duration) {
        let Outcome::NotStarted(reason) = outcome else {
            self.end(plate, outcome);
            *retry = RETRY_FIRST;
            return;
        };
        warn!(file = %plate.job.name, printer = %self.name(), reason = %reason, "not started; back in the queue");
        if let Err(e) = printq::unmark_started(&plate.job) {
            // With the marker left, a restart fails the plate rather than print it twice.
            warn!(file = %plate.job.name, "{e}");
        }
        self.set(|p| {
            p.state = "offline";
            p.reason = Some(reason.clone());
            p.clear_job();
        });
        let _ = self.events.send(FarmEvent::Returned(self.index, plate));
        tokio::time::sleep(*retry).await;
        *retry = (*retry * 2).min(RETRY_MAX);
    }

    /// Ends a plate that is not going back to the queue.
    fn end(&mut self, plate: Plate, outcome: Outcome) {
        let job = &plate.job;
        let name = self.settings.name.clone();
        match outcome {
            Outcome::Printed(lines) => {
                let seconds = started_seconds(job);
                if let Err(e) = move_into(&job.input(), &self.folders.done, &job.name) {
                    warn!(file = %job.name, "printed, but cannot move it to done/: {e}");
                }
                let _ = std::fs::remove_dir_all(&job.dir);
                info!(file = %job.name, printer = %name, "printed");
                if let Ok(mut s) = self.status.lock() {
                    s.printed(Printed {
                        file: job.name.clone(),
                        printer: name,
                        lines,
                        seconds,
                    });
                }
            }
            Outcome::Failed(reason) | Outcome::NotStarted(reason) => {
                let reason = format!("on printer {name}: {reason}");
                warn!(file = %job.name, reason = %reason, "print failed");
                if let Err(e) = fail_plate(&self.folders, &self.status, job, Some(&name), reason) {
                    warn!(file = %job.name, "cannot move it to failed/: {e}");
                }
            }
        }
        self.set(PrinterStatus::clear_job);
        // A confirmation given while this plate printed is not one for the bed it left.
        drop_bed_confirmation(&self.folders, self.name(), self.single);
        self.bed_in_use = self.settings.confirm_bed_clear;
    }
}

/// Follows `upload` on the host until it ends. An unreachable host is asked again,
/// for as long as it takes: the print goes on there whatever cleave knows.
async fn follow(
    st: &Station,
    host: &PrintHost,
    upload: &str,
    since_unix_s: f64,
    started: Instant,
) -> Outcome {
    let mut wait = FOLLOW_EVERY;
    loop {
        match host.job(upload, since_unix_s).await {
            Ok(HostJob::Printing(progress)) => {
                wait = FOLLOW_EVERY;
                st.set(|p| {
                    p.state = "printing";
                    p.reason = None;
                    p.progress = progress.or(p.progress);
                });
            }
            Ok(HostJob::Finished { success: true, .. }) => return Outcome::Printed(None),
            Ok(HostJob::Finished {
                success: false,
                how,
            }) => {
                return Outcome::Failed(format!("the host reports the print {how}"));
            }
            Ok(HostJob::Waiting | HostJob::Absent) if started.elapsed() > START_GRACE => {
                return Outcome::NotStarted(
                    "the host has shown no print of it since it was sent".into(),
                );
            }
            Ok(HostJob::Waiting | HostJob::Absent) => {}
            Err(e) => {
                let state = if e.is_unreachable() {
                    "offline"
                } else {
                    "error"
                };
                warn!(printer = %st.name(), "cannot follow the print: {e}");
                st.set(|p| {
                    p.state = state;
                    p.reason = Some(format!("{e} (following {upload})"));
                });
                wait = (wait * 2).min(RETRY_MAX);
            }
        }
        tokio::time::sleep(wait).await;
    }
}

/// Seconds since the plate was dispatched, from its marker.
fn started_seconds(job: &crate::daemon::claim::Job) -> f64 {
    std::fs::read(job.dir.join(printq::STARTED))
        .ok()
        .and_then(|b| serde_json::from_slice::<Dispatch>(&b).ok())
        .map_or(0.0, |d| (printq::unix_now_f64() - d.unix_s).max(0.0))
}
