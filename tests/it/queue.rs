//! The shared queue against a real PostgreSQL: migrations when several daemons start
//! at once, inputs stored once by content, jobs listed.

use std::time::Duration;

use cleave::queue::Queue;

use crate::daemon::Daemon;
use crate::postgres::{postgres, starting_up_in_front};

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

/// Every job, or `None` while the database does not answer.
pub(crate) fn jobs(url: &str) -> Option<Vec<cleave::queue::JobRow>> {
    runtime().block_on(async { Queue::connect(url).await.ok()?.jobs(None).await.ok() })
}

#[test]
fn daemons_starting_at_once_migrate_once_and_the_same_file_is_stored_once() {
    let Some(pg) = postgres() else { return };
    let url = pg.database("queue_submit");
    let rt = runtime();
    rt.block_on(async {
        // Three at once: each waits for the others' migration, none fails.
        let (a, b, c) = tokio::join!(
            Queue::connect(&url),
            Queue::connect(&url),
            Queue::connect(&url)
        );
        let (a, _b, _c) = (a.unwrap(), b.unwrap(), c.unwrap());
        let first = a.submit("cube.stl", b"same bytes").await.unwrap();
        let second = a.submit("copy.stl", b"same bytes").await.unwrap();
        let third = a.submit("other.stl", b"other bytes").await.unwrap();
        assert!(first < second && second < third);
        assert_eq!(a.stored_inputs().await.unwrap(), 2);
        let jobs = a.jobs(None).await.unwrap();
        let names: Vec<&str> = jobs.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["cube.stl", "copy.stl", "other.stl"]);
        assert!(jobs.iter().all(|j| j.state == "queued" && j.attempts == 0));
        assert!(jobs[0].submitted.ends_with('Z'), "{}", jobs[0].submitted);
        assert!(a.jobs(Some("done")).await.unwrap().is_empty());
    });
}

#[test]
fn workers_take_different_jobs_and_a_lost_lease_ends_with_the_last_claim() {
    let Some(pg) = postgres() else { return };
    let url = pg.database("queue_claim");
    let rt = runtime();
    rt.block_on(async {
        let (a, b) = (
            Queue::connect(&url).await.unwrap(),
            Queue::connect(&url).await.unwrap(),
        );
        for k in 0..3 {
            a.submit(&format!("m{k}.stl"), format!("model {k}").as_bytes())
                .await
                .unwrap();
        }
        let lease = Duration::from_secs(60);
        // At once: SKIP LOCKED hands each its own job.
        let (ja, jb) = tokio::join!(a.claim("a", lease, 3), b.claim("b", lease, 3));
        let (ja, jb) = (ja.unwrap().unwrap(), jb.unwrap().unwrap());
        assert_ne!(ja.id, jb.id);
        assert_eq!((ja.attempt, ja.fence), (1, 1));
        assert!(a.done(&ja, "outbox/1-m0").await.unwrap());
        // b's lease lapses (a short one); a takes the job again with a higher fence.
        assert!(b.renew(&jb, Duration::from_millis(1)).await.unwrap());
        tokio::time::sleep(Duration::from_millis(50)).await;
        // The oldest job first: the lapsed one comes before the third.
        let again = a.claim("a", lease, 3).await.unwrap().unwrap();
        assert_eq!(again.id, jb.id);
        assert_eq!((again.attempt, again.fence), (2, 2));
        // The old claim can neither renew nor end it; the new one can.
        assert!(!b.renew(&jb, lease).await.unwrap());
        assert!(!b.done(&jb, "stale").await.unwrap());
        assert!(a.done(&again, "outbox/2-m1").await.unwrap());
        let jobs = a.jobs(None).await.unwrap();
        let job = jobs.iter().find(|j| j.id == jb.id).unwrap();
        assert_eq!(job.state, "done");
        assert_eq!(job.result.as_deref(), Some("outbox/2-m1"));
        assert_eq!(job.reasons, ["attempt 1: b stopped renewing its lease"]);
        // The third, then nothing.
        let last = a.claim("a", lease, 3).await.unwrap().unwrap();
        assert!(a.done(&last, "outbox/3-m2").await.unwrap());
        assert!(a.claim("a", lease, 3).await.unwrap().is_none());
    });
}

