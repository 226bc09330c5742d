//! The serial port under the protocol: opening it, cutting what arrives into lines,
//! and driving a [`Host`] with real time until the job (or the handshake) ends.

use std::collections::VecDeque;
use std::path::Path;
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::mpsc;
use tokio_serial::{SerialPortBuilderExt, SerialStream};

use super::protocol::{Abort, Event, FirmwareInfo, Host, JobError, State};

/// Why the port could not be used.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// Opening failed (no such device, busy, permissions, not a tty).
    #[error("cannot open {path}: {source}")]
    Open {
        /// The device path.
        path: String,
        /// Why.
        source: tokio_serial::Error,
    },
    /// The job was refused before anything was sent.
    #[error("{0}")]
    Job(#[from] JobError),
    /// The job or the connection ended early.
    #[error("{0}")]
    Aborted(Abort),
    /// The job was cancelled (on request).
    #[error("cancelled")]
    Cancelled,
}

/// Opens a serial device (also a pseudo-terminal or a symlink to one) at `baud`.
///
/// Setting DTR fails on a pseudo-terminal (ENOTTY); serialport ignores that on open, so
/// it never stops a connection.
pub fn open(path: &Path, baud: u32) -> Result<SerialStream, TransportError> {
    let name = path.to_string_lossy().into_owned();
    let mut port = tokio_serial::new(&name, baud)
        .timeout(Duration::from_millis(100))
        .open_native_async()
        .map_err(|source| TransportError::Open {
            path: name.clone(),
            source,
        })?;
    // Another program writing to the same printer would corrupt both streams.
    let _ = port.set_exclusive(true);
    Ok(port)
}

/// Cuts a byte stream into lines: `\n` or `\r` ends one, bytes that are not UTF-8
/// (boot garbage) are replaced rather than failing, NULs are dropped.
#[derive(Debug, Default)]
pub struct LineSplitter {
    pending: Vec<u8>,
}

impl LineSplitter {
    /// Appends bytes and returns the lines they completed (empty ones skipped).
    pub fn push(&mut self, bytes: &[u8]) -> Vec<String> {
        let mut lines = Vec::new();
        for &b in bytes {
            match b {
                b'\n' | b'\r' => {
                    if !self.pending.is_empty() {
                        lines.push(String::from_utf8_lossy(&self.pending).into_owned());
                        self.pending.clear();
                    }
                }
                0 => {}
                _ => self.pending.push(b),
            }
        }
        // A line longer than any firmware writes is noise: keep memory bounded.
        if self.pending.len() > 4096 {
            self.pending.clear();
        }
        lines
    }
}

/// What the user can ask of a running job.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Stop sending job lines.
    Pause,
    /// Go on.
    Resume,
    /// Cancel the job (end script, then done).
    Cancel,
    /// M112: stop now.
    EmergencyStop,
}

/// How a session ended well.
#[derive(Clone, Debug, PartialEq)]
pub struct Finished {
    /// What the firmware said about itself.
    pub firmware: FirmwareInfo,
    /// Job lines acknowledged (the final M400 included).
    pub lines: usize,
    /// Time from the start of the job to its end (zero without a job).
    pub job_time: Duration,
}

