//! The real daemon (`cleave watch`) on real temporary folders.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use cleave::mesh::{check_closed, read_stl};
use serde_json::Value;

use crate::util::{sample, shared_meshes};

/// A quick search, and files taken after half a second of quiet.
pub(crate) const QUICK: &str = "
settle_seconds = 0.5
rescan_seconds = 1.0
[search]
population = 12
method = \"moga\"
generations = 6
simplify = 0.2
";

/// A running daemon on its own root; killed when dropped.
pub(crate) struct Daemon {
    root: PathBuf,
    child: Option<Child>,
    log: PathBuf,
    /// Extra environment for the next spawn (e.g. a crash point).
    pub(crate) env: Vec<(String, String)>,
}

impl Daemon {
    pub(crate) fn start(root: &Path, config: &str) -> Daemon {
        Daemon::start_with(root, config, &[])
    }

    /// Starts with extra environment variables.
    pub(crate) fn start_with(root: &Path, config: &str, env: &[(&str, &str)]) -> Daemon {
        let file = root.join("cleave.toml");
        std::fs::write(
            &file,
            format!("root = {:?}\n{config}", root.display().to_string()),
        )
        .unwrap();
        let log = root.join(format!(
            "daemon-{}.log",
            Instant::now().elapsed().as_nanos()
        ));
        let mut d = Daemon {
            root: root.to_path_buf(),
            child: None,
            log,
            env: env
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
        };
        d.spawn();
        d
    }

    pub(crate) fn spawn(&mut self) {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_cleave"))
            .arg("watch")
            .arg("--config")
            .arg(self.root.join("cleave.toml"))
            .env("CLEAVE_LOG", "info")
            // As from a shell, even when the tests themselves run under systemd.
            .env_remove("JOURNAL_STREAM")
            .envs(self.env.iter().map(|(k, v)| (k, v)))
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap();
        self.child = Some(child);
        // Ready once it has written its first status.
        self.wait_for("the daemon to start", Duration::from_secs(20), |d| {
            d.status().is_some()
        });
    }

    pub(crate) fn dir(&self, sub: &str) -> PathBuf {
        self.root.join(sub)
    }

    pub(crate) fn names(&self, sub: &str) -> Vec<String> {
        crate::util::names(&self.dir(sub))
    }

    pub(crate) fn status(&self) -> Option<Value> {
        let text = std::fs::read_to_string(self.root.join("status.json")).ok()?;
        serde_json::from_str(&text).ok()
    }

