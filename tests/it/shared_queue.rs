//! Three daemons (their own roots, one queue, one shared outbox) fed through two of
//! their inboxes and `cleave submit`, killed by SIGKILL at random moments and started
//! again, the database stopped for 10 s in the middle, and one model that crashes
//! every worker it meets.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use cleave::mesh::write_stl;

use crate::daemon::{Daemon, assert_result, cube_stl};
use crate::postgres::own_postgres;
use crate::queue::jobs;
use crate::util::{names, torus};

/// Models that finish, besides the poison.
const MODELS: usize = 40;
/// Kills and the outage each cost a running job an attempt; this many leaves room.
const MAX_ATTEMPTS: usize = 5;

fn config(url: &str, outbox: &Path) -> String {
    format!(
        "workers = 1\nsettle_seconds = 0.3\nrescan_seconds = 1.0\n\
         [search]\nmethod = \"moga\"\npopulation = 16\ngenerations = 20\nsimplify = 0.2\n\
         [queue]\nurl = {url:?}\noutbox = {:?}\nlease_seconds = 2.0\nmax_attempts = {MAX_ATTEMPTS}\n",
        outbox.display().to_string()
    )
}

/// xorshift64*, seeded from the clock unless `CLEAVE_TEST_SEED` gives the seed a
/// failing run printed.
struct Rng(u64);

impl Rng {
    fn new() -> Rng {
        let seed = std::env::var("CLEAVE_TEST_SEED")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| {
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .unwrap()
                    .as_nanos() as u64
                    | 1
            });
        eprintln!("shared queue chaos: CLEAVE_TEST_SEED={seed}");
        Rng(seed)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) % n
    }
}

fn submit(config: &Path, files: &[PathBuf]) {
    let out = assert_cmd::Command::cargo_bin("cleave")
        .unwrap()
        .arg("submit")
        .args(files)
        .arg("--config")
        .arg(config)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
}

