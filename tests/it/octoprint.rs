//! cleave against the real OctoPrint server and its virtual printer: the client's
//! upload, start, progress, completion and cancel; a wrong key; a host that is down;
//! the daemon printing through it and reconciling after a SIGKILL.

use std::time::{Duration, Instant};

use cleave::printhost::{HostError, HostJob, HostOptions, OctoPrint, Readiness};

use crate::daemon::Daemon;
use crate::hosts::{OCTOPRINT_KEY, Server, free_port, octoprint};

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

fn client(url: &str, key: &str) -> OctoPrint {
    OctoPrint::new(&HostOptions {
        url: url.to_owned(),
        api_key: Some(key.to_owned()),
        timeout: Duration::from_secs(10),
    })
    .unwrap()
}

/// G-code that takes about `dwell_ms × lines` on the virtual printer.
fn dwelling(lines: usize, dwell_ms: u32) -> String {
    let mut text = String::from("G28\nG1 Z0.2 F600\n");
    for i in 0..lines {
        text += &format!("G1 X{} Y{} E{}\nG4 P{dwell_ms}\n", i % 100, i % 90, i);
    }
    text
}

/// Polls `name` until `done` holds; every answer seen, in order.
async fn poll_until(
    host: &OctoPrint,
    name: &str,
    since: f64,
    timeout: Duration,
    done: impl Fn(&HostJob) -> bool,
) -> Vec<HostJob> {
    let start = Instant::now();
    let mut seen = Vec::new();
    loop {
        let job = host.job(name, since).await.unwrap();
        let end = done(&job);
        seen.push(job);
        if end {
            return seen;
        }
        assert!(start.elapsed() < timeout, "{seen:?}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

fn now() -> f64 {
    cleave::daemon::printq::unix_now_f64()
}

#[test]
fn the_client_uploads_starts_follows_and_cancels_on_the_real_octoprint() {
    let Some(server) = octoprint() else { return };
    let _turn = server.turn();
    let host = client(&server.url, OCTOPRINT_KEY);
    runtime().block_on(async {
        let v = host.version().await.unwrap();
        assert!(v.text.starts_with("OctoPrint 1."), "{v:?}");
        assert_eq!(v.readiness, Readiness::Ready);
        assert_eq!(
            host.job("never-uploaded.gcode", now()).await.unwrap(),
            HostJob::Absent
        );

        // Upload, start, progress, completion.
        let since = now();
        host.upload("cleave-client-a.gcode", dwelling(12, 200).as_bytes())
            .await
            .unwrap();
        assert_eq!(
            host.job("cleave-client-a.gcode", since).await.unwrap(),
            HostJob::Waiting,
            "uploaded, not started"
        );
        host.start("cleave-client-a.gcode").await.unwrap();
        let seen = poll_until(
            &host,
            "cleave-client-a.gcode",
            since,
            Duration::from_secs(60),
            |j| matches!(j, HostJob::Finished { .. }),
        )
        .await;
        assert!(
            seen.iter()
                .any(|j| matches!(j, HostJob::Printing(Some(p)) if *p > 0.0 && *p < 1.0)),
            "progress between 0 and 1 while printing: {seen:?}"
        );
        assert!(
            matches!(seen.last(), Some(HostJob::Finished { success: true, .. })),
            "{seen:?}"
        );
        let record = server.octoprint_file("cleave-client-a.gcode").unwrap();
        assert_eq!(record["prints"]["success"], 1, "{record}");

        // Cancel a long print.
        server.wait_for_state("Operational", Duration::from_secs(30));
        let since = now();
        host.upload("cleave-client-long.gcode", dwelling(400, 200).as_bytes())
            .await
            .unwrap();
        host.start("cleave-client-long.gcode").await.unwrap();
        poll_until(
            &host,
            "cleave-client-long.gcode",
            since,
            Duration::from_secs(30),
            |j| matches!(j, HostJob::Printing(_)),
        )
        .await;
        assert!(matches!(host.readiness().await.unwrap(), Readiness::Busy(Some(f)) if f == "cleave-client-long.gcode"));
        host.cancel().await.unwrap();
        let seen = poll_until(
            &host,
            "cleave-client-long.gcode",
            since,
            Duration::from_secs(60),
            |j| matches!(j, HostJob::Finished { .. }),
        )
        .await;
        assert!(
            matches!(seen.last(), Some(HostJob::Finished { success: false, .. })),
            "{seen:?}"
        );
        server.wait_for_state("Operational", Duration::from_secs(30));
    });
}

#[test]
fn a_wrong_key_and_a_host_that_is_down_are_one_clear_line_each() {
    let Some(server) = octoprint() else { return };
    runtime().block_on(async {
        let e = client(&server.url, "not-the-key")
            .version()
            .await
            .unwrap_err();
        assert!(e.is_auth(), "{e:?}");
        let text = e.to_string();
        assert!(
            text.contains(&server.url) && text.contains("403") && text.contains("API key"),
            "{text}"
        );
        assert!(!text.contains(OCTOPRINT_KEY) && !text.contains("not-the-key"));
        let down = format!("http://127.0.0.1:{}", free_port());
        let e = client(&down, OCTOPRINT_KEY).version().await.unwrap_err();
        assert!(matches!(e, HostError::Unreachable { .. }), "{e:?}");
        assert!(
            e.to_string().starts_with(&down) && !e.to_string().contains('\n'),
            "{e}"
        );
    });
    // check-config says so per printer, and fails.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("good.key"), format!("{OCTOPRINT_KEY}\n")).unwrap();
    std::fs::write(dir.path().join("bad.key"), "not-the-key\n").unwrap();
    let config = dir.path().join("cleave.toml");
    let entry = |name: &str, key: &str| {
        format!(
            "[[printers]]\nname = \"{name}\"\nkind = \"octoprint\"\nurl = \"{}\"\napi_key_file = {:?}\n",
            server.url,
            dir.path().join(key).display().to_string()
        )
    };
    std::fs::write(
        &config,
        format!("{}{}", entry("good", "good.key"), entry("bad", "bad.key")),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_cleave"))
        .arg("check-config")
        .arg(&config)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{stdout}");
    assert!(
        stdout
            .lines()
            // Ready, or printing for another test.
            .any(|l| l.starts_with("printer good (octoprint ") && l.contains("): OctoPrint 1.")),
        "{stdout}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("printer bad (octoprint ")
                && l.contains("error:")
                && l.contains("API key")),
        "{stdout}"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("1 of 2 printers failed"), "{stderr}");
}

/// The file names OctoPrint holds.
fn uploaded(server: &Server) -> Vec<String> {
    let (_, body) = crate::hosts::http_request(
        "GET",
        &format!("{}/api/files/local", server.url),
        Some(OCTOPRINT_KEY),
        None,
    )
    .unwrap();
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    v["files"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|f| f["name"].as_str().map(str::to_owned))
        .collect()
}

#[test]
fn the_daemon_prints_through_octoprint_and_after_a_sigkill_asks_it_instead_of_resending() {
    let Some(server) = octoprint() else { return };
    let _turn = server.turn();
    server.wait_for_state("Operational", Duration::from_secs(30));
    let root = tempfile::tempdir().unwrap();
    std::fs::write(root.path().join("ender.key"), OCTOPRINT_KEY).unwrap();
    let config = format!(
        "settle_seconds = 0.3\nrescan_seconds = 1.0\n[[printers]]\nname = \"ender\"\nkind = \"octoprint\"\n\
         url = \"{}\"\napi_key_file = {:?}\nconfirm_bed_clear = false\n",
        server.url,
        root.path().join("ender.key").display().to_string()
    );
    let mut d = Daemon::start(root.path(), &config);
    std::fs::write(d.dir("inbox").join("reconcile.gcode"), dwelling(40, 200)).unwrap();
    d.wait_for("the print to make progress", Duration::from_secs(60), |d| {
        d.status().is_some_and(|s| {
            s["printers"][0]["state"] == "printing"
                && s["printers"][0]["progress"]
                    .as_f64()
                    .is_some_and(|p| p > 0.0)
        })
    });
    d.signal("-KILL");
    d.spawn();
    d.wait_for(
        "the print to be recorded done",
        Duration::from_secs(120),
        |d| d.names("done") == ["reconcile.gcode"],
    );
    let name = uploaded(server)
        .into_iter()
        .find(|n| n.ends_with("-reconcile.gcode"))
        .expect("uploaded under its job's name");
    let record = server.octoprint_file(&name).unwrap();
    assert_eq!(record["prints"]["success"], 1, "printed once: {record}");
    assert_eq!(record["prints"]["failure"], 0, "never cancelled: {record}");
    d.wait_for("the status", Duration::from_secs(5), |d| {
        d.status()
            .is_some_and(|s| s["prints"]["done"][0]["printer"] == "ender")
    });
    assert!(d.log().contains("asking the host"), "{}", d.log());
    assert!(d.names("failed").is_empty());
    assert!(d.names("print").is_empty());
}