    pub(crate) fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    pub(crate) fn wait_for(&self, what: &str, timeout: Duration, done: impl Fn(&Daemon) -> bool) {
        let start = Instant::now();
        while !done(self) {
            assert!(
                start.elapsed() < timeout,
                "timed out waiting for {what}; inbox {:?} work {:?} outbox {:?} done {:?} failed {:?}\nlog:\n{}",
                self.names("inbox"),
                self.names("work"),
                self.names("outbox"),
                self.names("done"),
                self.names("failed"),
                self.log()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits for the daemon to exit by itself (a crash point); returns its status.
    pub(crate) fn wait_exit(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let mut child = self.child.take().expect("running");
        let start = Instant::now();
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                return status;
            }
            if start.elapsed() > timeout {
                let _ = child.kill();
                panic!("the daemon did not exit in {timeout:?}:\n{}", self.log());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Whether the daemon has exited by itself (it is then waited for).
    pub(crate) fn exited(&mut self) -> bool {
        match self.child.as_mut().map(|c| c.try_wait().unwrap()) {
            Some(Some(_)) => {
                self.child = None;
                true
            }
            Some(None) => false,
            None => true,
        }
    }

    /// Sends a signal to the daemon and waits for it to exit; returns how long it took.
    pub(crate) fn signal(&mut self, sig: &str) -> Duration {
        let mut child = self.child.take().expect("running");
        let start = Instant::now();
        Command::new("kill")
            .args([sig, &child.id().to_string()])
            .status()
            .unwrap();
        child.wait().unwrap();
        start.elapsed()
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Tells the daemon's only printer its bed is clear, as an operator would.
pub(crate) fn queue_continue(root: &Path) {
    queue_continue_with(root, &[]);
}

/// Tells the daemon one printer's bed is clear, as an operator would.
pub(crate) fn queue_continue_printer(root: &Path, printer: &str) {
    queue_continue_with(root, &["--printer", printer]);
}

fn queue_continue_with(root: &Path, args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_cleave"))
        .args(["queue", "continue", "--root"])
        .arg(root)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Copies `from` into the inbox the way a careful tool does: under a temporary name,
/// then renamed.
pub(crate) fn drop_file(d: &Daemon, from: &Path, name: &str) {
    let tmp = d.dir("inbox").join(format!("{name}.part"));
    std::fs::copy(from, &tmp).unwrap();
    std::fs::rename(&tmp, d.dir("inbox").join(name)).unwrap();
}

/// A closed cube as binary STL bytes (prints as it is: no cut).
pub(crate) fn cube_stl(size: f32) -> Vec<u8> {
    let v = |i: usize| {
        [
            (i & 1) as f32 * size,
            ((i >> 1) & 1) as f32 * size,
            ((i >> 2) & 1) as f32 * size,
        ]
    };
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let mut tris = Vec::new();
    for q in quads {
        tris.push([v(q[0]), v(q[1]), v(q[2])]);
        tris.push([v(q[0]), v(q[2]), v(q[3])]);
    }
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    for t in tris {
        out.extend_from_slice(&[0u8; 12]);
        for p in t {
            for c in p {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}

/// A 3MF that places two 10 mm cubes apart, objects `left` and `right`: two models.
pub(crate) fn two_cubes_3mf() -> Vec<u8> {
    let cube = |x: f64| {
        let mut m = cleave::mesh::parse_stl(&cube_stl(10.0)).unwrap().mesh;
        m.translate(glam::DVec3::new(x, 0.0, 0.0));
        m
    };
    let (a, b) = (cube(0.0), cube(40.0));
    let placed = |name, mesh| cleave::mesh::threemf::Placed {
        name,
        mesh,
        rotation: glam::DMat3::IDENTITY,
        translation: glam::DVec3::ZERO,
    };
    let mut bytes = std::io::Cursor::new(Vec::new());
    cleave::mesh::threemf::write_3mf(&mut bytes, &[placed("left", &a), placed("right", &b)])
        .unwrap();
    bytes.into_inner()
}

/// Checks a result folder: its record, and every piece closed.
pub(crate) fn assert_result(dir: &Path) {
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("assembly.json")).unwrap()).unwrap();
    assert!(dir.join("assembly.html").is_file());
    for p in record["pieces"].as_array().unwrap() {
        let mesh = read_stl(&dir.join(p["file"].as_str().unwrap()))
            .unwrap()
            .mesh;
        check_closed(&mesh).unwrap();
    }
    // The daemon drills connectors like `cleave decompose`: each pin's file is there.
    for p in record["pins"].as_array().into_iter().flatten() {
        let pin = read_stl(&dir.join(p["file"].as_str().unwrap()))
            .unwrap()
            .mesh;
        check_closed(&pin).unwrap();
    }
}

/// Nothing half-made in the outbox: no hidden folders, every result complete.
pub(crate) fn assert_outbox_whole(d: &Daemon) {
    for name in d.names("outbox") {
        assert!(
            !name.starts_with('.'),
            "partial result {name} in the outbox"
        );
        assert_result(&d.dir("outbox").join(name));
    }
}

#[test]
fn dropped_models_come_out_with_pieces_and_their_originals_in_done() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), QUICK);
    drop_file(&d, &sample(), "bunny_10pct.stl");
    let mut expected = vec!["bunny_10pct"];
    if let Some(shared) = shared_meshes() {
        drop_file(
            &d,
            &shared.join("decimated/dolphin_10pct.stl"),
            "Dolphin.STL",
        );
        expected.insert(0, "Dolphin");
    }
    // The status is written after each job has ended: waiting on it, not on done/,
    // leaves no window in which a job is half reported.
    d.wait_for("the results", Duration::from_secs(120), |d| {
        d.status()
            .is_some_and(|s| s["totals"]["done"] == expected.len() as u64)
    });
    assert_eq!(d.names("outbox"), expected);
    assert_outbox_whole(&d);
    // The default `[connectors]`: the bunny, once cut, is pinned.
    let record: Value = serde_json::from_str(
        &std::fs::read_to_string(d.dir("outbox").join("bunny_10pct/assembly.json")).unwrap(),
    )
    .unwrap();
    assert!(!record["cuts"].as_array().unwrap().is_empty());
    assert!(!record["connectors"].as_array().unwrap().is_empty());
    assert!(
        d.names("work").is_empty() && d.names("inbox").is_empty() && d.names("failed").is_empty()
    );
    let status = d.status().unwrap();
    assert_eq!(status["totals"]["done"], expected.len() as u64);
    let log = d.log();
    assert!(
        log.contains("claimed") && log.contains("done") && log.contains("pieces="),
        "{log}"
    );
}

#[test]
fn obj_and_3mf_are_taken_and_a_3mf_of_separate_objects_is_split() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), QUICK);
    let mesh = read_stl(&sample()).unwrap().mesh;
    let mut obj = String::new();
    for v in mesh.vertices() {
        obj.push_str(&format!("v {} {} {}\n", v.x, v.y, v.z));
    }
    for [a, b, c] in mesh.faces() {
        obj.push_str(&format!("f {} {} {}\n", a + 1, b + 1, c + 1));
    }
    let inbox = d.dir("inbox");
    std::fs::write(inbox.join(".Bunny.OBJ.part"), obj).unwrap();
    std::fs::rename(inbox.join(".Bunny.OBJ.part"), inbox.join("Bunny.OBJ")).unwrap();
    std::fs::write(inbox.join(".pair.3mf.part"), two_cubes_3mf()).unwrap();
    std::fs::rename(inbox.join(".pair.3mf.part"), inbox.join("pair.3mf")).unwrap();
    d.wait_for("the results", Duration::from_secs(120), |d| {
        d.status().is_some_and(|s| s["totals"]["done"] == 3)
    });
    assert_eq!(d.names("outbox"), ["Bunny", "pair-left", "pair-right"]);
    assert_outbox_whole(&d);
    assert_eq!(
        d.names("done"),
        ["Bunny.OBJ", "pair-left.3mf", "pair-right.3mf", "pair.3mf"]
    );
    assert!(d.names("failed").is_empty() && d.names("inbox").is_empty());
    assert!(d.log().contains("split"), "{}", d.log());
}

#[test]
fn a_file_written_slowly_is_taken_only_once_complete() {
    let root = tempfile::tempdir().unwrap();
    // A settle time far above each pause (300 ms), so that a slow machine stretching
    // a pause cannot make the daemon take the file half-written.
    let d = Daemon::start(
        root.path(),
        &QUICK.replace("settle_seconds = 0.5", "settle_seconds = 2.5"),
    );
    let bytes = std::fs::read(sample()).unwrap();
    // Written in place under its final name, in chunks, over about three seconds:
    // each pause is far shorter than the settle time, the whole longer.
    let mut f = std::fs::File::create(d.dir("inbox").join("slow.stl")).unwrap();
    for chunk in bytes.chunks(bytes.len() / 10 + 1) {
        f.write_all(chunk).unwrap();
        f.flush().unwrap();
        std::thread::sleep(Duration::from_millis(300));
        assert!(
            d.names("work").is_empty() && d.names("failed").is_empty(),
            "taken while being written"
        );
    }
    drop(f);
    d.wait_for("the slow file", Duration::from_secs(60), |d| {
        d.names("done") == ["slow.stl"]
    });
    assert!(d.names("failed").is_empty(), "{}", d.log());
    assert_outbox_whole(&d);
}

#[test]
fn broken_inputs_fail_with_a_reason_and_the_daemon_goes_on() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), QUICK);
    let good = cube_stl(10.0);
    let inbox = d.dir("inbox");
    std::fs::write(inbox.join("truncated.stl"), &good[..good.len() - 30]).unwrap();
    std::fs::write(inbox.join("text.stl"), b"this is not a model\n").unwrap();
    std::fs::write(inbox.join("empty.stl"), b"").unwrap();
    std::fs::write(inbox.join("model.obj"), b"v 0 0 0\n").unwrap();
    std::fs::write(inbox.join("ignored.stl.part"), b"half").unwrap();
    d.wait_for("the failures", Duration::from_secs(30), |d| {
        d.names("failed").len() == 8
    });
    for (name, words) in [
        ("truncated.stl", "truncated"),
        ("text.stl", "STL"),
        ("empty.stl", "empty"),
        ("model.obj", "OBJ file has no faces"),
    ] {
        let note =
            std::fs::read_to_string(d.dir("failed").join(format!("{name}.error.txt"))).unwrap();
        assert!(note.contains(words), "{name}: {note}");
        assert!(note.lines().count() <= 4, "{note}");
    }
    // Still running, and still working.
    std::fs::write(inbox.join("cube.stl"), &good).unwrap();
    d.wait_for(
        "the good file after the bad",
        Duration::from_secs(30),
        |d| d.names("done") == ["cube.stl"],
    );
    assert_eq!(
        d.names("inbox"),
        ["ignored.stl.part"],
        "temporary names are left alone"
    );
}

