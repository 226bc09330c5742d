use std::path::Path;

use assert_cmd::Command;
use cleave::decompose::{DecomposeConfig, apply_genome};
use cleave::mesh::{Mesh, check_closed, read_stl};
use cleave::printability::{OverhangOptions, overhang_area};
use cleave::report::{Record, RestsOn, write_result};
use cleave::search::genome_from_genes;
use glam::DVec3;
use serde_json::Value;

use crate::browser::{check_page, chromium};
use crate::slicer::prusa_slicer;
use crate::util::{sample, solid};

/// Three cuts through the sample: pieces with one, two and three cut faces.
const THREE_CUTS: &str = "0.5,0.5,0.45,0,0, 0.5,0.3,0.5,0.5,0, 0.65,0.5,0.5,0,0.5";

fn cleave() -> Command {
    Command::cargo_bin("cleave").unwrap()
}

fn record(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("assembly.json")).unwrap()).unwrap()
}

#[test]
fn the_sample_sheet_loads_in_a_real_browser_with_every_picture() {
    let Some(browser) = chromium() else { return };
    let dir = tempfile::tempdir().unwrap();
    cleave()
        .arg("decompose")
        .arg("--out")
        .arg(dir.path())
        .assert()
        .success();
    let result = dir.path().join("bunny_10pct");
    let v = record(&result);
    // Every picture the record names is there, and the sheet names each one.
    let html = std::fs::read_to_string(result.join("assembly.html")).unwrap();
    let mut pictures = vec![
        v["pictures"]["model"].clone(),
        v["pictures"]["exploded"].clone(),
    ];
    pictures.extend(
        v["pieces"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["picture"].clone()),
    );
    for p in &pictures {
        let p = p.as_str().unwrap();
        let bytes = std::fs::read(result.join(p)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{p} is not a PNG");
        assert!(
            html.contains(&format!("src=\"{p}\"")),
            "the sheet does not show {p}"
        );
    }
    let page = check_page(&browser, &result.join("assembly.html")).unwrap();
    assert!(
        page.is_clean(),
        "{:?} {:?} {:?}",
        page.console_errors,
        page.failed_loads,
        page.broken_images
    );
    assert!(page.screenshot_png.starts_with(b"\x89PNG"));
    let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("sample-assembly-sheet.png");
    std::fs::write(&shot, &page.screenshot_png).unwrap();
    eprintln!("screenshot: {}", shot.display());
}

#[test]
fn steps_join_every_piece_once_across_shared_cut_faces() {
    let dir = tempfile::tempdir().unwrap();
    cleave()
        .arg("apply")
        .arg(sample())
        .args(["--genome", THREE_CUTS, "--out"])
        .arg(dir.path())
        .assert()
        .success();
    let v = record(&dir.path().join("bunny_10pct"));
    let pieces = v["pieces"].as_array().unwrap();
    assert!(pieces.len() >= 4, "{} pieces", pieces.len());
    let steps = v["steps"].as_array().unwrap();
    assert_eq!(steps.len(), pieces.len());
    let mut placed: Vec<u64> = Vec::new();
    for (k, s) in steps.iter().enumerate() {
        let piece = s["piece"].as_u64().unwrap();
        assert!(!placed.contains(&piece), "piece {piece} placed twice");
        let mates = &pieces[piece as usize - 1]["mates"];
        let joins = s["joins"].as_array().unwrap();
        // The first step starts the assembly; every later one joins what is built.
        assert_eq!(joins.is_empty(), k == 0, "step {}", k + 1);
        for j in joins {
            assert!(placed.contains(&j["piece"].as_u64().unwrap()));
            assert!(
                mates.as_array().unwrap().contains(j),
                "{j} is not a mate of {piece}"
            );
        }
        placed.push(piece);
    }
}

/// Every piece, engraved and plain, cut by the same genome.
fn labelled_and_plain(
    model: &Mesh,
    genes: &[f64],
) -> (
    cleave::decompose::Decomposition,
    cleave::decompose::Decomposition,
) {
    let genome = genome_from_genes(genes);
    let mut config = DecomposeConfig {
        fidelity: cleave::decompose::Fidelity::Ratio(1.0),
        ..DecomposeConfig::default()
    };
    let labelled = apply_genome(model, &genome, &config).unwrap();
    config.label_pieces = false;
    let plain = apply_genome(model, &genome, &config).unwrap();
    (labelled, plain)
}

#[test]
fn engraved_numbers_keep_pieces_closed_and_take_only_their_recess() {
    let sample = cleave::mesh::into_solid(read_stl(&sample()).unwrap().mesh).unwrap();
    let genes: Vec<f64> = THREE_CUTS
        .split(',')
        .map(|g| g.trim().parse().unwrap())
        .collect();
    let mut cases = vec![("sample", sample, genes)];
    // A model with holes: its cut faces are rings.
    if let Some(fertility) = solid("decimated/fertility_10pct.stl") {
        cases.push((
            "fertility",
            fertility,
            vec![0.5, 0.5, 0.5, 0.47, 0.95, 0.5, 0.5, 0.3, 0.0, 0.0],
        ));
    }
    for (name, model, genes) in cases {
        let (labelled, plain) = labelled_and_plain(&model, &genes);
        assert_eq!(labelled.pieces.len(), plain.pieces.len());
        let mut engraved = 0;
        for (i, (l, p)) in labelled.pieces.iter().zip(&plain.pieces).enumerate() {
            check_closed(&l.placed).unwrap_or_else(|e| panic!("{name} piece {}: {e}", i + 1));
            let removed = p.volume_mm3 - l.volume_mm3;
            match &l.label {
                Some(label) => {
                    engraved += 1;
                    assert_eq!(label.text, (i + 1).to_string());
                    let recess = label.recess_mm3;
                    assert!(
                        recess > 0.0 && (removed - recess).abs() <= 1e-6 * p.volume_mm3,
                        "{name} {i}: {removed} vs {recess}"
                    );
                    // The recess is as deep as asked, and no more than the glyph box.
                    let box_volume = label.height_mm
                        * label.height_mm
                        * cleave::label::glyph::text_width(&label.text)
                        * label.depth_mm;
                    assert!(recess <= box_volume, "{name} {i}: {recess} > {box_volume}");
                    assert!(
                        l.overhang_mm2 >= p.overhang_mm2 - 1e-9,
                        "a recess cannot remove overhang"
                    );
                }
                None => {
                    assert!(
                        l.label_note.is_some(),
                        "{name} piece {}: no label and no reason",
                        i + 1
                    );
                    assert_eq!(removed, 0.0);
                }
            }
        }
        assert!(
            engraved >= labelled.pieces.len() / 2,
            "{name}: only {engraved} of {} engraved",
            labelled.pieces.len()
        );
    }
}

/// The fixtures the record keeps its keys and values against: what `cleave decompose`
/// and `cleave verify` wrote for the bundled sample before records had a version.
fn fixture(name: &str) -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Every key path in the order the text has them.
fn key_order(v: &Value, at: &str, out: &mut Vec<String>) {
    match v {
        Value::Object(o) => {
            for (k, v) in o {
                out.push(format!("{at}.{k}"));
                key_order(v, &format!("{at}.{k}"), out);
            }
        }
        Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                key_order(v, &format!("{at}[{i}]"), out);
            }
        }
        _ => {}
    }
}

