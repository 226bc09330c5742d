use std::path::Path;

use assert_cmd::Command;
use cleave::mesh::{check_closed, read_stl};
use cleave::printability::{OverhangOptions, overhang_area};
use glam::DVec3;
use serde_json::Value;

use crate::util::{all_shared_stls, sample};

fn cleave() -> Command {
    Command::cargo_bin("cleave").unwrap()
}

fn json_of(out: &[u8]) -> Value {
    serde_json::from_slice(out)
        .unwrap_or_else(|e| panic!("bad JSON ({e}): {}", String::from_utf8_lossy(out)))
}

/// `cleave inspect PATH --json`, which must succeed.
fn inspect_json(path: &Path) -> Value {
    let out = cleave()
        .arg("inspect")
        .arg(path)
        .arg("--json")
        .assert()
        .success();
    json_of(&out.get_output().stdout)
}

#[test]
fn inspect_reports_every_shared_mesh() {
    for path in all_shared_stls() {
        let v = inspect_json(&path);
        for key in [
            "triangles",
            "vertices",
            "closed",
            "oriented",
            "area_mm2",
            "volume_mm3",
            "overhang_mm2",
        ] {
            assert!(!v[key].is_null(), "{}: no {key}", path.display());
        }
        assert_eq!(v["closed"], true, "{}", path.display());
        assert_eq!(v["oriented"], true, "{}", path.display());
        let up = v["best_pose"]["up"].as_array().unwrap();
        assert_eq!(up.len(), 3);
        assert!(v["best_pose"]["overhang_mm2"].as_f64().unwrap() >= 0.0);
    }
}

#[test]
fn inspect_sample_reads_like_a_report() {
    let out = cleave().arg("inspect").arg(sample()).assert().success();
    let text = String::from_utf8(out.get_output().stdout.clone()).unwrap();
    assert!(text.contains("triangles   6962"), "{text}");
    assert!(text.contains("closed      yes"), "{text}");
    assert!(text.contains("best pose"), "{text}");
}