#[test]
fn after_sigkill_at_any_point_every_job_completes_once() {
    let root = tempfile::tempdir().unwrap();
    // A job of a few seconds, so that the kills land inside it.
    let slower = "settle_seconds = 0.3\n[search]\nmethod = \"moga\"\npopulation = 40\ngenerations = 40\nsimplify = 1.0\n";
    let mut d = Daemon::start(root.path(), slower);
    // Kill at several moments of a job: right after the claim, during the search,
    // and later (writing pieces and pictures, publishing). Where each kill lands
    // depends on the machine's speed; daemon_failures aborts at each step on purpose.
    let delays = [0, 400, 1200, 2500];
    for (i, &ms) in delays.iter().enumerate() {
        let name = format!("kill{i}.stl");
        drop_file(&d, &sample(), &name);
        d.wait_for("the claim", Duration::from_secs(30), |d| {
            !d.names("work").is_empty() || d.names("done").contains(&name)
        });
        std::thread::sleep(Duration::from_millis(ms));
        d.signal("-KILL");
        assert_outbox_whole(&d);
        d.spawn();
        d.wait_for("the resumed job", Duration::from_secs(90), |d| {
            d.names("done").contains(&name)
        });
    }
    d.wait_for("an empty work folder", Duration::from_secs(10), |d| {
        d.names("work").is_empty()
    });
    let done: Vec<String> = (0..delays.len()).map(|i| format!("kill{i}.stl")).collect();
    assert_eq!(d.names("done"), done, "each original exactly once");
    let results: Vec<String> = (0..delays.len()).map(|i| format!("kill{i}")).collect();
    assert_eq!(d.names("outbox"), results, "each result exactly once");
    assert_outbox_whole(&d);
    assert!(d.names("failed").is_empty());
}

