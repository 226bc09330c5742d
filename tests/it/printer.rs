//! The printer host against the simulated firmware over a real pseudo-terminal: the
//! library transport under random fault schedules, and the `cleave print` / `cleave
//! printer` binaries.

use std::process::Command;
use std::time::{Duration, Instant};

use cleave::printer::transport::{self, TransportError};
use cleave::printer::{Abort, Host, HostConfig};
use proptest::prelude::*;
use tokio::sync::mpsc;

use crate::printer_sim::{Faults, Flavor, Sim, SimConfig, default_capabilities};

/// Relative moves, so the final position proves every move ran exactly once.
fn job(lines: usize) -> (String, Vec<String>) {
    let mut text = String::from("; a test job\nG91\n");
    let mut want = vec!["G91".to_owned()];
    for i in 0..lines {
        let cmd = format!("G1 X1 Y{} E0.5", i % 3);
        text.push_str(&format!("{cmd} ; move {i}\n"));
        want.push(cmd);
    }
    want.push("M400".into());
    (text, want)
}

/// Fast timeouts: a lost line costs a fraction of a second, not ten. A timeout that
/// fires early on a loaded machine only sends a probe, which the protocol absorbs; what
/// must not happen is giving up, so the limits on tries are wide: twenty ok-timeouts
/// in a row (six seconds without a word) or ten unanswered hellos.
fn quick_host(window: usize) -> HostConfig {
    HostConfig {
        window,
        rx_buffer: 63,
        ok_timeout: Duration::from_millis(300),
        max_timeouts: 20,
        boot_wait: Duration::from_millis(1500),
        hello_timeout: Duration::from_millis(700),
        // At the fault rates of the property test three hellos all fail about once in
        // 700 runs (a legitimate "no answer"); five make that once in 60,000.
        hellos: 10,
        // The sim's long commands take 200 ms; a lost ok after one is found in 3 s.
        long_timeout: Duration::from_secs(3),
        ..HostConfig::default()
    }
}

/// Streams `text` to the sim with the library transport.
fn stream(
    sim: &Sim,
    config: HostConfig,
    text: &str,
) -> Result<transport::Finished, TransportError> {
    stream_within(sim, config, text, Duration::from_secs(60))
}

/// [`stream`], failing the test when the job takes longer than `limit`.
fn stream_within(
    sim: &Sim,
    config: HostConfig,
    text: &str,
    limit: Duration,
) -> Result<transport::Finished, TransportError> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let port = transport::open(sim.path(), 115_200)?;
        let (_tx, rx) = mpsc::unbounded_channel();
        let mut ignore = |_: &cleave::printer::Event| {};
        let run = transport::run(port, Host::new(config), Some(text), rx, &mut ignore);
        tokio::time::timeout(limit, run)
            .await
            .unwrap_or_else(|_| panic!("the job hung; sim log: {:?}", sim.log()))
    })
}

fn assert_exactly_once(sim: &Sim, want: &[String]) {
    let ran = sim.job();
    assert_eq!(ran, want, "sim log: {:?}", sim.log());
    let moves = (want.len() - 2) as f64;
    let p = sim.position();
    assert!(
        (p[0] - moves).abs() < 1e-9 && (p[3] - moves * 0.5).abs() < 1e-6,
        "position {p:?}"
    );
}

#[test]
fn a_clean_printer_runs_every_line_once() {
    let sim = Sim::start(SimConfig::new(Flavor::Marlin));
    let (text, want) = job(200);
    let done = stream(&sim, quick_host(1), &text).unwrap();
    assert_eq!(done.lines, want.len());
    assert!(
        done.firmware
            .name
            .as_deref()
            .unwrap_or("")
            .contains("Marlin")
    );
    assert_exactly_once(&sim, &want);
}