/// Key paths in the order the text has them, list items as `[]`, each once.
fn shape(v: &Value) -> Vec<String> {
    let mut all = Vec::new();
    key_order(v, "", &mut all);
    let mut out: Vec<String> = Vec::new();
    for k in all {
        let mut k = k;
        while let (Some(a), Some(b)) = (k.find('['), k.find(']')) {
            if b < a {
                break;
            }
            k.replace_range(a..=b, "<>");
        }
        let k = k.replace("<>", "[]");
        if !out.contains(&k) {
            out.push(k);
        }
    }
    out
}

#[test]
fn the_sample_record_keeps_the_keys_it_had_before_it_had_a_version() {
    // Values changed on purpose since (the front is scored on the full mesh and the
    // choice polished there); the keys a reader relies on stay, in their order, with
    // the search mesh's figure added. The old settings, so `simplify` is written.
    let dir = tempfile::tempdir().unwrap();
    cleave()
        .arg("decompose")
        .args([
            "--method",
            "moga",
            "--generations",
            "10",
            "--population",
            "16",
        ])
        .args(["--simplify", "0.1", "--out"])
        .arg(dir.path())
        .assert()
        .success();
    let result = dir.path().join("bunny_10pct");
    let written = record(&result);
    assert_eq!(written["format"], "cleave-assembly");
    assert_eq!(written["version"], 1);
    // Added since: the keys themselves and everything under them.
    let added = [
        ".format",
        ".version",
        ".pareto[].search_overhang_mm2",
        ".settings.connectors",
        ".steps[].pins",
        ".connectors",
        ".pins",
        ".joints",
        ".slicing.plates[].pins",
    ];
    let is_added = |k: &str| {
        added.iter().any(|a| {
            k == *a
                || k.strip_prefix(a)
                    .is_some_and(|rest| rest.starts_with(['.', '[']))
        })
    };
    let same = |old: Value, new: &Value| {
        let new: Vec<String> = shape(new).into_iter().filter(|k| !is_added(k)).collect();
        assert_eq!(shape(&old), new);
    };
    same(fixture("assembly-v0.json"), &written);
    let Some(_) = prusa_slicer() else { return };
    cleave().arg("verify").arg(&result).assert().success();
    same(fixture("assembly-v0-sliced.json"), &record(&result));
}