#[test]
fn sigterm_stops_within_seconds_and_the_job_is_redone() {
    let root = tempfile::tempdir().unwrap();
    let slow =
        "settle_seconds = 0.3\n[search]\nmethod = \"moga\"\npopulation = 50\ngenerations = 200\n";
    let mut d = Daemon::start(root.path(), slow);
    drop_file(&d, &sample(), "long.stl");
    d.wait_for("the job to run", Duration::from_secs(30), |d| {
        d.status()
            .is_some_and(|s| s["running"].as_array().is_some_and(|r| !r.is_empty()))
    });
    let took = d.signal("-TERM");
    assert!(took < Duration::from_secs(5), "took {took:?} to stop");
    assert!(d.names("outbox").is_empty());
    assert_eq!(
        d.names("work").len(),
        1,
        "the job stays claimed for the next start"
    );
    let s = d.status().unwrap();
    assert_eq!(s["accepting"], false);
    // It says it stopped, and which jobs the next start runs again.
    assert_eq!(s["state"], "stopped");
    assert_eq!(s["running"], serde_json::json!([]));
    assert_eq!(s["redo_on_start"][0]["file"], "long.stl");
}

#[test]
fn fifty_files_at_once_are_each_processed_exactly_once() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), &format!("workers = 2\n{QUICK}"));
    let staging = root.path().join("staging");
    std::fs::create_dir(&staging).unwrap();
    let names: Vec<String> = (0..50).map(|i| format!("cube{i:02}.stl")).collect();
    for (i, n) in names.iter().enumerate() {
        std::fs::write(staging.join(n), cube_stl(5.0 + i as f32)).unwrap();
    }
    for n in &names {
        std::fs::rename(staging.join(n), d.dir("inbox").join(n)).unwrap();
    }
    d.wait_for("fifty results", Duration::from_secs(180), |d| {
        d.status().is_some_and(|s| s["totals"]["done"] == 50)
    });
    assert_eq!(d.names("done"), names);
    let results: Vec<String> = names
        .iter()
        .map(|n| n.trim_end_matches(".stl").to_owned())
        .collect();
    assert_eq!(d.names("outbox"), results);
    assert!(d.names("failed").is_empty() && d.names("work").is_empty());
    assert_eq!(d.status().unwrap()["totals"]["done"], 50);
}

