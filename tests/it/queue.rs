//! The shared queue against a real PostgreSQL: migrations when several daemons start
//! at once, inputs stored once by content, jobs listed.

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
