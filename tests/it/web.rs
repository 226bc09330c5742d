//! The daemon's status page and HTTP API: the page in real headless Chromium, uploads,
//! the token, the size limit, names that try to leave the inbox, bed confirmation,
//! metrics.

use std::path::Path;
use std::time::Duration;

use crate::daemon::{Daemon, QUICK, cube_stl};
use crate::hosts::{free_port, http};
use crate::printer_sim::{Flavor, Sim, SimConfig};

/// A daemon with the page on a free port and these extra settings.
fn with_web(root: &Path, web: &str, extra: &str) -> (Daemon, String) {
    let port = free_port();
    let config = format!("{QUICK}{extra}\n[web]\nlisten = \"127.0.0.1:{port}\"\n{web}\n");
    (
        Daemon::start(root, &config),
        format!("http://127.0.0.1:{port}"),
    )
}

/// Waits until the page's address answers.
fn wait_listening(d: &Daemon, url: &str) {
    d.wait_for("the status page", Duration::from_secs(10), |_| {
        http("GET", &format!("{url}/"), &[], b"").is_ok_and(|(s, _)| s == 200)
    });
}

#[test]
fn the_page_in_chromium_shows_two_printers_and_a_finished_job_with_its_sheet() {
    let Some(browser) = crate::browser::chromium() else {
        return;
    };
    let (a, b) = (
        Sim::start(SimConfig::new(Flavor::Marlin)),
        Sim::start(SimConfig::new(Flavor::Marlin)),
    );
    let root = tempfile::tempdir().unwrap();
    let printers = format!(
        "[[printers]]\nname = \"mk3-a\"\nport = {:?}\n[[printers]]\nname = \"mk3-b\"\nport = {:?}\n",
        a.path().display().to_string(),
        b.path().display().to_string()
    );
    let (d, url) = with_web(root.path(), "", &printers);
    wait_listening(&d, &url);
    std::fs::write(d.dir("inbox").join("cube.stl"), cube_stl(20.0)).unwrap();
    d.wait_for("the result", Duration::from_secs(120), |d| {
        d.status()
            .is_some_and(|s| s["done"].as_array().is_some_and(|a| a.len() == 1))
    });
    // Waits for the page's own rendering, then follows its sheet link as a reader would.
    let probe = r##"(async () => {
        for (let i = 0; i < 100 && document.body.dataset.loaded !== "yes"; i++) {
            await new Promise(r => setTimeout(r, 100));
        }
        const printers = Array.from(document.querySelectorAll("#printers tbody tr"))
            .map(r => r.cells[0].textContent + ": " + r.cells[2].textContent);
        const link = document.querySelector("#done .result .name a");
        const sheet = link ? await fetch(link.href) : null;
        const text = sheet ? await sheet.text() : "";
        return {
            printers,
            link: link ? link.getAttribute("href") : null,
            sheet_status: sheet ? sheet.status : null,
            sheet_is_the_sheet: text.includes("cube"),
            image_ok: Array.from(document.querySelectorAll("#done img")).every(i => i.complete && i.naturalWidth > 0),
        };
    })()"##;
    let page = crate::browser::check_url(&browser, &format!("{url}/"), probe).unwrap();
    let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("status-page.png");
    std::fs::write(&shot, &page.screenshot_png).unwrap();
    eprintln!("screenshot: {}", shot.display());
    assert!(page.is_clean(), "{page:?}");
    let p = &page.probe;
    assert_eq!(
        p["printers"],
        serde_json::json!(["mk3-a: idle", "mk3-b: idle"]),
        "{p}"
    );
    assert_eq!(p["link"], "/outbox/cube/assembly.html", "{p}");
    assert_eq!(p["sheet_status"], 200, "{p}");
    assert_eq!(p["sheet_is_the_sheet"], true, "{p}");
    assert_eq!(p["image_ok"], true, "{p}");
}

