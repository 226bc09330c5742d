//! What the host state machine shows the world: its settings, what it reports about
//! the firmware, its events and states, and why a job ends early or cannot start.

use std::time::Duration;

use crate::printer::gcode::{MAX_LINE, Temperatures};

/// Settings of the host.
#[derive(Clone, Debug, PartialEq)]
pub struct HostConfig {
    /// Commands in flight at once (1: strict ping-pong, as OctoPrint and Printrun).
    pub window: usize,
    /// Bytes in flight at most (the firmware's receive buffer less one; Marlin on AVR
    /// has 128). One line is always allowed.
    pub rx_buffer: usize,
    /// How long to wait for `start` after opening (boards reset when the port opens).
    pub boot_wait: Duration,
    /// How long each hello waits for its `ok`.
    pub hello_timeout: Duration,
    /// Hellos sent before giving up.
    pub hellos: u32,
    /// No `ok` for this long while a command is in flight: resend it as a probe.
    pub ok_timeout: Duration,
    /// A long command (G28, M109, …) may take this long before the printer is
    /// considered gone (unless the firmware sends `busy:` lines, which keep the
    /// ordinary timeout from running out instead).
    pub long_timeout: Duration,
    /// Consecutive ok-timeouts after which the printer is declared dead.
    pub max_timeouts: u32,
    /// A `wait` (the firmware is idle with an empty queue) while a line has been in
    /// flight this long means the line or its `ok` was lost: probe at once instead of
    /// at the ok-timeout. Shorter than this, the line may still be on the wire.
    pub wait_grace: Duration,
    /// A `Resend` not followed by `ok` within this time counts as acknowledged.
    pub resend_ok_wait: Duration,
    /// The same line requested this many times in a row is fatal.
    pub max_same_resend: u32,
    /// Lines kept for resends.
    pub history: usize,
    /// Temperature poll interval (M155 autoreport when the firmware offers it).
    pub temperature_interval: Duration,
    /// Sent after a cancel, before the job counts as cancelled (heaters off, …).
    pub end_script: Vec<String>,
}

impl Default for HostConfig {
    fn default() -> Self {
        HostConfig {
            window: 1,
            rx_buffer: 127,
            boot_wait: Duration::from_secs(3),
            hello_timeout: Duration::from_secs(2),
            hellos: 3,
            ok_timeout: Duration::from_secs(10),
            long_timeout: Duration::from_secs(30 * 60),
            max_timeouts: 5,
            wait_grace: Duration::from_millis(500),
            resend_ok_wait: Duration::from_millis(500),
            max_same_resend: 10,
            history: 256,
            temperature_interval: Duration::from_secs(2),
            end_script: vec![
                "M104 S0".into(),
                "M140 S0".into(),
                "M107".into(),
                "M84".into(),
            ],
        }
    }
}

/// What the firmware said about itself (M115).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct FirmwareInfo {
    /// The `FIRMWARE_NAME:…` line, if any.
    pub name: Option<String>,
    /// `Cap:` lines: name and whether it is on.
    pub capabilities: Vec<(String, bool)>,
}

impl FirmwareInfo {
    /// Whether a capability is reported on.
    pub fn has(&self, cap: &str) -> bool {
        self.capabilities.iter().any(|(c, on)| c == cap && *on)
    }
}

/// Why a job (or the connection) ended early.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Abort {
    /// The printer reported a fatal condition.
    #[error("the printer stopped: {0}")]
    Fatal(String),
    /// The board restarted in the middle of the job.
    #[error(
        "the printer reset during the job (it sent `start`); the print is lost and is not resumed"
    )]
    Reset,
    /// The same line was asked for again and again.
    #[error("communication is stuck: the printer asked for line {0} {1} times in a row")]
    Stuck(u64, u32),
    /// A resend asked for a line the host no longer has (or never sent).
    #[error("the printer asked for line {0}, which is not in the host's history")]
    NoHistory(u64),
    /// No acknowledgement after repeated timeouts.
    #[error("the printer stopped answering (no ok after {0} timeouts)")]
    NoAnswer(u32),
    /// The handshake never got an `ok`.
    #[error("the printer did not answer the connection hello ({0} tries)")]
    NoHandshake(u32),
    /// The port closed or failed.
    #[error("the connection was lost: {0}")]
    Disconnected(String),
    /// The user asked for an emergency stop.
    #[error("emergency stop (M112)")]
    EmergencyStop,
}

/// A job that cannot be started.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum JobError {
    /// Not connected, or another job is running.
    #[error("the printer is not ready for a job ({0})")]
    NotReady(&'static str),
    /// A line too long for the firmware's buffer.
    #[error(
        "line {line} is too long for the printer ({length} bytes, at most {MAX_LINE} with its number)"
    )]
    LineTooLong {
        /// 1-based line in the file.
        line: usize,
        /// Its length once numbered.
        length: usize,
    },
    /// Nothing to send.
    #[error("the file holds no G-code commands")]
    Empty,
}

/// Something the driver should know about.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// The handshake finished.
    Connected(FirmwareInfo),
    /// A temperature report.
    Temperatures(Temperatures),
    /// Job lines acknowledged so far, of how many.
    Progress {
        /// Acknowledged.
        acked: usize,
        /// In the job.
        total: usize,
    },
    /// A line worth logging (firmware messages, recoveries).
    Log(String),
    /// Lines are sent again from this one (the firmware asked, or an ok was overdue).
    Resent {
        /// The first line sent again.
        from: u64,
    },
    /// A host action the firmware requested (`pause`, `resume`, `cancel`, …).
    Action(String),
    /// The job is paused (no job lines are sent).
    Paused,
    /// The job goes on.
    Resumed,
    /// Every job line was acknowledged and the final M400 returned.
    Finished,
    /// The job was cancelled and the end script acknowledged.
    Cancelled,
    /// The job ended early.
    Aborted(Abort),
    /// The connection cannot go on (the driver should close the port).
    Dead(Abort),
}

/// Where the host is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Waiting for the board to boot, or for the hello's `ok`.
    Connecting,
    /// Asking for capabilities.
    Handshake,
    /// Connected, no job.
    Idle,
    /// Streaming a job.
    Printing,
    /// A job is paused.
    Paused,
    /// Sending the end script after a cancel.
    Cancelling,
    /// The connection is over.
    Dead,
}
