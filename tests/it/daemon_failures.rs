//! Every job ends in exactly one place: `done/` with its result, or `failed/` with its
//! reason, whatever happens on the way.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;

use crate::daemon::{Daemon, QUICK, assert_outbox_whole, cube_stl, drop_file};
use crate::util::{sample, shared_meshes};

/// Steps of a job the daemon can be made to abort at (`CLEAVE_TEST_CRASH_AT`), each a
/// row of the recovery table in `daemon/job.rs`.
const CRASH_POINTS: [&str; 5] = ["claimed", "computed", "queued", "marked", "published"];

#[test]
fn a_crash_after_any_step_of_a_job_ends_it_exactly_once() {
    for step in CRASH_POINTS {
        let root = tempfile::tempdir().unwrap();
        let mut d = Daemon::start_with(root.path(), QUICK, &[("CLEAVE_TEST_CRASH_AT", step)]);
        drop_file(&d, &sample(), "m.stl");
        let status = d.wait_exit(Duration::from_secs(120));
        assert!(!status.success(), "{step}: the daemon should have aborted");
        assert_outbox_whole(&d);
        d.env.clear();
        d.spawn();
        d.wait_for(step, Duration::from_secs(120), |d| {
            d.names("done") == ["m.stl"] && d.names("work").is_empty()
        });
        assert_eq!(d.names("outbox"), ["m"], "{step}: one result");
        assert!(d.names("failed").is_empty(), "{step}: {}", d.log());
        assert_outbox_whole(&d);
    }
}

#[test]
fn a_crash_after_the_failure_note_still_ends_the_job_in_failed() {
    let root = tempfile::tempdir().unwrap();
    let mut d = Daemon::start_with(root.path(), QUICK, &[("CLEAVE_TEST_CRASH_AT", "noted")]);
    std::fs::write(d.dir("inbox").join("bad.stl"), b"solid x\nfacet nonsense\n").unwrap();
    assert!(!d.wait_exit(Duration::from_secs(60)).success());
    d.env.clear();
    d.spawn();
    d.wait_for("the failure", Duration::from_secs(60), |d| {
        d.names("work").is_empty() && d.names("failed").iter().any(|n| n.ends_with(".stl"))
    });
    assert!(d.names("done").is_empty() && d.names("outbox").is_empty());
}

#[test]
fn a_second_daemon_on_the_same_root_refuses_to_start() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), QUICK);
    let out = Command::new(env!("CARGO_BIN_EXE_cleave"))
        .arg("watch")
        .arg("--root")
        .arg(root.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let pid = d.status().unwrap()["pid"].as_u64().unwrap();
    assert!(
        err.trim()
            .ends_with(&format!("is served by another cleave (pid {pid})")),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // Not under journald, each log line carries its time.
    let first = d.log().lines().next().unwrap_or_default().to_owned();
    assert!(
        first.starts_with("20") && first.contains('T'),
        "no timestamp: {first}"
    );
    // The first one still works.
    std::fs::write(d.dir("inbox").join("cube.stl"), cube_stl(10.0)).unwrap();
    d.wait_for("the cube", Duration::from_secs(60), |d| {
        d.names("done") == ["cube.stl"]
    });
}

#[test]
fn a_very_long_file_name_is_processed_and_a_broken_one_fails_with_its_note() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), QUICK);
    let good = format!("{}.stl", "L".repeat(242));
    let bad = format!("{}.stl", "B".repeat(242));
    assert_eq!(good.len(), 246);
    std::fs::write(d.dir("inbox").join(&good), cube_stl(10.0)).unwrap();
    std::fs::write(d.dir("inbox").join(&bad), b"not a model").unwrap();
    d.wait_for("both", Duration::from_secs(60), |d| {
        d.names("work").is_empty() && d.names("done").len() == 1 && d.names("failed").len() == 2
    });
    assert_eq!(
        d.names("done"),
        [good.as_str()],
        "the original keeps its name"
    );
    let results = d.names("outbox");
    assert_eq!(results.len(), 1);
    assert!(results[0].starts_with("LLLLLLLLLL") && results[0].len() <= 150);
    assert_outbox_whole(&d);
    let failed = d.names("failed");
    let note = failed.iter().find(|n| n.ends_with(".error.txt")).unwrap();
    assert!(note.starts_with("BBBBBBBBBB"), "{failed:?}");
    let text = std::fs::read_to_string(d.dir("failed").join(note)).unwrap();
    assert!(
        text.contains(&bad),
        "the note names the file as dropped: {text}"
    );
}

