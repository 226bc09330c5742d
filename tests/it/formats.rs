//! Models as 3MF and OBJ: the same triangles, volume and result as the STL, written by
//! cleave and by independent writers; the 3MF project every result holds, opened and
//! sliced by the real PrusaSlicer; broken files refused in one line.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::Path;
use std::process::Command as Process;

use assert_cmd::Command;
use cleave::input::{Format, read_surface};
use cleave::mesh::threemf::{Placed, write_3mf};
use cleave::mesh::{Mesh, read_stl};
use glam::{DMat3, DVec3};
use serde_json::Value;

use crate::slicer::prusa_slicer;
use crate::util::{all_shared_stls, cuboid, sample, shared_meshes};

/// A quick search, fixed seed: the same model must give the same result.
const QUICK: [&str; 11] = [
    "--method",
    "moga",
    "--generations",
    "4",
    "--population",
    "12",
    "--search-triangles",
    "2000",
    "--seed",
    "7",
    "--no-labels",
];

fn write_3mf_file(path: &Path, mesh: &Mesh) {
    let mut file = std::fs::File::create(path).unwrap();
    write_3mf(&mut file, &[placed("model", mesh)]).unwrap();
}

/// OBJ text written here, by hand: a writer independent of cleave's readers.
fn write_obj_file(path: &Path, mesh: &Mesh) {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    writeln!(out, "# written by the test").unwrap();
    for v in mesh.vertices() {
        writeln!(out, "v {} {} {}", v.x, v.y, v.z).unwrap();
    }
    for [a, b, c] in mesh.faces() {
        writeln!(out, "f {} {} {}", a + 1, b + 1, c + 1).unwrap();
    }
}

/// Every triangle by its corners' coordinates, each turned to start at its smallest
/// corner (the winding kept), so meshes indexed differently compare equal.
fn triangles(mesh: &Mesh, shift: DVec3) -> BTreeSet<[[u64; 3]; 3]> {
    let key = |v: DVec3| (v - shift).to_array().map(f64::to_bits);
    mesh.faces()
        .iter()
        .map(|f| {
            let t = f.map(|k| key(mesh.vertices()[k as usize]));
            let first = (0..3).min_by_key(|&i| t[i]).unwrap();
            [t[first], t[(first + 1) % 3], t[(first + 2) % 3]]
        })
        .collect()
}

fn surface(path: &Path) -> cleave::input::Surface {
    let bytes = std::fs::read(path).unwrap();
    read_surface(&bytes, &path.file_name().unwrap().to_string_lossy())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn every_shared_mesh_reads_the_same_as_3mf_and_obj() {
    let dir = tempfile::tempdir().unwrap();
    for stl in all_shared_stls() {
        let mesh = read_stl(&stl).unwrap().mesh;
        let stem = stl.file_stem().unwrap().to_string_lossy().into_owned();
        let threemf = dir.path().join(format!("{stem}.3mf"));
        let obj = dir.path().join(format!("{stem}.obj"));
        write_3mf_file(&threemf, &mesh);
        write_obj_file(&obj, &mesh);
        for (path, format) in [(&threemf, Format::ThreeMf), (&obj, Format::Obj)] {
            let read = surface(path);
            assert_eq!(read.format, format);
            assert_eq!(read.mesh.face_count(), mesh.face_count(), "{stem}");
            assert_eq!(
                triangles(&read.mesh, DVec3::ZERO),
                triangles(&mesh, DVec3::ZERO),
                "{}",
                path.display()
            );
            assert_eq!(read.mesh.signed_volume(), mesh.signed_volume(), "{stem}");
        }
    }
}

#[test]
fn a_3mf_written_by_prusaslicer_reads_as_the_stl() {
    let (Some(_), Some(shared)) = (prusa_slicer(), shared_meshes()) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for rel in [
        "decimated/bunny_10pct.stl",
        "synthetic/torus.stl",
        "synthetic/jack.stl",
    ] {
        let stl = shared.join(rel);
        let out = dir.path().join("exported.3mf");
        let status = Process::new("prusa-slicer")
            .args(["--export-3mf", "--dont-arrange", "-o"])
            .arg(&out)
            .arg(&stl)
            .output()
            .unwrap();
        assert!(status.status.success(), "{rel}: {status:?}");
        let mesh = read_stl(&stl).unwrap().mesh;
        let read = surface(&out);
        assert_eq!(read.mesh.face_count(), mesh.face_count(), "{rel}");
        // PrusaSlicer keeps the corners as 32-bit floats and may move the object as a
        // whole: the same triangles up to that move, within a float's rounding.
        let (a, b) = (read.mesh.aabb().unwrap(), mesh.aabb().unwrap());
        let tolerance = 1e-5 * b.diagonal();
        assert!(
            (a.size() - b.size()).abs().max_element() < tolerance,
            "{rel}"
        );
        let shift = a.min - b.min;
        let mut theirs: Vec<DVec3> = read.mesh.vertices().iter().map(|&v| v - shift).collect();
        let mut ours: Vec<DVec3> = mesh.vertices().to_vec();
        let order = |v: &DVec3, w: &DVec3| v.to_array().partial_cmp(&w.to_array()).unwrap();
        theirs.sort_by(order);
        ours.sort_by(order);
        assert_eq!(theirs.len(), ours.len(), "{rel}");
        let worst = theirs
            .iter()
            .zip(&ours)
            .map(|(t, o)| (*t - *o).length())
            .fold(0.0, f64::max);
        assert!(worst < tolerance, "{rel}: corners differ by {worst} mm");
        let (v, w) = (read.mesh.signed_volume(), mesh.signed_volume());
        assert!((v - w).abs() < 1e-5 * w, "{rel}: {v} vs {w}");
    }
}

fn decompose(model: &Path, out: &Path) -> Value {
    let run = Command::cargo_bin("cleave")
        .unwrap()
        .arg("decompose")
        .arg(model)
        .args(QUICK)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}: {}",
        model.display(),
        String::from_utf8_lossy(&run.stderr)
    );
    let stem = model.file_stem().unwrap().to_string_lossy().into_owned();
    serde_json::from_str(&std::fs::read_to_string(out.join(stem).join("assembly.json")).unwrap())
        .unwrap()
}