/// Connects over `port` and, with `job`, streams it to the end: returns when every
/// line and the final M400 were acknowledged (or at once after the handshake without
/// a job). `on_event` sees every event; `control` pauses, resumes and cancels.
///
/// `port` is anything that reads and writes bytes: the serial port [`open`] gives, or
/// one end of `tokio::io::duplex` in a test. It is owned here and dropped before `run`
/// returns, so the device is closed and free for the next opener at once: nothing is
/// left reading it behind the caller's back.
pub async fn run<P>(
    port: P,
    mut host: Host,
    job: Option<&str>,
    mut control: mpsc::UnboundedReceiver<Control>,
    on_event: &mut (dyn FnMut(&Event) + Send),
) -> Result<Finished, TransportError>
where
    P: AsyncRead + AsyncWrite + Unpin,
{
    let mut port = port;
    let mut splitter = LineSplitter::default();
    let mut buf = vec![0u8; 4096];
    // Lines read but not yet given to the host: one per turn of the loop, so each
    // line's consequences go out before the next is looked at.
    let mut received: VecDeque<String> = VecDeque::new();
    host.connect(Instant::now());
    let mut job_started: Option<Instant> = None;
    let mut acked = 0;
    let mut control_open = true;
    let result = loop {
        // Everything that may go out now, then every event it caused.
        while let Some(bytes) = host.poll_transmit(Instant::now()) {
            if let Err(e) = port.write_all(&bytes).await {
                host.disconnected(&format!("write failed: {e}"));
                break;
            }
        }
        let _ = port.flush().await;
        let mut outcome = None;
        let mut any = false;
        while let Some(event) = host.poll_event() {
            any = true;
            on_event(&event);
            match &event {
                Event::Connected(_) => match job {
                    Some(text) if job_started.is_none() => match host.start_job(text) {
                        Ok(_) => job_started = Some(Instant::now()),
                        Err(e) => outcome = Some(Err(TransportError::Job(e))),
                    },
                    None => outcome = Some(Ok(())),
                    // Connected again after a reset: the job is not resumed.
                    Some(_) => {}
                },
                Event::Progress { acked: a, .. } => acked = *a,
                Event::Finished => outcome = Some(Ok(())),
                Event::Cancelled => outcome = Some(Err(TransportError::Cancelled)),
                Event::Aborted(why) | Event::Dead(why) => {
                    outcome.get_or_insert(Err(TransportError::Aborted(why.clone())));
                }
                _ => {}
            }
        }
        if let Some(outcome) = outcome {
            break outcome;
        }
        if host.state() == State::Dead {
            break Err(TransportError::Aborted(Abort::Disconnected(
                "the connection closed".into(),
            )));
        }
        // An event may have queued lines (a job just started): send them first.
        if any {
            continue;
        }
        if let Some(line) = received.pop_front() {
            host.receive_line(&line, Instant::now());
            continue;
        }
        let deadline = host.poll_timeout();
        // Reading is cancel-safe: a branch that loses the race has read nothing.
        tokio::select! {
            read = port.read(&mut buf) => match read {
                Ok(0) => host.disconnected("the port closed (end of file)"),
                Ok(n) => received.extend(splitter.push(&buf[..n])),
                Err(e) => host.disconnected(&format!("read failed: {e}")),
            },
            c = control.recv(), if control_open => match c {
                Some(Control::Pause) => host.pause(),
                Some(Control::Resume) => host.resume(),
                Some(Control::Cancel) => host.cancel(),
                Some(Control::EmergencyStop) => host.emergency_stop(),
                None => control_open = false,
            },
            _ = sleep_until(deadline) => host.handle_timeout(Instant::now()),
        }
    };
    // An emergency stop's last bytes must still reach the printer.
    while let Some(bytes) = host.poll_transmit(Instant::now()) {
        let _ = port.write_all(&bytes).await;
    }
    let _ = port.flush().await;
    drop(port);
    result.map(|()| Finished {
        firmware: host.firmware().clone(),
        lines: acked,
        job_time: job_started.map_or(Duration::ZERO, |t| t.elapsed()),
    })
}

async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(d) => tokio::time::sleep_until(d.into()).await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_cut_at_either_end_of_line_and_decoded_lossily() {
        let mut s = LineSplitter::default();
        assert!(s.push(b"\x80\x00sta").is_empty());
        assert_eq!(s.push(b"rt\r\nok T:20"), ["\u{fffd}start"]);
        assert_eq!(s.push(b"\nok\n\n"), ["ok T:20", "ok"]);
    }

    /// A firmware on the far end of `port`: `start`, then `ok` to every line, until
    /// M400; returns the commands it saw and whether the host then closed the link.
    async fn ok_to_everything<P: AsyncRead + AsyncWrite + Unpin>(
        mut port: P,
    ) -> (Vec<String>, bool) {
        port.write_all(b"start\n").await.unwrap();
        let mut splitter = LineSplitter::default();
        let mut buf = [0u8; 256];
        let mut seen = Vec::new();
        while seen.last().map(String::as_str) != Some("M400") {
            let n = port.read(&mut buf).await.unwrap();
            assert_ne!(n, 0, "the host hung up early");
            for line in splitter.push(&buf[..n]) {
                let command = line
                    .split_once(' ')
                    .map(|(_, c)| c.split('*').next().unwrap().to_owned());
                seen.push(command.unwrap_or(line));
                port.write_all(b"ok\n").await.unwrap();
            }
        }
        // Silent from here on: only the host letting go of its end ends this read.
        let closed = tokio::time::timeout(Duration::from_secs(30), port.read(&mut buf))
            .await
            .is_ok_and(|r| r.is_ok_and(|n| n == 0));
        (seen, closed)
    }

    #[tokio::test]
    async fn any_byte_stream_carries_a_job_and_is_let_go_when_run_returns() {
        let (host_end, printer_end) = tokio::io::duplex(64);
        let printer = tokio::spawn(ok_to_everything(printer_end));
        let (_tx, rx) = mpsc::unbounded_channel();
        let done = run(
            host_end,
            Host::new(Default::default()),
            Some("G28\nG1 X5\n"),
            rx,
            &mut |_| {},
        )
        .await
        .unwrap();
        assert_eq!(done.lines, 3);
        let (seen, closed) = printer.await.unwrap();
        assert_eq!(seen, ["M110 N0", "M115", "G28", "G1 X5", "M400"]);
        assert!(closed, "the host still holds its end after run returned");
    }

    #[tokio::test]
    async fn a_job_streams_over_a_pseudo_terminal_pair() {
        let (host_end, printer_end) = SerialStream::pair().unwrap();
        let printer = tokio::spawn(ok_to_everything(printer_end));
        let (_tx, rx) = mpsc::unbounded_channel();
        let done = run(
            host_end,
            Host::new(Default::default()),
            Some("G28\nG1 X5\n"),
            rx,
            &mut |_| {},
        )
        .await
        .unwrap();
        assert_eq!(done.lines, 3);
        let (seen, _) = printer.await.unwrap();
        assert_eq!(seen, ["M110 N0", "M115", "G28", "G1 X5", "M400"]);
    }
}