/// The property test's own seed: fixed, so every run draws the same ten fault mixes
/// (each case's `seed` and rates are printed when it fails); `PROPTEST_RNG_SEED=n`
/// explores others.
fn proptest_seed() -> u64 {
    std::env::var("PROPTEST_RNG_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(18)
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 10,
        rng_seed: proptest::test_runner::RngSeed::Fixed(proptest_seed()),
        ..ProptestConfig::default()
    })]
    #[test]
    fn every_line_runs_once_in_order_under_any_fault_mix(
        seed in any::<u64>(),
        flips in 0.0..0.08f64,
        lost in 0.0..0.05f64,
        lost_ok in 0.0..0.05f64,
        resend_without_ok in any::<bool>(),
        busy in any::<bool>(),
        temps in any::<bool>(),
        window in 1usize..4,
    ) {
        let faults = Faults {
            seed,
            flip_rate: flips,
            lose_line_rate: lost,
            lose_ok_rate: lost_ok,
            resend_without_ok,
            busy_commands: busy,
            long_time: Duration::from_millis(200),
            busy_interval: Duration::from_millis(50),
            temp_reports: temps.then(|| Duration::from_millis(40)),
            rx_buffer: Some(64),
            ..Faults::default()
        };
        let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(faults));
        let (mut text, mut want) = job(60);
        // A long command in the middle, answered by busy lines.
        text.push_str("G4 P100\nG1 X1\n");
        want.pop();
        want.extend(["G4 P100".to_owned(), "G1 X1".to_owned(), "M400".to_owned()]);
        let done = stream(&sim, quick_host(window), &text);
        let seed = proptest_seed();
        prop_assert!(done.is_ok(), "{:?} (PROPTEST_RNG_SEED={seed}); sim log: {:?}", done.err(), sim.log());
        prop_assert_eq!(sim.job(), want, "PROPTEST_RNG_SEED={}; sim log: {:?}", seed, sim.log());
        // Bytes dropped by the full receive buffer (probes and replays can exceed the
        // budget while old lines still wait in the pipe) are recovered like lost lines.
    }
}

/// The faulty link: 10 % of lines with a flipped bit, 2 % of lines and 2 % of
/// oks lost, a firmware that says `wait` after a second idle (Marlin's NO_TIMEOUTS), the
/// host's default timeouts. Returns the wall time and how many faults were recovered.
fn faulty_link(moves: usize, wait_grace: Duration, limit: Duration) -> (Duration, usize) {
    let faults = Faults {
        seed: 2026,
        flip_rate: 0.10,
        lose_line_rate: 0.02,
        lose_ok_rate: 0.02,
        idle_wait: Some(Duration::from_secs(1)),
        ..Faults::default()
    };
    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(faults));
    let (text, want) = job(moves);
    let config = HostConfig {
        wait_grace,
        ..HostConfig::default()
    };
    let start = Instant::now();
    stream_within(&sim, config, &text, limit).unwrap();
    let took = start.elapsed();
    assert_exactly_once(&sim, &want);
    let recovered = sim
        .log()
        .iter()
        .filter(|l| l.contains("flipped") || l.contains("lost"))
        .count();
    (took, recovered)
}

#[test]
fn a_lost_line_is_found_at_the_next_wait_not_at_the_ok_timeout() {
    // 300 moves: with 2 % of lines and oks lost each costs ten seconds at the
    // ok-timeout (over two minutes in all); found at the next `wait`, the job must
    // finish within 60 s.
    let (took, recovered) = faulty_link(
        300,
        HostConfig::default().wait_grace,
        Duration::from_secs(60),
    );
    eprintln!("300 moves, {recovered} faults recovered in {took:?}");
}

/// The figure: `cargo test --release --test it -- --ignored --nocapture faulty_link_figure`.
#[test]
#[ignore = "a measurement: runs for minutes without the wait cue"]
fn faulty_link_figure() {
    for (label, grace) in [
        ("wait as a probe cue", HostConfig::default().wait_grace),
        ("ok-timeout only", Duration::from_secs(3600)),
    ] {
        let (took, recovered) = faulty_link(300, grace, Duration::from_secs(1800));
        eprintln!(
            "{label}: 300 moves in {:.1} s, {recovered} faults, {:.2} s per fault",
            took.as_secs_f64(),
            took.as_secs_f64() / recovered.max(1) as f64
        );
    }
}