#[test]
fn the_sample_as_3mf_and_obj_gives_the_stl_result() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = read_stl(&sample()).unwrap().mesh;
    let threemf = dir.path().join("m3.3mf");
    let obj = dir.path().join("mo.obj");
    write_3mf_file(&threemf, &mesh);
    write_obj_file(&obj, &mesh);
    let stl = dir.path().join("ms.stl");
    std::fs::copy(sample(), &stl).unwrap();
    let records: Vec<Value> = [&stl, &threemf, &obj]
        .iter()
        .map(|m| decompose(m, &dir.path().join("out")))
        .collect();
    for r in &records[1..] {
        assert_eq!(r["cuts"], records[0]["cuts"]);
        assert_eq!(r["objective"], records[0]["objective"]);
        assert_eq!(
            r["source"]["volume_mm3"],
            records[0]["source"]["volume_mm3"]
        );
        assert_eq!(
            r["pieces"].as_array().unwrap().len(),
            records[0]["pieces"].as_array().unwrap().len()
        );
    }
}

/// `prusa-slicer --info`'s sections: one per object, with its facts.
fn prusa_info(file: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let out = Process::new("prusa-slicer")
        .arg("--info")
        .arg(file)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    // Each object's section starts with the file's name in brackets; PrusaSlicer's
    // log lines (also on stdout) start with a bracketed time.
    let header = format!("[{}]", file.file_name().unwrap().to_string_lossy());
    let mut sections = Vec::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        if line == header {
            sections.push(std::collections::HashMap::new());
        } else if let (Some(s), Some((k, v))) = (sections.last_mut(), line.split_once('=')) {
            s.insert(k.trim().to_owned(), v.trim().to_owned());
        }
    }
    sections
}

