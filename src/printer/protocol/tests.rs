//! Scripted conversations: one test (at least) per rule of the host protocol.

use std::time::Duration;

use super::*;
use crate::printer::gcode::checksum;
use proptest::prelude::*;

/// A clock the tests move by hand.
struct Clock(Instant);

impl Clock {
    fn new() -> Clock {
        Clock(Instant::now())
    }
    fn now(&self) -> Instant {
        self.0
    }
    fn advance(&mut self, d: Duration) -> Instant {
        self.0 += d;
        self.0
    }
}

/// Everything the host wants to send now, as text lines.
fn sent(host: &mut Host, now: Instant) -> Vec<String> {
    let mut out = Vec::new();
    while let Some(bytes) = host.poll_transmit(now) {
        out.push(String::from_utf8(bytes).unwrap().trim_end().to_owned());
    }
    out
}

fn events(host: &mut Host) -> Vec<Event> {
    std::iter::from_fn(|| host.poll_event()).collect()
}

fn line(n: u64, cmd: &str) -> String {
    let body = format!("N{n} {cmd}");
    format!("{body}*{}", checksum(&body))
}

/// A host through the handshake, with these capabilities on.
fn connected(config: HostConfig, caps: &[&str], clock: &Clock) -> Host {
    let autoreport = format!("M155 S{}", config.temperature_interval.as_secs().max(1));
    let mut host = Host::new(config);
    let now = clock.now();
    host.connect(now);
    host.receive_line("start", now);
    assert_eq!(sent(&mut host, now), ["N0 M110 N0*125"]);
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now), [line(1, "M115")]);
    host.receive_line("FIRMWARE_NAME:Marlin 2.1.2 PROTOCOL_VERSION:1.0", now);
    for c in caps {
        host.receive_line(&format!("Cap:{c}:1"), now);
    }
    host.receive_line("ok", now);
    assert_eq!(host.state(), State::Idle);
    let ev = events(&mut host);
    assert!(
        ev.iter().any(|e| matches!(e, Event::Connected(_))),
        "{ev:?}"
    );
    if caps.contains(&"AUTOREPORT_TEMP") {
        assert_eq!(sent(&mut host, now), [line(2, &autoreport)]);
        host.receive_line("ok", now);
        events(&mut host);
    }
    host
}

/// The default settings with temperature polls out of the way: conversations stay
/// exactly as scripted (polls have their own test).
fn cfg() -> HostConfig {
    HostConfig {
        temperature_interval: Duration::from_secs(3600),
        ..HostConfig::default()
    }
}

fn job_lines(n: usize) -> String {
    (0..n).map(|i| format!("G1 X{i} ; move {i}\n")).collect()
}

#[test]
fn the_handshake_waits_for_start_then_says_hello_and_asks_for_capabilities() {
    let clock = Clock::new();
    let host = connected(cfg(), &["AUTOREPORT_TEMP", "EMERGENCY_PARSER"], &clock);
    assert!(host.firmware().has("EMERGENCY_PARSER"));
    assert!(host.firmware().name.as_deref().unwrap().contains("Marlin"));
}

#[test]
fn a_board_that_does_not_reset_gets_the_hello_after_the_boot_wait() {
    let mut clock = Clock::new();
    let mut host = Host::new(cfg());
    host.connect(clock.now());
    assert!(sent(&mut host, clock.now()).is_empty());
    // Garbage from the boot loader is only noise.
    host.receive_line("\u{fffd}\u{fffd}echo: garbage", clock.now());
    let t = clock.advance(Duration::from_secs(3));
    host.handle_timeout(t);
    assert_eq!(sent(&mut host, t), ["N0 M110 N0*125"]);
    // No answer: up to three hellos, then the connection is given up.
    for _ in 0..2 {
        let t = clock.advance(Duration::from_secs(2));
        host.handle_timeout(t);
        assert_eq!(sent(&mut host, t), ["N0 M110 N0*125"]);
    }
    let t = clock.advance(Duration::from_secs(2));
    host.handle_timeout(t);
    assert_eq!(host.state(), State::Dead);
    assert!(events(&mut host).contains(&Event::Dead(Abort::NoHandshake(3))));
}

