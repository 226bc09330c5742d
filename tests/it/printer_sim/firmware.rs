//! The firmware loop: bytes in from the pty through the emergency parser into the
//! receive buffer, one line at a time framed and checked the flavour's way, timers (the
//! command running, busy lines, autoreports), and lines out.

mod commands;

use std::collections::VecDeque;
use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread;
use std::time::{Duration, Instant};

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

use super::gcode::{
    command_word, find, frame_klipper, frame_rrf, skip_line_number, strtol, text, xor,
};
use super::{Faults, Flavor, Shared, SimConfig, default_capabilities, lock};

/// Marlin's `MAX_CMD_SIZE`: longer lines are cut to this many bytes minus one.
const MAX_CMD_SIZE: usize = 96;
/// How long `disconnect_after` waits between the last `ok` and closing the pty.
const LINGER: Duration = Duration::from_millis(250);
/// The longest wait in the firmware loop, so `stop` is noticed quickly.
const TICK: Duration = Duration::from_millis(20);
/// What a Marlin board prints after boot garbage.
pub(super) const MARLIN_BANNER: [&str; 6] = [
    "start",
    "echo: External Reset",
    "Marlin 2.1.2",
    "echo: Last Updated: 2022-12-22 | Author: (cleave, sim)",
    "echo: Compiled: Jan  1 2023",
    "echo: Free Memory: 2841  PlannerBufferBytes: 1152",
];
const MARLIN_FIRMWARE: &str = "FIRMWARE_NAME:Marlin 2.1.2 (sim) \
    SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 \
    MACHINE_TYPE:cleave-sim EXTRUDER_COUNT:1";
const RRF_FIRMWARE: &str = "FIRMWARE_NAME: RepRapFirmware for Duet 3 MB6HC \
    FIRMWARE_VERSION: 3.5.1 ELECTRONICS: Duet 3 MB6HC v1.01 FIRMWARE_DATE: 2024-04-19";
pub(super) const KILLED: &str = "Error:Printer halted. kill() called!";
const DEFAULT_HOTEND: f64 = 210.0;
const DEFAULT_BED: f64 = 60.0;

enum Mode {
    Running,
    /// Marlin after kill() (M112, a fatal error), RRF after M112: reads and discards.
    Halted,
    /// Klipper after a shutdown: answers every command with `!! reason` + `ok`.
    Shutdown(String),
}

/// The command the firmware is busy with.
struct Running {
    cmd: String,
    done_at: Instant,
    next_busy: Option<Instant>,
    heating: bool,
}

/// The line errors Marlin answers with `Resend:`.
enum LineError {
    LineNumber,
    Checksum,
    NoChecksum,
}

pub(super) struct Firmware {
    flavor: Flavor,
    faults: Faults,
    capabilities: Vec<(String, bool)>,
    master: File,
    shared: Arc<Shared>,
    line_rng: ChaCha8Rng,
    ok_rng: ChaCha8Rng,
    /// The firmware's receive buffer.
    rx: VecDeque<u8>,
    /// The current incoming line as the emergency parser sees it.
    isr: Vec<u8>,
    connected: bool,
    closed: bool,
    mode: Mode,
    last_n: i64,
    pos: [f64; 4],
    /// G91 (Klipper: `absolute_coord` off).
    relative: bool,
    /// M83 (Marlin/RRF: also set by G90/G91).
    relative_e: bool,
    hotend: f64,
    bed: f64,
    autoreport: Option<Duration>,
    next_report: Option<Instant>,
    current: Option<Running>,
    job_done: u32,
    /// When `disconnect_after` closes the master.
    close_at: Option<Instant>,
    /// When an idle firmware says `wait` next (`Faults::idle_wait`).
    next_wait: Option<Instant>,
}

impl Firmware {
    pub(super) fn new(config: SimConfig, master: File, shared: Arc<Shared>) -> Self {
        let mut line_rng = ChaCha8Rng::seed_from_u64(config.faults.seed);
        line_rng.set_stream(1);
        let mut ok_rng = ChaCha8Rng::seed_from_u64(config.faults.seed);
        ok_rng.set_stream(2);
        let capabilities = if config.capabilities.is_empty() {
            default_capabilities()
        } else {
            config.capabilities
        };
        let now = Instant::now();
        let next_wait = config.faults.idle_wait.map(|every| now + every);
        Firmware {
            flavor: config.flavor,
            autoreport: config.faults.temp_reports,
            next_report: config.faults.temp_reports.map(|every| now + every),
            faults: config.faults,
            capabilities,
            master,
            shared,
            line_rng,
            ok_rng,
            rx: VecDeque::new(),
            isr: Vec::new(),
            connected: false,
            closed: false,
            mode: Mode::Running,
            last_n: 0,
            pos: [0.0; 4],
            relative: false,
            relative_e: false,
            hotend: DEFAULT_HOTEND,
            bed: DEFAULT_BED,
            current: None,
            job_done: 0,
            close_at: None,
            next_wait,
        }
    }

