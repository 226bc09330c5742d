//! Tests of the simulation itself, through a minimal host that opens the slave with std.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::thread;
use std::time::Duration;

use super::firmware::{KILLED, MARLIN_BANNER};
use super::{Faults, Flavor, Sim, SimConfig, checksum, numbered};

/// A minimal host: the slave opened with std, a reader thread turning lines into a channel.
struct RawHost {
    port: File,
    lines: std::sync::mpsc::Receiver<String>,
}

/// How long a test waits for a line that must come.
const PATIENCE: Duration = Duration::from_secs(5);
/// How long a test listens to make sure nothing comes.
const QUIET: Duration = Duration::from_millis(300);

impl RawHost {
    fn open(path: &Path) -> RawHost {
        let port = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY)
            .open(path)
            .unwrap();
        let mut reader = io::BufReader::new(port.try_clone().unwrap());
        let (tx, lines) = std::sync::mpsc::channel();
        thread::spawn(move || {
            loop {
                let mut buf = Vec::new();
                match io::BufRead::read_until(&mut reader, b'\n', &mut buf) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {
                        let line = String::from_utf8_lossy(&buf);
                        let line = line.trim_matches(['\r', '\n', '\0']).to_string();
                        if tx.send(line).is_err() {
                            return;
                        }
                    }
                }
            }
        });
        RawHost { port, lines }
    }

    fn send(&mut self, line: &str) {
        self.port.write_all(format!("{line}\n").as_bytes()).unwrap();
    }

    fn line(&self) -> String {
        self.lines
            .recv_timeout(PATIENCE)
            .expect("the simulated printer did not answer")
    }

    /// Lines up to and including the first that satisfies `last`.
    fn until(&self, last: impl Fn(&str) -> bool) -> Vec<String> {
        let mut got = Vec::new();
        loop {
            let line = self.line();
            let stop = last(&line);
            got.push(line);
            if stop {
                return got;
            }
        }
    }

    fn until_ok(&self) -> Vec<String> {
        self.until(|l| l.starts_with("ok"))
    }

    /// Asserts that nothing arrives for a while.
    fn quiet(&self) {
        if let Ok(line) = self.lines.recv_timeout(QUIET) {
            panic!("unexpected line from the printer: {line:?}");
        }
    }

    /// Waits until the printer side closes (EOF or a read error).
    fn wait_closed(&self) {
        loop {
            match self.lines.recv_timeout(PATIENCE) {
                Ok(_) => {}
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                    panic!("the printer side did not close")
                }
            }
        }
    }

    fn handshake(&mut self) {
        self.send("N0 M110 N0*125");
        assert_eq!(self.until_ok(), ["ok"]);
    }
}

fn quiet_marlin(faults: Faults) -> SimConfig {
    SimConfig::new(Flavor::Marlin).with_faults(Faults {
        no_start: true,
        ..faults
    })
}

#[test]
fn handshake_moves_and_queries() {
    let sim = Sim::start(SimConfig::default());
    let mut host = RawHost::open(sim.path());
    let boot = host.until(|l| l == MARLIN_BANNER[5]);
    assert!(boot[0].contains('\u{FFFD}'), "boot garbage first: {boot:?}");
    assert!(boot.iter().any(|l| l == "start"), "{boot:?}");

    assert_eq!(checksum("N0 M110 N0"), 125);
    host.handshake();
    for (n, cmd) in [(1, "G1 X10"), (2, "G91"), (3, "G1 X5 Y2 E1.5")] {
        host.send(&numbered(n, cmd));
        assert_eq!(host.until_ok(), ["ok"], "{cmd}");
    }
    host.send("M114");
    assert_eq!(
        host.until_ok(),
        ["X:15.00 Y:2.00 Z:0.00 E:1.50 Count X:0 Y:0 Z:0", "ok"]
    );
    host.port.write_all(b"M105\r\n").unwrap();
    assert_eq!(host.until_ok(), ["ok T:210.0 /210.0 B:60.0 /60.0 @:0 B@:0"]);
    host.send("M115");
    let info = host.until_ok();
    assert!(
        info[0].starts_with("FIRMWARE_NAME:Marlin 2.1.2"),
        "{info:?}"
    );
    assert!(
        info.iter().any(|l| l == "Cap:EMERGENCY_PARSER:1"),
        "{info:?}"
    );
    host.send("M9999 X1");
    assert_eq!(
        host.until_ok(),
        ["echo:Unknown command: \"M9999 X1\"", "ok"]
    );
    host.send("M118 A1 action:pause");
    assert_eq!(host.until_ok(), ["//action:pause", "ok"]);

    assert_eq!(sim.position(), [15.0, 2.0, 0.0, 1.5]);
    assert_eq!(
        sim.job(),
        ["G1 X10", "G91", "G1 X5 Y2 E1.5", "M118 A1 action:pause"]
    );
    let executed = sim.stop();
    assert_eq!(executed[0], "M110 N0");
    assert!(executed.iter().any(|c| c == "M9999 X1"), "{executed:?}");
}

