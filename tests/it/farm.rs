//! The farm: two simulated serial printers behind one daemon, plates of several sizes,
//! a SIGKILL in the middle.

use std::collections::HashMap;
use std::time::Duration;

use crate::daemon::Daemon;
use crate::printer_sim::{Faults, Flavor, Sim, SimConfig};

/// A plate of `lines` extruding moves that reaches `x` × `y` × `z` mm. Every line
/// carries the feed rate `tag` (the firmware keeps no comments), so what a printer
/// ran tells which plate it was.
fn plate(tag: u32, lines: usize, [x, y, z]: [f64; 3]) -> String {
    let mut text = format!("G1 Z0.2 F{tag}\n");
    for i in 0..lines {
        let t = i as f64 / (lines.max(2) - 1) as f64;
        text += &format!(
            "G1 X{:.2} Y{:.2} Z{:.2} E{:.3} F{tag}\n",
            x * t,
            y * t,
            0.2 + (z - 0.2) * t,
            i as f64 * 0.1
        );
    }
    text
}

/// The plates a printer ran, in order, by their tags; and whether each ran whole
/// (every line of it, once, in order).
fn plates_run(sim: &Sim, texts: &HashMap<u32, String>) -> Vec<(u32, bool)> {
    let job: Vec<String> = sim.job().into_iter().filter(|l| l != "M400").collect();
    let mut out = Vec::new();
    let mut k = 0;
    while k < job.len() {
        let tag = texts
            .keys()
            .copied()
            .find(|t| job[k].ends_with(&format!(" F{t}")))
            .unwrap_or(0);
        let ran: Vec<&str> = job[k..]
            .iter()
            .take_while(|l| l.ends_with(&format!(" F{tag}")))
            .map(String::as_str)
            .collect();
        let whole = texts
            .get(&tag)
            .is_some_and(|text| text.lines().eq(ran.iter().copied()));
        out.push((tag, whole));
        k += ran.len().max(1);
    }
    out
}

fn printers(a: &Sim, b: &Sim, confirm: bool) -> String {
    format!(
        "settle_seconds = 0.3\nrescan_seconds = 1.0\n\
         [[printers]]\nname = \"small\"\nport = {:?}\nbuild_volume_mm = [100.0, 100.0, 100.0]\n\
         ok_timeout_seconds = 1.0\nconfirm_bed_clear = {confirm}\n\
         [[printers]]\nname = \"large\"\nport = {:?}\nbuild_volume_mm = [250.0, 210.0, 210.0]\n\
         ok_timeout_seconds = 1.0\nconfirm_bed_clear = {confirm}\n",
        a.path().display().to_string(),
        b.path().display().to_string()
    )
}

fn slow_marlin() -> Sim {
    Sim::start(SimConfig::new(Flavor::Marlin).with_faults(Faults {
        command_time: Duration::from_millis(10),
        ..Faults::default()
    }))
}

/// Drops every plate into the inbox at once.
fn drop_all(d: &Daemon, texts: &[(&str, &str)]) {
    for (name, text) in texts {
        let tmp = d.dir("inbox").join(format!(".{name}.part"));
        std::fs::write(&tmp, text).unwrap();
        std::fs::rename(&tmp, d.dir("inbox").join(name)).unwrap();
    }
}