#[test]
fn a_failure_note_that_cannot_be_written_is_retried_then_parked_with_its_cause() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), QUICK);
    // failed/ replaced by a file: nothing can be written into it.
    std::fs::remove_dir(d.dir("failed")).unwrap();
    std::fs::write(d.dir("failed"), b"").unwrap();
    std::fs::write(d.dir("inbox").join("bad.stl"), b"solid x\nfacet nonsense\n").unwrap();
    d.wait_for("the job to be parked", Duration::from_secs(60), |d| {
        d.status().is_some_and(|s| {
            s["set_aside"]
                .as_array()
                .is_some_and(|a| a.iter().any(|j| j["state"] == "parked"))
        })
    });
    let status = d.status().unwrap();
    let parked = &status["set_aside"][0];
    assert_eq!(parked["file"], "bad.stl");
    let reason = parked["reason"].as_str().unwrap();
    assert!(
        reason.contains("ASCII STL") && reason.contains("failed"),
        "the original cause and the folder error: {reason}"
    );
    let log = d.log();
    assert_eq!(log.matches("tried again in").count(), 2, "{log}");
    assert!(
        log.contains("ASCII STL"),
        "the first cause is logged: {log}"
    );
    // The job is kept, whole, for the next start.
    assert_eq!(d.names("work").len(), 1);
}