#[test]
fn job_lines_are_numbered_checksummed_and_sent_one_at_a_time() {
    let clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    let now = clock.now();
    let total = host.start_job("; header\n\nG28\nG1 X10 Y5 ; go\n").unwrap();
    assert_eq!(total, 3, "two commands and the final M400");
    assert_eq!(sent(&mut host, now), [line(2, "G28")]);
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now), [line(3, "G1 X10 Y5")]);
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now), [line(4, "M400")]);
    assert_eq!(
        host.state(),
        State::Printing,
        "not finished before M400 returns"
    );
    host.receive_line("ok", now);
    let ev = events(&mut host);
    assert!(ev.contains(&Event::Progress { acked: 3, total: 3 }));
    assert_eq!(ev.last(), Some(&Event::Finished));
    assert_eq!(host.state(), State::Idle);
}

#[test]
fn jobs_are_refused_when_not_ready_empty_or_too_long() {
    let clock = Clock::new();
    let mut host = Host::new(cfg());
    assert!(matches!(host.start_job("G28"), Err(JobError::NotReady(_))));
    let mut host = connected(cfg(), &[], &clock);
    assert_eq!(host.start_job("; nothing\n\n"), Err(JobError::Empty));
    let long = format!("G28\nM117 {}\n", "x".repeat(90));
    assert!(matches!(
        host.start_job(&long),
        Err(JobError::LineTooLong { line: 2, .. })
    ));
    host.start_job("G28").unwrap();
    assert!(matches!(host.start_job("G28"), Err(JobError::NotReady(_))));
}

#[test]
fn a_window_is_capped_by_lines_and_by_bytes_in_flight() {
    let clock = Clock::new();
    let config = HostConfig {
        window: 4,
        rx_buffer: 40,
        ..cfg()
    };
    let mut host = connected(config, &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(10)).unwrap();
    let first = sent(&mut host, now);
    // "N2 G1 X0*nn\n" is 12 bytes: three fit in 40, a fourth would not.
    assert_eq!(first.len(), 3, "{first:?}");
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now).len(), 1);
    let config = HostConfig { window: 2, ..cfg() };
    let mut host = connected(config, &[], &clock);
    host.start_job(&job_lines(10)).unwrap();
    assert_eq!(sent(&mut host, now).len(), 2);
}

#[test]
fn a_resend_replays_from_that_line_with_the_same_numbers_and_text() {
    for request in ["Resend: 3", "Resend:3", "rs N3", "rs 3"] {
        let clock = Clock::new();
        let config = HostConfig { window: 3, ..cfg() };
        let mut host = connected(config, &[], &clock);
        let now = clock.now();
        host.start_job(&job_lines(5)).unwrap();
        assert_eq!(
            sent(&mut host, now),
            [line(2, "G1 X0"), line(3, "G1 X1"), line(4, "G1 X2")]
        );
        host.receive_line("ok", now); // line 2
        host.receive_line("Error:checksum mismatch, Last Line: 2", now);
        host.receive_line(request, now);
        // Nothing is sent until the request's own ok came (or its time ran out).
        assert!(sent(&mut host, now).is_empty(), "{request}");
        host.receive_line("ok", now);
        assert_eq!(
            sent(&mut host, now),
            [line(3, "G1 X1"), line(4, "G1 X2"), line(5, "G1 X3")],
            "{request}"
        );
    }
}