#[test]
fn three_plates_on_two_printers_each_print_once_on_a_printer_they_fit() {
    let (small, large) = (slow_marlin(), slow_marlin());
    let root = tempfile::tempdir().unwrap();
    let d = Daemon::start(root.path(), &printers(&small, &large, false));
    let a = plate(1001, 60, [80.0, 80.0, 10.0]);
    let big = plate(1002, 60, [200.0, 150.0, 20.0]);
    let c = plate(1003, 60, [60.0, 90.0, 30.0]);
    let huge = plate(1004, 10, [300.0, 100.0, 10.0]);
    drop_all(
        &d,
        &[
            ("a.gcode", &a),
            ("0-big.gcode", &big),
            ("c.gcode", &c),
            ("huge.gcode", &huge),
        ],
    );
    d.wait_for(
        "three prints and one refusal",
        Duration::from_secs(60),
        |d| d.names("done").len() == 3 && d.names("failed").contains(&"huge.gcode".to_owned()),
    );
    let texts: HashMap<u32, String> = [(1001, &a), (1002, &big), (1003, &c)]
        .into_iter()
        .map(|(t, x)| (t, x.clone()))
        .collect();
    let on_small = plates_run(&small, &texts);
    let on_large = plates_run(&large, &texts);
    let all: Vec<&(u32, bool)> = on_small.iter().chain(&on_large).collect();
    assert!(
        all.iter().all(|(_, whole)| *whole),
        "small {on_small:?}, large {on_large:?}"
    );
    let mut tags: Vec<u32> = all.iter().map(|(t, _)| *t).collect();
    tags.sort();
    assert_eq!(tags, [1001, 1002, 1003], "each plate once");
    assert!(
        on_large.iter().any(|(t, _)| *t == 1002),
        "only the large printer holds the big plate: small {on_small:?}"
    );
    assert!(
        !on_small.is_empty() && !on_large.is_empty(),
        "both printers worked"
    );
    let note = std::fs::read_to_string(d.dir("failed").join("huge.gcode.error.txt")).unwrap();
    assert!(
        note.contains("300 × 100 × 10 mm") && note.contains("large 250"),
        "{note}"
    );
    // status.json follows within a second.
    d.wait_for("the status", Duration::from_secs(5), |d| {
        d.status()
            .is_some_and(|s| s["prints"]["done"].as_array().is_some_and(|a| a.len() == 3))
    });
    let status = d.status().unwrap();
    let done = status["prints"]["done"].as_array().unwrap();
    let by: HashMap<&str, &str> = done
        .iter()
        .map(|p| (p["file"].as_str().unwrap(), p["printer"].as_str().unwrap()))
        .collect();
    assert_eq!(by["0-big.gcode"], "large", "{status}");
    let names: Vec<&str> = status["printers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["small", "large"]);
    assert!(d.names("print").is_empty());
}

#[test]
fn a_sigkill_mid_print_then_a_restart_prints_nothing_twice_and_loses_nothing() {
    let (small, large) = (slow_marlin(), slow_marlin());
    let root = tempfile::tempdir().unwrap();
    let mut d = Daemon::start(root.path(), &printers(&small, &large, true));
    let texts: Vec<(String, String)> = (1..=3)
        .map(|k| {
            (
                format!("p{k}.gcode"),
                plate(2000 + k, 150, [50.0, 50.0, 5.0]),
            )
        })
        .collect();
    let refs: Vec<(&str, &str)> = texts
        .iter()
        .map(|(n, t)| (n.as_str(), t.as_str()))
        .collect();
    drop_all(&d, &refs);
    d.wait_for(
        "both printers to be printing",
        Duration::from_secs(30),
        |_| small.job().len() > 10 && large.job().len() > 10,
    );
    d.signal("-KILL");
    // What was in the firmware's buffer at the kill still runs.
    std::thread::sleep(Duration::from_millis(500));
    let before = (small.job().len(), large.job().len());
    d.spawn();
    // The two interrupted plates fail; the third goes to whichever bed is cleared first.
    d.wait_for(
        "the interrupted plates to fail",
        Duration::from_secs(20),
        |d| {
            d.names("failed")
                .iter()
                .filter(|n| n.ends_with(".error.txt"))
                .count()
                == 2
        },
    );
    std::thread::sleep(Duration::from_millis(800));
    assert_eq!(
        (small.job().len(), large.job().len()),
        before,
        "nothing is sent while both beds wait"
    );
    let status = d.status().unwrap();
    for p in status["printers"].as_array().unwrap() {
        assert_eq!(p["state"], "waiting for the bed to be cleared", "{status}");
    }
    crate::daemon::queue_continue_printer(root.path(), "large");
    d.wait_for("the third plate", Duration::from_secs(30), |d| {
        d.names("done").len() == 1
    });
    // Every plate ended in exactly one place.
    let done = d.names("done");
    let failed: Vec<String> = d
        .names("failed")
        .into_iter()
        .filter(|n| !n.ends_with(".error.txt"))
        .collect();
    let mut all: Vec<String> = done.iter().chain(&failed).cloned().collect();
    all.sort();
    assert_eq!(all, ["p1.gcode", "p2.gcode", "p3.gcode"]);
    for name in &failed {
        let note =
            std::fs::read_to_string(d.dir("failed").join(format!("{name}.error.txt"))).unwrap();
        assert!(
            note.contains("partly done") && note.contains("on printer "),
            "{note}"
        );
    }
    // The plate printed after the restart ran whole on the large printer, once, and
    // no interrupted plate was sent again.
    let map: HashMap<u32, String> = texts
        .iter()
        .map(|(n, t)| (2000 + n[1..2].parse::<u32>().unwrap(), t.clone()))
        .collect();
    let on_large = plates_run(&large, &map);
    let third = 2000 + done[0][1..2].parse::<u32>().unwrap();
    assert_eq!(on_large.last(), Some(&(third, true)), "{on_large:?}");
    let mut seen: Vec<u32> = plates_run(&small, &map)
        .into_iter()
        .chain(on_large)
        .map(|(t, _)| t)
        .collect();
    seen.sort();
    assert_eq!(
        seen,
        [2001, 2002, 2003],
        "each plate reached a printer once"
    );
    assert!(d.names("print").is_empty());
}

#[test]
fn a_printer_that_cannot_start_a_plate_leaves_it_for_another() {
    let mk3 = slow_marlin();
    let root = tempfile::tempdir().unwrap();
    // A host nobody answers at, and a "port" that is a plain file: it exists, so the
    // printer looks available, and opening it as a serial port fails.
    let not_a_port = root.path().join("not-a-port");
    std::fs::write(&not_a_port, b"").unwrap();
    std::fs::write(root.path().join("key"), b"k").unwrap();
    let config = format!(
        "settle_seconds = 0.3\n\
         [[printers]]\nname = \"octo\"\nkind = \"octoprint\"\nurl = \"http://127.0.0.1:{}\"\n\
         api_key_file = {:?}\nrequest_timeout_seconds = 2.0\n\
         [[printers]]\nname = \"broken\"\nport = {:?}\nconfirm_bed_clear = false\n\
         [[printers]]\nname = \"mk3\"\nport = {:?}\nconfirm_bed_clear = false\n",
        crate::hosts::free_port(),
        root.path().join("key").display().to_string(),
        not_a_port.display().to_string(),
        mk3.path().display().to_string(),
    );
    let d = Daemon::start(root.path(), &config);
    let text = plate(3001, 30, [40.0, 40.0, 4.0]);
    drop_all(&d, &[("one.gcode", &text)]);
    d.wait_for("the plate to be printed", Duration::from_secs(60), |d| {
        d.names("done") == ["one.gcode"]
    });
    let texts = HashMap::from([(3001, text)]);
    assert_eq!(plates_run(&mk3, &texts), [(3001, true)]);
    d.wait_for("the status", Duration::from_secs(5), |d| {
        d.status()
            .is_some_and(|s| s["prints"]["done"][0]["printer"] == "mk3")
    });
    let status = d.status().unwrap();
    let printers = status["printers"].as_array().unwrap();
    assert_eq!(printers[0]["state"], "offline", "{status}");
    assert!(
        printers[0]["reason"]
            .as_str()
            .unwrap()
            .contains("does not answer"),
        "{status}"
    );
    assert!(
        d.log().contains("not started; back in the queue"),
        "{}",
        d.log()
    );
    assert!(d.names("failed").is_empty());
}

#[test]
fn check_config_asks_each_serial_printer_for_its_firmware() {
    let sim = Sim::start(SimConfig::new(Flavor::Marlin));
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("cleave.toml");
    std::fs::write(
        &config,
        format!(
            "[[printers]]\nname = \"mk3\"\nport = {:?}\nbuild_volume_mm = [250.0, 210.0, 210.0]\n\
             [[printers]]\nname = \"gone\"\nport = \"/dev/cleave-no-such-port\"\n",
            sim.path().display().to_string()
        ),
    )
    .unwrap();
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_cleave"))
            .arg("check-config")
            .arg(&config)
            .args(extra)
            .output()
            .unwrap()
    };
    let out = run(&[]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{stdout}");
    let mk3 = stdout
        .lines()
        .find(|l| l.starts_with("printer mk3 (serial "))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(
        mk3.ends_with("250 × 210 × 210 mm): Marlin 2.1.2 (sim), machine cleave-sim"),
        "{mk3}"
    );
    let gone = stdout
        .lines()
        .find(|l| l.starts_with("printer gone (serial /dev/cleave-no-such-port"))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(gone.contains("error: cannot open"), "{gone}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("1 of 2 printers failed the check"),
        "{out:?}"
    );
    // The file alone.
    let out = run(&["--no-printers"]);
    assert!(out.status.success(), "{out:?}");
    assert!(!String::from_utf8_lossy(&out.stdout).contains("printer mk3 ("));
}