/// Runs `cleave inspect` on bytes and returns the error line.
fn inspect_fails(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    let out = cleave().arg("inspect").arg(&path).assert().code(1);
    let err = String::from_utf8(out.get_output().stderr.clone()).unwrap();
    assert_eq!(err.lines().count(), 1, "not one line: {err:?}");
    assert!(err.starts_with("cleave: "), "{err}");
    assert!(err.contains(name), "error does not name the file: {err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn binary_stl(triangles: &[[[f32; 3]; 3]], declared: u32) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend(declared.to_le_bytes());
    for t in triangles {
        b.extend([0u8; 12]);
        for v in t {
            for c in v {
                b.extend(c.to_le_bytes());
            }
        }
        b.extend([0u8; 2]);
    }
    b
}

#[test]
fn malformed_files_give_one_line_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(sample()).unwrap();
    let tri = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];

    let e = inspect_fails(dir.path(), "empty.stl", b"");
    assert!(e.contains("empty"), "{e}");
    inspect_fails(dir.path(), "short.stl", b"0123456789");
    let e = inspect_fails(dir.path(), "truncated.stl", &good[..10_000]);
    assert!(e.contains("truncated"), "{e}");
    let mut lying = binary_stl(&[tri], 1);
    lying[80..84].copy_from_slice(&1000u32.to_le_bytes());
    let e = inspect_fails(dir.path(), "lying-header.stl", &lying);
    assert!(e.contains("1000"), "{e}");
    inspect_fails(
        dir.path(),
        "garbage.stl",
        b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 1 2 banana\n",
    );
    inspect_fails(dir.path(), "noise.stl", &[0xA5u8; 333]);
    let e = inspect_fails(
        dir.path(),
        "nan.stl",
        &binary_stl(
            &[
                tri,
                [[f32::NAN, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            ],
            2,
        ),
    );
    assert!(
        e.to_lowercase().contains("nan") || e.contains("finite"),
        "{e}"
    );
    inspect_fails(
        dir.path(),
        "inf.stl",
        &binary_stl(
            &[[[f32::INFINITY, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]],
            1,
        ),
    );
    inspect_fails(dir.path(), "zero-faces.stl", &binary_stl(&[], 0));
    inspect_fails(
        dir.path(),
        "all-degenerate.stl",
        &binary_stl(&[[[1.0, 1.0, 1.0]; 3]], 1),
    );

    // A missing file and a folder are input errors too.
    let out = cleave()
        .arg("inspect")
        .arg(dir.path().join("nope.stl"))
        .assert()
        .code(1);
    assert!(String::from_utf8_lossy(&out.get_output().stderr).contains("nope.stl"));
    cleave().arg("inspect").arg(dir.path()).assert().code(1);
}

#[test]
fn open_mesh_is_inspected_but_not_cut() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("open.stl");
    let tri = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    std::fs::write(&path, binary_stl(&[tri], 1)).unwrap();
    let v = inspect_json(&path);
    assert_eq!(v["closed"], false);
    assert!(v["best_pose"].is_null());
    let out = cleave()
        .args([
            "cut",
            path.to_str().unwrap(),
            "--point",
            "0,0,0",
            "--normal",
            "1,0,0",
            "--out",
        ])
        .arg(dir.path().join("out"))
        .assert()
        .code(1);
    let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
    assert!(err.contains("watertight"), "{err}");
}

#[test]
fn orient_writes_the_model_resting_on_the_bed_in_its_best_pose() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("oriented.stl");
    let out = cleave()
        .arg("orient")
        .arg(sample())
        .arg("-o")
        .arg(&out_path)
        .arg("--json")
        .assert()
        .success();
    let v = json_of(&out.get_output().stdout);
    let reported = v["overhang_mm2"].as_f64().unwrap();
    assert_eq!(v["rotation"].as_array().unwrap().len(), 3);
    assert_eq!(v["output"], out_path.display().to_string());

    let placed = read_stl(&out_path).unwrap().mesh;
    let b = placed.aabb().unwrap();
    assert!(b.min.z.abs() < 1e-4, "not on the bed: {b:?}");
    assert!(
        b.center().x.abs() < 1e-3 && b.center().y.abs() < 1e-3,
        "not centred: {b:?}"
    );
    let original = read_stl(&sample()).unwrap().mesh;
    assert!(
        (placed.signed_volume() - original.signed_volume()).abs() < 1e-3 * original.signed_volume()
    );
    // The file really prints with the reported overhang when +Z is up.
    let as_written = overhang_area(&placed, DVec3::Z, &OverhangOptions::default());
    assert!(
        (as_written - reported).abs() < 0.01 * reported.max(1.0),
        "{as_written} vs {reported}"
    );

    // A second run does not overwrite the file unless asked to.
    cleave()
        .arg("orient")
        .arg(sample())
        .arg("-o")
        .arg(&out_path)
        .assert()
        .code(1);
    cleave()
        .arg("orient")
        .arg(sample())
        .arg("-o")
        .arg(&out_path)
        .arg("--force")
        .assert()
        .success();
}

#[test]
fn cut_writes_closed_pieces_whose_volumes_add_up() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("pieces");
    let out = cleave()
        .arg("cut")
        .arg(sample())
        .args(["--point", "0,0,50", "--normal", "0.2,-0.1,1", "--out"])
        .arg(&out_dir)
        .arg("--json")
        .assert()
        .success();
    let v = json_of(&out.get_output().stdout);
    let pieces = v["pieces"].as_array().unwrap();
    assert!(pieces.len() >= 2);
    let original = read_stl(&sample()).unwrap().mesh.signed_volume();
    let mut total = 0.0;
    for p in pieces {
        assert_eq!(p["closed"], true);
        let mesh = read_stl(Path::new(p["file"].as_str().unwrap()))
            .unwrap()
            .mesh;
        // Closed after the round trip through f32 STL too.
        check_closed(&mesh).unwrap();
        assert_eq!(mesh.face_count() as u64, p["triangles"].as_u64().unwrap());
        total += p["volume_mm3"].as_f64().unwrap();
    }
    assert!(((total - original) / original).abs() < 1e-6);

    // Existing pieces are kept unless --force.
    cleave()
        .arg("cut")
        .arg(sample())
        .args(["--point", "0,0,50", "--normal", "0,0,1", "--out"])
        .arg(&out_dir)
        .assert()
        .code(1);
}