#[test]
fn the_sample_s_3mf_project_opens_and_slices_in_prusaslicer() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    Command::cargo_bin("cleave")
        .unwrap()
        .arg("decompose")
        .args(QUICK)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let result = out.join("bunny_10pct");
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(result.join("assembly.json")).unwrap())
            .unwrap();
    let pieces = record["pieces"].as_array().unwrap();
    let pins: u64 = record["pins"]
        .as_array()
        .map_or(0, |p| p.iter().map(|p| p["count"].as_u64().unwrap()).sum());
    assert!(
        pins > 0,
        "the default connectors make pins: {}",
        record["pins"]
    );
    let project = result.join("bunny_10pct.3mf");

    // cleave's reader: every piece and pin, each placed and whole.
    let bytes = std::fs::read(&project).unwrap();
    let items = cleave::mesh::threemf::read_items(&bytes, &Default::default()).unwrap();
    assert_eq!(items.len() as u64, pieces.len() as u64 + pins);
    for (i, p) in pieces.iter().enumerate() {
        let name = format!("bunny_10pct-{:02}", i + 1);
        let item = items
            .iter()
            .find(|it| it.name == name)
            .unwrap_or_else(|| panic!("{name}"));
        let piece = read_stl(&result.join(p["file"].as_str().unwrap()))
            .unwrap()
            .mesh;
        let placed = Mesh::new(item.vertices.clone(), item.faces.clone()).unwrap();
        assert!(
            (placed.signed_volume() - piece.signed_volume()).abs() < 1e-6 * piece.signed_volume()
        );
        assert!(
            placed.aabb().unwrap().min.z.abs() < 1e-9,
            "{name} rests on the bed"
        );
    }

    let Some(_) = prusa_slicer() else { return };
    let info = prusa_info(&project);
    assert_eq!(info.len() as u64, pieces.len() as u64 + pins, "{info:?}");
    assert!(
        info.iter()
            .all(|s| s.get("manifold").map(String::as_str) == Some("yes")),
        "{info:?}"
    );
    let gcode = dir.path().join("project.gcode");
    let sliced = Process::new("prusa-slicer")
        .args(["--export-gcode", "--gcode-label-objects", "-o"])
        .arg(&gcode)
        .arg(&project)
        .output()
        .unwrap();
    assert!(sliced.status.success(), "{sliced:?}");
    let text = std::fs::read_to_string(&gcode).unwrap();
    let objects: BTreeSet<&str> = text
        .lines()
        .filter_map(|l| l.strip_prefix("; printing object "))
        .map(|l| l.split(" id:").next().unwrap())
        .collect();
    assert_eq!(
        objects.len() as u64,
        pieces.len() as u64 + pins,
        "{objects:?}"
    );
}

/// `cleave decompose FILE`'s failure: one line on stderr, naming the file.
fn refused(file: &Path) -> String {
    let run = Command::cargo_bin("cleave")
        .unwrap()
        .arg("decompose")
        .arg(file)
        .args(QUICK)
        .arg("--out")
        .arg(file.with_extension("out"))
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1), "{}: {run:?}", file.display());
    let stderr = String::from_utf8_lossy(&run.stderr).trim().to_owned();
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        stderr.contains(&*file.file_name().unwrap().to_string_lossy()),
        "{stderr}"
    );
    stderr
}

fn zip_of(parts: &[(&str, &[u8])]) -> Vec<u8> {
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in parts {
        zip.start_file(*name, options).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap().into_inner()
}

#[test]
fn broken_3mf_and_obj_files_are_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let ns = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02";
    let tetra = "<mesh><vertices><vertex x=\"0\" y=\"0\" z=\"0\"/><vertex x=\"9\" y=\"0\" z=\"0\"/>\
        <vertex x=\"0\" y=\"9\" z=\"0\"/><vertex x=\"0\" y=\"0\" z=\"9\"/></vertices><triangles>\
        <triangle v1=\"0\" v2=\"2\" v3=\"1\"/><triangle v1=\"0\" v2=\"1\" v3=\"3\"/>\
        <triangle v1=\"0\" v2=\"3\" v3=\"2\"/><triangle v1=\"1\" v2=\"2\" v3=\"3\"/></triangles></mesh>";
    let model = |resources: &str, build: &str| {
        format!(
            "<model unit=\"millimeter\" xmlns=\"{ns}\"><resources>{resources}</resources><build>{build}</build></model>"
        )
    };
    let good = model(
        &format!("<object id=\"1\">{tetra}</object>"),
        "<item objectid=\"1\"/>",
    );
    // A part that says it inflates to 3 GB: refused before a byte is inflated.
    let mut bomb = zip_of(&[("3D/3dmodel.model", good.as_bytes())]);
    patch_sizes(&mut bomb, 3_000_000_000);
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "text.3mf",
            b"this is not a zip\n".to_vec(),
            "not a 3MF file: it is not a zip archive",
        ),
        (
            "empty.3mf",
            Vec::new(),
            "not a 3MF file: it is not a zip archive",
        ),
        (
            "nomodel.3mf",
            zip_of(&[("readme.txt", b"hi")]),
            "has no model part 3D/3dmodel.model",
        ),
        (
            "badxml.3mf",
            zip_of(&[("3D/3dmodel.model", b"<model><resources><object id=\"1\">")]),
            "not valid XML",
        ),
        (
            "missing.3mf",
            zip_of(&[(
                "3D/3dmodel.model",
                model(
                    &format!("<object id=\"1\">{tetra}</object>"),
                    "<item objectid=\"4\"/>",
                )
                .as_bytes(),
            )]),
            "has no object 4",
        ),
        ("bomb.3mf", bomb, "inflates to more than 2048 MB"),
        (
            "badindex.obj",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n".to_vec(),
            "line 4: a face refers to vertex 7, but the file defines 3",
        ),
        (
            "nofaces.obj",
            b"v 0 0 0\nv 1 0 0\nl 1 2\n".to_vec(),
            "no faces",
        ),
        (
            // What made tobj 4.0.5 panic, found by fuzzing.
            "relative.obj",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 6/-3 -2 -1\n".to_vec(),
            "line 4: a face refers to vertex 6",
        ),
        (
            "nan.obj",
            b"v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n".to_vec(),
            "line 2: \"nan\" is not a finite number",
        ),
    ];
    for (name, bytes, words) in cases {
        let file = dir.path().join(name);
        std::fs::write(&file, bytes).unwrap();
        let e = refused(&file);
        assert!(e.contains(words), "{name}: wanted {words:?} in: {e}");
    }
}