#[test]
fn a_window_never_overflows_the_receive_buffer() {
    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        rx_buffer: Some(64),
        command_time: Duration::from_millis(2),
        ..Faults::default()
    }));
    let (text, want) = job(150);
    stream(&sim, quick_host(4), &text).unwrap();
    assert_exactly_once(&sim, &want);
    assert_eq!(
        sim.dropped_bytes(),
        0,
        "four lines in flight, never more than 63 bytes"
    );
}

#[test]
fn klipper_and_reprapfirmware_peers_stream_too() {
    for flavor in [Flavor::Klipper, Flavor::Rrf] {
        let faults = Faults {
            seed: 7,
            // RRF drops a corrupted line without a word: only the timeout recovers it.
            lose_line_rate: if flavor == Flavor::Rrf { 0.05 } else { 0.0 },
            ..Faults::default()
        };
        let sim = Sim::start(SimConfig::new(flavor).with_faults(faults));
        let (text, want) = job(80);
        stream(&sim, quick_host(1), &text).unwrap_or_else(|e| panic!("{flavor:?}: {e}"));
        assert_exactly_once(&sim, &want);
    }
}

#[test]
fn fatal_conditions_abort_with_their_message() {
    let runaway = "Error:Thermal Runaway, system stopped! Heater_ID: bed";
    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        fatal_after: Some((20, runaway.to_owned())),
        ..Faults::default()
    }));
    let (text, _) = job(100);
    match stream(&sim, quick_host(1), &text) {
        Err(TransportError::Aborted(Abort::Fatal(m))) => {
            assert!(m.contains("Thermal Runaway"), "{m}")
        }
        other => panic!("{other:?}"),
    }
    assert!(sim.job().len() <= 21);

    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        reset_after: Some(15),
        ..Faults::default()
    }));
    assert!(matches!(
        stream(&sim, quick_host(1), &text),
        Err(TransportError::Aborted(Abort::Reset))
    ));
    assert!(sim.job().len() <= 16, "never resumed after the reset");

    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        disconnect_after: Some(10),
        ..Faults::default()
    }));
    assert!(matches!(
        stream(&sim, quick_host(1), &text),
        Err(TransportError::Aborted(Abort::Disconnected(_)))
    ));

    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        silent: true,
        ..Faults::default()
    }));
    assert!(matches!(
        stream(&sim, quick_host(1), &text),
        Err(TransportError::Aborted(Abort::NoHandshake(10)))
    ));
}

#[test]
fn lost_acknowledgements_are_recovered_by_the_ok_timeout() {
    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        seed: 3,
        lose_ok_rate: 0.15,
        ..Faults::default()
    }));
    let (text, want) = job(60);
    let start = Instant::now();
    stream(&sim, quick_host(1), &text).unwrap();
    assert_exactly_once(&sim, &want);
    assert!(start.elapsed() < Duration::from_secs(30));
}

/// A Marlin that sends nothing after its last `ok`: no temperature autoreport (so the
/// host sends no M155) and no busy lines. A reader left waiting on the port would wait
/// forever.
fn silent_after_last_ok() -> Sim {
    let capabilities = default_capabilities()
        .into_iter()
        .filter(|(c, _)| c != "AUTOREPORT_TEMP")
        .collect();
    Sim::start(SimConfig {
        capabilities,
        ..SimConfig::new(Flavor::Marlin)
    })
}

