//! The record against real records written before it had a version, and the README.

use serde_json::Value;

use super::*;
use crate::report::tests::{SLICED_V0, sliced_record};

/// The bundled sample's record as `cleave decompose` wrote it before records had a version.
const UNSLICED_V0: &str = include_str!("../../../tests/fixtures/assembly-v0.json");

/// Its record after `cleave verify` found no slicer, from before records had a version.
const FAILED_V0: &str = include_str!("../../../tests/fixtures/assembly-v0-slicing-failed.json");

/// The README, whose key lists are the documented ones.
const README: &str = include_str!("../../../README.md");

fn parse(text: &str) -> Result<Record, RecordError> {
    Record::parse(text, Path::new("assembly.json"))
}

fn value(text: &str) -> Value {
    serde_json::from_str(text).unwrap()
}

#[test]
fn records_from_before_the_version_read_as_version_1() {
    for text in [UNSLICED_V0, SLICED_V0, FAILED_V0] {
        assert!(value(text).get("format").is_none() && value(text).get("version").is_none());
        let record = parse(text).unwrap();
        assert_eq!(record.source.file, "bunny_10pct.stl");
        assert!(!record.pieces.is_empty());
        assert!(record.pareto.iter().filter(|p| p.chosen).count() == 1);
    }
    assert!(parse(UNSLICED_V0).unwrap().slicing.is_none());
    assert!(matches!(
        parse(SLICED_V0).unwrap().slicing,
        Some(Slicing::Ok(_))
    ));
    assert!(matches!(
        parse(FAILED_V0).unwrap().slicing,
        Some(Slicing::Failed { reason }) if reason.contains("not installed")
    ));
}

#[test]
fn the_writer_gives_the_old_keys_and_values_and_the_format_first() {
    for text in [UNSLICED_V0, SLICED_V0, FAILED_V0] {
        let written = parse(text).unwrap().to_json();
        assert!(
            written.starts_with("{\n  \"format\": \"cleave-assembly\",\n  \"version\": 1,\n"),
            "{}",
            &written[..80]
        );
        let mut new = value(&written);
        let o = new.as_object_mut().unwrap();
        o.shift_remove("format");
        o.shift_remove("version");
        // Same keys, same values, same order as the old writer.
        assert_eq!(
            serde_json::to_string(&new).unwrap(),
            serde_json::to_string(&value(text)).unwrap()
        );
    }
}

#[test]
fn a_record_written_and_read_is_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let mut record = sliced_record(&["gcode/a-plate-1.gcode", "gcode/a-plate-2.gcode"]);
    record.pieces[0].label = None;
    record.pieces[0].label_note = Some("no room \"here\"".into());
    record.pieces[0].rests_on = RestsOn::Surface;
    record.settings.build_volume_mm = None;
    record.write(dir.path()).unwrap();
    let read = Record::read(dir.path()).unwrap();
    assert_eq!(read, record);
    assert_eq!(read.to_json(), record.to_json());
    record.slicing = Some(Slicing::failed("the slicer was killed"));
    record.write(dir.path()).unwrap();
    assert_eq!(Record::read(dir.path()).unwrap(), record);
    record.slicing = None;
    record.write(dir.path()).unwrap();
    assert_eq!(Record::read(dir.path()).unwrap(), record);
    assert!(
        !std::fs::read_to_string(dir.path().join(RECORD_FILE))
            .unwrap()
            .contains("slicing")
    );
}

#[test]
fn another_format_or_a_newer_version_is_refused() {
    let with = |format: Value, version: Value| {
        let mut v = value(UNSLICED_V0);
        let o = v.as_object_mut().unwrap();
        o.insert("format".into(), format);
        o.insert("version".into(), version);
        parse(&v.to_string())
    };
    assert!(with("cleave-assembly".into(), 1.into()).is_ok());
    let err = with("cleave-settings".into(), 1.into()).unwrap_err();
    assert!(matches!(&err, RecordError::Format { found, .. } if found == "cleave-settings"));
    let err = with("cleave-assembly".into(), 2.into()).unwrap_err();
    assert!(matches!(err, RecordError::Version { found: 2, .. }));
    assert!(err.to_string().contains("reads up to version 1"), "{err}");
    assert!(matches!(
        with("cleave-assembly".into(), "1".into()),
        Err(RecordError::Malformed { .. })
    ));
    assert!(matches!(parse("{}"), Err(RecordError::Malformed { .. })));
    assert!(matches!(
        parse("not json"),
        Err(RecordError::Malformed { .. })
    ));
    let err = Record::read(Path::new("/nonexistent/result")).unwrap_err();
    assert!(matches!(err, RecordError::Io { what: "read", .. }));
}

