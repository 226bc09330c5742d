//! A simulated printer firmware behind a real pseudo-terminal, for the printer tests.
//!
//! [`Sim::start`] opens a pty pair, puts the slave side in raw mode and runs a firmware on
//! the master side in a std thread. The host under test opens [`Sim::path`] (`/dev/pts/N`)
//! like any serial port: with tokio-serial, `cleave print --port PATH`, or plain
//! `std::fs::OpenOptions` (read + write). The firmware follows
//! `shared/notes/printer-protocol-and-slicers.md` §1–2: Marlin 2.1 by default, Klipper's pty
//! and RepRapFirmware 3 as [`Flavor`]s. [`Faults`] adds seeded, reproducible misbehaviour:
//! bit errors, lost lines and `ok`s, an overflowing receive buffer, busy waits, resets,
//! disconnects and fatal errors.
//!
//! The firmware records what it ran ([`Sim::executed`], [`Sim::job`], [`Sim::position`]),
//! so a test can check the exactly-once property: every job line ran once, in order.
//!
//! # Connection model
//! Opening the slave plugs the board in and closing it unplugs it (the master sees
//! `POLLHUP` while no slave is open). A Marlin board resets on every open (as DTR does to
//! an AVR board) and prints garbage bytes and its boot banner, unless `no_start` is set;
//! Klipper and RRF print nothing on open. While unplugged the firmware sends nothing and
//! forgets its receive buffer. `disconnect_after` closes the master: the host reads EOF
//! and the device node disappears.
//!
//! # Timing model
//! Bytes are read from the pty as soon as they arrive (that is "the wire"), through the
//! emergency parser, into the firmware's receive buffer (`rx_buffer` bytes, unbounded by
//! default). The firmware takes one line at a time from that buffer, checks it and runs
//! it; a command occupies the firmware for `command_time` (or `long_time`) and its `ok`
//! is sent when it finishes. There is no separate BUFSIZE command queue: a line is checked
//! only when the previous command has finished.
//!
//! # Where it departs from real firmware
//! - A bit flip that turns the leading `N` into `n` makes the line unknown (`Unknown
//!   command` + `ok`). Real Marlin's parser would skip `n<digits>` and run the rest
//!   unchecked, which no host can guard against; the sim keeps single-bit errors caught.
//! - What the emergency parser acts on (M112, M108) is not subject to `flip_rate` or
//!   `lose_line_rate`, which apply when the firmware takes the line from its buffer.
//! - RRF with `flip_rate`: a flip that makes a `;` hides the checksum in a comment, and
//!   RRF (checksums not required) runs the cut line, as a real Duet would. Exactly-once
//!   can break there; Marlin answers such a line with `No Checksum`.
//!
//! Layout: `firmware.rs` (the loop: input, framing, timers, output),
//! `firmware/commands.rs` (what each command does and answers), `gcode.rs` (parsing
//! helpers), `tests.rs` (a raw std host and tests of the simulation itself).

#![allow(
    dead_code,
    reason = "fixture API for the printer tests; not every item has a user yet"
)]

use std::ffi::CStr;
use std::fs::{File, OpenOptions};
use std::io;
use std::mem::MaybeUninit;
use std::os::fd::{AsRawFd, FromRawFd};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::{self, JoinHandle};
use std::time::Duration;

mod firmware;
mod gcode;
mod tests;

use firmware::Firmware;
use gcode::{command_word, xor};

/// Which firmware's serial behaviour the simulation plays.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Flavor {
    /// Marlin 2.1: boot banner, line numbers and checksums checked, `Resend:` on errors.
    #[default]
    Marlin,
    /// Klipper's pty (klippy `GCodeIO`): no banner, `N` and `*` stripped and ignored,
    /// never `Resend`, errors as `!! msg` + `ok`, information as `// msg`.
    Klipper,
    /// RepRapFirmware 3: a bad checksum discards the line silently (no reply at all),
    /// line numbers are not checked for sequence, otherwise `ok` per command.
    Rrf,
}

