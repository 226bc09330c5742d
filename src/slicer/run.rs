//! Running the slicer as a child process: no shell, a timeout, and the one line of its
//! output that says why it failed.

use std::ffi::OsString;
use std::io::Read;
use std::path::Path;
use std::process::{Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::SliceError;

/// Output kept from each stream: a failing slicer's reason is in its last lines, and a
/// chatty one must not grow the daemon without bound.
const KEPT_BYTES: usize = 64 * 1024;

/// A reason longer than this is cut: it goes into one line of a log or a status file.
const REASON_CHARS: usize = 240;

/// Runs `program` with `arguments` and waits at most `timeout` for it to exit 0.
pub(super) fn run(
    program: &Path,
    arguments: &[OsString],
    timeout: Duration,
) -> Result<(), SliceError> {
    let (status, output) = run_capturing(program, arguments, timeout)?;
    if status.success() {
        return Ok(());
    }
    let reason = failure_reason(&output);
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        // A shell reports a signal as 128 + n; the program may have been started by one.
        (Some(code), _) if code > 128 && code < 160 => Err(SliceError::Killed {
            signal: code - 128,
            reason,
        }),
        (Some(code), _) => Err(SliceError::Failed { code, reason }),
        (None, Some(signal)) => Err(SliceError::Killed { signal, reason }),
        (None, None) => Err(SliceError::Failed { code: -1, reason }),
    }
}

/// Runs `program` and returns the first line of what it printed that is not a log line.
pub(super) fn first_line(
    program: &Path,
    arguments: &[String],
    timeout: Duration,
) -> Result<String, SliceError> {
    let arguments: Vec<OsString> = arguments.iter().map(Into::into).collect();
    let (status, output) = run_capturing(program, &arguments, timeout)?;
    if !status.success() {
        // A broken install (a library missing) answers too, but not with a version.
        return Err(SliceError::Failed {
            code: status.code().unwrap_or(-1),
            reason: failure_reason(&output),
        });
    }
    Ok(output
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('['))
        .unwrap_or_default()
        .to_owned())
}

fn run_capturing(
    program: &Path,
    arguments: &[OsString],
    timeout: Duration,
) -> Result<(ExitStatus, String), SliceError> {
    use std::os::unix::process::CommandExt;
    // Its own process group, so a wrapper script and whatever it started stop together.
    let mut child = Command::new(program)
        .args(arguments)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .map_err(|source| match source.kind() {
            std::io::ErrorKind::NotFound => SliceError::Missing(program.to_path_buf()),
            _ => SliceError::Start {
                path: program.to_path_buf(),
                source,
            },
        })?;
    // Both pipes are drained while the child runs, or a full pipe would stall it.
    let stdout = child.stdout.take().map(drain);
    let stderr = child.stderr.take().map(drain);
    let group = child.id();
    let _running = Running::register(group);
    let stop = |child: &mut std::process::Child| {
        kill_group(group);
        let _ = child.kill();
        let _ = child.wait();
    };
    let start = Instant::now();
    let mut pause = Duration::from_millis(5);
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if start.elapsed() >= timeout => {
                stop(&mut child);
                return Err(SliceError::TimedOut(timeout.as_secs_f64()));
            }
            Ok(None) => {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(100));
            }
            Err(source) => {
                stop(&mut child);
                return Err(SliceError::Lost(source));
            }
        }
    };
    // Anything it left running would hold the pipes open and the slice's files busy.
    kill_group(group);
    let mut output = collect(stdout);
    output.push('\n');
    output.push_str(&collect(stderr));
    Ok((status, output))
}

/// The process groups of the slicers running now, for [`stop_all`].
static RUNNING: std::sync::Mutex<Vec<u32>> = std::sync::Mutex::new(Vec::new());

/// A running slicer's entry in [`RUNNING`], removed when the slice ends however it ends.
struct Running(u32);

impl Running {
    fn register(group: u32) -> Running {
        if let Ok(mut r) = RUNNING.lock() {
            r.push(group);
        }
        Running(group)
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Ok(mut r) = RUNNING.lock() {
            r.retain(|&g| g != self.0);
        }
    }
}

/// Kills every slicer this process is running: a daemon that stops must not leave
/// them working on folders it will redo on its next start.
pub fn stop_all() {
    if let Ok(r) = RUNNING.lock() {
        for &group in r.iter() {
            kill_group(group);
        }
    }
}

/// Kills every process left in the slicer's process group.
fn kill_group(group: u32) {
    if let Ok(pgid) = libc::pid_t::try_from(group) {
        // SAFETY: killpg only sends a signal; a group that is gone gives ESRCH.
        unsafe {
            libc::killpg(pgid, libc::SIGKILL);
        }
    }
}