#[test]
fn prints_are_the_plates_or_else_the_pieces() {
    let mut record = sliced_record(&["gcode/a-plate-1.gcode"]);
    assert_eq!(record.prints(), ["gcode/a-plate-1.gcode"]);
    let Some(Slicing::Ok(s)) = &mut record.slicing else {
        unreachable!()
    };
    s.plates.clear();
    let pieces: Vec<String> = s.pieces.iter().map(|p| p.gcode.clone()).collect();
    assert!(pieces.len() > 1);
    assert_eq!(record.prints(), pieces);
    record.slicing = Some(Slicing::failed("x"));
    assert!(record.prints().is_empty());
    record.slicing = None;
    assert!(record.prints().is_empty());
}

/// The fenced block after `marker` in the README.
fn readme_block(marker: &str) -> &'static str {
    let at = README
        .find(marker)
        .unwrap_or_else(|| panic!("the README has no {marker:?}"));
    let start = README[at..]
        .find("```text\n")
        .expect("a text block after the marker")
        + at
        + 8;
    let end = README[start..].find("```").expect("a closed block") + start;
    &README[start..end]
}

/// `a.{b, c[].{d}}, e` as the paths `a.b`, `a.c[].d`, `e`.
fn expand(list: &str) -> Vec<String> {
    fn items(s: &str) -> Vec<&str> {
        let (mut depth, mut start, mut out) = (0, 0, Vec::new());
        for (i, c) in s.char_indices() {
            match c {
                '{' => depth += 1,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    out.push(s[start..i].trim());
                    start = i + 1;
                }
                _ => {}
            }
        }
        out.push(s[start..].trim());
        out.into_iter().filter(|s| !s.is_empty()).collect()
    }
    let mut paths = Vec::new();
    for item in items(list) {
        match item.find(".{") {
            Some(dot) => {
                assert!(item.ends_with('}'), "{item}");
                let (head, inner) = (&item[..dot], &item[dot + 2..item.len() - 1]);
                paths.extend(expand(inner).into_iter().map(|p| format!("{head}.{p}")));
            }
            None => paths.push(item.to_owned()),
        }
    }
    paths
}

/// Whether `path` (`a.b[].c`) names a key of `v`; under a list, of some item of it.
fn has(v: &Value, path: &str) -> bool {
    let Some((key, rest)) = path.split_once('.') else {
        return v.get(path.trim_end_matches("[]")).is_some();
    };
    match key.strip_suffix("[]") {
        Some(list) => v[list]
            .as_array()
            .is_some_and(|items| items.iter().any(|item| has(item, rest))),
        None => v.get(key).is_some_and(|inner| has(inner, rest)),
    }
}