#[test]
fn line_errors_ask_for_a_resend_and_flush_the_buffer() {
    let sim = Sim::start(quiet_marlin(Faults::default()));
    let mut host = RawHost::open(sim.path());
    host.handshake();

    // One bit of the command changed, the checksum still that of the original.
    host.send(&format!("N1 G1 X11*{}", checksum("N1 G1 X10")));
    assert_eq!(
        host.until_ok(),
        ["Error:checksum mismatch, Last Line: 0", "Resend: 1", "ok"]
    );
    host.send(&numbered(2, "G1 X20"));
    assert_eq!(
        host.until_ok(),
        [
            "Error:Line Number is not Last Line Number+1, Last Line: 0",
            "Resend: 1",
            "ok"
        ]
    );
    host.send("N1 G1 X10");
    assert_eq!(
        host.until_ok(),
        [
            "Error:No Checksum with line number, Last Line: 0",
            "Resend: 1",
            "ok"
        ]
    );
    host.send(&numbered(1, "G1 X10"));
    assert_eq!(host.until_ok(), ["ok"]);

    // M110 without a line number of its own sets the next one.
    host.send("M110 N5");
    assert_eq!(host.until_ok(), ["ok"]);
    host.send(&numbered(6, "G1 Y1"));
    assert_eq!(host.until_ok(), ["ok"]);

    // Two lines in one write: the bad first one makes the firmware drop the second.
    let bad = format!("N7 G1 X1*{}", checksum("N7 G1 X1") ^ 1);
    let two = format!("{bad}\n{}\n", numbered(8, "G1 X2"));
    host.port.write_all(two.as_bytes()).unwrap();
    assert_eq!(
        host.until_ok(),
        ["Error:checksum mismatch, Last Line: 6", "Resend: 7", "ok"]
    );
    host.quiet();
    assert_eq!(sim.job(), ["G1 X10", "G1 Y1"]);
    assert!(
        sim.log().iter().any(|l| l.starts_with("discarded")),
        "{:?}",
        sim.log()
    );
}

/// Streams `job` ping-pong (one line in flight), following every `Resend:`; returns
/// everything the printer said.
fn stream_ping_pong(host: &mut RawHost, job: &[String]) -> Vec<String> {
    let mut transcript = Vec::new();
    let mut next = 1;
    for _ in 0..20 * job.len() {
        if next > job.len() {
            return transcript;
        }
        host.send(&numbered(next as u64, &job[next - 1]));
        let reply = host.until_ok();
        next = match reply.iter().find_map(|l| l.strip_prefix("Resend: ")) {
            Some(k) => k.parse().unwrap(),
            None => next + 1,
        };
        transcript.extend(reply);
    }
    panic!("the job did not get through: {transcript:?}");
}