#[test]
fn requests_caused_by_lines_already_in_flight_are_ignored() {
    let clock = Clock::new();
    let config = HostConfig { window: 4, ..cfg() };
    let mut host = connected(config, &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(8)).unwrap();
    assert_eq!(sent(&mut host, now).len(), 4); // lines 2..=5
    // Line 2 arrived corrupted; 3, 4 and 5 each draw the same request.
    host.receive_line("Error:checksum mismatch, Last Line: 1", now);
    host.receive_line("Resend: 2", now);
    host.receive_line("ok", now);
    let replay = sent(&mut host, now);
    assert_eq!(
        replay,
        [
            line(2, "G1 X0"),
            line(3, "G1 X1"),
            line(4, "G1 X2"),
            line(5, "G1 X3")
        ]
    );
    for _ in 0..3 {
        host.receive_line(
            "Error:Line Number is not Last Line Number+1, Last Line: 1",
            now,
        );
        host.receive_line("Resend: 2", now);
        host.receive_line("ok", now);
        assert!(
            sent(&mut host, now).is_empty(),
            "a duplicate request replays nothing"
        );
    }
    // Now the replayed lines are acknowledged one by one and the job goes on.
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now), [line(6, "G1 X4")]);
}

#[test]
fn the_count_of_expected_duplicate_requests_ends_with_the_replay() {
    let mut clock = Clock::new();
    let config = HostConfig { window: 4, ..cfg() };
    let mut host = connected(config, &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(8)).unwrap(); // lines 2..=9, M400 is 10
    assert_eq!(sent(&mut host, now).len(), 4);
    // Line 2 corrupted; Marlin flushed 3, 4 and 5 from its buffer, so the three
    // duplicate requests the host expects never come.
    host.receive_line("Error:checksum mismatch, Last Line: 1", now);
    host.receive_line("Resend: 2", now);
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now).len(), 4, "2..=5 replayed");
    for n in 6..=9 {
        host.receive_line("ok", now);
        assert_eq!(sent(&mut host, now), [line(n, &format!("G1 X{}", n - 2))]);
    }
    // The oks of 6..=9 are lost; the probe finds a printer that has them all.
    let t = clock.advance(Duration::from_secs(10));
    host.handle_timeout(t);
    assert_eq!(sent(&mut host, t), [line(9, "G1 X7")]);
    host.receive_line(
        "Error:Line Number is not Last Line Number+1, Last Line: 9",
        t,
    );
    host.receive_line("Resend: 10", t);
    host.receive_line("ok", t);
    assert_eq!(sent(&mut host, t), [line(10, "M400")]);
    // The M400 arrives corrupted: this request is the printer's own, not a leftover
    // of the first replay, and must be answered.
    host.receive_line("Error:checksum mismatch, Last Line: 9", t);
    host.receive_line("Resend: 10", t);
    host.receive_line("ok", t);
    assert_eq!(
        sent(&mut host, t),
        [line(10, "M400")],
        "the request was taken for a duplicate"
    );
    host.receive_line("ok", t);
    assert!(events(&mut host).contains(&Event::Finished));
}

#[test]
fn a_reset_forgets_the_duplicate_requests_expected_before_it() {
    let mut clock = Clock::new();
    let config = HostConfig { window: 4, ..cfg() };
    let mut host = connected(config, &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(8)).unwrap();
    assert_eq!(sent(&mut host, now).len(), 4);
    // Three duplicate requests expected, then the board resets before they come.
    host.receive_line("Resend: 2", now);
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now).len(), 4);
    host.receive_line("start", now);
    assert_eq!(sent(&mut host, now), ["N0 M110 N0*125"]);
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now), [line(1, "M115")]);
    host.receive_line("ok", now);
    events(&mut host);
    host.start_job(&job_lines(6)).unwrap(); // lines 2..=7, M400 is 8
    assert_eq!(sent(&mut host, now).len(), 4);
    // The oks of 2..=5 are lost; the probe finds a printer that has them all.
    let t = clock.advance(Duration::from_secs(10));
    host.handle_timeout(t);
    assert_eq!(sent(&mut host, t), [line(5, "G1 X3")]);
    host.receive_line("Resend: 6", t);
    host.receive_line("ok", t);
    assert_eq!(sent(&mut host, t).len(), 3, "6, 7 and the M400");
    // Line 6 corrupted (7 and 8 flushed): the printer's own request, to be answered.
    host.receive_line("Error:checksum mismatch, Last Line: 5", t);
    host.receive_line("Resend: 6", t);
    host.receive_line("ok", t);
    assert_eq!(
        sent(&mut host, t),
        [line(6, "G1 X4"), line(7, "G1 X5"), line(8, "M400")],
        "the request was taken for a duplicate from before the reset"
    );
}

