//! Slicing with real PrusaSlicer: `cleave verify`, the support it saves, G-code per
//! piece and plate, a failing or missing slicer, and the daemon slicing what it cuts.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cleave::mesh::write_stl;
use cleave::printability::{PoseOptions, best_pose, place_on_bed};
use cleave::slicer::{SliceJob, Slicer};
use serde_json::Value;

use crate::util::{shared_meshes, solid};

/// PrusaSlicer on `PATH`, or a skip (a failure where CI says it must be there).
pub fn prusa_slicer() -> Option<PathBuf> {
    let found = std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join("prusa-slicer"))
            .find(|c| c.is_file())
    });
    if found.is_none() {
        assert!(
            std::env::var_os("CLEAVE_REQUIRE_SLICER").is_none(),
            "CLEAVE_REQUIRE_SLICER is set but prusa-slicer is not on PATH (apt install prusa-slicer)"
        );
        eprintln!("SKIPPED: prusa-slicer is not installed (apt install prusa-slicer)");
    }
    found
}

fn cleave(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cleave"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn record(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("assembly.json")).unwrap()).unwrap()
}

/// Every file under `dir`, relative to it, sorted.
fn tree(dir: &Path) -> Vec<String> {
    fn walk(base: &Path, dir: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.push(p.strip_prefix(base).unwrap().display().to_string());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// Decomposes a shared mesh quickly into `out/`; the result folder.
fn decompose(rel: &str, out: &Path) -> Option<PathBuf> {
    let mesh = shared_meshes()?.join(rel);
    ok(&cleave(&[
        "decompose",
        mesh.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--method",
        "moga",
        "--generations",
        "20",
    ]));
    let name = Path::new(rel).file_stem().unwrap().to_str().unwrap();
    Some(out.join(name))
}

#[test]
fn verify_shows_the_pieces_of_the_mushroom_need_no_support() {
    let Some(_) = prusa_slicer() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let Some(dir) = decompose("synthetic/mushroom.stl", tmp.path()) else {
        return;
    };
    let report: Value =
        serde_json::from_str(&ok(&cleave(&["verify", dir.to_str().unwrap(), "--json"]))).unwrap();
    for key in [
        "support_before_cm3",
        "support_after_cm3",
        "saving_pct",
        "filament_before_cm3",
        "filament_after_cm3",
        "time_before_s",
        "time_after_s",
    ] {
        assert!(report[key].is_number(), "{key} missing in {report}");
    }
    let before = report["support_before_cm3"].as_f64().unwrap();
    let after = report["support_after_cm3"].as_f64().unwrap();
    assert!(before > 0.5, "the mushroom's cap needs support: {report}");
    assert!(after <= 0.1 * before, "{report}");
    // Every piece and the plate have G-code, recorded and on the sheet.
    let r = record(&dir);
    assert_eq!(r["slicing"]["status"], "ok");
    let pieces = r["pieces"].as_array().unwrap().len();
    let sliced = r["slicing"]["pieces"].as_array().unwrap();
    assert_eq!(sliced.len(), pieces);
    for p in sliced
        .iter()
        .chain(r["slicing"]["plates"].as_array().unwrap())
    {
        let file = dir.join(p["gcode"].as_str().unwrap());
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(
            text.contains(";TYPE:External perimeter"),
            "{}",
            file.display()
        );
        assert!(
            !text.contains(";TYPE:Support material"),
            "{}",
            file.display()
        );
        assert!(p["filament_cm3"].as_f64().unwrap() > 0.0);
        assert!(p["time_s"].as_f64().unwrap() > 0.0);
    }
    assert_eq!(r["slicing"]["plates"].as_array().unwrap().len(), 1);
    // The stem and the cap are pinned together, and the pins print on the plate.
    let pins: u64 = r["pins"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            assert!(dir.join(p["file"].as_str().unwrap()).is_file(), "{p}");
            p["count"].as_u64().unwrap()
        })
        .sum();
    let on_plates: u64 = r["slicing"]["plates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["pins"].as_u64().unwrap_or(0))
        .sum();
    assert!(pins > 0, "no connectors in {}", dir.display());
    assert_eq!(on_plates, pins);
    assert_eq!(r["slicing"]["support"]["saving_pct"], report["saving_pct"]);
    let html = std::fs::read_to_string(dir.join("assembly.html")).unwrap();
    assert!(html.contains("id=\"slicing\"") && html.contains("plate-<wbr>1.gcode"));
    // The sheet with its slicing section loads cleanly in a real browser.
    if let Some(browser) = crate::browser::chromium() {
        let check = crate::browser::check_page(&browser, &dir.join("assembly.html"))
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(check.is_clean(), "{check:?}");
        let shots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/tmp");
        std::fs::create_dir_all(&shots).unwrap();
        std::fs::write(
            shots.join("sheet-sliced-mushroom.png"),
            &check.screenshot_png,
        )
        .unwrap();
    }
    assert!(
        !tree(&dir)
            .iter()
            .any(|f| f.contains("partial") || f.contains(".ini")),
        "{:?}",
        tree(&dir)
    );
}

#[test]
fn verify_of_an_stl_cuts_the_t_shape_first_and_saves_its_support() {
    let Some(_) = prusa_slicer() else { return };
    let Some(meshes) = shared_meshes() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let stdout = ok(&cleave(&[
        "verify",
        meshes.join("synthetic/t_shape.stl").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(
        stdout.contains("none needed uncut in its best pose"),
        "{stdout}"
    );
    let r = record(&out.join("t_shape"));
    let s = &r["slicing"]["support"];
    let before = s["support_before_cm3"].as_f64().unwrap();
    let after = s["support_after_cm3"].as_f64().unwrap();
    // Its best pose is lying flat, which needs none; as designed its bar does.
    assert!(s["support_as_given_cm3"].as_f64().unwrap() > 0.5, "{s}");
    assert!(after <= 0.1 * before, "{s}");
    assert_eq!(after, 0.0, "{s}");
}

#[test]
fn the_support_read_from_gcode_is_what_support_adds_to_the_mushroom() {
    let Some(executable) = prusa_slicer() else {
        return;
    };
    let Some(mesh) = solid("synthetic/mushroom.stl") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let pose = best_pose(&mesh, &PoseOptions::default()).unwrap();
    let (rotation, translation) = place_on_bed(&mesh, &pose);
    let mut posed = mesh.clone();
    posed.transform(rotation, translation);
    let stl = tmp.path().join("mushroom.stl");
    write_stl(&stl, &posed).unwrap();
    let slicer = Slicer {
        executable,
        ..Slicer::default()
    };
    let slice = |support: bool| {
        let out = tmp.path().join(format!("m-{support}.gcode"));
        slicer
            .slice(&SliceJob {
                input: &stl,
                output: &out,
                support,
                oversize_bed: None,
            })
            .unwrap()
    };
    let (with, without) = (slice(true), slice(false));
    let added = with.filament_mm - without.filament_mm;
    let error = (with.support_mm - added).abs() / with.support_mm;
    eprintln!(
        "mushroom: support {:.1} mm, with − without {added:.1} mm: {:.2} % apart",
        with.support_mm,
        100.0 * error
    );
    assert!(with.support_mm > 300.0 && without.support_mm == 0.0);
    assert!(
        error < 0.05,
        "support {} vs difference {added}",
        with.support_mm
    );
    assert!(
        (with.filament_mm - with.reported_filament_mm.unwrap()).abs() < 0.1,
        "our sum is the slicer's own"
    );
}

/// A stand-in slicer: a shell script, to fail in each way PrusaSlicer can.
fn fake_slicer(dir: &Path, name: &str, body: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join(name);
    std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

#[test]
fn a_failing_slicer_leaves_the_result_whole_and_says_which_piece() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(dir) = decompose("synthetic/t_shape.stl", &tmp.path().join("out")) else {
        return;
    };
    let before = tree(&dir);
    let pieces_before: Vec<Vec<u8>> = before
        .iter()
        .filter(|f| f.starts_with("pieces/"))
        .map(|f| std::fs::read(dir.join(f)).unwrap())
        .collect();
    // `--help` answers, so the slicer is found; slicing then fails each way.
    let help = "case \"$1\" in --help) echo 'FakeSlicer-1.0'; exit 0;; esac\n";
    // The output path follows `--output`.
    let half = "out=''; while [ $# -gt 0 ]; do [ \"$1\" = --output ] && out=\"$2\"; shift; done\n\
                printf 'G1 X1 Y1 E1\\n' > \"$out\"";
    // Where the slow slicer writes its child's pid, to check the child went with it.
    let slow_child = tmp.path().join("slow-child.pid");
    let cases = [
        (
            "abort",
            format!(
                "{help}echo \"terminate called after throwing an instance of 'Slic3r::RuntimeError'\" >&2\n\
                     echo '  what():  Objects could not fit on the bed' >&2\nkill -ABRT $$"
            ),
            "killed by signal 6: Objects could not fit on the bed",
        ),
        (
            "error",
            format!("{help}{half}\necho 'bad.stl: Loading of a model file failed.' >&2\nexit 1"),
            "exit code 1: bad.stl: Loading of a model file failed.",
        ),
        ("silent", format!("{help}exit 0"), "wrote no G-code"),
        (
            // Like PrusaSlicer, it writes `<output>.tmp` first; a child keeps running.
            "slow",
            format!(
                "{help}{half}\nprintf x > \"$out.tmp\"\n(sleep 30) &\necho $! > '{}'\nsleep 30",
                slow_child.display()
            ),
            "longer than 1 s",
        ),
    ];
    for (name, body, expected) in cases {
        let script = fake_slicer(tmp.path(), name, &body);
        let config = tmp.path().join(format!("{name}.toml"));
        std::fs::write(
            &config,
            format!(
                "[slicer]\nexecutable = {:?}\ntimeout_seconds = 1\n",
                script.display().to_string()
            ),
        )
        .unwrap();
        let started = std::time::Instant::now();
        let out = cleave(&[
            "verify",
            dir.to_str().unwrap(),
            "--config",
            config.to_str().unwrap(),
        ]);
        assert_eq!(out.status.code(), Some(1), "{name}");
        assert!(started.elapsed().as_secs() < 15, "{name} took too long");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{name}: one line: {err}");
        assert!(
            err.contains("piece 1 (pieces/t_shape-01.stl)"),
            "{name}: {err}"
        );
        assert!(err.contains(expected), "{name}: {err}");
        // The result is as it was, plus a record of why it has no G-code.
        assert_eq!(tree(&dir), before, "{name}: nothing half-written is kept");
        let pieces_after: Vec<Vec<u8>> = before
            .iter()
            .filter(|f| f.starts_with("pieces/"))
            .map(|f| std::fs::read(dir.join(f)).unwrap())
            .collect();
        assert_eq!(pieces_after, pieces_before);
        let r = record(&dir);
        assert_eq!(r["slicing"]["status"], "failed");
        assert!(r["slicing"]["reason"].as_str().unwrap().contains(expected));
        let html = std::fs::read_to_string(dir.join("assembly.html")).unwrap();
        assert!(html.contains("Slicing failed"), "{name}");
        if name == "slow" {
            let pid = std::fs::read_to_string(&slow_child).unwrap();
            assert!(
                process_gone(pid.trim().parse().unwrap()),
                "the timed-out slicer's child {} is still running",
                pid.trim()
            );
        }
    }
    let out = cleave(&[
        "verify",
        dir.to_str().unwrap(),
        "--slicer",
        "/nonexistent/prusa-slicer",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is not installed"), "{err}");
    assert_eq!(tree(&dir), before);
}

#[test]
fn verify_asks_for_the_original_when_it_has_moved() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(meshes) = shared_meshes() else {
        return;
    };
    let model = tmp.path().join("t.stl");
    std::fs::copy(meshes.join("synthetic/t_shape.stl"), &model).unwrap();
    ok(&cleave(&[
        "decompose",
        model.to_str().unwrap(),
        "--out",
        tmp.path().join("out").to_str().unwrap(),
    ]));
    std::fs::remove_file(&model).unwrap();
    let out = cleave(&["verify", tmp.path().join("out/t").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--original"), "{err}");
    let out = cleave(&["verify", tmp.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a cleave result folder"));
}

#[test]
fn relative_e_gives_the_same_totals_as_absolute_e() {
    let Some(executable) = prusa_slicer() else {
        return;
    };
    let Some(meshes) = shared_meshes() else {
        return;
    };
    let mesh = meshes.join("synthetic/mushroom.stl");
    let tmp = tempfile::tempdir().unwrap();
    let slice = |extra: &[&str], name: &str| {
        let mut arguments = cleave::slicer::default_arguments();
        arguments.extend(extra.iter().map(|s| s.to_string()));
        let slicer = Slicer {
            executable: executable.clone(),
            arguments,
            ..Slicer::default()
        };
        let out = tmp.path().join(name);
        let stats = slicer
            .slice(&SliceJob {
                input: &mesh,
                output: &out,
                support: true,
                oversize_bed: None,
            })
            .unwrap();
        (stats, std::fs::read_to_string(&out).unwrap())
    };
    let (abs, _) = slice(&[], "abs.gcode");
    // A space inside an argument stays inside it: no shell splits it.
    let (rel, text) = slice(
        &["--use-relative-e-distances", "--layer-gcode", "G92 E0"],
        "rel.gcode",
    );
    assert!(text.contains("\nM83"), "the slicer really wrote relative E");
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-3 * b.abs();
    for s in [&abs, &rel] {
        assert!(
            close(s.filament_mm, s.reported_filament_mm.unwrap()),
            "{s:?}"
        );
        assert!(
            s.support_mm > 0.0 && s.time_s.is_some_and(|t| t > 0.0),
            "{s:?}"
        );
        let summed: f64 = s.by_role.iter().map(|(_, mm)| mm).sum();
        assert!(close(summed, s.filament_mm), "{s:?}");
    }
    assert!(close(rel.filament_mm, abs.filament_mm) && close(rel.support_mm, abs.support_mm));
}

#[test]
fn a_profile_is_used_and_a_part_too_big_for_its_bed_is_named_or_measured_on_a_larger_one() {
    let Some(executable) = prusa_slicer() else {
        return;
    };
    let Some(meshes) = shared_meshes() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let profile = tmp.path().join("small.ini");
    std::fs::write(
        &profile,
        "bed_shape = 0x0,50x0,50x50,0x50\nlayer_height = 0.3\nfilament_diameter = 2.85\n",
    )
    .unwrap();
    let slicer = Slicer {
        executable,
        profile: Some(profile.clone()),
        ..Slicer::default()
    };
    assert_eq!(
        slicer.bed(),
        [50.0, 50.0],
        "plates are laid out on the profile's bed"
    );
    // The T-shape is 60 mm wide: PrusaSlicer aborts on a 50 mm bed.
    let t = meshes.join("synthetic/t_shape.stl");
    let out = tmp.path().join("t.gcode");
    let job = |oversize_bed| SliceJob {
        input: &t,
        output: &out,
        support: true,
        oversize_bed,
    };
    match slicer.slice(&job(None)) {
        Err(cleave::slicer::SliceError::Killed { signal: 6, reason }) => {
            assert!(reason.contains("could not fit on the bed"), "{reason}")
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(tree(tmp.path()), ["small.ini"], "nothing half-written");
    // Measuring the uncut model widens the bed on the command line.
    let s = slicer
        .slice(&job(Some(glam::DVec3::new(80.0, 80.0, 80.0))))
        .unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.contains("; layer_height = 0.3"),
        "the profile was loaded"
    );
    assert!(
        text.contains("; bed_shape = 0x0,250x0,250x210,0x210"),
        "widened to the printer's"
    );
    assert_eq!(s.filament_diameter_mm, Some(2.85));
    assert!(
        s.support_mm > 0.0,
        "the T-shape upright needs support under its bar"
    );
}

#[test]
fn verify_finds_the_bundled_sample_that_decompose_cut() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    ok(&cleave(&[
        "decompose",
        "--out",
        out.to_str().unwrap(),
        "--method",
        "moga",
        "--generations",
        "5",
    ]));
    let r = record(&out.join("bunny_10pct"));
    assert!(
        r["source"]["path"].is_null(),
        "the sample was never a file: {}",
        r["source"]
    );
    // The original is found (the sample), so what fails is only the missing slicer.
    let failed = cleave(&[
        "verify",
        out.join("bunny_10pct").to_str().unwrap(),
        "--slicer",
        "/nonexistent/prusa-slicer",
    ]);
    let err = String::from_utf8_lossy(&failed.stderr);
    assert!(err.contains("is not installed"), "{err}");
}

/// Whether `pid` is gone (or a zombie) within a few seconds: a kill takes effect soon,
/// not at once.
fn process_gone(pid: u32) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < std::time::Duration::from_secs(5) {
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            return true;
        };
        // The state follows the command name in parentheses.
        if stat
            .rsplit(')')
            .next()
            .is_some_and(|r| r.trim_start().starts_with('Z'))
        {
            return true;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    false
}