#[test]
fn each_engraved_piece_records_the_overhang_of_its_engraved_mesh() {
    let model = cleave::mesh::into_solid(read_stl(&sample()).unwrap().mesh).unwrap();
    let genes: Vec<f64> = THREE_CUTS
        .split(',')
        .map(|g| g.trim().parse().unwrap())
        .collect();
    let (labelled, plain) = labelled_and_plain(&model, &genes);
    let dir = tempfile::tempdir().unwrap();
    let config = DecomposeConfig {
        fidelity: cleave::decompose::Fidelity::Ratio(1.0),
        ..DecomposeConfig::default()
    };
    let result = write_result(dir.path(), "m", &sample(), &labelled, &config, false).unwrap();
    let record = Record::read(&result).unwrap();
    let opts = OverhangOptions::default()
        .with_critical_angle_deg(record.settings.critical_angle_deg)
        .with_bed_tolerance_mm(record.settings.bed_tolerance_mm);
    let mut on_the_bed = 0;
    for ((p, engraved), before) in record
        .pieces
        .iter()
        .zip(&labelled.pieces)
        .zip(&plain.pieces)
    {
        let Some(label) = &p.label else { continue };
        // The file in the result is the engraved piece (its recess is a few mm³)...
        let file = read_stl(&result.join(&p.file)).unwrap().mesh;
        assert!(
            (file.signed_volume() - p.volume_mm3).abs() < 0.01,
            "piece {}: its file holds {} mm³, the record says {}",
            p.id,
            file.signed_volume(),
            p.volume_mm3
        );
        // ...and its overhang, measured afresh, is the recorded one. (Measured on the
        // double-precision mesh the file was written from: single precision tips faces
        // the pose search left right at the critical angle, about 1 mm² on the sample.)
        let fresh = overhang_area(&engraved.placed, DVec3::Z, &opts);
        assert!(
            (fresh - p.overhang_mm2).abs() <= 1e-4,
            "piece {}: recorded {} mm², its mesh has {fresh} mm²",
            p.id,
            p.overhang_mm2
        );
        // A number in the face that rests on the bed has a ceiling over the bed.
        if p.rests_on == RestsOn::Cut(label.cut) {
            on_the_bed += 1;
            assert!(
                p.overhang_mm2 > before.overhang_mm2 + 0.1,
                "piece {}: engraved in its bed face, {} mm² against {} mm² plain",
                p.id,
                p.overhang_mm2,
                before.overhang_mm2
            );
        }
    }
    assert!(on_the_bed > 0, "no number went into a bed face");
    let total: f64 = record.pieces.iter().map(|p| p.overhang_mm2).sum();
    assert!((total - record.overhang_mm2).abs() < 1e-3);
}