#[test]
fn a_request_for_the_line_about_to_be_sent_is_ignored() {
    let mut clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(3)).unwrap();
    assert_eq!(sent(&mut host, now), [line(2, "G1 X0")]);
    // The ok was lost; the probe after the timeout reaches a printer that has line 2.
    let t = clock.advance(Duration::from_secs(10));
    host.handle_timeout(t);
    assert_eq!(sent(&mut host, t), [line(2, "G1 X0")]);
    host.receive_line(
        "Error:Line Number is not Last Line Number+1, Last Line: 2",
        t,
    );
    host.receive_line("Resend: 3", t);
    host.receive_line("ok", t);
    // Line 2 counts as done, and 3 is simply next.
    assert_eq!(sent(&mut host, t), [line(3, "G1 X1")]);
    assert!(events(&mut host).contains(&Event::Progress { acked: 1, total: 4 }));
}

#[test]
fn a_resend_without_its_ok_counts_as_acknowledged_after_half_a_second() {
    let mut clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(3)).unwrap();
    sent(&mut host, now);
    host.receive_line("Error:checksum mismatch, Last Line: 1", now);
    host.receive_line("Resend: 2", now);
    assert!(sent(&mut host, now).is_empty());
    assert_eq!(host.poll_timeout(), Some(now + Duration::from_millis(500)));
    let t = clock.advance(Duration::from_millis(500));
    host.handle_timeout(t);
    assert_eq!(sent(&mut host, t), [line(2, "G1 X0")]);
    // The replayed line's ok acknowledges it (it is not taken for the resend's).
    host.receive_line("ok", t);
    assert_eq!(sent(&mut host, t), [line(3, "G1 X1")]);
}

#[test]
fn unknown_lines_and_endless_resends_are_fatal() {
    let clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(3)).unwrap();
    sent(&mut host, now);
    host.receive_line("Resend: 99", now);
    assert!(events(&mut host).contains(&Event::Aborted(Abort::NoHistory(99))));
    assert_eq!(host.state(), State::Dead);

    let mut host = connected(cfg(), &[], &clock);
    host.start_job(&job_lines(3)).unwrap();
    sent(&mut host, now);
    for _ in 0..10 {
        host.receive_line("Error:checksum mismatch, Last Line: 1", now);
        host.receive_line("Resend: 2", now);
        host.receive_line("ok", now);
        sent(&mut host, now);
    }
    assert!(events(&mut host).contains(&Event::Aborted(Abort::Stuck(2, 10))));
}

#[test]
fn temperatures_busy_and_wait_are_understood() {
    let mut clock = Clock::new();
    let mut host = connected(cfg(), &["AUTOREPORT_TEMP"], &clock);
    let now = clock.now();
    host.start_job("M104 S200\nG1 X1\n").unwrap();
    sent(&mut host, now);
    // Unsolicited reports do not stand in for the ok.
    let t = clock.advance(Duration::from_secs(6));
    host.receive_line("T:150.0 /200.0 B:60.0 /60.0 @:127 B@:0", t);
    host.receive_line("wait", t);
    let t = clock.advance(Duration::from_secs(4));
    host.handle_timeout(t);
    assert_eq!(
        sent(&mut host, t),
        [line(3, "M104 S200")],
        "the ok-timeout fired despite the reports"
    );
    host.receive_line("ok T:151.0 /200.0 B:60.0 /60.0", t);
    let ev = events(&mut host);
    let temps: Vec<_> = ev
        .iter()
        .filter(|e| matches!(e, Event::Temperatures(_)))
        .collect();
    assert_eq!(temps.len(), 2, "{ev:?}");
    // busy: keeps the host waiting without a timeout.
    sent(&mut host, t);
    for _ in 0..5 {
        let t = clock.advance(Duration::from_secs(8));
        host.receive_line("echo:busy: processing", t);
        host.handle_timeout(t);
        assert!(sent(&mut host, t).is_empty());
    }
    assert_ne!(host.state(), State::Dead);
}