#[test]
fn a_job_that_stops_every_worker_fails_after_max_attempts_with_each_reason() {
    let Some(pg) = postgres() else { return };
    let url = pg.database("queue_poison");
    let rt = runtime();
    rt.block_on(async {
        let q = Queue::connect(&url).await.unwrap();
        q.submit("poison.stl", b"crashes its worker").await.unwrap();
        let short = Duration::from_millis(1);
        for attempt in 1..=2 {
            let j = q
                .claim(&format!("w{attempt}"), short, 2)
                .await
                .unwrap()
                .unwrap();
            assert_eq!(j.attempt, attempt);
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        // Both attempts used: never taken again, and failed by the sweep.
        assert!(q.claim("w3", short, 2).await.unwrap().is_none());
        assert_eq!(q.expire(2).await.unwrap(), 1);
        let job = &q.jobs(Some("failed")).await.unwrap()[0];
        assert_eq!(
            job.reasons,
            [
                "attempt 1: w1 stopped renewing its lease",
                "attempt 2: w2 stopped renewing its lease"
            ]
        );
        q.submit("bad.stl", b"not a model").await.unwrap();
        let j = q
            .claim("w", Duration::from_secs(60), 2)
            .await
            .unwrap()
            .unwrap();
        assert!(q.failed(&j, "not an STL file").await.unwrap());
        let jobs = q.jobs(Some("failed")).await.unwrap();
        assert_eq!(jobs[1].reasons, ["attempt 1: not an STL file"]);
    });
}

#[test]
fn cleave_submit_and_cleave_jobs_use_the_configured_queue() {
    let Some(pg) = postgres() else { return };
    let url = pg.database("queue_cli");
    let dir = tempfile::tempdir().unwrap();
    let url_file = dir.path().join("queue.url");
    std::fs::write(&url_file, format!("{url}\n")).unwrap();
    let config = dir.path().join("cleave.toml");
    std::fs::write(
        &config,
        format!(
            "root = {:?}\n[queue]\nurl_file = {:?}\noutbox = {:?}\n",
            dir.path().join("root"),
            url_file,
            dir.path().join("shared")
        ),
    )
    .unwrap();
    let sample = crate::util::sample();
    let out = assert_cmd::Command::cargo_bin("cleave")
        .unwrap()
        .arg("submit")
        .arg(&sample)
        .arg(&sample)
        .arg("--config")
        .arg(&config)
        .arg("--json")
        .assert()
        .success();
    let ids: serde_json::Value = serde_json::from_slice(&out.get_output().stdout).unwrap();
    assert_eq!(ids.as_array().unwrap().len(), 2, "{ids}");
    let out = assert_cmd::Command::cargo_bin("cleave")
        .unwrap()
        .args(["jobs", "--json", "--state", "queued", "--config"])
        .arg(&config)
        .assert()
        .success();
    let jobs: serde_json::Value = serde_json::from_slice(&out.get_output().stdout).unwrap();
    let jobs = jobs.as_array().unwrap();
    assert_eq!(jobs.len(), 2);
    assert_eq!(jobs[0]["name"], "bunny_10pct.stl");
    assert_eq!(jobs[0]["state"], "queued");
    for key in [
        "id",
        "worker",
        "attempts",
        "submitted",
        "finished",
        "result",
        "reasons",
    ] {
        assert!(jobs[0].get(key).is_some(), "{key}: {}", jobs[0]);
    }
    // A missing file submits nothing and says which.
    let run = assert_cmd::Command::cargo_bin("cleave")
        .unwrap()
        .arg("submit")
        .arg(&sample)
        .arg(dir.path().join("missing.stl"))
        .arg("--config")
        .arg(&config)
        .assert()
        .code(1);
    let stderr = String::from_utf8_lossy(&run.get_output().stderr).into_owned();
    assert!(stderr.contains("missing.stl"), "{stderr}");
    assert_eq!(self::jobs(&url).unwrap().len(), 2);

    // A server just restarted refuses connections until it has recovered: the
    // submission waits for it instead of failing a farm's script.
    let front = starting_up_in_front(pg.port, Duration::from_secs(2));
    std::fs::write(
        &url_file,
        url.replace(&format!(":{}/", pg.port), &format!(":{front}/")),
    )
    .unwrap();
    let started = std::time::Instant::now();
    let run = assert_cmd::Command::cargo_bin("cleave")
        .unwrap()
        .arg("submit")
        .arg(&sample)
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert!(run.status.success(), "{run:?}");
    assert!(started.elapsed() >= Duration::from_secs(2));
    assert_eq!(self::jobs(&url).unwrap().len(), 3);
}

/// `[queue]` for a daemon on `url`, publishing into `outbox`, as worker `prep-1`.
fn queue_section(url: &str, outbox: &std::path::Path) -> String {
    format!(
        "[queue]\nurl = {url:?}\noutbox = {:?}\nworker = \"prep-1\"\nlease_seconds = 5.0\n",
        outbox.display().to_string()
    )
}

#[test]
fn the_lease_shows_in_the_status_metrics_and_page_and_sigterm_hands_the_job_back() {
    let Some(pg) = postgres() else { return };
    let url = pg.database("queue_status");
    let dir = tempfile::tempdir().unwrap();
    let port = crate::hosts::free_port();
    // A search long enough to be looked at while it runs.
    let config = format!(
        "settle_seconds = 0.2\n[search]\nmethod = \"moga\"\npopulation = 50\ngenerations = 400\n\
         [web]\nlisten = \"127.0.0.1:{port}\"\n{}",
        queue_section(&url, &dir.path().join("shared"))
    );
    let root = dir.path().join("root");
    std::fs::create_dir_all(&root).unwrap();
    let mut d = Daemon::start(&root, &config);
    crate::daemon::drop_file(&d, &crate::util::sample(), "bunny.stl");
    d.wait_for("the lease in status.json", Duration::from_secs(30), |d| {
        d.status().is_some_and(|s| {
            s["queue"]["leases"][0]["worker"] == "prep-1" && s["running"][0]["file"] == "bunny.stl"
        })
    });
    let status = d.status().unwrap();
    assert_eq!(status["queue"]["connected"], true, "{status}");
    assert_eq!(status["queue"]["running"], 1, "{status}");
    assert_eq!(status["queue"]["leases"][0]["name"], "bunny.stl");
    // Submitted, so the original is in done/ while the job runs.
    assert_eq!(d.names("done"), ["bunny.stl"]);
    let base = format!("http://127.0.0.1:{port}");
    let (code, metrics) = crate::hosts::http("GET", &format!("{base}/metrics"), &[], b"").unwrap();
    assert_eq!(code, 200);
    for line in [
        "cleave_queue_connected 1",
        "cleave_queue_jobs{state=\"running\"} 1",
        "cleave_queue_leases{worker=\"prep-1\"} 1",
    ] {
        assert!(metrics.contains(line), "{line} in:\n{metrics}");
    }
    let (_, page) = crate::hosts::http("GET", &format!("{base}/"), &[], b"").unwrap();
    assert!(page.contains("Shared queue"), "{page}");
    // Stopping hands the job back at once, without spending an attempt on it.
    d.signal("-TERM");
    let jobs = jobs(&url).unwrap();
    assert_eq!(jobs.len(), 1);
    assert_eq!(
        (jobs[0].state.as_str(), jobs[0].attempts),
        ("queued", 0),
        "{jobs:?}"
    );
    assert!(jobs[0].reasons.is_empty(), "{jobs:?}");
}

#[test]
fn a_3mf_of_two_models_becomes_two_jobs_and_a_broken_file_fails_with_its_reason() {
    let Some(pg) = postgres() else { return };
    let url = pg.database("queue_split");
    let dir = tempfile::tempdir().unwrap();
    let shared = dir.path().join("shared");
    let root = dir.path().join("root");
    std::fs::create_dir_all(&root).unwrap();
    let d = Daemon::start(
        &root,
        &format!("{}{}", crate::daemon::QUICK, queue_section(&url, &shared)),
    );
    let pair = dir.path().join("pair.3mf");
    std::fs::write(&pair, crate::daemon::two_cubes_3mf()).unwrap();
    crate::daemon::drop_file(&d, &pair, "pair.3mf");
    let broken = dir.path().join("broken.stl");
    std::fs::write(&broken, b"solid x\nfacet nonsense\n").unwrap();
    crate::daemon::drop_file(&d, &broken, "broken.stl");
    let ended = |jobs: &[cleave::queue::JobRow]| {
        jobs.len() == 4
            && jobs
                .iter()
                .all(|j| j.state == "done" || j.state == "failed")
    };
    let start = std::time::Instant::now();
    let jobs = loop {
        let jobs = jobs(&url).unwrap();
        if ended(&jobs) {
            break jobs;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "{jobs:?}\n{}",
            d.log()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let by_name = |n: &str| jobs.iter().find(|j| j.name == n).unwrap();
    let parent = by_name("pair.3mf");
    assert_eq!(parent.state, "done");
    assert_eq!(
        parent.result.as_deref(),
        Some("split into 2 models, one job each")
    );
    for (name, stem) in [
        ("pair-left.3mf", "pair-left"),
        ("pair-right.3mf", "pair-right"),
    ] {
        let j = by_name(name);
        assert_eq!(j.state, "done", "{j:?}");
        let result = shared.join(format!("{:06}-{stem}", j.id));
        assert_eq!(j.result.as_deref(), Some(result.to_str().unwrap()));
        crate::daemon::assert_result(&result);
    }
    let failed = by_name("broken.stl");
    assert_eq!(failed.state, "failed");
    assert_eq!(failed.attempts, 1);
    let reason = failed.reason.as_deref().unwrap();
    assert!(
        reason.starts_with("attempt 1: ") && reason.contains("STL"),
        "{reason}"
    );
    // Both originals went to done/: the queue holds what became of them.
    assert_eq!(d.names("done"), ["broken.stl", "pair.3mf"]);
}

#[test]
fn a_file_the_database_refuses_fails_with_the_reason_and_the_next_goes_on() {
    let Some(pg) = postgres() else { return };
    let url = pg.database("queue_refused");
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("root");
    std::fs::create_dir_all(&root).unwrap();
    let d = Daemon::start(
        &root,
        &format!(
            "{}{}",
            crate::daemon::QUICK,
            queue_section(&url, &dir.path().join("shared"))
        ),
    );
    d.wait_for("the tables", Duration::from_secs(10), |d| {
        d.status().is_some_and(|s| s["queue"]["connected"] == true)
    });
    // A rule of the operator's that this daemon cannot satisfy by asking again.
    pg.psql(
        "queue_refused",
        "CREATE FUNCTION no_drafts() RETURNS trigger LANGUAGE plpgsql AS $$
         BEGIN
             IF NEW.name LIKE 'draft%' THEN RAISE EXCEPTION 'no drafts in this farm'; END IF;
             RETURN NEW;
         END $$;
         CREATE TRIGGER no_drafts BEFORE INSERT ON cleave_jobs
         FOR EACH ROW EXECUTE FUNCTION no_drafts();",
    );
    let cube = dir.path().join("cube.stl");
    std::fs::write(&cube, crate::daemon::cube_stl(10.0)).unwrap();
    crate::daemon::drop_file(&d, &cube, "draft.stl");
    d.wait_for("the refusal", Duration::from_secs(20), |d| {
        d.names("failed").len() == 2
    });
    crate::daemon::drop_file(&d, &cube, "final.stl");
    d.wait_for("the next file submitted", Duration::from_secs(20), |d| {
        d.names("done") == ["final.stl"]
    });
    assert_eq!(d.names("failed"), ["draft.stl", "draft.stl.error.txt"]);
    let note = std::fs::read_to_string(d.dir("failed").join("draft.stl.error.txt")).unwrap();
    assert!(
        note.contains("the queue refused it") && note.contains("no drafts in this farm"),
        "{note}"
    );
}

#[test]
fn check_config_asks_the_queues_database_and_says_when_it_cannot() {
    let Some(pg) = postgres() else { return };
    let url = pg.database("queue_check");
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("cleave.toml");
    let write = |url: &str| {
        std::fs::write(
            &config,
            format!(
                "root = {:?}\n{}",
                dir.path().join("root"),
                queue_section(url, &dir.path().join("shared"))
            ),
        )
        .unwrap()
    };
    write(&url);
    let out = assert_cmd::Command::cargo_bin("cleave")
        .unwrap()
        .arg("check-config")
        .arg(&config)
        .assert()
        .success();
    let text = String::from_utf8_lossy(&out.get_output().stdout).into_owned();
    assert!(
        text.contains(": PostgreSQL ") && text.contains("0 queued, 0 running, 0 done, 0 failed"),
        "{text}"
    );
    // Nothing listens on this port: one error line and exit 1, unless the file alone
    // is to be checked.
    write(&format!(
        "postgres://cleave@127.0.0.1:{}/none",
        crate::hosts::free_port()
    ));
    let out = assert_cmd::Command::cargo_bin("cleave")
        .unwrap()
        .arg("check-config")
        .arg(&config)
        .assert()
        .code(1);
    let text = String::from_utf8_lossy(&out.get_output().stdout).into_owned();
    assert!(
        text.contains("error: the queue's database: error connecting to server"),
        "{text}"
    );
    assert_cmd::Command::cargo_bin("cleave")
        .unwrap()
        .args(["check-config", "--no-printers"])
        .arg(&config)
        .assert()
        .success();
}