/// Reads a pipe to its end on a thread, keeping the last [`KEPT_BYTES`].
fn drain(mut pipe: impl Read + Send + 'static) -> JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut kept = Vec::new();
        let mut buf = [0u8; 8192];
        while let Ok(n) = pipe.read(&mut buf) {
            if n == 0 {
                break;
            }
            kept.extend_from_slice(&buf[..n]);
            if kept.len() > 2 * KEPT_BYTES {
                kept.drain(..kept.len() - KEPT_BYTES);
            }
        }
        kept
    })
}

fn collect(handle: Option<JoinHandle<Vec<u8>>>) -> String {
    handle
        .and_then(|h| h.join().ok())
        .map(|bytes| String::from_utf8_lossy(&bytes).into_owned())
        .unwrap_or_default()
}

/// The line of a failed slicer's output that says why, without log decoration.
///
/// PrusaSlicer states a fatal exception as `what():  …` after `terminate called`, logs
/// errors as `[time] [thread] [error] …`, and otherwise says what went wrong last.
fn failure_reason(output: &str) -> String {
    let lines: Vec<&str> = output
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    let what = lines
        .iter()
        .rev()
        .find_map(|l| l.split_once("what():").map(|(_, w)| w.trim().to_owned()));
    let error = || {
        lines
            .iter()
            .rev()
            .find(|l| l.contains("[error]"))
            .map(|l| undecorated(l))
    };
    let last = || {
        lines
            .iter()
            .rev()
            .find(|l| {
                !l.contains("[trace]")
                    && !l.contains("[info]")
                    && !l.contains("=>")
                    && !l.starts_with("terminate called")
            })
            .map(|l| undecorated(l))
    };
    let reason = what
        .or_else(error)
        .or_else(last)
        .unwrap_or_else(|| "it gave no reason".to_owned());
    if reason.chars().count() > REASON_CHARS {
        reason.chars().take(REASON_CHARS).collect::<String>() + "…"
    } else {
        reason
    }
}

