//! Models that are almost solids, as downloaded models are: holes, a missing cap,
//! corners a hair apart. They are repaired as slicers do, the repair is reported, and
//! the pieces come out closed.

use std::path::Path;

use assert_cmd::Command;
use cleave::mesh::{Mesh, check_closed, read_stl, topology, write_stl};
use glam::DVec3;
use serde_json::Value;

use crate::util::{cuboid, sample};

/// A quick search; no numbers or holes, so the pieces' volumes add up exactly.
const QUICK: [&str; 11] = [
    "--method",
    "moga",
    "--generations",
    "5",
    "--population",
    "12",
    "--search-triangles",
    "3000",
    "--no-labels",
    "--connectors",
    "none",
];

/// A closed box from the origin to `size`, wound outward.
fn boxed(size: DVec3) -> Mesh {
    cuboid(DVec3::ZERO, size)
}

/// `mesh` without the faces `drop` picks.
fn without(mesh: &Mesh, drop: impl Fn(usize, [DVec3; 3]) -> bool) -> Mesh {
    let (v, f, _) = mesh.clone().into_parts();
    let kept: Vec<[u32; 3]> = f
        .iter()
        .enumerate()
        .filter(|(i, t)| !drop(*i, t.map(|k| v[k as usize])))
        .map(|(_, t)| *t)
        .collect();
    Mesh::new(v, kept).unwrap()
}

/// Decomposes `file` into `out`; the record.
fn decompose(file: &Path, out: &Path) -> Value {
    Command::cargo_bin("cleave")
        .unwrap()
        .arg("decompose")
        .arg(file)
        .args(QUICK)
        .arg("--out")
        .arg(out)
        .assert()
        .success();
    let stem = file.file_stem().unwrap().to_string_lossy().into_owned();
    let dir = out.join(&stem);
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("assembly.json")).unwrap()).unwrap();
    // Every piece is a closed, outward solid, and together they hold the repaired
    // volume.
    let mut volume = 0.0;
    for p in record["pieces"].as_array().unwrap() {
        let piece = read_stl(&dir.join(p["file"].as_str().unwrap()))
            .unwrap()
            .mesh;
        check_closed(&piece).unwrap_or_else(|e| panic!("{}: {e}", p["file"]));
        assert!(piece.signed_volume() > 0.0);
        volume += piece.signed_volume();
    }
    let source = record["source"]["volume_mm3"].as_f64().unwrap();
    // 1e-5: a cap over a loop that is far from flat can fold a little where the
    // loop's outline crosses itself seen from its plane, and the cut meets that fold.
    assert!(
        (volume - source).abs() < source * 1e-5,
        "pieces {volume} of {source} mm³"
    );
    record
}

#[test]
fn a_sample_with_small_holes_is_repaired_reported_and_cut_into_closed_pieces() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = read_stl(&sample()).unwrap().mesh;
    // Three faces far apart gone: three small holes, as exporters leave them.
    let n = mesh.face_count();
    let holed = without(&mesh, |i, _| i == 10 || i == n / 2 || i == n - 10);
    assert_eq!(topology(&holed).boundary_edges, 9);
    let file = dir.path().join("holed.stl");
    write_stl(&file, &holed).unwrap();

    // Refused as before with --no-repair.
    let refused = Command::cargo_bin("cleave")
        .unwrap()
        .arg("decompose")
        .arg(&file)
        .args(QUICK)
        .arg("--no-repair")
        .arg("--out")
        .arg(dir.path().join("refused"))
        .assert()
        .failure();
    let stderr = String::from_utf8_lossy(&refused.get_output().stderr).into_owned();
    assert!(stderr.contains("not watertight (9 open"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");

    let record = decompose(&file, &dir.path().join("out"));
    let repair = &record["source"]["repair"];
    assert_eq!(repair["holes_filled"], 3, "{repair}");
    assert_eq!(repair["shells"], 1, "{repair}");
    let filled = repair["filled_area_mm2"].as_f64().unwrap();
    let removed: f64 = {
        let (v, f, _) = mesh.into_parts();
        [10, n / 2, n - 10]
            .iter()
            .map(|&i| {
                let [a, b, c] = f[i].map(|k| v[k as usize]);
                (b - a).cross(c - a).length() / 2.0
            })
            .sum()
    };
    assert!(
        (filled - removed).abs() < 1e-2,
        "filled {filled}, removed {removed}"
    );
    let sheet = std::fs::read_to_string(dir.path().join("out/holed/assembly.html")).unwrap();
    assert!(
        sheet.contains("Repaired") && sheet.contains("3 holes closed"),
        "the sheet says so"
    );
}

#[test]
fn a_box_without_its_lid_is_closed_by_a_cap_of_the_lids_area() {
    let dir = tempfile::tempdir().unwrap();
    let cube = boxed(DVec3::new(40.0, 30.0, 20.0));
    let open = without(&cube, |_, t| t.iter().all(|p| p.z == 20.0));
    let file = dir.path().join("box.stl");
    write_stl(&file, &open).unwrap();
    let record = decompose(&file, &dir.path().join("out"));
    let repair = &record["source"]["repair"];
    assert_eq!(repair["holes_filled"], 1, "{repair}");
    assert_eq!(repair["filled_area_mm2"], 1200.0, "{repair}");
    assert_eq!(record["source"]["volume_mm3"], 24000.0);
}

#[test]
fn a_clean_model_records_no_repair() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("cube.stl");
    write_stl(&file, &boxed(DVec3::splat(20.0))).unwrap();
    let record = decompose(&file, &dir.path().join("out"));
    assert!(
        record["source"].get("repair").is_none(),
        "{}",
        record["source"]
    );
}

