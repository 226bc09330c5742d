//! The host side of the Marlin serial protocol as a pure state machine (sans-IO).
//!
//! The driver feeds it the lines the printer sent ([`Host::receive_line`]) and the
//! passing of time ([`Host::handle_timeout`] at [`Host::poll_timeout`]), writes whatever
//! [`Host::poll_transmit`] returns, and reads [`Host::poll_event`]. Nothing in here
//! reads a clock, sleeps or touches a port, so every rule is tested with scripted
//! conversations (see `protocol_tests.rs`).
//!
//! Every line after the hello is numbered and checksummed and kept in a history, so a
//! resend replays exactly what was sent: lines are never reordered or rewritten. One
//! command is in flight by default; a window of several is also capped by the bytes in
//! flight, below the firmware's receive buffer.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use super::gcode::{MAX_LINE, Reply, Temperatures, clean, is_long_running, numbered, parse_reply};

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

/// A line in flight or in the history: its number, text and job line.
#[derive(Clone, Debug)]
struct Sent {
    n: u64,
    text: String,
    /// Index into the job's lines, for progress.
    job_line: Option<usize>,
}

#[derive(Clone, Debug)]
struct Job {
    lines: Vec<String>,
    /// Next line to number and send.
    next: usize,
    /// Lines acknowledged.
    acked: usize,
}

/// The host state machine.
#[derive(Debug)]
pub struct Host {
    config: HostConfig,
    state: State,
    firmware: FirmwareInfo,
    /// Number of the next new line.
    next_n: u64,
    history: VecDeque<Sent>,
    in_flight: VecDeque<(u64, usize, bool)>,
    /// Replaying history from this number up to `next_n - 1`.
    replay: Option<u64>,
    /// Host commands waiting to be sent (handshake, polls, end script).
    commands: VecDeque<String>,
    job: Option<Job>,
    /// Bytes that bypass everything (M112, M108).
    urgent: VecDeque<Vec<u8>>,
    events: VecDeque<Event>,
    /// A `Resend` arrived; its `ok` (if any) acknowledges nothing. Until then (or the
    /// deadline) nothing is sent, so the ok cannot be mistaken for a replayed line's.
    swallow_ok: Option<Instant>,
    /// Further requests for the same line expected from lines sent before the first.
    duplicate_resends: usize,
    last_resend: Option<(u64, u32)>,
    /// When the host gives up waiting for an `ok`.
    ok_deadline: Option<Instant>,
    timeouts: u32,
    /// Handshake: when the current wait ends, and hellos sent.
    connect_deadline: Option<Instant>,
    hellos_sent: u32,
    /// The handshake's M115 line number.
    probe_n: Option<u64>,
    next_poll: Option<Instant>,
    /// The firmware sends `busy:` while it works on long commands: then they need no
    /// longer timeout, the busy lines keep the ordinary one from running out.
    busy_seen: bool,
}

impl Host {
    /// A host that is not yet connected; call [`Host::connect`] once the port is open.
    pub fn new(config: HostConfig) -> Host {
        Host {
            config,
            state: State::Connecting,
            firmware: FirmwareInfo::default(),
            next_n: 1,
            history: VecDeque::new(),
            in_flight: VecDeque::new(),
            replay: None,
            commands: VecDeque::new(),
            job: None,
            urgent: VecDeque::new(),
            events: VecDeque::new(),
            swallow_ok: None,
            duplicate_resends: 0,
            last_resend: None,
            ok_deadline: None,
            timeouts: 0,
            connect_deadline: None,
            hellos_sent: 0,
            probe_n: None,
            next_poll: None,
            busy_seen: false,
        }
    }

    /// Where the host is.
    pub fn state(&self) -> State {
        self.state
    }

    /// What the firmware reported about itself.
    pub fn firmware(&self) -> &FirmwareInfo {
        &self.firmware
    }

    /// The port was just opened: wait for the board's `start` (or send the hello when
    /// none comes).
    pub fn connect(&mut self, now: Instant) {
        self.reset_link();
        self.state = State::Connecting;
        self.hellos_sent = 0;
        self.connect_deadline = Some(now + self.config.boot_wait);
    }