/// A log line without its leading `[…]` fields.
fn undecorated(line: &str) -> String {
    let mut rest = line.trim();
    while let Some(after) = rest.strip_prefix('[') {
        match after.find(']') {
            Some(end) => rest = after[end + 1..].trim_start(),
            None => break,
        }
    }
    rest.to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_abort_is_explained_by_its_exception() {
        let out = "[2026-12-14 02:31:56.855811] [0x7f41] [trace]   Initializing StaticPrintConfigs\n\
                   terminate called after throwing an instance of 'Slic3r::RuntimeError'\n\
                   \x20 what():  Objects could not fit on the bed\n";
        assert_eq!(failure_reason(out), "Objects could not fit on the bed");
    }

    #[test]
    fn an_error_line_loses_its_decoration() {
        let out = "[2026-12-14 02:31:56.9] [0x7f06] [trace]   Initializing\n\
                   [2026-12-14 02:31:56.99] [0x7f06] [error]   stl_open_count_facets: The input is an empty file: bad.stl\n\
                   bad.stl: Loading of a model file failed.\n";
        assert_eq!(
            failure_reason(out),
            "stl_open_count_facets: The input is an empty file: bad.stl"
        );
    }

    #[test]
    fn otherwise_the_last_plain_line_says_why() {
        let out = "[x] [y] [trace] Initializing\nNo such file: nonexist.stl\n";
        assert_eq!(failure_reason(out), "No such file: nonexist.stl");
        assert_eq!(failure_reason(""), "it gave no reason");
    }

    #[test]
    fn signals_exit_codes_and_timeouts_are_told_apart() {
        let sh = Path::new("/bin/sh");
        let arg = |s: &str| vec![OsString::from("-c"), OsString::from(s)];
        let long = Duration::from_secs(10);
        assert!(run(sh, &arg("exit 0"), long).is_ok());
        match run(
            sh,
            &arg("echo 'what():  Objects could not fit on the bed' >&2; kill -ABRT $$"),
            long,
        ) {
            Err(SliceError::Killed { signal: 6, reason }) => {
                assert_eq!(reason, "Objects could not fit on the bed")
            }
            other => panic!("{other:?}"),
        }
        match run(sh, &arg("echo broken; exit 3"), long) {
            Err(SliceError::Failed { code: 3, reason }) => assert_eq!(reason, "broken"),
            other => panic!("{other:?}"),
        }
        let start = Instant::now();
        assert!(matches!(
            run(sh, &arg("sleep 30"), Duration::from_millis(300)),
            Err(SliceError::TimedOut(_))
        ));
        assert!(start.elapsed() < Duration::from_secs(5));
        assert!(matches!(
            run(Path::new("/nonexistent/slicer"), &[], long),
            Err(SliceError::Missing(_))
        ));
        // A wrapper's child goes with it: the pipes close and nothing keeps running.
        let start = Instant::now();
        assert!(matches!(
            run(sh, &arg("sleep 30 & sleep 30"), Duration::from_millis(300)),
            Err(SliceError::TimedOut(_))
        ));
        assert!(run(sh, &arg("sleep 30 & exit 0"), long).is_ok());
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "{:?}",
            start.elapsed()
        );
    }

    /// A slicer stand-in that starts a child writing nowhere (so no pipe betrays it),
    /// records the child's pid in `pidfile`, then runs `rest`.
    fn with_child(pidfile: &Path, rest: &str) -> Vec<OsString> {
        let script = format!(
            "sleep 30 >/dev/null 2>&1 </dev/null & echo $! > '{}'; {rest}",
            pidfile.display()
        );
        vec![OsString::from("-c"), OsString::from(script)]
    }

    /// The pid the stand-in wrote, once it is there.
    fn child_pid(pidfile: &Path) -> i32 {
        let start = Instant::now();
        loop {
            if let Some(pid) = std::fs::read_to_string(pidfile)
                .ok()
                .and_then(|s| s.trim().parse().ok())
            {
                return pid;
            }
            assert!(start.elapsed() < Duration::from_secs(20), "no pid written");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits (a generous while: a signal takes effect soon, not at once) for `pid` to be
    /// gone or a zombie, and says whether it went.
    fn gone(pid: i32) -> bool {
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(5) {
            match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
                Err(_) => return true,
                // The state follows the command name in parentheses.
                Ok(stat)
                    if stat
                        .rsplit(')')
                        .next()
                        .is_some_and(|r| r.trim_start().starts_with('Z')) =>
                {
                    return true;
                }
                Ok(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
        false
    }

    #[test]
    fn a_timed_out_slicers_children_are_killed_with_it() {
        let dir = tempfile::tempdir().unwrap();
        let pidfile = dir.path().join("child.pid");
        let sh = Path::new("/bin/sh");
        let result = run(
            sh,
            &with_child(&pidfile, "sleep 30"),
            Duration::from_millis(500),
        );
        assert!(matches!(result, Err(SliceError::TimedOut(_))), "{result:?}");
        let pid = child_pid(&pidfile);
        assert!(gone(pid), "the slicer's child {pid} outlived the timeout");
    }

    #[test]
    fn a_child_left_behind_by_a_slicer_that_finished_is_killed() {
        let dir = tempfile::tempdir().unwrap();
        let pidfile = dir.path().join("child.pid");
        let sh = Path::new("/bin/sh");
        run(sh, &with_child(&pidfile, "exit 0"), Duration::from_secs(20)).unwrap();
        let pid = child_pid(&pidfile);
        assert!(gone(pid), "the slicer's child {pid} is still running");
    }

    /// The name of this test, for running it alone in a process of its own.
    const STOP_ALL_TEST: &str =
        "slicer::run::tests::stop_all_kills_every_running_slicer_and_its_children";

    #[test]
    fn stop_all_kills_every_running_slicer_and_its_children() {
        // stop_all kills every slicer of its process, so the real test runs alone in
        // a process of its own, where it cannot hit the slicers of other tests.
        if std::env::var_os("CLEAVE_TEST_STOP_ALL").is_none() {
            let out = Command::new(std::env::current_exe().unwrap())
                .args(["--exact", STOP_ALL_TEST, "--nocapture", "--test-threads=1"])
                .env("CLEAVE_TEST_STOP_ALL", "1")
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&out.stdout) + String::from_utf8_lossy(&out.stderr);
            assert!(out.status.success() && text.contains("1 passed"), "{text}");
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let pidfiles: Vec<_> = (0..2)
            .map(|i| dir.path().join(format!("{i}.pid")))
            .collect();
        let slicers: Vec<_> = pidfiles
            .iter()
            .map(|f| {
                let args = with_child(f, "wait");
                std::thread::spawn(move || {
                    run(Path::new("/bin/sh"), &args, Duration::from_secs(60))
                })
            })
            .collect();
        let pids: Vec<i32> = pidfiles.iter().map(|f| child_pid(f)).collect();
        let start = Instant::now();
        stop_all();
        for slicer in slicers {
            let result = slicer.join().unwrap();
            assert!(
                matches!(result, Err(SliceError::Killed { signal: 9, .. })),
                "{result:?}"
            );
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the slicers ran on"
        );
        for pid in pids {
            assert!(gone(pid), "a slicer's child {pid} outlived stop_all");
        }
        assert!(
            RUNNING.lock().unwrap().is_empty(),
            "stopped slicers are forgotten"
        );
    }

    #[test]
    fn a_flood_of_output_neither_blocks_nor_grows_without_bound() {
        let sh = Path::new("/bin/sh");
        let script = "yes 'a line of progress' | head -c 5000000; echo 'the end' >&2; exit 1";
        let args = [OsString::from("-c"), OsString::from(script)];
        match run(sh, &args, Duration::from_secs(20)) {
            Err(SliceError::Failed { code: 1, reason }) => assert_eq!(reason, "the end"),
            other => panic!("{other:?}"),
        }
    }
}