fn flipped_run(seed: u64) -> (Vec<String>, Vec<String>) {
    let sim = Sim::start(quiet_marlin(Faults {
        seed,
        flip_rate: 0.3,
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    host.send("N0 M110 N0*125");
    host.until_ok();
    let mut job = vec!["G91".to_string()];
    job.extend((0..30).map(|i| format!("G1 X1 Y{} E0.5", i % 3)));
    let transcript = stream_ping_pong(&mut host, &job);
    // Relative moves: a line run twice or not at all would show here.
    assert_eq!(sim.position(), [30.0, 30.0, 0.0, 15.0]);
    assert_eq!(sim.job(), job);
    let log = sim.log();
    drop(host);
    sim.stop();
    (transcript, log)
}

#[test]
fn bit_flips_are_reproducible_and_never_run_a_line_twice() {
    let (transcript, log) = flipped_run(7);
    let flips = log.iter().filter(|l| l.starts_with("flipped")).count();
    assert!(flips >= 3, "expected some flips: {log:?}");
    assert!(transcript.iter().any(|l| l.starts_with("Resend: ")));
    assert_eq!(flipped_run(7), (transcript, log.clone()));
    assert_ne!(flipped_run(8).1, log);
}

#[test]
fn a_full_receive_buffer_drops_bytes() {
    let sim = Sim::start(quiet_marlin(Faults {
        rx_buffer: Some(64),
        command_time: Duration::from_millis(20),
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    // 8 × 19 bytes in one write, into a buffer that holds 63.
    let burst: String = (0..8).map(|i| format!("G1 X1{i}.000 Y10.000\n")).collect();
    host.port.write_all(burst.as_bytes()).unwrap();
    while host.lines.recv_timeout(QUIET).is_ok() {}
    assert!(sim.dropped_bytes() > 0);
    assert!(sim.job().len() < 8, "{:?}", sim.job());

    // Within the budget nothing is lost.
    let sim = Sim::start(quiet_marlin(Faults {
        rx_buffer: Some(64),
        command_time: Duration::from_millis(20),
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    let three: String = (0..3).map(|i| format!("G1 X1{i}.000 Y10.000\n")).collect();
    assert!(three.len() <= 63);
    host.port.write_all(three.as_bytes()).unwrap();
    for _ in 0..3 {
        assert_eq!(host.until_ok(), ["ok"]);
    }
    assert_eq!(sim.dropped_bytes(), 0);
    assert_eq!(sim.job().len(), 3);
}

#[test]
fn busy_lines_autoreports_and_m108() {
    let sim = Sim::start(quiet_marlin(Faults {
        busy_commands: true,
        long_time: Duration::from_millis(400),
        busy_interval: Duration::from_millis(100),
        temp_reports: Some(Duration::from_millis(150)),
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    host.send("G4 P400");
    let lines = host.until_ok();
    let busy = lines
        .iter()
        .filter(|l| *l == "echo:busy: processing")
        .count();
    assert!(busy >= 2, "{lines:?}");
    // An autoreport comes during the wait or, on a starved machine, right after it.
    let report = "T:210.0 /210.0 B:60.0 /60.0 @:0 B@:0";
    if !lines.iter().any(|l| l == report) {
        host.until(|l| l == report);
    }
    host.send("M155 S0");
    host.until_ok();

    // A heat-up wait that would last a minute, broken by the emergency parser.
    let sim = Sim::start(quiet_marlin(Faults {
        busy_commands: true,
        long_time: Duration::from_secs(60),
        busy_interval: Duration::from_millis(50),
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    host.send("M109 S215");
    host.until(|l| l == "T:215.0 /215.0 B:60.0 /60.0 @:0 B@:0 W:?");
    host.send("M108");
    assert!(host.until_ok().last().is_some_and(|l| l == "ok"));
    assert_eq!(host.until_ok().last().unwrap(), "ok");
    assert_eq!(sim.executed(), ["M109 S215", "M108"]);
}

#[test]
fn resets_disconnects_and_fatal_errors() {
    // Reset: banner again, line numbers forgotten.
    let sim = Sim::start(quiet_marlin(Faults {
        reset_after: Some(2),
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    host.handshake();
    host.send(&numbered(1, "G1 X1"));
    assert_eq!(host.until_ok(), ["ok"]);
    host.send(&numbered(2, "G1 X2"));
    assert_eq!(host.until_ok(), ["ok"]);
    let boot = host.until(|l| l == MARLIN_BANNER[5]);
    assert!(boot.iter().any(|l| l == "start"), "{boot:?}");
    assert_eq!(sim.position(), [0.0; 4]);
    host.send(&numbered(1, "G1 X3"));
    assert_eq!(host.until_ok(), ["ok"]);
    assert_eq!(sim.position(), [3.0, 0.0, 0.0, 0.0]);

    // Disconnect: the host reads EOF.
    let sim = Sim::start(quiet_marlin(Faults {
        disconnect_after: Some(1),
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    host.handshake();
    host.send("G1 X1");
    assert_eq!(host.until_ok(), ["ok"]);
    host.wait_closed();
    assert!(sim.is_closed());

    // Thermal runaway: the message, kill(), then silence.
    let runaway = "Error:Thermal Runaway, system stopped! Heater_ID: bed";
    let sim = Sim::start(quiet_marlin(Faults {
        fatal_after: Some((1, runaway.to_string())),
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    host.send("G1 X1");
    assert_eq!(host.until_ok(), ["ok"]);
    assert_eq!(host.line(), runaway);
    assert_eq!(host.line(), KILLED);
    host.send("G1 X2");
    host.quiet();
    assert_eq!(sim.job(), ["G1 X1"]);

    // M112 behind a long command acts at once.
    let sim = Sim::start(quiet_marlin(Faults {
        busy_commands: true,
        long_time: Duration::from_secs(60),
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    host.send("G4 S60");
    host.send("M112");
    let lines = host.until(|l| l == KILLED);
    assert!(!lines.iter().any(|l| l.starts_with("ok")), "{lines:?}");
    host.send("M105");
    host.quiet();
    assert_eq!(sim.executed(), ["M112"]);
}

#[test]
fn klipper_rrf_and_a_dead_printer() {
    let sim = Sim::start(SimConfig::new(Flavor::Klipper));
    let mut host = RawHost::open(sim.path());
    host.send("M105");
    assert_eq!(host.until_ok(), ["ok B:60.0 /60.0 T0:210.0 /210.0"]);
    host.send("N5 G1 X1*0");
    assert_eq!(host.until_ok(), ["ok"]);
    host.send("M201 X1000");
    assert_eq!(host.until_ok(), ["// Unknown command:\"M201\"", "ok"]);
    host.send("G1 Xabc");
    assert_eq!(host.until_ok(), ["!! Unable to parse move 'G1 Xabc'", "ok"]);
    host.send("M112");
    assert_eq!(
        host.until_ok(),
        [
            "// Klipper state: Shutdown",
            "!! Shutdown due to M112 command",
            "!! Shutdown due to M112 command",
            "ok"
        ]
    );
    host.send("M105");
    assert_eq!(host.until_ok(), ["ok T:0"]);
    assert_eq!(sim.job(), ["G1 X1", "M112"]);

    let sim = Sim::start(SimConfig::new(Flavor::Rrf));
    let mut host = RawHost::open(sim.path());
    host.send(&format!("N1 G1 X2*{}", checksum("N1 G1 X1")));
    host.quiet();
    host.send(&numbered(7, "G1 X1"));
    assert_eq!(host.until_ok(), ["ok"]);
    assert_eq!(sim.job(), ["G1 X1"]);

    let sim = Sim::start(quiet_marlin(Faults {
        silent: true,
        ..Faults::default()
    }));
    let mut host = RawHost::open(sim.path());
    host.send("N0 M110 N0*125");
    host.send("M105");
    host.quiet();
    assert!(sim.executed().is_empty());
}

/// The way the real host opens it: tokio-serial (exclusive access, its own termios, a DTR
/// toggle that a pty refuses).
#[tokio::test]
async fn tokio_serial_talks_to_it() {
    use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
    use tokio_serial::SerialPortBuilderExt;

    let sim = Sim::start(SimConfig::default());
    let port = tokio_serial::new(sim.path().to_string_lossy(), 115_200)
        .open_native_async()
        .unwrap();
    let (reader, mut writer) = tokio::io::split(port);
    let mut reader = BufReader::new(reader);
    let mut next_line = async || {
        let mut buf = Vec::new();
        tokio::time::timeout(PATIENCE, reader.read_until(b'\n', &mut buf))
            .await
            .expect("the simulated printer did not answer")
            .unwrap();
        String::from_utf8_lossy(&buf).trim().to_string()
    };
    while next_line().await != MARLIN_BANNER[5] {}
    writer.write_all(b"N0 M110 N0*125\n").await.unwrap();
    assert_eq!(next_line().await, "ok");
    writer
        .write_all(format!("{}\n", numbered(1, "G1 Z0.2")).as_bytes())
        .await
        .unwrap();
    assert_eq!(next_line().await, "ok");
    assert_eq!(sim.job(), ["G1 Z0.2"]);
}