    pub(super) fn run(mut self) {
        while !self.shared.stop.load(Ordering::Relaxed) && !self.closed {
            let now = Instant::now();
            let wait = if self.can_process() && self.has_line() {
                Duration::ZERO
            } else {
                self.next_deadline()
                    .map_or(TICK, |at| at.saturating_duration_since(now))
                    .min(TICK)
            };
            self.poll_input(wait);
            let now = Instant::now();
            if self.close_at.is_some_and(|at| at <= now) {
                self.closed = true;
            }
            self.handle_timers(now);
            if self.can_process()
                && let Some(line) = self.take_line()
            {
                self.handle_line(line, now);
            }
        }
        if self.closed {
            lock(&self.shared).closed = true;
        }
        // Dropping self closes the master: the host reads EOF.
    }

    // ---- input ---------------------------------------------------------------------

    fn poll_input(&mut self, wait: Duration) {
        let room = self.read_room();
        let mut pfd = libc::pollfd {
            fd: self.master.as_raw_fd(),
            events: if room > 0 { libc::POLLIN } else { 0 },
            revents: 0,
        };
        let ms = wait.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd.
        let ready = unsafe { libc::poll(&mut pfd, 1, ms) };
        if ready < 0 {
            return; // EINTR
        }
        let hung_up = pfd.revents & libc::POLLHUP != 0;
        if !hung_up && !self.connected {
            self.on_connect(Instant::now());
        }
        if pfd.revents & libc::POLLIN != 0 {
            self.read_available();
        }
        if hung_up {
            if self.connected {
                self.on_disconnect();
            }
            // poll reports POLLHUP at once while nobody has the slave open.
            thread::sleep(Duration::from_millis(5));
        }
    }

    /// How many bytes may be read from the pty now: Klipper stops reading when its
    /// buffer is full (backpressure); the others read everything and drop what overflows.
    fn read_room(&self) -> usize {
        match (self.flavor, self.faults.rx_buffer) {
            (Flavor::Klipper, Some(cap)) => cap.saturating_sub(self.rx.len()),
            _ => usize::MAX,
        }
    }

    fn read_available(&mut self) {
        let mut buf = [0u8; 4096];
        loop {
            let want = self.read_room().min(buf.len());
            if want == 0 {
                return;
            }
            match (&self.master).read(&mut buf[..want]) {
                Ok(0) => return,
                Ok(n) => self.receive(&buf[..n]),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                // WouldBlock: all read; EIO: the host closed the slave.
                Err(_) => return,
            }
        }
    }

    /// Bytes off the wire: through the emergency parser into the receive buffer.
    fn receive(&mut self, bytes: &[u8]) {
        if let Some(every) = self.faults.idle_wait {
            self.next_wait = Some(Instant::now() + every);
        }
        let cap = match (self.flavor, self.faults.rx_buffer) {
            (_, None) => usize::MAX,
            (Flavor::Klipper, Some(cap)) => cap,
            // A ring buffer of n bytes holds n - 1.
            (_, Some(cap)) => cap.saturating_sub(1),
        };
        let mut dropped = 0;
        for &b in bytes {
            self.isr_byte(b);
            if matches!(self.mode, Mode::Halted) || self.faults.silent {
                continue;
            }
            if self.rx.len() < cap {
                self.rx.push_back(b);
            } else {
                dropped += 1;
            }
        }
        if dropped > 0 {
            let mut record = lock(&self.shared);
            record.dropped_bytes += dropped;
            record
                .log
                .push(format!("rx buffer full: dropped {dropped} bytes"));
        }
    }

    fn isr_byte(&mut self, b: u8) {
        if b == b'\n' || b == b'\r' {
            let line = std::mem::take(&mut self.isr);
            self.emergency(&line);
        } else if self.isr.len() < MAX_CMD_SIZE {
            self.isr.push(b);
        }
    }