#[test]
fn without_autoreport_temperatures_are_polled_between_lines() {
    let mut clock = Clock::new();
    let mut host = connected(HostConfig::default(), &[], &clock);
    host.start_job(&job_lines(3)).unwrap();
    assert_eq!(sent(&mut host, clock.now()), [line(2, "G1 X0")]);
    let t = clock.advance(Duration::from_secs(2));
    host.handle_timeout(t);
    host.receive_line("ok", t);
    // The poll goes before the next job line, numbered like any other.
    assert_eq!(sent(&mut host, t), [line(3, "M105")]);
    host.receive_line("ok T:200.0 /200.0 B:60.0 /60.0", t);
    assert_eq!(sent(&mut host, t), [line(4, "G1 X1")]);
    assert!(
        events(&mut host)
            .iter()
            .any(|e| matches!(e, Event::Temperatures(_)))
    );
}

#[test]
fn no_ok_timeout_runs_during_long_commands() {
    let mut clock = Clock::new();
    let mut host = connected(cfg(), &["AUTOREPORT_TEMP"], &clock);
    host.start_job("M109 S210\nG28\n").unwrap();
    sent(&mut host, clock.now());
    for _ in 0..30 {
        let t = clock.advance(Duration::from_secs(10));
        host.receive_line("T:180.0 /210.0 B:60.0 /60.0 W:?", t);
        host.handle_timeout(t);
        assert!(sent(&mut host, t).is_empty(), "probed during M109");
    }
    let t = clock.now();
    host.receive_line("ok", t);
    assert_eq!(sent(&mut host, t), [line(4, "G28")]);
}

#[test]
fn a_lost_line_ahead_of_a_long_command_still_times_out() {
    let mut clock = Clock::new();
    let config = HostConfig { window: 2, ..cfg() };
    let mut host = connected(config, &[], &clock);
    host.start_job("G1 X1\n").unwrap();
    // G1 X1 (lost) and the final M400 in flight: the wait is for the G1's ok.
    assert_eq!(
        sent(&mut host, clock.now()),
        [line(2, "G1 X1"), line(3, "M400")]
    );
    let t = clock.advance(Duration::from_secs(10));
    host.handle_timeout(t);
    assert_eq!(
        sent(&mut host, t),
        [line(3, "M400")],
        "probed with the last line"
    );
    host.receive_line(
        "Error:Line Number is not Last Line Number+1, Last Line: 1",
        t,
    );
    host.receive_line("Resend: 2", t);
    host.receive_line("ok", t);
    assert_eq!(sent(&mut host, t), [line(2, "G1 X1"), line(3, "M400")]);
}

#[test]
fn once_busy_lines_were_seen_a_lost_ok_after_a_long_command_times_out_as_usual() {
    let mut clock = Clock::new();
    let mut host = connected(cfg(), &["AUTOREPORT_TEMP"], &clock);
    host.start_job("G28\nG1 X1\n").unwrap();
    assert_eq!(sent(&mut host, clock.now()), [line(3, "G28")]);
    let t = clock.advance(Duration::from_secs(5));
    host.receive_line("echo:busy: processing", t);
    // G28's ok is lost: no busy lines any more, and after the ok-timeout a probe.
    let t = clock.advance(Duration::from_secs(10));
    host.handle_timeout(t);
    assert_eq!(sent(&mut host, t), [line(3, "G28")]);
}

#[test]
fn five_timeouts_in_a_row_declare_the_printer_dead() {
    let mut clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    host.start_job("G1 X1\n").unwrap();
    sent(&mut host, clock.now());
    for i in 1..5 {
        let t = clock.advance(Duration::from_secs(10));
        host.handle_timeout(t);
        assert_eq!(sent(&mut host, t), [line(2, "G1 X1")], "probe {i}");
    }
    let t = clock.advance(Duration::from_secs(10));
    host.handle_timeout(t);
    assert!(events(&mut host).contains(&Event::Aborted(Abort::NoAnswer(5))));
}

