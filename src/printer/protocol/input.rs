//! What comes in: lines the printer sent and the passing of time.

use std::time::Instant;

use super::timer::Timer;
use super::{Abort, Event, Host, State};
use crate::printer::gcode::{Reply, numbered, parse_reply};

impl Host {
    /// A line the printer sent (decoded, without the newline).
    pub fn receive_line(&mut self, line: &str, now: Instant) {
        let line = line.trim_matches(|c: char| c.is_whitespace() || c == '\0');
        if line.is_empty() || self.state == State::Dead {
            return;
        }
        let reply = parse_reply(line);
        // A protocol reply other than `ok` after a `Resend` means that resend came
        // without its ok.
        if self.timers.is_set(Timer::ResendOk)
            && matches!(
                reply,
                Reply::Resend(_)
                    | Reply::LineError(_)
                    | Reply::MissingLineNumber(_)
                    | Reply::Start
                    | Reply::Fatal(_)
            )
        {
            self.timers.stop(Timer::ResendOk);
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
            Reply::Wait => self.on_wait(now),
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
        if self.timers.is_set(Timer::ResendOk) {
            self.timers.stop(Timer::ResendOk);
            return;
        }
        if self.state == State::Connecting {
            if self.hellos_sent > 0 {
                // The hello's ok: ask who we are talking to.
                self.state = State::Handshake;
                self.timers.stop(Timer::Connect);
                self.probe_n = Some(self.next_n);
                self.commands.push_back("M115".into());
            }
            return;
        }
        self.timeouts = 0;
        if let Some(f) = self.in_flight.pop_front() {
            self.acknowledged(f.n);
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
        if let (Some(i), Some(print)) = (job_line, &mut self.print) {
            print.acked = print.acked.max(i + 1);
            let (acked, total) = (print.acked, print.lines.len());
            self.events.push_back(Event::Progress { acked, total });
            if acked == total && self.state != State::Cancelling {
                self.print = None;
                self.state = State::Idle;
                self.events.push_back(Event::Finished);
            }
        }
        if self.state == State::Cancelling && self.commands.is_empty() && self.in_flight.is_empty()
        {
            self.print = None;
            self.state = State::Idle;
            self.events.push_back(Event::Cancelled);
        }
    }

    fn on_resend(&mut self, k: u64, now: Instant) {
        self.timeouts = 0;
        // Each request is followed by an ok that acknowledges no line.
        self.timers
            .set(Timer::ResendOk, now + self.config.resend_ok_wait);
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
        while let Some(f) = self.in_flight.front().copied()
            && f.n < k
        {
            self.in_flight.pop_front();
            self.acknowledged(f.n);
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
        self.duplicate_resends = self.in_flight.iter().filter(|f| f.n > k).count();
        self.in_flight.clear();
        self.replay = Some(k);
        self.arm_ok_deadline(now);
        self.events
            .push_back(Event::Log(format!("resending from line {k}")));
        self.events.push_back(Event::Resent { from: k });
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
        for timer in Timer::ALL {
            if !self.timers.take_expired(timer, now) {
                continue;
            }
            match timer {
                Timer::Connect => self.connect_timed_out(now),
                // The resend came without its ok: go on as if it had come.
                Timer::ResendOk => {}
                Timer::Ok => self.ok_timed_out(now),
                Timer::TemperaturePoll => self.poll_temperatures(now),
            }
            if self.state == State::Dead {
                return;
            }
        }
    }

    fn connect_timed_out(&mut self, now: Instant) {
        match self.state {
            State::Connecting if self.hellos_sent < self.config.hellos.max(1) => {
                self.send_hello(now)
            }
            State::Connecting => self.die(Abort::NoHandshake(self.hellos_sent)),
            _ => {}
        }
    }

    fn ok_timed_out(&mut self, now: Instant) {
        self.probe(now, "no ok in time");
    }

    /// `wait`: the firmware is idle with nothing queued. Lines in flight for a while
    /// then never arrived, or their `ok`s were lost: probe now, as the ok-timeout
    /// would later. Never taken as an `ok` (that would skip a lost line).
    fn on_wait(&mut self, now: Instant) {
        let grace = self.config.wait_grace;
        let settled = |at: Instant| now.saturating_duration_since(at) >= grace;
        let stale = self.in_flight.back().is_some_and(|f| settled(f.sent_at))
            && self.probed_at.is_none_or(settled);
        let busy = self.long_in_flight() || self.timers.is_set(Timer::ResendOk);
        let streaming = matches!(
            self.state,
            State::Idle | State::Printing | State::Paused | State::Cancelling | State::Handshake
        );
        if stale && !busy && streaming {
            self.probe(now, "the printer waits with a line unanswered");
        }
    }

    /// Sends the last line in flight again under its own number: a printer that never
    /// got it carries it out, one that did asks for the next. Counts towards
    /// [`HostConfig::max_timeouts`](super::HostConfig::max_timeouts).
    fn probe(&mut self, now: Instant, why: &str) {
        self.timeouts += 1;
        if self.timeouts >= self.config.max_timeouts {
            self.die(Abort::NoAnswer(self.timeouts));
            return;
        }
        if let Some(last) = self.in_flight.back()
            && let Some(s) = self.history.iter().find(|s| s.n == last.n)
        {
            self.urgent.push_back(numbered(s.n, &s.text).into_bytes());
            self.events
                .push_back(Event::Log(format!("{why}: sending line {} again", s.n)));
            self.events.push_back(Event::Resent { from: s.n });
        }
        self.probed_at = Some(now);
        self.timers.set(Timer::Ok, now + self.config.ok_timeout);
    }

    /// Without temperature autoreport, ask for M105 every interval while connected.
    fn schedule_poll(&mut self, now: Instant) {
        let connected = matches!(self.state, State::Idle | State::Printing | State::Paused);
        if !connected || self.firmware.has("AUTOREPORT_TEMP") {
            self.timers.stop(Timer::TemperaturePoll);
        } else if !self.timers.is_set(Timer::TemperaturePoll) {
            self.timers.set(
                Timer::TemperaturePoll,
                now + self.config.temperature_interval,
            );
        }
    }

    fn poll_temperatures(&mut self, now: Instant) {
        self.timers.stop(Timer::TemperaturePoll);
        let connected = matches!(self.state, State::Idle | State::Printing | State::Paused);
        if connected && !self.commands.iter().any(|c| c == "M105") {
            self.commands.push_back("M105".into());
        }
        self.schedule_poll(now);
    }
}