#[test]
fn inspect_shows_what_repair_would_do() {
    let dir = tempfile::tempdir().unwrap();
    let cube = boxed(DVec3::new(40.0, 30.0, 20.0));
    let file = dir.path().join("box.stl");
    write_stl(&file, &without(&cube, |_, t| t.iter().all(|p| p.z == 20.0))).unwrap();
    let out = Command::cargo_bin("cleave")
        .unwrap()
        .args(["inspect", "--json"])
        .arg(&file)
        .assert()
        .success();
    let v: Value = serde_json::from_slice(&out.get_output().stdout).unwrap();
    assert_eq!(v["closed"], false);
    assert_eq!(v["repair"]["holes_filled"], 1, "{v}");
    assert_eq!(v["repair"]["volume_mm3"], 24000.0, "{v}");
    assert!(
        v["best_pose"].is_object(),
        "the pose of the repaired solid: {v}"
    );
}

#[test]
fn the_sample_without_its_base_is_closed_again_as_the_original_bunny_was() {
    // The Stanford bunny as scanned has holes in its base; the sample is the closed
    // version. Taking the base away again gives the kind of file a scan or a download
    // is: a large, uneven hole.
    let dir = tempfile::tempdir().unwrap();
    let mesh = read_stl(&sample()).unwrap().mesh;
    let bottom = mesh.aabb().unwrap().min.z;
    let open = without(&mesh, |_, t| t.iter().all(|p| p.z < bottom + 1.5));
    let t = topology(&open);
    assert!(t.boundary_edges > 20, "{t:?}");
    let file = dir.path().join("baseless.stl");
    write_stl(&file, &open).unwrap();
    let record = decompose(&file, &dir.path().join("out"));
    let repair = &record["source"]["repair"];
    assert!(repair["holes_filled"].as_u64().unwrap() >= 1, "{repair}");
    assert!(
        repair["filled_area_mm2"].as_f64().unwrap() > 0.0,
        "{repair}"
    );
    // Flat at the bottom: a little volume lost, never much.
    let volume = record["source"]["volume_mm3"].as_f64().unwrap();
    let original = mesh.signed_volume();
    assert!(
        (volume - original).abs() < original * 0.02,
        "repaired {volume} mm³, original {original} mm³"
    );
}

#[test]
fn shells_that_overlap_are_refused_and_shells_apart_are_one_model() {
    let dir = tempfile::tempdir().unwrap();
    let shells = |offset: DVec3| {
        let a = boxed(DVec3::new(20.0, 20.0, 20.0));
        let (v, f, _) = boxed(DVec3::new(10.0, 10.0, 30.0)).into_parts();
        let (mut all_v, mut all_f, _) = a.into_parts();
        let base = all_v.len() as u32;
        all_v.extend(v.iter().map(|&p| p + offset));
        all_f.extend(f.iter().map(|t| t.map(|k| k + base)));
        Mesh::new(all_v, all_f).unwrap()
    };
    // A post stuck through the box: two solids sharing room.
    let file = dir.path().join("stuck.stl");
    write_stl(&file, &shells(DVec3::new(5.0, 5.0, -5.0))).unwrap();
    let run = Command::cargo_bin("cleave")
        .unwrap()
        .arg("decompose")
        .arg(&file)
        .args(QUICK)
        .arg("--out")
        .arg(dir.path().join("out"))
        .assert()
        .code(1);
    let stderr = String::from_utf8_lossy(&run.get_output().stderr).into_owned();
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("shells 1 and 2 of the model overlap: they need a boolean union"),
        "{stderr}"
    );
    // The post beside the box: one model of two shells, cut and whole.
    let file = dir.path().join("beside.stl");
    write_stl(&file, &shells(DVec3::new(30.0, 0.0, 0.0))).unwrap();
    let record = decompose(&file, &dir.path().join("out"));
    assert_eq!(record["source"]["volume_mm3"].as_f64().unwrap(), 11000.0);
}