#[test]
fn line_errors_wait_for_the_resend_and_a_missing_line_number_counts_as_ok() {
    let clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(3)).unwrap();
    sent(&mut host, now);
    host.receive_line("Error:checksum mismatch, Last Line: 1", now);
    assert!(sent(&mut host, now).is_empty(), "waits for the Resend");
    host.receive_line("Resend: 2", now);
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now), [line(2, "G1 X0")]);
    host.receive_line("Error:No Line Number with checksum, Last Line: 1", now);
    assert_eq!(sent(&mut host, now), [line(3, "G1 X1")]);
    host.receive_line("echo:Unknown command: \"G1 X1\"", now);
    host.receive_line("ok", now);
    let ev = events(&mut host);
    assert!(
        ev.iter()
            .any(|e| matches!(e, Event::Log(l) if l.contains("Unknown command")))
    );
    assert_eq!(host.state(), State::Printing);
}

#[test]
fn fatal_messages_abort_the_job() {
    for fatal in [
        "Error:Printer halted. kill() called!",
        "Error:Thermal Runaway, system stopped! Heater_ID: bed",
        "Error:MINTEMP triggered, system stopped! Heater_ID: E0",
        "Error:MAXTEMP triggered, system stopped! Heater_ID: E0",
        "Error:Printer stopped due to errors. Fix the error and use M999 to restart.",
        "fatal: everything is on fire",
        "!! Move out of range: 300.000 0.000",
    ] {
        let clock = Clock::new();
        let mut host = connected(cfg(), &[], &clock);
        host.start_job(&job_lines(3)).unwrap();
        sent(&mut host, clock.now());
        host.receive_line(fatal, clock.now());
        let ev = events(&mut host);
        assert!(
            ev.contains(&Event::Aborted(Abort::Fatal(fatal.into()))),
            "{fatal}: {ev:?}"
        );
        assert_eq!(host.state(), State::Dead);
        assert!(sent(&mut host, clock.now()).is_empty());
    }
}

#[test]
fn a_start_in_mid_job_aborts_it_and_connects_again() {
    let clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(5)).unwrap();
    sent(&mut host, now);
    host.receive_line("ok", now);
    sent(&mut host, now);
    host.receive_line("start", now);
    assert!(events(&mut host).contains(&Event::Aborted(Abort::Reset)));
    // Never resumed: a new hello, numbering from scratch, no job lines.
    assert_eq!(sent(&mut host, now), ["N0 M110 N0*125"]);
    host.receive_line("ok", now);
    assert_eq!(sent(&mut host, now), [line(1, "M115")]);
    host.receive_line("ok", now);
    assert_eq!(host.state(), State::Idle);
    assert!(sent(&mut host, now).is_empty());
}

#[test]
fn host_actions_pause_resume_and_cancel() {
    let clock = Clock::new();
    let mut host = connected(cfg(), &["EMERGENCY_PARSER"], &clock);
    let now = clock.now();
    host.start_job(&job_lines(6)).unwrap();
    sent(&mut host, now);
    host.receive_line("//action:pause", now);
    host.receive_line("ok", now);
    assert!(sent(&mut host, now).is_empty(), "paused: no job lines");
    assert_eq!(host.state(), State::Paused);
    host.receive_line("//action:resume", now);
    assert_eq!(sent(&mut host, now), [line(3, "G1 X1")]);
    host.receive_line("//action:cancel", now);
    // M108 jumps the queue (the firmware has an emergency parser), then the end script.
    assert_eq!(sent(&mut host, now), ["M108"]);
    host.receive_line("ok", now); // line 3
    let mut script = Vec::new();
    for _ in 0..5 {
        let s = sent(&mut host, now);
        script.extend(s);
        host.receive_line("ok", now);
    }
    let texts: Vec<&str> = script
        .iter()
        .map(|l| l.split_once(' ').unwrap().1)
        .collect();
    assert_eq!(
        texts
            .iter()
            .map(|t| t.split('*').next().unwrap())
            .collect::<Vec<_>>(),
        ["M104 S0", "M140 S0", "M107", "M84", "M400"]
    );
    let ev = events(&mut host);
    assert!(ev.contains(&Event::Cancelled), "{ev:?}");
    assert_eq!(host.state(), State::Idle);
}