/// Misbehaviour to inject. Everything defaults to "none"; the random faults are drawn
/// from ChaCha8 seeded with `seed` (one stream for received lines, one for `ok`s), so a
/// host that sends the same bytes sees the same faults.
#[derive(Clone, Debug)]
pub struct Faults {
    /// Seed of the fault streams.
    pub seed: u64,
    /// Probability that a received line gets one random bit flipped before parsing
    /// (Marlin: checksum error; RRF: silent discard). A flipped byte that becomes `\n`
    /// stays inside the line: the flip happens after framing.
    pub flip_rate: f64,
    /// Probability that a received line vanishes: no reply at all, not executed.
    pub lose_line_rate: f64,
    /// Probability that an `ok` the firmware sends (also `ok T:..` and the `ok` after a
    /// `Resend:`) is not sent. The command still ran.
    pub lose_ok_rate: f64,
    /// After `Resend:` send no `ok` (some Marlin versions and states, issue #18955).
    pub resend_without_ok: bool,
    /// Size of the firmware's receive buffer in bytes, as a ring that holds one byte less
    /// (Marlin `RX_BUFFER_SIZE`). Marlin and RRF drop bytes that arrive while it is full,
    /// like an AVR without flow control; Klipper stops reading the pty instead (its
    /// backpressure, nothing is lost). `None`: unbounded.
    pub rx_buffer: Option<usize>,
    /// Time the firmware spends on one ordinary command before its `ok`.
    pub command_time: Duration,
    /// Long commands (G28, G29, G4, M109, M190, M400) take `long_time`; Marlin sends
    /// `echo:busy: processing` every `busy_interval` while they run (M109/M190 also a
    /// `T:.. W:?` line). Off: they take `command_time` like the rest.
    pub busy_commands: bool,
    /// Duration of a long command when `busy_commands` is on.
    pub long_time: Duration,
    /// Interval of the busy lines (zero: none).
    pub busy_interval: Duration,
    /// Unsolicited temperature reports (`T:210.0 /210.0 B:60.0 /60.0 @:0 B@:0`) from boot
    /// at this interval, as after `M155 S<n>`. `M155 S<n>` (Marlin with
    /// `Cap:AUTOREPORT_TEMP:1`) sets n seconds, `M155 S0` stops them.
    pub temp_reports: Option<Duration>,
    /// After the n-th job command (see [`is_housekeeping`]; n ≥ 1) behave like a board
    /// reset: forget the receive buffer, line number (last N = 0), position, modes and
    /// the command running; Marlin then sends garbage bytes, `start` and the banner.
    /// Happens once.
    pub reset_after: Option<u32>,
    /// After the n-th job command and its `ok` (plus 250 ms in which it does nothing, so
    /// the `ok` is not flushed by the hang-up) close the pty master: the host sees EOF /
    /// a read error, the device node disappears and the firmware thread ends.
    pub disconnect_after: Option<u32>,
    /// After the n-th job command (and its `ok`) send these line(s) (`\n`-separated, e.g.
    /// `Error:Thermal Runaway, system stopped! Heater_ID: bed`) and stop: Marlin adds
    /// `Error:Printer halted. kill() called!` unless given and then answers nothing,
    /// RRF answers nothing, Klipper answers `!! <first line>` + `ok` to every command.
    pub fatal_after: Option<(u32, String)>,
    /// Never send anything and execute nothing (a dead printer).
    pub silent: bool,
    /// Send nothing on open (a board whose USB does not reset it).
    pub no_start: bool,
    /// Say `wait` this long after the last byte received, and as often again, while
    /// idle with nothing queued: Marlin's `NO_TIMEOUTS`, Repetier, OctoPrint's virtual
    /// printer. `None`: never.
    pub idle_wait: Option<Duration>,
}

impl Default for Faults {
    fn default() -> Self {
        Faults {
            seed: 0,
            flip_rate: 0.0,
            lose_line_rate: 0.0,
            lose_ok_rate: 0.0,
            resend_without_ok: false,
            rx_buffer: None,
            command_time: Duration::ZERO,
            busy_commands: false,
            long_time: Duration::from_secs(1),
            busy_interval: Duration::from_millis(250),
            temp_reports: None,
            reset_after: None,
            disconnect_after: None,
            fatal_after: None,
            silent: false,
            no_start: false,
            idle_wait: None,
        }
    }
}