#[test]
fn the_same_name_twice_gives_two_results() {
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), QUICK);
    std::fs::write(d.dir("inbox").join("part.stl"), cube_stl(10.0)).unwrap();
    d.wait_for("the first", Duration::from_secs(30), |d| {
        d.names("done").len() == 1
    });
    std::fs::write(d.dir("inbox").join("part.stl"), cube_stl(20.0)).unwrap();
    d.wait_for("the second", Duration::from_secs(30), |d| {
        d.names("done").len() == 2
    });
    assert_eq!(d.names("done"), ["part-2.stl", "part.stl"]);
    assert_eq!(d.names("outbox"), ["part", "part-2"]);
    // The second result is the second file (the larger cube), not a copy of the first.
    let volume = |dir: &str| {
        let v: Value = serde_json::from_str(
            &std::fs::read_to_string(d.dir("outbox").join(dir).join("assembly.json")).unwrap(),
        )
        .unwrap();
        v["source"]["volume_mm3"].as_f64().unwrap()
    };
    assert!((volume("part") - 1000.0).abs() < 1e-3 && (volume("part-2") - 8000.0).abs() < 1e-3);
}

#[test]
fn an_unwritable_root_fails_at_start_with_one_line() {
    let root = tempfile::tempdir().unwrap();
    let file = root.path().join("not-a-folder");
    std::fs::write(&file, b"").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cleave"))
        .arg("watch")
        .arg("--root")
        .arg(file.join("sub"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("not-a-folder"), "{err}");
}

#[test]
fn dropped_gcode_is_printed_in_turn_after_the_bed_is_cleared() {
    use crate::printer_sim::{Flavor, Sim, SimConfig};
    let sim = Sim::start(SimConfig::new(Flavor::Marlin));
    let root = tempfile::tempdir().unwrap();
    let printer = format!(
        "[printer]\nport = {:?}\nok_timeout_seconds = 1.0\nconfirm_bed_clear = true\n",
        sim.path().display().to_string()
    );
    let d = Daemon::start(root.path(), &format!("settle_seconds = 0.3\n{printer}"));
    let job = |tag: &str| {
        (0..40)
            .map(|i| format!("G1 X{i} Y{tag}\n"))
            .collect::<String>()
    };
    std::fs::write(d.dir("inbox").join("first.gcode"), job("1")).unwrap();
    d.wait_for("the first print", Duration::from_secs(30), |d| {
        d.names("done") == ["first.gcode"]
    });
    std::fs::write(d.dir("inbox").join("second.GCODE"), job("2")).unwrap();
    d.wait_for(
        "the queue to wait for the bed",
        Duration::from_secs(10),
        |d| {
            d.status().is_some_and(|s| {
                s["printers"][0]["state"] == "waiting for the bed to be cleared"
                    && s["prints"]["queued"]
                        .as_array()
                        .is_some_and(|q| q.len() == 1)
            })
        },
    );
    // A window for a wrong send to show, not synchronisation: the state above is
    // already reached, and a slow machine can only hide a bug here, never fail a
    // correct daemon.
    std::thread::sleep(Duration::from_millis(500));
    let first: Vec<String> = job("1")
        .lines()
        .map(str::to_owned)
        .chain(["M400".to_owned()])
        .collect();
    assert_eq!(
        sim.job(),
        first,
        "nothing of the second before the bed is cleared"
    );
    queue_continue(root.path());
    d.wait_for("the second print", Duration::from_secs(30), |d| {
        d.names("done").len() == 2
    });
    let mut both = first.clone();
    both.extend(
        job("2")
            .lines()
            .map(str::to_owned)
            .chain(["M400".to_owned()]),
    );
    assert_eq!(sim.job(), both, "each line once, in order, file after file");
    // status.json follows within a second.
    d.wait_for("the status", Duration::from_secs(5), |d| {
        d.status()
            .is_some_and(|s| s["prints"]["done"].as_array().is_some_and(|a| a.len() == 2))
    });
    assert_eq!(d.status().unwrap()["prints"]["done"][0]["lines"], 41);
    assert!(d.names("print").is_empty());
}

#[test]
fn a_print_interrupted_by_a_crash_is_not_sent_again() {
    use crate::printer_sim::{Faults, Flavor, Sim, SimConfig};
    // Each command takes a moment, so the kill lands in the middle of the print.
    let sim = Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        command_time: Duration::from_millis(20),
        ..Faults::default()
    }));
    let root = tempfile::tempdir().unwrap();
    let config = format!(
        "settle_seconds = 0.3\n[printer]\nport = {:?}\nconfirm_bed_clear = false\n",
        sim.path().display().to_string()
    );
    let mut d = Daemon::start(root.path(), &config);
    let text: String = (0..200).map(|i| format!("G1 X{i}\n")).collect();
    std::fs::write(d.dir("inbox").join("long.gcode"), &text).unwrap();
    d.wait_for("the print to start", Duration::from_secs(20), |_| {
        sim.job().len() > 5
    });
    d.signal("-KILL");
    let sent_before = sim.job().len();
    assert!(sent_before < 201, "the print finished before the kill");
    d.spawn();
    d.wait_for(
        "the interrupted print to fail",
        Duration::from_secs(20),
        |d| {
            d.names("failed")
                .contains(&"long.gcode.error.txt".to_owned())
        },
    );
    let note = std::fs::read_to_string(d.dir("failed").join("long.gcode.error.txt")).unwrap();
    assert!(note.contains("partly done"), "{note}");
    // A window for a wrong resend to show (see above): it cannot fail a correct daemon.
    std::thread::sleep(Duration::from_millis(800));
    assert!(
        sim.job().len() <= sent_before + 1,
        "nothing resent after the restart"
    );
    assert_eq!(
        d.status().unwrap()["printers"][0]["state"],
        "waiting for the bed to be cleared"
    );
}