    /// The emergency parser: M112 (and for Marlin/RRF M108) act as soon as they arrive,
    /// even behind a busy command or a full buffer. Klipper's reader always does this
    /// for M112; Marlin and RRF only with `EMERGENCY_PARSER`.
    fn emergency(&mut self, line: &[u8]) {
        let on = match self.flavor {
            Flavor::Klipper => true,
            Flavor::Marlin | Flavor::Rrf => self.cap("EMERGENCY_PARSER"),
        };
        if !on || !matches!(self.mode, Mode::Running) || self.faults.silent {
            return;
        }
        let body = String::from_utf8_lossy(skip_line_number(line.trim_ascii_start()));
        match command_word(&body).as_deref() {
            Some("M112") => self.kill("M112"),
            Some("M108") if self.flavor != Flavor::Klipper => {
                if let Some(run) = self.current.as_mut()
                    && run.heating
                {
                    run.done_at = Instant::now();
                    let cmd = run.cmd.clone();
                    self.log(format!("M108 broke the wait of {cmd:?}"));
                }
            }
            _ => {}
        }
    }

    fn on_connect(&mut self, now: Instant) {
        self.connected = true;
        self.log("host opened the port".into());
        if self.flavor == Flavor::Marlin && !self.faults.no_start {
            self.reboot(now);
        }
    }

    fn on_disconnect(&mut self) {
        self.connected = false;
        self.rx.clear();
        self.isr.clear();
        self.log("host closed the port".into());
    }

    fn can_process(&self) -> bool {
        self.connected
            && self.current.is_none()
            && !self.faults.silent
            && !matches!(self.mode, Mode::Halted)
    }

    fn rx_full(&self) -> bool {
        self.faults
            .rx_buffer
            .is_some_and(|cap| self.rx.len() + 1 >= cap)
    }

    fn has_line(&self) -> bool {
        self.rx_full() || self.rx.iter().any(|&b| b == b'\n' || b == b'\r')
    }

    /// The next non-empty line from the receive buffer (without its terminator). A full
    /// buffer without a terminator is taken whole, as garbage.
    fn take_line(&mut self) -> Option<Vec<u8>> {
        loop {
            let line: Vec<u8> = match self.rx.iter().position(|&b| b == b'\n' || b == b'\r') {
                Some(end) => {
                    let line = self.rx.drain(..end).collect();
                    self.rx.pop_front();
                    line
                }
                None if self.rx_full() => self.rx.drain(..).collect(),
                None => return None,
            };
            if !line.trim_ascii().is_empty() {
                return Some(line);
            }
        }
    }

    // ---- lines ---------------------------------------------------------------------

    fn handle_line(&mut self, mut raw: Vec<u8>, now: Instant) {
        let lose = uniform(&mut self.line_rng) < self.faults.lose_line_rate;
        let flip = uniform(&mut self.line_rng) < self.faults.flip_rate;
        if lose {
            self.log(format!("lost line {:?}", String::from_utf8_lossy(&raw)));
            return;
        }
        if flip {
            let at = (self.line_rng.next_u64() % raw.len() as u64) as usize;
            let bit = self.line_rng.next_u64() % 8;
            let before = String::from_utf8_lossy(&raw).into_owned();
            raw[at] ^= 1 << bit;
            self.log(format!("flipped bit {bit} of byte {at} in {before:?}"));
        }
        match self.flavor {
            Flavor::Marlin => {
                raw.truncate(MAX_CMD_SIZE - 1);
                match self.frame_marlin(&raw) {
                    Ok(cmd) => self.start_command(cmd, now),
                    Err(err) => self.line_error(err),
                }
            }
            Flavor::Klipper => self.start_command(frame_klipper(&raw), now),
            Flavor::Rrf => match frame_rrf(&raw) {
                Some(cmd) => self.start_command(cmd, now),
                None => self.log(format!(
                    "discarded {:?}: bad checksum",
                    String::from_utf8_lossy(&raw)
                )),
            },
        }
    }

    /// Marlin's `get_serial_commands`: the comment is cut off first; a line starting
    /// with `N` must be last N + 1 (unless it contains M110, whose own `N` is taken) and
    /// carry a correct checksum; lines without `N` are taken as they are.
    fn frame_marlin(&mut self, raw: &[u8]) -> Result<String, LineError> {
        let mut line = raw.trim_ascii_start();
        if let Some(semi) = line.iter().position(|&b| b == b';') {
            line = &line[..semi];
        }
        if line.first() != Some(&b'N') {
            let end = line.iter().position(|&b| b == b'*').unwrap_or(line.len());
            return Ok(text(&line[..end]));
        }
        let m110 = find(line, b"M110");
        let n_at = m110
            .and_then(|at| {
                line[at + 4..]
                    .iter()
                    .position(|&b| b == b'N')
                    .map(|j| at + 4 + j)
            })
            .unwrap_or(0);
        let n = strtol(&line[n_at + 1..]);
        if m110.is_none() && n != self.last_n + 1 {
            return Err(LineError::LineNumber);
        }
        let Some(star) = line.iter().rposition(|&b| b == b'*') else {
            return Err(LineError::NoChecksum);
        };
        if strtol(&line[star + 1..]) != i64::from(xor(&line[..star])) {
            return Err(LineError::Checksum);
        }
        self.last_n = n;
        Ok(text(skip_line_number(&line[..star])))
    }

