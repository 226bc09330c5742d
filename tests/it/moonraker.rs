//! cleave against the real Moonraker, as far as it runs without Klipper: the version
//! and Klipper's state, upload, the job queue, what a file's state reads as; and the
//! daemon leaving a plate for another printer while Klipper is not ready.
//!
//! Not covered, because no Klipper runs here: a print starting, its progress and its
//! end in Moonraker's history (the client reads `print_stats`, `virtual_sdcard` and
//! `/server/history/list` for those).

use std::time::Duration;

use cleave::printhost::{HostJob, HostOptions, Moonraker, Readiness};

use crate::daemon::Daemon;
use crate::hosts::{http_request, moonraker};

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn the_client_uploads_and_queues_on_the_real_moonraker() {
    let Some(server) = moonraker() else { return };
    let _turn = server.turn();
    let host = Moonraker::new(&HostOptions {
        url: server.url.clone(),
        api_key: None,
        timeout: Duration::from_secs(10),
    })
    .unwrap();
    let since = cleave::daemon::printq::unix_now_f64();
    runtime().block_on(async {
        let v = host.version().await.unwrap();
        assert!(v.text.starts_with("Moonraker "), "{v:?}");
        assert!(
            matches!(&v.readiness, Readiness::NotReady(why) if why.contains("Klipper")),
            "{v:?}"
        );
        assert_eq!(
            host.job("cleave-never.gcode", since).await.unwrap(),
            HostJob::Absent
        );
        host.upload("cleave-queued.gcode", b"G28\nG1 X10 Y10 E1\n")
            .await
            .unwrap();
        assert_eq!(
            host.job("cleave-queued.gcode", since).await.unwrap(),
            HostJob::Waiting,
            "uploaded, not printed"
        );
        host.start("cleave-queued.gcode").await.unwrap();
        assert_eq!(host.queued().await.unwrap(), ["cleave-queued.gcode"]);
        assert_eq!(
            host.job("cleave-queued.gcode", since).await.unwrap(),
            HostJob::Waiting,
            "queued until Klipper is ready"
        );
    });
    assert!(server.base.join("gcodes/cleave-queued.gcode").is_file());
    let (status, body) = http_request(
        "DELETE",
        &format!("{}/server/job_queue/job?all=true", server.url),
        None,
        None,
    )
    .unwrap();
    assert_eq!(status, 200, "{body}");
}

#[test]
fn a_moonraker_without_klipper_leaves_the_plate_for_another_printer() {
    let Some(server) = moonraker() else { return };
    let _turn = server.turn();
    let sim = crate::printer_sim::Sim::start(crate::printer_sim::SimConfig::new(
        crate::printer_sim::Flavor::Marlin,
    ));
    let root = tempfile::tempdir().unwrap();
    let config = format!(
        "settle_seconds = 0.3\n[[printers]]\nname = \"voron\"\nkind = \"moonraker\"\nurl = \"{}\"\n\
         [[printers]]\nname = \"mk3\"\nport = {:?}\nconfirm_bed_clear = false\n",
        server.url,
        sim.path().display().to_string()
    );
    let d = Daemon::start(root.path(), &config);
    std::fs::write(d.dir("inbox").join("m.gcode"), "G28\nG1 X10 Y10 E1\n").unwrap();
    d.wait_for(
        "the plate on the serial printer",
        Duration::from_secs(30),
        |d| {
            d.status()
                .is_some_and(|s| s["prints"]["done"][0]["printer"] == "mk3")
        },
    );
    let status = d.status().unwrap();
    let voron = &status["printers"][0];
    assert_eq!(voron["state"], "offline", "{status}");
    assert!(
        voron["reason"]
            .as_str()
            .unwrap()
            .contains("Klipper is not ready"),
        "{status}"
    );
    assert!(!server.base.join("gcodes").join("m.gcode").exists());
}