/// A tmpfs of `kib` KiB mounted at `dir` (root only), unmounted when dropped.
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, kib: u64) -> Option<Tmpfs> {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs"])
            .arg(dir)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            assert!(
                std::env::var_os("CLEAVE_REQUIRE_TMPFS").is_none(),
                "CLEAVE_REQUIRE_TMPFS is set but a tmpfs cannot be mounted (run as root)"
            );
            eprintln!("SKIPPED: cannot mount a tmpfs (not root)");
            return None;
        }
        Some(Tmpfs(dir.to_path_buf()))
    }

    fn resize(&self, kib: u64) {
        let ok = Command::new("mount")
            .args(["-o", &format!("remount,size={kib}k")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(ok.success());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_keeps_the_job_waiting_and_it_finishes_once_space_is_back() {
    let base = tempfile::tempdir().unwrap();
    let mount = base.path().join("root");
    let Some(fs) = Tmpfs::mount(&mount, 640) else {
        return;
    };
    let d = Daemon::start(&mount, QUICK);
    drop_file(&d, &sample(), "bunny.stl");
    d.wait_for("the job to wait for space", Duration::from_secs(120), |d| {
        d.status().is_some_and(|s| {
            s["set_aside"].as_array().is_some_and(|a| {
                a.iter()
                    .any(|j| j["state"] == "waiting for disk space" && j["file"] == "bunny.stl")
            })
        })
    });
    assert!(
        d.names("failed").is_empty(),
        "a full disk is not the file's fault"
    );
    assert_eq!(d.names("work").len(), 1, "the original is kept");
    fs.resize(64 * 1024);
    d.wait_for(
        "the job after space is back",
        Duration::from_secs(120),
        |d| d.names("done") == ["bunny.stl"],
    );
    assert_eq!(d.names("outbox"), ["bunny"]);
    assert_outbox_whole(&d);
    drop(d);
}

/// The decimated dolphin on a 20 mm printer: no cut makes every piece fit.
fn tiny_printer(extra: &str) -> String {
    format!("{QUICK}build_volume_mm = [20, 20, 20]\n{extra}")
}

#[test]
fn a_result_whose_pieces_do_not_fit_fails_with_the_attempt_kept_beside_it() {
    let Some(shared) = shared_meshes() else {
        return;
    };
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), &tiny_printer(""));
    drop_file(
        &d,
        &shared.join("decimated/dolphin_10pct.stl"),
        "dolphin.stl",
    );
    d.wait_for("the failure", Duration::from_secs(120), |d| {
        d.names("work").is_empty() && !d.names("failed").is_empty()
    });
    assert!(d.names("outbox").is_empty() && d.names("done").is_empty());
    assert_eq!(
        d.names("failed"),
        ["dolphin.stl", "dolphin.stl.error.txt", "dolphin.stl.result"]
    );
    let note = std::fs::read_to_string(d.dir("failed/dolphin.stl.error.txt")).unwrap();
    assert!(
        note.contains("do not fit the printer") && note.contains("20.0 × 20.0 × 20.0 mm"),
        "{note}"
    );
    let record: Value = serde_json::from_str(
        &std::fs::read_to_string(d.dir("failed/dolphin.stl.result/assembly.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(record["feasible"], false);
    // `cleave decompose` says the same and exits 1.
    let out = Command::new(env!("CARGO_BIN_EXE_cleave"))
        .args([
            "decompose",
            "--build-volume",
            "20,20,20",
            "--population",
            "12",
        ])
        .args([
            "--method",
            "moga",
            "--generations",
            "6",
            "--simplify",
            "0.2",
            "--out",
        ])
        .arg(root.path().join("cli"))
        .arg(shared.join("decimated/dolphin_10pct.stl"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("do not fit the printer"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn a_model_in_metres_fails_with_a_hint_and_nothing_panics() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), QUICK);
    std::fs::write(d.dir("inbox").join("tiny.stl"), cube_stl(1e-5)).unwrap();
    d.wait_for("the failure", Duration::from_secs(60), |d| {
        d.names("failed").len() == 2
    });
    let note = std::fs::read_to_string(d.dir("failed/tiny.stl.error.txt")).unwrap();
    assert!(
        note.contains("0.00001 mm across: is it in metres?"),
        "{note}"
    );
    let file = root.path().join("tiny.stl");
    std::fs::write(&file, cube_stl(1e-5)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cleave"))
        .arg("decompose")
        .arg(&file)
        .arg("--out")
        .arg(root.path().join("cli"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("is it in metres?"));
}

#[test]
fn a_root_that_is_a_file_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("afile");
    std::fs::write(&file, b"").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cleave"))
        .arg("watch")
        .arg("--root")
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.trim()
            .ends_with(&format!("{} is not a folder", file.display())),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn os_errors_are_said_once() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("afile");
    std::fs::write(&file, b"").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cleave"))
        .args([
            "decompose",
            "--population",
            "8",
            "--method",
            "moga",
            "--generations",
            "2",
            "--out",
        ])
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("os error").count(), 1, "{err}");
}

#[test]
fn a_file_over_the_size_limit_fails_at_once_with_its_size() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), QUICK);
    let staging = root.path().join("big.stl");
    // Sparse: it takes no disk, and must not be read into memory.
    std::fs::File::create(&staging)
        .unwrap()
        .set_len(600 * 1024 * 1024)
        .unwrap();
    std::fs::rename(&staging, d.dir("inbox").join("big.stl")).unwrap();
    d.wait_for("the failure", Duration::from_secs(30), |d| {
        d.names("failed").len() == 2
    });
    let note = std::fs::read_to_string(d.dir("failed/big.stl.error.txt")).unwrap();
    assert!(note.contains("600 MB, more than the 512 MB"), "{note}");
}