/// What to simulate.
#[derive(Clone, Debug, Default)]
pub struct SimConfig {
    /// The firmware.
    pub flavor: Flavor,
    /// Injected misbehaviour.
    pub faults: Faults,
    /// Marlin's `Cap:` lines in the M115 reply. `EMERGENCY_PARSER` also decides whether
    /// M112/M108 act on arrival (else they wait their turn), `AUTOREPORT_TEMP` whether
    /// M155 is known. Empty (the `Default`): [`default_capabilities`].
    pub capabilities: Vec<(String, bool)>,
}

impl SimConfig {
    /// A firmware of this flavour without faults.
    pub fn new(flavor: Flavor) -> Self {
        SimConfig {
            flavor,
            ..SimConfig::default()
        }
    }

    /// The same with these faults.
    pub fn with_faults(self, faults: Faults) -> Self {
        SimConfig { faults, ..self }
    }
}

/// The capabilities of a stock Marlin 2.1 build with the host features on.
pub fn default_capabilities() -> Vec<(String, bool)> {
    [
        ("SERIAL_XON_XOFF", false),
        ("BINARY_FILE_TRANSFER", false),
        ("EEPROM", true),
        ("AUTOREPORT_TEMP", true),
        ("AUTOREPORT_POS", false),
        ("PROGRESS", false),
        ("PRINT_JOB", true),
        ("AUTOLEVEL", false),
        ("Z_PROBE", false),
        ("SOFTWARE_POWER", false),
        ("TOGGLE_LIGHTS", false),
        ("EMERGENCY_PARSER", true),
        ("HOST_ACTION_COMMANDS", true),
        ("PROMPT_SUPPORT", false),
        ("SDCARD", false),
        ("THERMAL_PROTECTION", true),
    ]
    .into_iter()
    .map(|(name, on)| (name.to_string(), on))
    .collect()
}

/// Whether `cmd` is the host's own bookkeeping rather than a job line: M110 (line
/// numbers), M105 (temperatures), M114 (position), M115 (firmware info), M155
/// (autoreport). These do not count for `reset_after` and friends and are left out of
/// [`Sim::job`].
pub fn is_housekeeping(cmd: &str) -> bool {
    matches!(
        command_word(cmd).as_deref(),
        Some("M110" | "M105" | "M114" | "M115" | "M155")
    )
}

/// The XOR checksum of a line's bytes (everything before the `*`).
pub fn checksum(text: &str) -> u8 {
    xor(text.as_bytes())
}

/// A numbered line as a host sends it: `N<n> <cmd>*<checksum>`.
pub fn numbered(n: u64, cmd: &str) -> String {
    let body = format!("N{n} {cmd}");
    let cs = checksum(&body);
    format!("{body}*{cs}")
}

/// A simulated printer: a pty whose master side is driven by a firmware thread. Dropping
/// it stops the thread and closes the pty.
pub struct Sim {
    path: PathBuf,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Sim {
    /// Opens a pty and starts the firmware thread. Panics if no pty can be opened.
    pub fn start(config: SimConfig) -> Sim {
        let (master, path) = open_pty().expect("cannot open a pseudo-terminal");
        let shared = Arc::new(Shared::default());
        let firmware = Firmware::new(config, master, Arc::clone(&shared));
        let thread = thread::Builder::new()
            .name("printer-sim".into())
            .spawn(move || firmware.run())
            .expect("cannot start the printer simulation thread");
        Sim {
            path,
            shared,
            thread: Some(thread),
        }
    }

    /// The slave device to give the host (`/dev/pts/N`); already in raw mode.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every command the firmware processed, in order, as its text without `N`, checksum
    /// and comment (`"G1 X1 Y2"`). Includes the host's housekeeping (the `M110` handshake,
    /// M105, M115, …), commands the firmware did not know (answered `Unknown command`,
    /// e.g. a line whose `N` a bit flip destroyed) and M112. [`Sim::job`] leaves those
    /// out. A command is recorded when it finishes, just before its `ok`.
    pub fn executed(&self) -> Vec<String> {
        self.record()
            .executed
            .iter()
            .map(|e| e.text.clone())
            .collect()
    }

    /// The executed commands that the firmware knew and that are not housekeeping
    /// ([`is_housekeeping`]): what the job's own lines should match exactly once.
    pub fn job(&self) -> Vec<String> {
        self.record()
            .executed
            .iter()
            .filter(|e| e.job)
            .map(|e| e.text.clone())
            .collect()
    }

    /// X, Y, Z, E after the moves executed so far (G0–G3, G28, G90/G91, M82/M83, G92).
    pub fn position(&self) -> [f64; 4] {
        self.record().position
    }

    /// Every line the firmware sent, in order (bytes decoded lossily, without `\n`;
    /// boot garbage included, lost `ok`s not).
    pub fn sent(&self) -> Vec<String> {
        self.record().sent.clone()
    }

    /// What happened besides the protocol: faults injected (flipped bits, lost lines and
    /// `ok`s), bytes dropped or discarded, resets, disconnects. Same seed and same host
    /// bytes give the same log.
    pub fn log(&self) -> Vec<String> {
        self.record().log.clone()
    }

    /// Bytes dropped because the receive buffer was full (`rx_buffer`).
    pub fn dropped_bytes(&self) -> usize {
        self.record().dropped_bytes
    }

    /// Whether the firmware closed the pty (`disconnect_after`).
    pub fn is_closed(&self) -> bool {
        self.record().closed
    }

    /// Stops the firmware thread, closes the pty and returns [`Sim::executed`].
    pub fn stop(mut self) -> Vec<String> {
        if let Some(thread) = self.halt_thread() {
            assert!(thread.join().is_ok(), "the printer simulation panicked");
        }
        self.executed()
    }

    fn halt_thread(&mut self) -> Option<JoinHandle<()>> {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.thread.take()
    }

    fn record(&self) -> MutexGuard<'_, Record> {
        lock(&self.shared)
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        if let Some(thread) = self.halt_thread() {
            let _ = thread.join();
        }
    }
}