#[test]
fn bad_usage_exits_2() {
    cleave().assert().code(2);
    cleave().arg("cut").arg(sample()).assert().code(2);
    cleave()
        .arg("cut")
        .arg(sample())
        .args(["--point", "1,2", "--normal", "0,0,1", "--out", "x"])
        .assert()
        .code(2);
    cleave().args(["inspect", "--bogus"]).assert().code(2);
    cleave().arg("--help").assert().success();
}

#[test]
fn negative_coordinates_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    cleave()
        .arg("cut")
        .arg(sample())
        .args(["--point", "-10,0,40", "--normal", "-1,0,0", "--out"])
        .arg(dir.path())
        .assert()
        .success();
}

/// Runs `cleave ARGS`, which must be refused as bad usage; returns the first line.
fn usage_error(args: &[&str]) -> String {
    let out = cleave().args(args).assert().code(2);
    assert!(out.get_output().stdout.is_empty(), "{args:?}");
    let err = String::from_utf8(out.get_output().stderr.clone()).unwrap();
    assert!(!err.contains("panicked"), "{err}");
    // clap's hint for a value that looks like a flag would make `-1` a model path.
    assert!(!err.contains("-- -"), "{args:?}: {err}");
    err.lines().next().unwrap_or_default().to_string()
}

#[test]
fn out_of_range_flags_exit_2_naming_flag_range_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    let model = sample();
    let model = model.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["decompose", "--max-cuts", "100"],
            "--max-cuts must be between 0 and 32 (got 100)",
        ),
        (
            &["decompose", "--max-cuts", "-1"],
            "--max-cuts must be between 0 and 32 (got -1)",
        ),
        (
            &["decompose", "--population", "1"],
            "--population must be between 4 and 10000 (got 1)",
        ),
        (
            &["decompose", "--generations", "100001"],
            "--generations must be between 0 and 100000 (got 100001)",
        ),
        (
            &["decompose", "--seed", "-1"],
            "--seed must be between 0 and 18446744073709551615 (got -1)",
        ),
        (
            &["decompose", "--simplify", "-0.5"],
            "--simplify must be in (0, 1] (got -0.5)",
        ),
        (
            &["decompose", "--simplify", "2"],
            "--simplify must be in (0, 1] (got 2)",
        ),
        (
            &["decompose", "--min-piece", "1.5"],
            "--min-piece must be in [0, 0.5) (got 1.5)",
        ),
        (
            &["decompose", "--critical-angle", "200"],
            "--critical-angle must be strictly between 0 and 90 degrees (got 200)",
        ),
        (
            &["decompose", "--bed-tolerance", "-1"],
            "--bed-tolerance must be between 0 and 10 mm (got -1)",
        ),
        (
            &["decompose", "--overhang-tolerance", "-0.1"],
            "--overhang-tolerance must be between 0 and 1 (got -0.1)",
        ),
        (
            &["decompose", "--build-volume", "250,0,210"],
            "--build-volume must be three lengths, each in (0, 10000] mm (got 250,0,210)",
        ),
        (
            &["decompose", "--jobs", "0"],
            "--jobs must be between 1 and 64 (got 0)",
        ),
        (
            &[
                "apply",
                model,
                "--genome",
                "0.5,0.5,0.5,0.5,0.5",
                "--simplify",
                "0",
            ],
            "--simplify must be in (0, 1] (got 0)",
        ),
        (
            &["inspect", model, "--critical-angle", "90"],
            "--critical-angle must be strictly between 0 and 90 degrees (got 90)",
        ),
        (
            &["watch", "--root", out, "--workers", "0"],
            "--workers must be between 1 and 64 (got 0)",
        ),
        (
            &["print", model, "--port", "/dev/null", "--window", "0"],
            "--window must be between 1 and 64 (got 0)",
        ),
        (
            &["printer", "--port", "/dev/null", "--ok-timeout", "-1"],
            "--ok-timeout must be between 0.1 and 3600 seconds (got -1)",
        ),
    ];
    for (args, message) in cases {
        // Given an --out, the refusal must come before anything is written.
        let with_out: Vec<&str> = match args[0] {
            "decompose" | "apply" => [*args, &["--out", out]].concat(),
            _ => args.to_vec(),
        };
        assert_eq!(
            usage_error(&with_out),
            format!("error: {message}"),
            "{args:?}"
        );
        assert!(!Path::new(out).exists(), "{args:?} wrote {out}");
    }
}