#[test]
fn the_api_takes_uploads_and_refuses_what_it_must() {
    let sim = Sim::start(SimConfig::new(Flavor::Marlin));
    let root = tempfile::tempdir().unwrap();
    let token_file = root.path().join("token");
    std::fs::write(&token_file, "s3cret-token\n").unwrap();
    let printer = format!(
        "[printer]\nname = \"mk3\"\nport = {:?}\n",
        sim.path().display().to_string()
    );
    let web = format!(
        "token_file = {:?}\nmax_upload_mb = 1\n",
        token_file.display().to_string()
    );
    let (d, url) = with_web(root.path(), &web, &printer);
    wait_listening(&d, &url);
    let auth = [("Authorization", "Bearer s3cret-token")];

    // Without the token, or with a wrong one: 401; the page itself needs none.
    for headers in [&[][..], &[("Authorization", "Bearer nope")][..]] {
        let (status, body) = http("GET", &format!("{url}/api/status"), headers, b"").unwrap();
        assert_eq!(status, 401, "{body}");
    }
    let (status, _) = http("GET", &format!("{url}/outbox/"), &[], b"").unwrap();
    assert_eq!(status, 401);
    let (status, body) = http("GET", &format!("{url}/api/status"), &auth, b"").unwrap();
    assert_eq!(status, 200, "{body}");
    let s: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(s["printers"][0]["name"], "mk3", "{s}");
    assert_eq!(s["printers"][0]["kind"], "serial", "{s}");
    let cookie = [("Cookie", "cleave_token=s3cret-token")];
    assert_eq!(
        http("GET", &format!("{url}/api/status"), &cookie, b"")
            .unwrap()
            .0,
        200
    );

    // An upload: 202 with the job's id, and the job runs.
    let (status, body) = http(
        "POST",
        &format!("{url}/api/jobs?name=cube.stl"),
        &auth,
        &cube_stl(20.0),
    )
    .unwrap();
    assert_eq!(status, 202, "{body}");
    let reply: serde_json::Value = serde_json::from_str(&body).unwrap();
    let id = reply["id"].as_str().unwrap().to_owned();
    assert_eq!(reply["file"], "cube.stl");
    d.wait_for("the uploaded job", Duration::from_secs(120), |d| {
        d.names("done") == ["cube.stl"]
    });
    assert!(d.log().contains(&id), "{}", d.log());

    // Refusals leave nothing behind.
    let big = vec![b'x'; 2 << 20];
    let (status, body) =
        http("POST", &format!("{url}/api/jobs?name=big.stl"), &auth, &big).unwrap();
    assert_eq!(status, 413, "{body}");
    for name in ["../x.stl", "..%2Fx.stl", "notes.txt", ".hidden.stl"] {
        let (status, body) = http(
            "POST",
            &format!("{url}/api/jobs?name={name}"),
            &auth,
            b"solid x\nendsolid x\n",
        )
        .unwrap();
        assert_eq!(status, 400, "{name}: {body}");
    }
    assert!(d.names("inbox").is_empty(), "{:?}", d.names("inbox"));
    assert!(!root.path().join("x.stl").exists());
    d.wait_for("nothing left in work/", Duration::from_secs(10), |d| {
        d.names("work").is_empty()
    });
    assert_eq!(d.names("done"), ["cube.stl"]);

    // The bed button: unknown printers and idle beds are refused.
    let (status, body) = http(
        "POST",
        &format!("{url}/api/printers/nope/bed-cleared"),
        &auth,
        b"",
    )
    .unwrap();
    assert_eq!(status, 404, "{body}");
    let (status, body) = http(
        "POST",
        &format!("{url}/api/printers/mk3/bed-cleared"),
        &auth,
        b"",
    )
    .unwrap();
    assert_eq!(status, 409, "{body}");
    assert!(body.contains("not waiting"), "{body}");

    // Metrics, in the Prometheus text format.
    let (status, text) = http("GET", &format!("{url}/metrics"), &auth, b"").unwrap();
    assert_eq!(status, 200);
    for line in [
        "cleave_jobs_ended{state=\"done\"} 1",
        "cleave_job_duration_seconds_count 1",
        "cleave_printer_state{printer=\"mk3\",state=\"idle\"} 1",
        "cleave_lines_streamed_total{printer=\"mk3\"} 0",
    ] {
        assert!(text.lines().any(|l| l == line), "{line} in\n{text}");
    }
}

#[test]
fn a_print_through_the_api_waits_for_the_bed_and_the_button_clears_it() {
    let sim = Sim::start(SimConfig::new(Flavor::Marlin));
    let root = tempfile::tempdir().unwrap();
    let printer = format!(
        "[printer]\nname = \"mk3\"\nport = {:?}\nconfirm_bed_clear = true\n",
        sim.path().display().to_string()
    );
    let (d, url) = with_web(root.path(), "", &printer);
    wait_listening(&d, &url);
    let plate = |k: u32| -> String { (0..20).map(|i| format!("G1 X{i} Y{k} E{i}\n")).collect() };
    for k in 1..=2 {
        let (status, body) = http(
            "POST",
            &format!("{url}/api/jobs?name=p{k}.gcode"),
            &[],
            plate(k).as_bytes(),
        )
        .unwrap();
        assert_eq!(status, 202, "{body}");
    }
    d.wait_for(
        "the first print and the bed wait",
        Duration::from_secs(30),
        |d| {
            d.status().is_some_and(|s| {
                s["printers"][0]["state"] == "waiting for the bed to be cleared"
                    && s["prints"]["done"].as_array().is_some_and(|a| a.len() == 1)
            })
        },
    );
    let (status, body) = http(
        "POST",
        &format!("{url}/api/printers/mk3/bed-cleared"),
        &[],
        b"",
    )
    .unwrap();
    assert_eq!(status, 202, "{body}");
    d.wait_for("the second print", Duration::from_secs(30), |d| {
        d.names("done").len() == 2
    });
    let (_, text) = http("GET", &format!("{url}/metrics"), &[], b"").unwrap();
    assert!(
        text.lines()
            .any(|l| l == "cleave_lines_streamed_total{printer=\"mk3\"} 42"),
        "{text}"
    );
}

#[test]
fn a_listen_beyond_loopback_without_a_token_is_refused_at_start() {
    let root = tempfile::tempdir().unwrap();
    let config = root.path().join("cleave.toml");
    std::fs::write(
        &config,
        format!(
            "root = {:?}\n[web]\nlisten = \"0.0.0.0:{}\"\n",
            root.path().display().to_string(),
            free_port()
        ),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_cleave"))
        .arg("watch")
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("'token_file' in [web] must be a file holding the token"),
        "{stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}