// See: issue 18, "back-to-back prints fail".
#[test]
fn r18_the_port_is_free_again_as_soon_as_a_print_ends() {
    let sim = silent_after_last_ok();
    let (text, want) = job(20);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        for print in 1..=2 {
            // Opened with nothing in between: no await, so no chance for a task left
            // behind by the last print to run and let go of the port.
            let port = transport::open(sim.path(), 115_200)
                .unwrap_or_else(|e| panic!("print {print}: {e}; sim log: {:?}", sim.log()));
            let (_tx, rx) = mpsc::unbounded_channel();
            let mut ignore = |_: &cleave::printer::Event| {};
            let run = transport::run(port, Host::new(quick_host(1)), Some(&text), rx, &mut ignore);
            tokio::time::timeout(Duration::from_secs(60), run)
                .await
                .expect("the print hung")
                .unwrap_or_else(|e| panic!("print {print}: {e}; sim log: {:?}", sim.log()));
            assert_eq!(
                sim.sent().last().map(String::as_str),
                Some("ok"),
                "the firmware's last word is the ok"
            );
        }
    });
    let mut twice = want.clone();
    twice.extend(want);
    assert_eq!(sim.job(), twice);
}

/// `cleave watch` on its own root with the printer on `port`; killed when dropped.
struct Watch {
    root: tempfile::TempDir,
    child: std::process::Child,
}

