//! The shared queue against a real PostgreSQL: migrations when several daemons start
//! at once, inputs stored once by content, jobs listed.

use std::time::Duration;

use cleave::queue::Queue;

use crate::postgres::postgres;

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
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
    let rt = runtime();
    let count = rt.block_on(async {
        Queue::connect(&url)
            .await
            .unwrap()
            .jobs(None)
            .await
            .unwrap()
            .len()
    });
    assert_eq!(count, 2);
}