/// Sets the uncompressed size of every entry in a zip's headers to `size`.
fn patch_sizes(zip: &mut [u8], size: u32) {
    let mut at = 0;
    while at + 30 < zip.len() {
        let offset = match &zip[at..at + 4] {
            b"PK\x03\x04" => Some(22),
            b"PK\x01\x02" => Some(24),
            _ => None,
        };
        if let Some(offset) = offset {
            zip[at + offset..at + offset + 4].copy_from_slice(&size.to_le_bytes());
        }
        at += 1;
    }
}

/// Two boxes, as separate objects of one 3MF, 15 mm apart.
fn two_boxes(path: &Path) {
    let a = cuboid(DVec3::ZERO, DVec3::new(20.0, 20.0, 30.0));
    let b = cuboid(DVec3::new(35.0, 0.0, 0.0), DVec3::new(55.0, 20.0, 10.0));
    let mut file = std::fs::File::create(path).unwrap();
    write_3mf(&mut file, &[placed("tower", &a), placed("slab", &b)]).unwrap();
}

/// Two tetrahedra in opposite corners of one 10 mm box: placed together (their
/// bounding boxes are the same), yet apart.
fn two_corners(path: &Path) {
    let s = 10.0;
    let near = Mesh::new(
        vec![DVec3::ZERO, DVec3::X * s, DVec3::Y * s, DVec3::Z * s],
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    )
    .unwrap();
    let far = Mesh::new(
        vec![
            DVec3::splat(s),
            DVec3::new(0.0, s, s),
            DVec3::new(s, 0.0, s),
            DVec3::new(s, s, 0.0),
        ],
        vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]],
    )
    .unwrap();
    assert!(near.signed_volume() > 0.0 && far.signed_volume() > 0.0);
    let mut file = std::fs::File::create(path).unwrap();
    write_3mf(&mut file, &[placed("near", &near), placed("far", &far)]).unwrap();
}

fn placed<'a>(name: &'a str, mesh: &'a Mesh) -> Placed<'a> {
    Placed {
        name,
        mesh,
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    }
}

#[test]
fn a_3mf_of_objects_apart_gives_one_result_each_and_objects_together_one() {
    let dir = tempfile::tempdir().unwrap();
    let apart = dir.path().join("apart.3mf");
    let touching = dir.path().join("touching.3mf");
    two_boxes(&apart);
    two_corners(&touching);
    let out = dir.path().join("out");
    for model in [&apart, &touching] {
        Command::cargo_bin("cleave")
            .unwrap()
            .arg("decompose")
            .arg(model)
            .args(QUICK)
            .arg("--out")
            .arg(&out)
            .assert()
            .success();
    }
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["apart-slab", "apart-tower", "touching"]);
    let volume = |name: &str| -> f64 {
        let record: Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(name).join("assembly.json")).unwrap(),
        )
        .unwrap();
        record["source"]["volume_mm3"].as_f64().unwrap()
    };
    assert!((volume("apart-tower") - 12000.0).abs() < 1e-6);
    assert!((volume("apart-slab") - 4000.0).abs() < 1e-6);
    let together = volume("touching");
    assert!((together - 2000.0 / 6.0).abs() < 1e-3, "{together}");
}
