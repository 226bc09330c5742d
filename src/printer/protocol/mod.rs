//! The host side of the Marlin serial protocol as a pure state machine (sans-IO).
//!
//! The driver feeds it the lines the printer sent ([`Host::receive_line`]) and the
//! passing of time ([`Host::handle_timeout`] at [`Host::poll_timeout`]), writes whatever
//! [`Host::poll_transmit`] returns, and reads [`Host::poll_event`]. Nothing in here
//! reads a clock, sleeps or touches a port, so every rule is tested with scripted
//! conversations (the `tests` module).
//!
//! Every line after the hello is numbered and checksummed and kept in a history, so a
//! resend replays exactly what was sent: lines are never reordered or rewritten. One
//! command is in flight by default; a window of several is also capped by the bytes in
//! flight, below the firmware's receive buffer.

mod input;
mod timer;
mod types;

use std::collections::VecDeque;
use std::time::Instant;

use super::gcode::{MAX_LINE, clean, is_long_running, numbered};
use timer::{Timer, TimerTable};
pub use types::{Abort, Event, FirmwareInfo, HostConfig, JobError, State};

/// A line in flight or in the history: its number, text and job line.
#[derive(Clone, Debug)]
struct Sent {
    n: u64,
    text: String,
    /// Index into the job's lines, for progress.
    job_line: Option<usize>,
}

/// A line sent and not yet acknowledged.
#[derive(Clone, Copy, Debug)]
struct InFlight {
    /// Its line number.
    n: u64,
    /// Its size on the wire, newline included (for the receive-buffer budget).
    bytes: usize,
    /// A long-running command (G28, M109, …): its `ok` may take minutes.
    long: bool,
    /// When it was written (first, or last replayed).
    sent_at: Instant,
}

/// The G-code file being streamed (the daemon's job is a different thing: the file's
/// way through the folders).
#[derive(Clone, Debug)]
struct PrintFile {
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
    in_flight: VecDeque<InFlight>,
    /// Replaying history from this number up to `next_n - 1`.
    replay: Option<u64>,
    /// Host commands waiting to be sent (handshake, polls, end script).
    commands: VecDeque<String>,
    print: Option<PrintFile>,
    /// Bytes that bypass everything (M112, M108).
    urgent: VecDeque<Vec<u8>>,
    events: VecDeque<Event>,
    /// Every deadline. While [`Timer::ResendOk`] runs, a `Resend` arrived whose `ok` (if
    /// any) acknowledges nothing: until it comes (or the timer runs out) nothing is
    /// sent, so that ok cannot be mistaken for a replayed line's.
    timers: TimerTable,
    /// Further requests for the same line expected from lines sent before the first.
    duplicate_resends: usize,
    last_resend: Option<(u64, u32)>,
    /// Ok-timeouts in a row.
    timeouts: u32,
    /// Hellos sent in this handshake.
    hellos_sent: u32,
    /// The handshake's M115 line number.
    probe_n: Option<u64>,
    /// When the last probe (a line sent again for want of its ok) went out.
    probed_at: Option<Instant>,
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
            print: None,
            urgent: VecDeque::new(),
            events: VecDeque::new(),
            timers: TimerTable::default(),
            duplicate_resends: 0,
            last_resend: None,
            timeouts: 0,
            hellos_sent: 0,
            probe_n: None,
            probed_at: None,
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
        self.timers.set(Timer::Connect, now + self.config.boot_wait);
    }

    /// Forgets everything about the line in flight: after a reset the firmware's line
    /// numbers start again.
    fn reset_link(&mut self) {
        self.next_n = 1;
        self.history.clear();
        self.in_flight.clear();
        self.replay = None;
        self.commands.clear();
        self.timers.stop(Timer::ResendOk);
        self.timers.stop(Timer::Ok);
        self.duplicate_resends = 0;
        self.last_resend = None;
        self.timeouts = 0;
        self.probe_n = None;
        self.probed_at = None;
    }

    fn send_hello(&mut self, now: Instant) {
        // N0 M110 N0: the firmware's last line is 0, ours continue at 1.
        self.urgent.push_back(numbered(0, "M110 N0").into_bytes());
        self.hellos_sent += 1;
        self.timers
            .set(Timer::Connect, now + self.config.hello_timeout);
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
        self.print = Some(PrintFile {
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
        if let Some(print) = &mut self.print {
            print.next = print.lines.len();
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
        if self.print.take().is_some() || matches!(self.state, State::Cancelling) {
            self.events.push_back(Event::Aborted(why.clone()));
        }
        self.state = State::Dead;
        self.timers.stop(Timer::Ok);
        self.timers.stop(Timer::Connect);
        self.events.push_back(Event::Dead(why));
    }

    fn abort_job(&mut self, why: Abort) {
        if self.print.take().is_some() {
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
        self.timers.next_timeout()
    }

    fn bytes_in_flight(&self) -> usize {
        self.in_flight.iter().map(|f| f.bytes).sum()
    }

    /// Whether the command whose `ok` comes next is a long one. Only the oldest line
    /// counts: a lost ordinary line ahead of an M400 must still time out.
    fn long_in_flight(&self) -> bool {
        self.in_flight.front().is_some_and(|f| f.long)
    }

    fn arm_ok_deadline(&mut self, now: Instant) {
        let wait = if self.in_flight.is_empty() {
            None
        } else if self.long_in_flight() && !self.busy_seen {
            Some(self.config.long_timeout)
        } else {
            Some(self.config.ok_timeout)
        };
        self.timers.set_or_stop(Timer::Ok, wait.map(|w| now + w));
    }

    /// The next bytes to write to the port, if any may be sent now.
    pub fn poll_transmit(&mut self, now: Instant) -> Option<Vec<u8>> {
        if let Some(bytes) = self.urgent.pop_front() {
            return Some(bytes);
        }
        if self.state == State::Dead
            || self.state == State::Connecting
            || self.timers.is_set(Timer::ResendOk)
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
        self.in_flight.push_back(InFlight {
            n: sent.n,
            bytes: wire.len(),
            long: is_long_running(&sent.text),
            sent_at: now,
        });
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
            let print = self.print.as_ref()?;
            let text = print.lines.get(print.next)?;
            return Some(Sent {
                n: self.next_n,
                text: text.clone(),
                job_line: Some(print.next),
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
            if let Some(print) = &mut self.print {
                print.next += 1;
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
}

#[cfg(test)]
mod tests;
