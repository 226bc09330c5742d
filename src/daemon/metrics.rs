//! `/metrics` in the Prometheus (OpenMetrics) text format: jobs by state, job
//! durations, printer states, lines streamed and resends.
//!
//! Counters that only grow are kept here as things happen; gauges are set from the
//! status snapshot when scraped, so they never disagree with `status.json`.

use std::sync::Mutex;

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;

use super::status::Status;

/// The states a printer's gauge is reported for, one of them 1 at a time.
const PRINTER_STATES: [&str; 6] = [
    "starting",
    "idle",
    "printing",
    "waiting for the bed to be cleared",
    "offline",
    "error",
];

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StateLabel {
    state: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct PrinterLabel {
    printer: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct WorkerLabel {
    worker: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct PrinterStateLabel {
    printer: String,
    state: String,
}

/// Every metric the daemon exports.
pub struct Metrics {
    registry: Registry,
    jobs: Family<StateLabel, Gauge>,
    jobs_ended: Family<StateLabel, Gauge>,
    job_seconds: Histogram,
    printer_state: Family<PrinterStateLabel, Gauge>,
    lines: Family<PrinterLabel, Counter>,
    resends: Family<PrinterLabel, Counter>,
    queue_jobs: Family<StateLabel, Gauge>,
    queue_connected: Gauge,
    queue_leases: Family<WorkerLabel, Gauge>,
    /// Serialises scrapes: the gauges are set, then encoded.
    scrape: Mutex<()>,
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics::new()
    }
}

impl Metrics {
    /// Empty metrics, registered under `cleave_`.
    pub fn new() -> Metrics {
        let mut registry = Registry::with_prefix("cleave");
        let jobs = Family::<StateLabel, Gauge>::default();
        registry.register(
            "jobs",
            "Model jobs now, by state (arriving, claimed, running, set_aside, print_queued)",
            jobs.clone(),
        );
        let jobs_ended = Family::<StateLabel, Gauge>::default();
        registry.register(
            "jobs_ended",
            "Jobs ended since the daemon started, by how (done, failed)",
            jobs_ended.clone(),
        );
        // From a cube (seconds) to a large model with slicing (an hour).
        let job_seconds = Histogram::new([
            1.0, 5.0, 15.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0,
        ]);
        registry.register(
            "job_duration_seconds",
            "Time from claim to result of each finished job",
            job_seconds.clone(),
        );
        let printer_state = Family::<PrinterStateLabel, Gauge>::default();
        registry.register(
            "printer_state",
            "1 for each printer's current state, 0 for the others",
            printer_state.clone(),
        );
        let lines = Family::<PrinterLabel, Counter>::default();
        registry.register(
            "lines_streamed",
            "G-code lines acknowledged by serial printers",
            lines.clone(),
        );
        let resends = Family::<PrinterLabel, Counter>::default();
        registry.register(
            "resends",
            "Times a serial printer was sent lines again (resend requests and overdue oks)",
            resends.clone(),
        );
        let queue_jobs = Family::<StateLabel, Gauge>::default();
        registry.register(
            "queue_jobs",
            "Jobs of the shared queue, every worker's, by state (queued, running, done, failed)",
            queue_jobs.clone(),
        );
        let queue_connected = Gauge::default();
        registry.register(
            "queue_connected",
            "1 while the shared queue's database answers, 0 while it does not",
            queue_connected.clone(),
        );
        let queue_leases = Family::<WorkerLabel, Gauge>::default();
        registry.register(
            "queue_leases",
            "Leases held on the shared queue's jobs, by worker",
            queue_leases.clone(),
        );
        Metrics {
            registry,
            queue_jobs,
            queue_connected,
            queue_leases,
            jobs,
            jobs_ended,
            job_seconds,
            printer_state,
            lines,
            resends,
            scrape: Mutex::new(()),
        }
    }

    /// A job finished after `seconds`.
    pub fn job_finished(&self, seconds: f64) {
        self.job_seconds.observe(seconds);
    }

    /// A serial printer had `n` more lines acknowledged.
    pub fn lines_acked(&self, printer: &str, n: u64) {
        self.lines
            .get_or_create(&PrinterLabel {
                printer: printer.to_owned(),
            })
            .inc_by(n);
    }

    /// A serial printer was sent lines again.
    pub fn resent(&self, printer: &str) {
        self.resends
            .get_or_create(&PrinterLabel {
                printer: printer.to_owned(),
            })
            .inc();
    }

    /// The text a scrape gets, with the gauges set from `status`.
    pub fn encode(&self, status: &Status) -> String {
        let _one = self.scrape.lock().unwrap_or_else(|p| p.into_inner());
        let count = |state: &str, n: usize| {
            self.jobs
                .get_or_create(&StateLabel {
                    state: state.to_owned(),
                })
                .set(n as i64);
        };
        let arriving = status
            .queued
            .iter()
            .filter(|q| q.state == "arriving")
            .count();
        count("arriving", arriving);
        count("claimed", status.queued.len() - arriving);
        count("running", status.running.len());
        count("set_aside", status.set_aside.len());
        count(
            "print_queued",
            status.prints.as_ref().map_or(0, |p| p.queued.len()),
        );
        for (state, n) in [
            ("done", status.totals.done),
            ("failed", status.totals.failed),
        ] {
            self.jobs_ended
                .get_or_create(&StateLabel {
                    state: state.to_owned(),
                })
                .set(n as i64);
        }
        for p in &status.printers {
            for state in PRINTER_STATES {
                self.printer_state
                    .get_or_create(&PrinterStateLabel {
                        printer: p.name.clone(),
                        state: state.to_owned(),
                    })
                    .set(i64::from(p.state == state));
            }
            // Present from the start, so a rate over them is defined before the first print.
            let _ = self.lines.get_or_create(&PrinterLabel {
                printer: p.name.clone(),
            });
            let _ = self.resends.get_or_create(&PrinterLabel {
                printer: p.name.clone(),
            });
        }
        if let Some(q) = &status.queue {
            for (state, n) in [
                ("queued", q.jobs.queued),
                ("running", q.jobs.running),
                ("done", q.jobs.done),
                ("failed", q.jobs.failed),
            ] {
                self.queue_jobs
                    .get_or_create(&StateLabel {
                        state: state.to_owned(),
                    })
                    .set(n);
            }
            self.queue_connected.set(i64::from(q.connected));
            // A worker that holds no lease any more drops out, not keeps its last count.
            self.queue_leases.clear();
            for lease in &q.jobs.leases {
                self.queue_leases
                    .get_or_create(&WorkerLabel {
                        worker: lease.worker.clone(),
                    })
                    .inc();
            }
        }
        let mut text = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut text, &self.registry);
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::status::PrinterStatus;

    #[test]
    fn a_scrape_shows_jobs_printers_lines_and_resends() {
        let m = Metrics::new();
        let mut status = Status::new();
        status.printers.push(PrinterStatus {
            name: "mk3-a".into(),
            state: "printing",
            ..PrinterStatus::default()
        });
        status.totals.done = 4;
        m.job_finished(12.0);
        m.lines_acked("mk3-a", 41);
        m.resent("mk3-a");
        let text = m.encode(&status);
        for line in [
            "cleave_jobs{state=\"running\"} 0",
            "cleave_jobs_ended{state=\"done\"} 4",
            "cleave_job_duration_seconds_count 1",
            "cleave_printer_state{printer=\"mk3-a\",state=\"printing\"} 1",
            "cleave_printer_state{printer=\"mk3-a\",state=\"idle\"} 0",
            "cleave_lines_streamed_total{printer=\"mk3-a\"} 41",
            "cleave_resends_total{printer=\"mk3-a\"} 1",
        ] {
            assert!(text.lines().any(|l| l == line), "{line} in\n{text}");
        }
        assert!(text.ends_with("# EOF\n"), "{text}");
    }
}