#[test]
fn every_key_the_readme_documents_is_written() {
    let mut record = parse(SLICED_V0).unwrap();
    // Written before the search chose its own size and the front was re-scored on
    // the full mesh: a record written now has both figures.
    record.settings.search_triangles = Some(8000);
    record.source.scout_triangles = Some(3000);
    for p in &mut record.pareto {
        p.search_overhang_mm2 = Some(p.overhang_mm2);
    }
    // Written before connectors: a record written now has them.
    record.settings.connectors = Some(crate::connectors::ConnectorOptions {
        diameter_mm: Some(5.0),
        ..Default::default()
    });
    let pin = "pins/pin-5.0x15.0mm-x1.stl".to_owned();
    record.connectors = vec![super::ConnectorRecord {
        id: 1,
        cut: 1,
        pieces: [1, 2],
        position: [0.0; 3],
        axis: [0.0, 0.0, 1.0],
        diameter_mm: 5.0,
        depth_mm: [7.5, 7.5],
        clearance_mm: 0.15,
        pin: pin.clone(),
    }];
    record.pins = vec![super::PinRecord {
        file: pin.clone(),
        count: 1,
        diameter_mm: 5.0,
        length_mm: 15.0,
    }];
    record.joints = vec![super::JointRecord {
        cut: 1,
        pieces: [1, 2],
        area_mm2: 400.0,
        connectors: 1,
    }];
    record.steps[1].pins = vec![super::StepPins {
        count: 1,
        diameter_mm: 5.0,
        pin,
        into: 1,
        cut: 1,
    }];
    if let Some(Slicing::Ok(s)) = &mut record.slicing {
        s.plates[0].pins = 1;
    }
    let sliced = value(&record.to_json());
    let keys = expand(readme_block("<!-- record keys -->"));
    assert!(keys.len() > 80, "{} keys", keys.len());
    for key in &keys {
        assert!(
            has(&sliced, key),
            "the README documents {key}, the record has none"
        );
    }
    let failed = value(&parse(FAILED_V0).unwrap().to_json());
    let keys = expand(readme_block("<!-- record keys when slicing failed -->"));
    assert_eq!(keys, ["slicing.status", "slicing.reason"]);
    for key in &keys {
        assert!(has(&failed, key), "{key}");
    }
    // The check itself can fail.
    assert!(!has(&sliced, "pieces[].no_such_key"));
    assert!(!has(&sliced, "source.overhang_mm2.no_such_key"));
}

#[test]
fn slicing_figures_are_numbered_from_1_and_rounded_as_before() {
    use crate::slicer::GcodeStats;
    use crate::slicer::{PieceGcode, PlateGcode, Sliced};
    let stats = |filament_mm: f64, support_mm: f64, time_s: Option<f64>| GcodeStats {
        filament_mm,
        support_mm,
        time_s,
        ..GcodeStats::default()
    };
    let sliced = Sliced {
        slicer: "PrusaSlicer-2.5.0".into(),
        profile: Some("p/x.ini".into()),
        pieces: vec![
            PieceGcode {
                file: "gcode/m-01.gcode".into(),
                stats: stats(1234.56789, 0.0, Some(725.4)),
                with_support: Some(stats(1250.0, 23.4567, Some(800.0))),
            },
            PieceGcode {
                file: "gcode/m-02.gcode".into(),
                stats: stats(2000.004, 0.0, None),
                with_support: Some(stats(2010.0, 11.1111, None)),
            },
        ],
        plates: vec![PlateGcode {
            file: "gcode/m-plate-1.gcode".into(),
            pieces: vec![0, 1],
            pins: 0,
            stats: stats(3234.5678, 0.0, Some(7300.6)),
        }],
        original: Some(stats(9876.54321, 3456.789, Some(29927.4))),
        original_as_given: Some(stats(9000.0, 500.0, None)),
        wall_s: 167.3749,
    };
    let written = serde_json::to_value(Slicing::from(&sliced)).unwrap();
    let expected = serde_json::json!({
        "status": "ok", "slicer": "PrusaSlicer-2.5.0", "profile": "p/x.ini", "wall_s": 167.37,
        "pieces": [
            {"piece": 1, "gcode": "gcode/m-01.gcode", "filament_mm": 1234.57, "filament_cm3": 2.969,
             "time_s": 725.0, "support_cm3": 0.056},
            {"piece": 2, "gcode": "gcode/m-02.gcode", "filament_mm": 2000.0, "filament_cm3": 4.811,
             "time_s": null, "support_cm3": 0.027},
        ],
        "plates": [{"plate": 1, "gcode": "gcode/m-plate-1.gcode", "pieces": [1, 2],
                    "filament_mm": 3234.57, "filament_cm3": 7.78, "time_s": 7301.0}],
        "original": {"filament_mm": 9876.54, "filament_cm3": 23.756, "time_s": 29927.0,
                     "support_cm3": 8.315},
        "support": {"support_before_cm3": 8.315, "support_as_given_cm3": 1.203,
                    "support_after_cm3": 0.083, "saving_cm3": 8.231, "saving_pct": 99.0,
                    "filament_before_cm3": 23.756, "filament_after_cm3": 7.78,
                    "time_before_s": 29927.0, "time_after_s": 725.0},
    });
    assert_eq!(
        serde_json::to_string(&written).unwrap(),
        serde_json::to_string(&expected).unwrap()
    );
}