#[derive(Default)]
struct Shared {
    stop: AtomicBool,
    record: Mutex<Record>,
}

#[derive(Default)]
struct Record {
    executed: Vec<Executed>,
    position: [f64; 4],
    sent: Vec<String>,
    log: Vec<String>,
    dropped_bytes: usize,
    closed: bool,
}

struct Executed {
    text: String,
    job: bool,
}

fn lock(shared: &Shared) -> MutexGuard<'_, Record> {
    shared.record.lock().unwrap_or_else(|e| e.into_inner())
}

/// Opens a pty master (non-blocking, close-on-exec) and returns it with the slave's path.
/// The slave is opened once to put it in raw mode (no echo, no line editing, no CR/LF
/// translation; the setting stays with the pty) and closed again, so the master sees
/// `POLLHUP` until the host opens it.
fn open_pty() -> io::Result<(File, PathBuf)> {
    // SAFETY: posix_openpt returns a new descriptor (or -1), which File then owns.
    let fd = unsafe { libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC) };
    if fd < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: fd is open and owned by nobody else.
    let master = unsafe { File::from_raw_fd(fd) };
    // SAFETY: plain calls on an open pty master.
    if unsafe { libc::grantpt(fd) } != 0 || unsafe { libc::unlockpt(fd) } != 0 {
        return Err(io::Error::last_os_error());
    }
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: ptsname_r writes at most name.len() bytes, NUL-terminated, into name.
    let rc = unsafe { libc::ptsname_r(fd, name.as_mut_ptr(), name.len()) };
    if rc != 0 {
        return Err(io::Error::from_raw_os_error(rc));
    }
    // SAFETY: ptsname_r succeeded, so name holds a NUL-terminated string.
    let name = unsafe { CStr::from_ptr(name.as_ptr()) };
    let path = PathBuf::from(name.to_str().map_err(io::Error::other)?);

    let slave = OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY)
        .open(&path)?;
    let mut termios = MaybeUninit::<libc::termios>::uninit();
    // SAFETY: tcgetattr fills the termios on success, checked before assume_init.
    if unsafe { libc::tcgetattr(slave.as_raw_fd(), termios.as_mut_ptr()) } != 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: initialised by the successful tcgetattr above.
    let mut termios = unsafe { termios.assume_init() };
    // SAFETY: these only modify the struct and set the attributes of an open tty.
    unsafe {
        libc::cfmakeraw(&mut termios);
        termios.c_cflag |= libc::CLOCAL | libc::CREAD;
        libc::cfsetispeed(&mut termios, libc::B115200);
        libc::cfsetospeed(&mut termios, libc::B115200);
        if libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &termios) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    drop(slave);

    // SAFETY: fcntl flag calls on an open descriptor.
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        if flags < 0 || libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) < 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok((master, path))
}