#[test]
fn killed_workers_and_a_stopped_database_lose_nothing_and_repeat_nothing() {
    let Some(pg) = own_postgres() else { return };
    let url = pg.database("farm");
    let shared = tempfile::tempdir().unwrap();
    let outbox = shared.path().join("outbox");
    let models = shared.path().join("models");
    std::fs::create_dir_all(&models).unwrap();
    let config = config(&url, &outbox);
    let roots: Vec<tempfile::TempDir> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    let poison = [("CLEAVE_TEST_CRASH_ON", "poison")];
    let mut daemons: Vec<Daemon> = roots
        .iter()
        .map(|r| Daemon::start_with(r.path(), &config, &poison))
        .collect();
    // Tori of different tubes, so that each is an input of its own that needs a cut
    // (a search of about a second here: long enough to be killed in).
    let files: Vec<PathBuf> = (0..MODELS)
        .map(|k| {
            let path = models.join(format!("torus-{k:02}.stl"));
            write_stl(&path, &torus(20.0, 6.0 + k as f64 * 0.05, 32, 16)).unwrap();
            path
        })
        .collect();
    let poison_file = models.join("poison.stl");
    std::fs::write(&poison_file, cube_stl(4.0)).unwrap();
    // Two inboxes take 27 between them, one every 0.4 s; cleave submit the rest, with
    // the database up, before and after the outage.
    let (by_inbox, by_cli) = files.split_at(27);
    let client_config = roots[0].path().join("cleave.toml");
    submit(
        &client_config,
        &[&by_cli[..6], std::slice::from_ref(&poison_file)].concat(),
    );

    let mut rng = Rng::new();
    let start = Instant::now();
    let mut dropped = 0;
    let mut next_kill = Duration::from_millis(1500 + rng.below(2000));
    let (mut kills, mut outage_done, mut late_submitted) = (0, false, false);
    let mut db_down_at: Option<Instant> = None;
    let deadline = Duration::from_secs(120);
    let finished = loop {
        let t = start.elapsed();
        assert!(
            t < deadline,
            "not finished in {deadline:?}: {:?}",
            jobs(&url)
        );
        if dropped < by_inbox.len() && t >= Duration::from_millis(400 * dropped as u64) {
            let d = &daemons[dropped % 2];
            let name = format!("torus-{dropped:02}.stl");
            let tmp = d.dir("inbox").join(format!(".{name}.part"));
            std::fs::copy(&by_inbox[dropped], &tmp).unwrap();
            std::fs::rename(&tmp, d.dir("inbox").join(&name)).unwrap();
            dropped += 1;
        }
        if !outage_done && db_down_at.is_none() && t >= Duration::from_secs(5) {
            pg.stop();
            db_down_at = Some(Instant::now());
        }
        if db_down_at.is_some_and(|at| at.elapsed() >= Duration::from_secs(10)) {
            // Not waiting for recovery: `cleave submit` below and the daemons may meet
            // "the database system is starting up", and must wait it out.
            pg.start_listening();
            db_down_at = None;
            outage_done = true;
        }
        if outage_done && !late_submitted {
            submit(&client_config, &by_cli[6..]);
            late_submitted = true;
        }
        // SIGKILL one daemon at a random moment (for the first 30 s), and start again
        // every daemon that is down, killed or crashed by the poison.
        if t >= next_kill && t < Duration::from_secs(30) {
            // A daemon in the middle of a job, when one is.
            let busy: Vec<usize> = (0..daemons.len())
                .filter(|&k| {
                    daemons[k]
                        .status()
                        .is_some_and(|s| s["running"].as_array().is_some_and(|r| !r.is_empty()))
                })
                .collect();
            let k = if busy.is_empty() {
                rng.below(3) as usize
            } else {
                busy[rng.below(busy.len() as u64) as usize]
            };
            daemons[k].signal("-KILL");
            kills += 1;
            next_kill = t + Duration::from_millis(1000 + rng.below(3000));
        }
        for d in &mut daemons {
            if d.exited() {
                d.spawn();
            }
        }
        // Once everything is in, about once a second: is every job ended?
        if late_submitted
            && dropped == by_inbox.len()
            && t.as_millis() % 1000 < 100
            && let Some(all) = jobs(&url)
            && all.len() == MODELS + 1
            && all.iter().all(|j| j.state == "done" || j.state == "failed")
        {
            break all;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    eprintln!(
        "shared queue chaos: {kills} kills, {} attempts for {} jobs, {:.1} s",
        finished.iter().map(|j| j.attempts).sum::<i32>(),
        finished.len(),
        start.elapsed().as_secs_f64()
    );

    let redone = finished
        .iter()
        .filter(|j| j.name != "poison.stl" && j.attempts > 1)
        .count();
    assert!(
        redone > 0,
        "no kill or outage cost a job an attempt: {finished:?}"
    );
    // Each model once: no inbox file submitted twice, however often its daemon died.
    let mut submitted: Vec<&str> = finished.iter().map(|j| j.name.as_str()).collect();
    submitted.sort();
    let mut expected: Vec<String> = (0..MODELS).map(|k| format!("torus-{k:02}.stl")).collect();
    let through_inboxes = expected[..by_inbox.len()].to_vec();
    expected.push("poison.stl".into());
    expected.sort();
    assert_eq!(submitted, expected);
    // The poison fails after its attempts, each one's reason kept; the others are done.
    let poisoned = finished.iter().find(|j| j.name == "poison.stl").unwrap();
    assert_eq!(poisoned.state, "failed", "{poisoned:?}");
    assert_eq!(poisoned.attempts as usize, MAX_ATTEMPTS, "{poisoned:?}");
    assert_eq!(poisoned.reasons.len(), MAX_ATTEMPTS, "{poisoned:?}");
    assert!(
        poisoned
            .reasons
            .iter()
            .all(|r| r.contains("stopped renewing its lease")),
        "{poisoned:?}"
    );
    // One complete result per done job, in the folder its row names, and nothing else.
    let mut results = Vec::new();
    for j in finished.iter().filter(|j| j.name != "poison.stl") {
        assert_eq!(j.state, "done", "{j:?}");
        let result = PathBuf::from(j.result.as_deref().unwrap());
        let stem = j.name.trim_end_matches(".stl");
        assert_eq!(result, outbox.join(format!("{:06}-{stem}", j.id)), "{j:?}");
        assert_result(&result);
        results.push(format!("{:06}-{stem}", j.id));
    }
    results.sort();
    assert_eq!(names(&outbox), results, "nothing half copied or twice");
    // The inboxes' originals reach their done/ folders (a daemon killed after
    // submitting moves its original once started again); nothing stays in work/.
    let originals = || {
        let mut v: Vec<String> = [0, 1]
            .iter()
            .flat_map(|&k| daemons[k].names("done"))
            .collect();
        v.sort();
        v
    };
    let waited = Instant::now();
    while originals() != through_inboxes && waited.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(originals(), through_inboxes);
    for d in &daemons {
        assert!(d.names("inbox").is_empty(), "{:?}", d.names("inbox"));
        assert!(d.names("work").is_empty(), "{:?}", d.names("work"));
    }
}