    /// Forgets everything about the line in flight: after a reset the firmware's line
    /// numbers start again.
    fn reset_link(&mut self) {
        self.next_n = 1;
        self.history.clear();
        self.in_flight.clear();
        self.replay = None;
        self.commands.clear();
        self.swallow_ok = None;
        self.duplicate_resends = 0;
        self.last_resend = None;
        self.ok_deadline = None;
        self.timeouts = 0;
        self.probe_n = None;
    }

    fn send_hello(&mut self, now: Instant) {
        // N0 M110 N0: the firmware's last line is 0, ours continue at 1.
        self.urgent.push_back(numbered(0, "M110 N0").into_bytes());
        self.hellos_sent += 1;
        self.connect_deadline = Some(now + self.config.hello_timeout);
    }

    /// Starts streaming `text` (a G-code file): comments and blank lines are dropped
    /// and a final M400 waits for the last move to finish.
    pub fn start_job(&mut self, text: &str) -> Result<usize, JobError> {
        if self.state != State::Idle {
            return Err(JobError::NotReady(match self.state {
                State::Connecting | State::Handshake => "still connecting",
                State::Dead => "the connection is closed",
                _ => "a job is running",
            }));
        }
        let mut lines = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            if let Some(command) = clean(raw) {
                // Room for `N<9 digits> ` and `*255`.
                let length = command.len() + 15;
                if length > MAX_LINE {
                    return Err(JobError::LineTooLong {
                        line: i + 1,
                        length,
                    });
                }
                lines.push(command.to_owned());
            }
        }
        if lines.is_empty() {
            return Err(JobError::Empty);
        }
        lines.push("M400".to_owned());
        let total = lines.len();
        self.job = Some(Job {
            lines,
            next: 0,
            acked: 0,
        });
        self.state = State::Printing;
        Ok(total)
    }

    /// Stops sending job lines (commands in flight still complete).
    pub fn pause(&mut self) {
        if self.state == State::Printing {
            self.state = State::Paused;
            self.events.push_back(Event::Paused);
        }
    }

    /// Continues a paused job with its next line.
    pub fn resume(&mut self) {
        if self.state == State::Paused {
            self.state = State::Printing;
            self.events.push_back(Event::Resumed);
        }
    }

    /// Cancels the job: no more job lines, M108 to break a heating wait (when the
    /// firmware acts on it at once), then the end script and M400.
    pub fn cancel(&mut self) {
        if !matches!(self.state, State::Printing | State::Paused) {
            return;
        }
        if let Some(job) = &mut self.job {
            job.next = job.lines.len();
        }
        if self.firmware.has("EMERGENCY_PARSER") {
            self.urgent.push_back(b"M108\n".to_vec());
        }
        self.commands.extend(self.config.end_script.iter().cloned());
        self.commands.push_back("M400".into());
        self.state = State::Cancelling;
    }

    /// Emergency stop: M112 ahead of everything (bare, then numbered), heaters off,
    /// and the connection is over.
    pub fn emergency_stop(&mut self) {
        if self.state == State::Dead {
            return;
        }
        self.urgent.push_back(b"M112\n".to_vec());
        self.urgent
            .push_back(numbered(self.next_n, "M112").into_bytes());
        self.urgent.push_back(b"M104 S0\n".to_vec());
        self.urgent.push_back(b"M140 S0\n".to_vec());
        self.die(Abort::EmergencyStop);
    }

    /// The port closed or failed.
    pub fn disconnected(&mut self, reason: &str) {
        if self.state != State::Dead {
            self.die(Abort::Disconnected(reason.to_owned()));
        }
    }

    fn die(&mut self, why: Abort) {
        if self.job.take().is_some() || matches!(self.state, State::Cancelling) {
            self.events.push_back(Event::Aborted(why.clone()));
        }
        self.state = State::Dead;
        self.ok_deadline = None;
        self.connect_deadline = None;
        self.events.push_back(Event::Dead(why));
    }

    fn abort_job(&mut self, why: Abort) {
        if self.job.take().is_some() {
            self.events.push_back(Event::Aborted(why));
        }
        self.commands.clear();
        if matches!(
            self.state,
            State::Printing | State::Paused | State::Cancelling
        ) {
            self.state = State::Idle;
        }
    }

    /// The next event, if any.
    pub fn poll_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }

    /// When [`Host::handle_timeout`] should be called next.
    pub fn poll_timeout(&self) -> Option<Instant> {
        [
            self.connect_deadline,
            self.ok_deadline,
            self.swallow_ok,
            self.next_poll,
        ]
        .into_iter()
        .flatten()
        .min()
    }

    fn bytes_in_flight(&self) -> usize {
        self.in_flight.iter().map(|f| f.1).sum()
    }

    /// Whether the command whose `ok` comes next is a long one. Only the oldest line
    /// counts: a lost ordinary line ahead of an M400 must still time out.
    fn long_in_flight(&self) -> bool {
        self.in_flight.front().is_some_and(|f| f.2)
    }

    fn arm_ok_deadline(&mut self, now: Instant) {
        self.ok_deadline = if self.in_flight.is_empty() {
            None
        } else if self.long_in_flight() && !self.busy_seen {
            Some(now + self.config.long_timeout)
        } else {
            Some(now + self.config.ok_timeout)
        };
    }

    /// The next bytes to write to the port, if any may be sent now.
    pub fn poll_transmit(&mut self, now: Instant) -> Option<Vec<u8>> {
        if let Some(bytes) = self.urgent.pop_front() {
            return Some(bytes);
        }
        if self.state == State::Dead || self.state == State::Connecting || self.swallow_ok.is_some()
        {
            return None;
        }
        let sent = self.next_line()?;
        let wire = numbered(sent.n, &sent.text);
        let room = self.in_flight.len() < self.config.window.max(1)
            && (self.in_flight.is_empty()
                || self.bytes_in_flight() + wire.len() <= self.config.rx_buffer);
        if !room {
            return None;
        }
        self.take_line(&sent);
        self.in_flight
            .push_back((sent.n, wire.len(), is_long_running(&sent.text)));
        self.arm_ok_deadline(now);
        Some(wire.into_bytes())
    }

    /// What would be sent next (replayed history first, then host commands, then the
    /// job), without taking it.
    fn next_line(&self) -> Option<Sent> {
        if let Some(n) = self.replay {
            return self.history.iter().find(|s| s.n == n).cloned();
        }
        if let Some(c) = self.commands.front() {
            return Some(Sent {
                n: self.next_n,
                text: c.clone(),
                job_line: None,
            });
        }
        if self.state == State::Printing {
            let job = self.job.as_ref()?;
            let text = job.lines.get(job.next)?;
            return Some(Sent {
                n: self.next_n,
                text: text.clone(),
                job_line: Some(job.next),
            });
        }
        None
    }

    /// Commits to sending `sent` (as [`Host::next_line`] gave it).
    fn take_line(&mut self, sent: &Sent) {
        if let Some(n) = self.replay {
            self.replay = (n + 1 < self.next_n).then_some(n + 1);
            return;
        }
        if sent.job_line.is_some() {
            if let Some(job) = &mut self.job {
                job.next += 1;
            }
        } else {
            self.commands.pop_front();
        }
        self.next_n += 1;
        self.history.push_back(sent.clone());
        while self.history.len() > self.config.history.max(16) {
            self.history.pop_front();
        }
    }

    /// A line the printer sent (decoded, without the newline).
    pub fn receive_line(&mut self, line: &str, now: Instant) {
        let line = line.trim_matches(|c: char| c.is_whitespace() || c == '\0');
        if line.is_empty() || self.state == State::Dead {
            return;
        }
        let reply = parse_reply(line);
        // A protocol reply other than `ok` after a `Resend` means that resend came
        // without its ok.
        if self.swallow_ok.is_some()
            && matches!(
                reply,
                Reply::Resend(_)
                    | Reply::LineError(_)
                    | Reply::MissingLineNumber(_)
                    | Reply::Start
                    | Reply::Fatal(_)
            )
        {
            self.swallow_ok = None;
        }
        match reply {
            Reply::Ok(temps) => {
                if let Some(t) = temps {
                    self.events.push_back(Event::Temperatures(t));
                }
                self.on_ok(now);
            }
            Reply::MissingLineNumber(text) => {
                self.events.push_back(Event::Log(text));
                self.on_ok(now);
            }
            Reply::Resend(n) => self.on_resend(n, now),
            Reply::Start => self.on_start(now),
            Reply::Busy => {
                self.busy_seen = true;
                self.timeouts = 0;
                self.arm_ok_deadline(now);
            }
            Reply::Wait => {}
            Reply::Temperatures(t) => self.events.push_back(Event::Temperatures(t)),
            Reply::Action(action) => self.on_action(action),
            Reply::LineError(text)
            | Reply::UnknownCommand(text)
            | Reply::OtherError(text)
            | Reply::Info(text) => {
                self.events.push_back(Event::Log(text));
            }
            Reply::Fatal(text) => {
                self.events.push_back(Event::Log(text.clone()));
                self.die(Abort::Fatal(text));
            }
            Reply::FirmwareInfo(text) => self.firmware.name = Some(text),
            Reply::Capability(name, on) => {
                self.firmware.capabilities.retain(|(c, _)| *c != name);
                self.firmware.capabilities.push((name, on));
            }
        }
    }

    fn on_ok(&mut self, now: Instant) {
        if self.swallow_ok.take().is_some() {
            return;
        }
        if self.state == State::Connecting {
            if self.hellos_sent > 0 {
                // The hello's ok: ask who we are talking to.
                self.state = State::Handshake;
                self.connect_deadline = None;
                self.probe_n = Some(self.next_n);
                self.commands.push_back("M115".into());
            }
            return;
        }
        self.timeouts = 0;
        if let Some((n, _, _)) = self.in_flight.pop_front() {
            self.acknowledged(n);
        }
        self.arm_ok_deadline(now);
        self.schedule_poll(now);
    }

    /// Line `n` was carried out.
    fn acknowledged(&mut self, n: u64) {
        if self.last_resend.is_some_and(|(k, _)| n >= k) {
            self.last_resend = None;
            self.duplicate_resends = 0;
        }
        if self.probe_n == Some(n) {
            self.probe_n = None;
            self.state = State::Idle;
            if self.firmware.has("AUTOREPORT_TEMP") {
                let secs = self.config.temperature_interval.as_secs().max(1);
                self.commands.push_back(format!("M155 S{secs}"));
            }
            self.events
                .push_back(Event::Connected(self.firmware.clone()));
            return;
        }
        let job_line = self
            .history
            .iter()
            .find(|s| s.n == n)
            .and_then(|s| s.job_line);
        if let (Some(i), Some(job)) = (job_line, &mut self.job) {
            job.acked = job.acked.max(i + 1);
            let (acked, total) = (job.acked, job.lines.len());
            self.events.push_back(Event::Progress { acked, total });
            if acked == total && self.state != State::Cancelling {
                self.job = None;
                self.state = State::Idle;
                self.events.push_back(Event::Finished);
            }
        }
        if self.state == State::Cancelling && self.commands.is_empty() && self.in_flight.is_empty()
        {
            self.job = None;
            self.state = State::Idle;
            self.events.push_back(Event::Cancelled);
        }
    }

    fn on_resend(&mut self, k: u64, now: Instant) {
        self.timeouts = 0;
        // Each request is followed by an ok that acknowledges no line.
        self.swallow_ok = Some(now + self.config.resend_ok_wait);
        if self.state == State::Connecting {
            return;
        }
        let (same, count) = match self.last_resend {
            Some((last, c)) if last == k => (true, c + 1),
            _ => (false, 1),
        };
        if same && self.duplicate_resends > 0 {
            // Caused by a line sent before the first request: already handled.
            self.duplicate_resends -= 1;
            return;
        }
        self.last_resend = Some((k, count));
        if count >= self.config.max_same_resend {
            self.die(Abort::Stuck(k, count));
            return;
        }
        // Everything before k arrived: those lines are done.
        while self.in_flight.front().is_some_and(|f| f.0 < k) {
            let (n, _, _) = self.in_flight.pop_front().expect("checked");
            self.acknowledged(n);
        }
        if k == self.next_n && self.in_flight.is_empty() {
            // The line about to be sent: the printer has all the others.
            return;
        }
        if k >= self.next_n || !self.history.iter().any(|s| s.n == k) {
            self.die(Abort::NoHistory(k));
            return;
        }
        // Replay from k; the lines in flight after k will each draw the same request.
        self.duplicate_resends = self.in_flight.iter().filter(|f| f.0 > k).count();
        self.in_flight.clear();
        self.replay = Some(k);
        self.arm_ok_deadline(now);
        self.events
            .push_back(Event::Log(format!("resending from line {k}")));
    }

    fn on_start(&mut self, now: Instant) {
        match self.state {
            State::Connecting => {
                // Booted: say hello now rather than at the end of the wait.
                if self.hellos_sent == 0 {
                    self.send_hello(now);
                }
            }
            _ => {
                self.events
                    .push_back(Event::Log("the printer reset (start)".into()));
                self.abort_job(Abort::Reset);
                self.reset_link();
                self.state = State::Connecting;
                self.hellos_sent = 0;
                self.send_hello(now);
            }
        }
    }

    fn on_action(&mut self, action: String) {
        match action.as_str() {
            "pause" => self.pause(),
            "resume" => self.resume(),
            "cancel" => self.cancel(),
            _ => {}
        }
        self.events.push_back(Event::Action(action));
    }

    /// Time passed: call at (or after) [`Host::poll_timeout`].
    pub fn handle_timeout(&mut self, now: Instant) {
        if self.connect_deadline.is_some_and(|d| now >= d) {
            match self.state {
                State::Connecting if self.hellos_sent < self.config.hellos.max(1) => {
                    self.send_hello(now)
                }
                State::Connecting => self.die(Abort::NoHandshake(self.hellos_sent)),
                _ => self.connect_deadline = None,
            }
        }
        if self.swallow_ok.is_some_and(|d| now >= d) {
            self.swallow_ok = None;
        }
        if self.ok_deadline.is_some_and(|d| now >= d) {
            self.timeouts += 1;
            if self.timeouts >= self.config.max_timeouts {
                self.die(Abort::NoAnswer(self.timeouts));
                return;
            }
            // Probe with the last line sent, under its own number: a printer that never
            // got it carries it out, one that did asks for the next.
            if let Some(&(n, _, _)) = self.in_flight.back()
                && let Some(s) = self.history.iter().find(|s| s.n == n)
            {
                self.urgent.push_back(numbered(s.n, &s.text).into_bytes());
                self.events
                    .push_back(Event::Log(format!("no ok in time: sending line {n} again")));
            }
            self.ok_deadline = Some(now + self.config.ok_timeout);
        }
        if self.next_poll.is_some_and(|d| now >= d) {
            self.poll_temperatures(now);
        }
    }

    /// Without temperature autoreport, ask for M105 every interval while connected.
    fn schedule_poll(&mut self, now: Instant) {
        let connected = matches!(self.state, State::Idle | State::Printing | State::Paused);
        if !connected || self.firmware.has("AUTOREPORT_TEMP") {
            self.next_poll = None;
        } else if self.next_poll.is_none() {
            self.next_poll = Some(now + self.config.temperature_interval);
        }
    }

    fn poll_temperatures(&mut self, now: Instant) {
        self.next_poll = None;
        let connected = matches!(self.state, State::Idle | State::Printing | State::Paused);
        if connected && !self.commands.iter().any(|c| c == "M105") {
            self.commands.push_back("M105".into());
        }
        self.schedule_poll(now);
    }
}

#[cfg(test)]
#[path = "protocol_tests.rs"]
mod tests;