#[test]
fn an_emergency_stop_jumps_every_queue() {
    let clock = Clock::new();
    let config = HostConfig { window: 1, ..cfg() };
    let mut host = connected(config, &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(5)).unwrap();
    sent(&mut host, now); // one line in flight, the window is full
    host.emergency_stop();
    let out = sent(&mut host, now);
    assert_eq!(out[0], "M112");
    assert_eq!(out[1], line(3, "M112"));
    assert_eq!(&out[2..], ["M104 S0", "M140 S0"]);
    assert!(events(&mut host).contains(&Event::Aborted(Abort::EmergencyStop)));
    assert_eq!(host.state(), State::Dead);
}

#[test]
fn a_klipper_peer_streams_and_its_errors_abort() {
    let clock = Clock::new();
    let mut host = Host::new(cfg());
    let now = clock.now();
    host.connect(now);
    let t = now + Duration::from_secs(3);
    host.handle_timeout(t); // no `start` from Klipper
    sent(&mut host, t);
    host.receive_line("ok", t);
    sent(&mut host, t);
    host.receive_line("ok FIRMWARE_NAME:Klipper FIRMWARE_VERSION:v0.12", t);
    assert_eq!(host.state(), State::Idle);
    host.start_job(&job_lines(3)).unwrap();
    for _ in 0..4 {
        assert_eq!(sent(&mut host, t).len(), 1);
        host.receive_line("// Klipper state: Ready", t);
        host.receive_line("ok", t);
    }
    assert!(events(&mut host).contains(&Event::Finished));
    host.start_job("G1 X500\n").unwrap();
    sent(&mut host, t);
    host.receive_line("!! Move out of range: 500.000 0.000 0.000 [0.000]", t);
    host.receive_line("ok", t);
    assert!(
        events(&mut host)
            .iter()
            .any(|e| matches!(e, Event::Aborted(Abort::Fatal(_))))
    );
}

#[test]
fn a_line_dropped_silently_is_recovered_by_the_timeout() {
    // RepRapFirmware discards a bad line without a word.
    let mut clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    host.start_job(&job_lines(2)).unwrap();
    assert_eq!(sent(&mut host, clock.now()), [line(2, "G1 X0")]);
    let t = clock.advance(Duration::from_secs(10));
    host.handle_timeout(t);
    assert_eq!(sent(&mut host, t), [line(2, "G1 X0")]);
    host.receive_line("ok", t);
    assert_eq!(sent(&mut host, t), [line(3, "G1 X1")]);
}

/// A small Marlin for property tests: line numbers, checksums, an RX buffer emptied
/// on every error, and faults chosen by the test.
struct Firmware {
    last: u64,
    executed: Vec<String>,
    replies: Vec<String>,
}