/// A stand-in slicer that answers `--help` and then dies the way PrusaSlicer does when
/// a part does not fit the bed.
fn aborting_slicer(dir: &Path) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join("aborting-slicer");
    std::fs::write(
        &path,
        "#!/bin/sh\ncase \"$1\" in --help) echo 'FakeSlicer-1.0'; exit 0;; esac\n\
         echo '  what():  Objects could not fit on the bed' >&2\nkill -ABRT $$\n",
    )
    .unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

#[test]
fn a_failing_slicer_keeps_the_result_and_reports_sliced_failed() {
    let root = tempfile::tempdir().unwrap();
    let slicer = aborting_slicer(root.path());
    let d = Daemon::start(
        root.path(),
        &format!(
            "{QUICK}[slicer]\nexecutable = {:?}\n",
            slicer.display().to_string()
        ),
    );
    std::fs::write(d.dir("inbox").join("cube.stl"), cube_stl(20.0)).unwrap();
    d.wait_for("the job", Duration::from_secs(60), |d| {
        d.status()
            .is_some_and(|s| s["done"].as_array().is_some_and(|a| !a.is_empty()))
    });
    let done = &d.status().unwrap()["done"][0];
    let sliced = done["sliced"].as_str().unwrap();
    assert!(
        sliced
            .starts_with("failed (piece 1 (pieces/cube-01.stl): the slicer was killed by signal 6"),
        "{done}"
    );
    assert!(
        sliced.contains("Objects could not fit on the bed"),
        "{sliced}"
    );
    assert_eq!(d.names("outbox"), ["cube"]);
    assert_outbox_whole(&d);
    let result = d.dir("outbox").join("cube");
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(result.join("assembly.json")).unwrap())
            .unwrap();
    assert_eq!(record["slicing"]["status"], "failed");
    assert!(!result.join("gcode").exists());
    assert_eq!(d.names("done"), ["cube.stl"]);
    assert!(d.names("failed").is_empty());
    assert!(d.log().contains("sliced: failed"), "{}", d.log());
}