impl Watch {
    fn start(port: &std::path::Path, printer: &str) -> Watch {
        let root = tempfile::tempdir().unwrap();
        let config = root.path().join("cleave.toml");
        std::fs::write(
            &config,
            format!(
                "root = {:?}\nsettle_seconds = 0.3\n[printer]\nport = {:?}\n{printer}",
                root.path().display().to_string(),
                port.display().to_string()
            ),
        )
        .unwrap();
        let log = std::fs::File::create(root.path().join("daemon.log")).unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_cleave"))
            .arg("watch")
            .arg("--config")
            .arg(&config)
            .env("CLEAVE_LOG", "info")
            .stdout(std::process::Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap();
        let w = Watch { root, child };
        w.wait_for("the daemon to start", |w| w.path("status.json").exists());
        w
    }

    fn path(&self, sub: &str) -> std::path::PathBuf {
        self.root.path().join(sub)
    }

    fn names(&self, sub: &str) -> Vec<String> {
        crate::util::names(&self.path(sub))
    }

    /// Polls until `done` holds; a generous limit, since only a hang should reach it.
    fn wait_for(&self, what: &str, done: impl Fn(&Watch) -> bool) {
        let start = Instant::now();
        while !done(self) {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "timed out waiting for {what}; done {:?} failed {:?}\nlog:\n{}",
                self.names("done"),
                self.names("failed"),
                std::fs::read_to_string(self.path("daemon.log")).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

// See: issue 18: with no bed confirmation the second of two files failed at once,
// "cannot open PORT: Unable to acquire exclusive lock on serial port".
#[test]
fn r18_the_daemon_prints_two_files_back_to_back() {
    let sim = silent_after_last_ok();
    let w = Watch::start(sim.path(), "confirm_bed_clear = false\n");
    let (a, want_a) = job(30);
    let (b, want_b) = job(31);
    // One into place before the other, so the order is known.
    std::fs::write(w.path("inbox/a.gcode.part"), &a).unwrap();
    std::fs::write(w.path("inbox/b.gcode.part"), &b).unwrap();
    std::fs::rename(w.path("inbox/a.gcode.part"), w.path("inbox/a.gcode")).unwrap();
    std::fs::rename(w.path("inbox/b.gcode.part"), w.path("inbox/b.gcode")).unwrap();
    // Hidden names in failed/ are notes still being written.
    let failed = |w: &Watch| -> Vec<String> {
        w.names("failed")
            .into_iter()
            .filter(|n| !n.starts_with('.'))
            .collect()
    };
    w.wait_for("both prints", |w| {
        w.names("done").len() == 2 || !failed(w).is_empty()
    });
    assert_eq!(
        failed(&w),
        Vec::<String>::new(),
        "{}",
        std::fs::read_to_string(w.path("daemon.log")).unwrap_or_default()
    );
    assert_eq!(w.names("done"), ["a.gcode", "b.gcode"]);
    let ran = sim.job();
    assert!(
        ran == [want_a.clone(), want_b.clone()].concat() || ran == [want_b, want_a].concat(),
        "each file's lines once, file after file: {ran:?}"
    );
}

fn cleave(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cleave"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn cleave_print_streams_a_file_and_says_how_it_went() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("part.gcode");
    let (text, want) = job(150);
    std::fs::write(&file, &text).unwrap();
    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        seed: 11,
        flip_rate: 0.03,
        ..Faults::default()
    }));
    // Through a symlink, as udev rules name printers.
    let link = dir.path().join("printer");
    std::os::unix::fs::symlink(sim.path(), &link).unwrap();
    let out = cleave(&[
        "print",
        file.to_str().unwrap(),
        "--port",
        link.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["ok"], true);
    assert_eq!(v["lines"], want.len());
    assert_exactly_once(&sim, &want);

    // A printer that dies mid-job: exit 1 and one line saying why.
    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        fatal_after: Some((
            30,
            "Error:MAXTEMP triggered, system stopped! Heater_ID: E0".into(),
        )),
        ..Faults::default()
    }));
    let out = cleave(&[
        "print",
        file.to_str().unwrap(),
        "--port",
        sim.path().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("MAXTEMP") && err.trim().lines().count() == 1,
        "{err}"
    );

    let out = cleave(&[
        "print",
        file.to_str().unwrap(),
        "--port",
        "/dev/no-such-printer",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/dev/no-such-printer"));
}

#[test]
fn cleave_printer_reports_firmware_and_capabilities() {
    let sim = Sim::start(SimConfig::new(Flavor::Marlin));
    let out = cleave(&["printer", "--port", sim.path().to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["firmware"].as_str().unwrap().contains("Marlin"));
    let caps = v["capabilities"].as_array().unwrap();
    assert!(
        caps.iter()
            .any(|c| c["name"] == "EMERGENCY_PARSER" && c["on"] == true),
        "{v}"
    );
}

/// The speed figures for the note: 100k lines at window 1 against a simulator that
/// answers at once, and 20k against one that takes 1 ms per command (a busy printer),
/// each with the host's own CPU time (run with `--ignored --nocapture`).
#[test]
#[ignore = "a measurement, not a check: prints lines/s and the host's CPU share"]
fn streaming_a_hundred_thousand_lines() {
    for (lines, command_time) in [
        (100_000, Duration::ZERO),
        (20_000, Duration::from_millis(1)),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("big.gcode");
        let (text, want) = job(lines);
        std::fs::write(&file, &text).unwrap();
        let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
            command_time,
            ..Faults::default()
        }));
        let start = Instant::now();
        // Reaped by wait4 below, which also gives its CPU time.
        #[allow(clippy::zombie_processes)]
        let child = Command::new(env!("CARGO_BIN_EXE_cleave"))
            .args([
                "print",
                file.to_str().unwrap(),
                "--port",
                sim.path().to_str().unwrap(),
                "--json",
            ])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let pid = child.id() as libc::pid_t;
        let mut status = 0;
        // SAFETY: wait4 on our own child with valid pointers; rusage is plain data.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        let waited = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
        assert_eq!(waited, pid);
        let wall = start.elapsed().as_secs_f64();
        let cpu = usage.ru_utime.tv_sec as f64
            + usage.ru_utime.tv_usec as f64 * 1e-6
            + usage.ru_stime.tv_sec as f64
            + usage.ru_stime.tv_usec as f64 * 1e-6;
        assert_eq!(sim.job().len(), want.len());
        println!(
            "{} lines, {:?} per command: {wall:.1} s wall, {:.0} lines/s, host CPU {cpu:.2} s = {:.1} % of one core ({:.1} µs per line)",
            want.len(),
            command_time,
            want.len() as f64 / wall,
            100.0 * cpu / wall,
            cpu / want.len() as f64 * 1e6
        );
    }
}