impl Firmware {
    fn receive(&mut self, wire: &str, corrupt: bool, lose: bool, lose_ok: bool) {
        if lose {
            return;
        }
        let text = wire.trim_end();
        let Some((body, cs)) = text.rsplit_once('*') else {
            // Bare commands (M108, M112) are executed as they come.
            return;
        };
        let good = !corrupt && cs.parse::<u8>().ok() == Some(checksum(body));
        let (n, command) = body[1..].split_once(' ').unwrap();
        let n: u64 = n.parse().unwrap();
        if !good {
            self.replies
                .push(format!("Error:checksum mismatch, Last Line: {}", self.last));
            self.replies.push(format!("Resend: {}", self.last + 1));
            self.replies.push("ok".into());
            return;
        }
        if command.contains("M110") {
            self.last = n;
        } else if n != self.last + 1 {
            self.replies.push(format!(
                "Error:Line Number is not Last Line Number+1, Last Line: {}",
                self.last
            ));
            self.replies.push(format!("Resend: {}", self.last + 1));
            self.replies.push("ok".into());
            return;
        } else {
            self.last = n;
            self.executed.push(command.to_owned());
        }
        if !lose_ok {
            self.replies.push("ok".into());
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]
    #[test]
    fn every_job_line_runs_once_in_order_whatever_is_lost_or_corrupted(
        faults in proptest::collection::vec(0u8..24, 200),
        window in 1usize..4,
    ) {
        // Five lost tries of one line in a row (or ten corrupted) are fatal by design:
        // keep runs of faults shorter.
        prop_assume!(!faults.windows(4).any(|w| w.iter().all(|&f| f < 3)));
        let mut clock = Clock::new();
        let config = HostConfig { window, ..cfg() };
        let mut host = connected(config, &[], &clock);
        let job: Vec<String> = (0..30).map(|i| format!("G1 X{i}")).collect();
        host.start_job(&job.join("\n")).unwrap();
        let mut fw = Firmware { last: 1, executed: Vec::new(), replies: Vec::new() };
        let mut k = 0;
        let mut finished = false;
        for _ in 0..2000 {
            let now = clock.now();
            let mut busy = false;
            while let Some(bytes) = host.poll_transmit(now) {
                busy = true;
                let f = faults[k % faults.len()];
                k += 1;
                // 0: corrupt, 1: lose the line, 2: lose the ok, else deliver.
                fw.receive(std::str::from_utf8(&bytes).unwrap(), f == 0, f == 1, f == 2);
            }
            for r in std::mem::take(&mut fw.replies) {
                busy = true;
                host.receive_line(&r, now);
            }
            for e in events(&mut host) {
                prop_assert!(!matches!(e, Event::Aborted(_) | Event::Dead(_)), "{e:?}");
                finished |= e == Event::Finished;
            }
            if finished {
                break;
            }
            if !busy {
                let next = host.poll_timeout().unwrap_or(now + Duration::from_secs(1));
                let t = clock.advance(next.saturating_duration_since(now).max(Duration::from_millis(1)));
                host.handle_timeout(t);
            }
        }
        prop_assert!(finished, "the job did not finish");
        let mut want = job.clone();
        want.push("M400".into());
        // Temperature polls are the host's own lines, not the job's.
        let executed: Vec<String> = fw.executed.into_iter().filter(|c| c != "M105").collect();
        prop_assert_eq!(executed, want);
    }
}

#[test]
fn a_wait_with_a_line_unanswered_probes_at_once_and_is_never_an_ok() {
    let mut clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    let now = clock.now();
    host.start_job(&job_lines(3)).unwrap();
    assert_eq!(sent(&mut host, now), [line(2, "G1 X0")]);
    // Just sent: a `wait` may have left the printer before the line arrived.
    let t = clock.advance(Duration::from_millis(100));
    host.receive_line("wait", t);
    assert!(
        sent(&mut host, t).is_empty(),
        "probed a line still on the wire"
    );
    // Half a second on, the line or its ok was lost: probe now, not at 10 s.
    let t = clock.advance(Duration::from_millis(500));
    host.receive_line("wait", t);
    assert_eq!(sent(&mut host, t), [line(2, "G1 X0")]);
    // A second `wait` right after the probe does not probe again.
    host.receive_line("wait", t);
    assert!(sent(&mut host, t).is_empty());
    // And no wait counted as an ok: line 2 is still unacknowledged.
    assert!(
        !events(&mut host)
            .iter()
            .any(|e| matches!(e, Event::Progress { .. }))
    );
    host.receive_line("ok", t);
    assert_eq!(sent(&mut host, t), [line(3, "G1 X1")]);
}

#[test]
fn a_wait_with_nothing_in_flight_or_a_long_command_running_sends_nothing() {
    let mut clock = Clock::new();
    let mut host = connected(cfg(), &[], &clock);
    let t = clock.advance(Duration::from_secs(5));
    host.receive_line("wait", t);
    assert!(sent(&mut host, t).is_empty());
    host.start_job("G28\n").unwrap();
    assert_eq!(sent(&mut host, t), [line(2, "G28")]);
    // Homing can take a minute; Marlin does not say `wait` then, but a stray one must
    // not make the host send G28 twice.
    let t = clock.advance(Duration::from_secs(5));
    host.receive_line("wait", t);
    assert!(sent(&mut host, t).is_empty());
}