#[test]
fn max_cuts_0_leaves_the_model_uncut_with_every_other_setting_at_its_default() {
    let dir = tempfile::tempdir().unwrap();
    let out = cleave()
        .args(["decompose", "--max-cuts", "0", "--json", "--out"])
        .arg(dir.path())
        .assert()
        .success();
    let v = json_of(&out.get_output().stdout);
    assert_eq!(v["cuts"].as_array().unwrap().len(), 0, "{v}");
    assert_eq!(v["pieces"].as_array().unwrap().len(), 1);
    assert_eq!(v["pareto"].as_array().unwrap().len(), 1);
    // The uncut model is the only candidate: one evaluation, no search.
    assert_eq!(v["evaluations"], 1);
    assert_eq!(v["feasible"], true);
    let piece = dir.path().join("bunny_10pct/pieces/bunny_10pct-01.stl");
    let volume = read_stl(&piece).unwrap().mesh.signed_volume();
    let source = v["source"]["volume_mm3"].as_f64().unwrap();
    assert!(
        (volume - source).abs() < 1e-3 * source,
        "{volume} vs {source}"
    );

    // The flags' defaults are the settings' defaults (and so the daemon's).
    let d = cleave::settings::SearchSettings::default();
    let s = &v["settings"];
    assert_eq!(v["method"], "hybrid");
    assert_eq!(v["seed"], d.seed);
    assert_eq!(s["max_cuts"], 0);
    assert_eq!(s["population"], d.population);
    assert_eq!(s["generations"], d.generations);
    assert_eq!(s["cmaes_seeded"], !d.cmaes_paper);
    assert_eq!(s["search_triangles"], d.search_triangles);
    assert!(s["simplify"].is_null() && d.simplify.is_none());
    assert_eq!(s["critical_angle_deg"], d.critical_angle_deg);
    assert_eq!(s["bed_tolerance_mm"], d.bed_tolerance_mm);
    assert_eq!(s["min_piece_fraction"], d.min_piece_fraction);
    assert_eq!(s["overhang_tolerance"], d.overhang_tolerance);
    assert_eq!(s["label_pieces"], d.label_pieces);
    let volume: Vec<f64> = serde_json::from_value(s["build_volume_mm"].clone()).unwrap();
    assert_eq!(volume, d.build_volume_mm);

    // CMA-ES, which otherwise runs once per cut count from 1, does not cut either.
    let out = cleave()
        .args([
            "decompose",
            "--method",
            "cmaes",
            "--max-cuts",
            "0",
            "--json",
            "--out",
        ])
        .arg(dir.path().join("cmaes"))
        .assert()
        .success();
    let v = json_of(&out.get_output().stdout);
    assert_eq!(v["cuts"].as_array().unwrap().len(), 0, "{v}");
    assert_eq!(v["evaluations"], 1);
}

#[test]
fn apply_help_speaks_of_apply() {
    let out = Command::new(env!("CARGO_BIN_EXE_cleave"))
        .args(["apply", "--help"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    let out_flag = help
        .split("--out <DIR>")
        .nth(1)
        .unwrap_or_default()
        .split("--")
        .next()
        .unwrap_or_default();
    assert!(out_flag.contains("nothing is written"), "{help}");
    assert!(!help.contains("`decompose`"), "{help}");
}