    /// Marlin's `gcode_line_error` + `flush_and_request_resend`: the error, then the
    /// whole receive buffer is discarded (PR #13018), then `Resend:` and `ok`.
    fn line_error(&mut self, err: LineError) {
        let what = match err {
            LineError::LineNumber => "Line Number is not Last Line Number+1",
            LineError::Checksum => "checksum mismatch",
            LineError::NoChecksum => "No Checksum with line number",
        };
        self.send(&format!("Error:{what}, Last Line: {}", self.last_n));
        if !self.rx.is_empty() {
            self.log(format!(
                "discarded {} buffered bytes after an error",
                self.rx.len()
            ));
            self.rx.clear();
        }
        self.send(&format!("Resend: {}", self.last_n + 1));
        if !self.faults.resend_without_ok {
            self.send_ok("ok");
        }
    }

    // ---- time ----------------------------------------------------------------------

    fn next_deadline(&self) -> Option<Instant> {
        let run = self.current.as_ref();
        [
            run.map(|r| r.done_at),
            run.and_then(|r| r.next_busy),
            self.next_report,
            self.next_wait,
        ]
        .into_iter()
        .flatten()
        .min()
    }

    fn handle_timers(&mut self, now: Instant) {
        if matches!(self.mode, Mode::Halted) || self.faults.silent {
            return;
        }
        let mut busy_lines = 0;
        let mut heating = false;
        let mut done = false;
        if let Some(run) = self.current.as_mut() {
            while let Some(at) = run.next_busy
                && at <= now
                && at < run.done_at
            {
                busy_lines += 1;
                run.next_busy = Some(at + self.faults.busy_interval);
            }
            heating = run.heating;
            done = run.done_at <= now;
        }
        for _ in 0..busy_lines {
            self.send("echo:busy: processing");
            if heating {
                let line = format!("{} W:?", self.temp_line());
                self.send(&line);
            }
        }
        if done && let Some(run) = self.current.take() {
            self.complete(run.cmd, now);
        }
        if let (Some(every), Some(at)) = (self.autoreport, self.next_report)
            && at <= now
        {
            let line = self.temp_line();
            self.send(&line);
            let next = at + every;
            self.next_report = Some(if next <= now { now + every } else { next });
        }
        if let (Some(every), Some(at)) = (self.faults.idle_wait, self.next_wait)
            && at <= now
        {
            let idle = matches!(self.mode, Mode::Running)
                && self.connected
                && self.current.is_none()
                && !self.has_line();
            if idle {
                self.send("wait");
            }
            self.next_wait = Some(now + every);
        }
    }

    fn temp_line(&self) -> String {
        let (t, b) = (self.hotend, self.bed);
        match self.flavor {
            Flavor::Marlin => format!("T:{t:.1} /{t:.1} B:{b:.1} /{b:.1} @:0 B@:0"),
            Flavor::Klipper => format!("B:{b:.1} /{b:.1} T0:{t:.1} /{t:.1}"),
            Flavor::Rrf => format!("T:{t:.1} /{t:.1} B:{b:.1} /{b:.1}"),
        }
    }

    // ---- output --------------------------------------------------------------------

    fn send_ok(&mut self, ok: &str) {
        if uniform(&mut self.ok_rng) < self.faults.lose_ok_rate {
            self.log(format!("lost {ok:?}"));
            return;
        }
        self.send(ok);
    }

    fn send(&mut self, line: &str) {
        self.write_line(line.as_bytes());
    }

    /// Writes one line (and `\n`) to the host. Nothing goes out while unplugged or
    /// silent; a host that does not read loses what does not fit in the pty.
    fn write_line(&mut self, line: &[u8]) {
        if !self.connected || self.faults.silent {
            return;
        }
        let mut bytes = line.to_vec();
        bytes.push(b'\n');
        match (&self.master).write(&bytes) {
            Ok(n) if n == bytes.len() => {
                lock(&self.shared)
                    .sent
                    .push(String::from_utf8_lossy(line).into_owned());
            }
            Ok(n) => self.log(format!("pty full: {} bytes not sent", bytes.len() - n)),
            Err(e) => self.log(format!("write failed: {e}")),
        }
    }

    fn log(&self, event: String) {
        lock(&self.shared).log.push(event);
    }
}

/// A uniform draw in [0, 1) with 53 random bits.
fn uniform(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}