#[test]
fn a_dropped_model_is_cut_sliced_and_printed_plate_after_plate() {
    use crate::printer_sim::{Flavor, Sim, SimConfig, is_housekeeping};
    let Some(_) = crate::slicer::prusa_slicer() else {
        return;
    };
    let Some(meshes) = shared_meshes() else {
        return;
    };
    let sim = Sim::start(SimConfig::new(Flavor::Marlin));
    let root = tempfile::tempdir().unwrap();
    // A 60 mm printer: the mushroom fits, but its cap and stem need a bed each.
    let config = QUICK.replace("[search]", "[search]\nbuild_volume_mm = [60.0, 60.0, 60.0]");
    let d = Daemon::start(
        root.path(),
        &format!(
            "{config}[slicer]\n[printer]\nport = {:?}\nok_timeout_seconds = 2.0\n\
             confirm_bed_clear = true\nauto_print = true\n",
            sim.path().display().to_string()
        ),
    );
    drop_file(&d, &meshes.join("synthetic/mushroom.stl"), "mushroom.stl");
    let printed = |n: usize| {
        move |d: &Daemon| {
            d.status()
                .is_some_and(|s| s["prints"]["done"].as_array().is_some_and(|a| a.len() == n))
        }
    };
    d.wait_for(
        "the first plate to be printed",
        Duration::from_secs(240),
        printed(1),
    );
    let status = d.status().unwrap();
    let done = &status["done"][0];
    assert_eq!(done["sliced"], "ok", "{done}");
    assert!(done["pieces"].as_u64().unwrap() >= 2, "{done}");
    assert_eq!(
        done["queued_for_printer"],
        serde_json::json!(["mushroom-plate-1.gcode", "mushroom-plate-2.gcode"])
    );
    assert!(
        done["support_saving_pct"].as_f64().unwrap() >= 90.0,
        "{done}"
    );
    // The second plate waits for the operator to clear the bed.
    d.wait_for(
        "the queue to wait for the bed",
        Duration::from_secs(10),
        |d| {
            d.status().is_some_and(|s| {
                s["printers"][0]["state"] == "waiting for the bed to be cleared"
                    && s["prints"]["queued"] == serde_json::json!(["mushroom-plate-2.gcode"])
            })
        },
    );
    // A window for an early second plate to show (see above).
    std::thread::sleep(Duration::from_millis(500));
    // The printer ran each plate's G-code as sliced: every command once, in order.
    let commands = |k: usize| {
        let plate = d
            .dir("outbox")
            .join(format!("mushroom/gcode/mushroom-plate-{k}.gcode"));
        let text = std::fs::read_to_string(&plate).unwrap();
        let mut c: Vec<String> = text
            .lines()
            .filter_map(cleave::printer::gcode::clean)
            .map(str::to_owned)
            .collect();
        c.push("M400".to_owned());
        c
    };
    let ran = || -> Vec<String> {
        sim.executed()
            .into_iter()
            .filter(|c| !is_housekeeping(c))
            .collect()
    };
    let mut expected = commands(1);
    assert!(
        ran() == expected,
        "the first plate ran as sliced, and only it"
    );
    queue_continue(root.path());
    d.wait_for(
        "the second plate to be printed",
        Duration::from_secs(120),
        printed(2),
    );
    expected.extend(commands(2));
    let ran = ran();
    assert_eq!(ran.len(), expected.len());
    assert!(
        ran == expected,
        "the second plate ran as sliced, after the first"
    );
    assert_eq!(
        d.names("done"),
        [
            "mushroom-plate-1.gcode",
            "mushroom-plate-2.gcode",
            "mushroom.stl"
        ]
    );
    assert!(d.names("print").is_empty() && d.names("failed").is_empty());
}
