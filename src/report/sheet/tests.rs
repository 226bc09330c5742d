//! The sheet against a hand-made record.

use serde_json::json;

use super::*;
use crate::report::Slicing;

fn fixture() -> Record {
    serde_json::from_value(json!({
        "source": {"file": "bunny.stl", "triangles": 69664, "volume_mm3": 123456.7,
                   "overhang_mm2": {"as_given": 5000.1, "best_pose": 2772.3}, "search_triangles": 6966},
        "method": "cmaes", "seed": 1,
        "settings": {"max_cuts": 6, "cmaes_seeded": true, "population": 50, "generations": 50, "simplify": 0.1,
                     "critical_angle_deg": 45.0, "bed_tolerance_mm": 0.2, "min_piece_fraction": 0.02,
                     "build_volume_mm": [250.0, 210.0, 210.0], "overhang_tolerance": 0.05,
                     "label_pieces": true},
        "evaluations": 12000, "wall_s": 3.2,
        "cuts": [{"point": [1.0, 2.0, 3.0], "normal": [0.0, 0.0, 1.0]},
                 {"point": [1.0, 2.0, 30.0], "normal": [0.0, 1.0, 0.0]}],
        "pieces": [
            {"id": 1, "file": "bunny_piece_01.stl", "colour": "#4e79a7", "triangles": 40000,
             "volume_mm3": 80000.0, "overhang_mm2": 10.5, "size_mm": [80.1, 60.2, 50.3],
             "up": [0.0, 0.0, 1.0], "tilt_deg": 12.5, "rests_on": {"cut": 1},
             "to_model": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
             "mates": [{"piece": 2, "cut": 1}],
             "label": {"text": "1", "cut": 1, "height_mm": 6.0, "depth_mm": 0.4, "recess_mm3": 1.5},
             "label_note": null, "picture": "pictures/piece_01.png"},
            {"id": 2, "file": "bunny_piece_02.stl", "colour": "#f28e2b", "triangles": 20000,
             "volume_mm3": 38000.0, "overhang_mm2": 60.2, "size_mm": [70.0, 40.0, 30.0],
             "up": [0.0, 1.0, 0.0], "tilt_deg": 90.0, "rests_on": "surface",
             "to_model": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
             "mates": [{"piece": 1, "cut": 1}, {"piece": 3, "cut": 2}],
             "label": {"text": "2", "cut": 2, "height_mm": 6.5, "depth_mm": 0.4, "recess_mm3": 1.7},
             "label_note": null, "picture": "pictures/piece_02.png"},
            {"id": 3, "file": "bunny_piece_03.stl", "colour": "#e15759", "triangles": 9000,
             "volume_mm3": 5456.7, "overhang_mm2": 11.0, "size_mm": [20.0, 15.5, 12.25],
             "up": [0.0, 0.0, 1.0], "tilt_deg": 0.0, "rests_on": {"cut": 2},
             "to_model": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
             "mates": [{"piece": 2, "cut": 2}],
             "label": null, "label_note": "cut face too small for a legible number",
             "picture": "pictures/piece_03.png"}
        ],
        "steps": [{"step": 1, "piece": 1, "joins": []},
                  {"step": 2, "piece": 2, "joins": [{"piece": 1, "cut": 1}]},
                  {"step": 3, "piece": 3, "joins": [{"piece": 2, "cut": 2}]}],
        "pareto": [{"cuts": 0, "overhang_mm2": 2772.3, "feasible": true, "chosen": false, "genome": []},
                   {"cuts": 1, "overhang_mm2": 410.0, "feasible": true, "chosen": false, "genome": [0.5, 0.5, 0.5, 0.5, 0.5]},
                   {"cuts": 2, "overhang_mm2": 81.7, "feasible": true, "chosen": true, "genome": []},
                   {"cuts": 3, "overhang_mm2": 40.0, "feasible": false, "chosen": false, "genome": []}],
        "pictures": {"model": "pictures/model.png", "exploded": "pictures/exploded.png"},
        "overhang_mm2": 81.7, "feasible": true, "reduction": 0.97
    }))
    .unwrap()
}

/// The `<svg>…</svg>` part of a page.
fn svg(html: &str) -> &str {
    let start = html.find("<svg").expect("an svg");
    let end = html[start..].find("</svg>").expect("a closed svg") + start;
    &html[start..end]
}

#[test]
fn fixture_renders_every_section() {
    let html = assembly_html(&fixture());
    assert!(html.starts_with("<!DOCTYPE html>"));
    for needle in [
        "<html lang=\"en\">",
        "<meta charset=\"utf-8\">",
        "<title>Assembly sheet — bunny.stl</title>",
        "@page { size: A4; margin: 12mm }",
        "print-color-adjust: exact",
        "id=\"summary\"",
        "id=\"pictures\"",
        "id=\"pieces\"",
        "id=\"cards\"",
        "id=\"steps\"",
        "id=\"pareto\"",
        "<footer>",
        "2,772.3 mm² → 81.7 mm²",
        "97.0%",
        "12,000",
        "3.2 s",
        "80.1 × 60.2 × 50.3",
        "80.0",
        "5.46",
        "cut 1 face",
        "model surface",
        "piece 1 across cut 1, piece 3 across cut 2",
        "engraved ‘1’ on cut 1 face, 6 mm high",
        "6.5 mm high",
        "cut face too small for a legible number",
        "src=\"pictures/model.png\"",
        "src=\"pictures/exploded.png\"",
        "Join <span class=\"swatch\" style=\"background:#f28e2b\"></span>piece 2 to piece 1 along cut 1.",
        "250.0 × 210.0 × 210.0",
        "label_pieces:</dt><dd>true",
    ] {
        assert!(html.contains(needle), "missing {needle:?}");
    }
    assert!(!html.contains("class=\"warning\""));
    assert!(!html.contains("<script"));
}

#[test]
fn every_img_has_alt_and_size() {
    let html = assembly_html(&fixture());
    let imgs: Vec<&str> = html
        .split("<img ")
        .skip(1)
        .map(|s| &s[..s.find('>').unwrap()])
        .collect();
    assert_eq!(imgs.len(), 2 + 3);
    for img in imgs {
        assert!(img.contains("alt=\"") && !img.contains("alt=\"\""), "{img}");
        assert!(img.contains("width=\"800\" height=\"800\""), "{img}");
    }
}

#[test]
fn every_piece_picture_is_an_img_src() {
    let record = fixture();
    let html = assembly_html(&record);
    for p in &record.pieces {
        let src = format!("<img src=\"{}\"", p.picture);
        assert!(html.contains(&src), "missing {src}");
    }
}

#[test]
fn strings_from_the_record_are_escaped() {
    let mut record = fixture();
    let nasty = "a<b&\"c\".stl";
    record.source.file = nasty.into();
    record.pieces[0].file = nasty.into();
    record.pieces[2].label_note = Some("face < 6 mm & 'thin'".into());
    record.pieces[1].colour = "red;background:url(http://x/y.png)".into();
    record.pieces[0].picture = "pictures/p\"1.png".into();
    record.pieces[1].label.as_mut().unwrap().text = "<2>".into();
    record.slicing = Some(Slicing::Ok(crate::report::SlicedRecord {
        slicer: "<s>".into(),
        profile: Some("a&b.ini".into()),
        wall_s: 1.0,
        pieces: Vec::new(),
        plates: Vec::new(),
        original: None,
        support: None,
    }));
    let html = assembly_html(&record);
    assert!(!html.contains(nasty));
    assert!(html.contains("a&lt;b&amp;&quot;c&quot;.stl"));
    assert!(html.contains("engraved ‘&lt;2&gt;’"));
    assert!(html.contains("Sliced by &lt;s&gt; with the profile <span class=\"file\">a&amp;b.ini"));
    assert!(html.contains("face &lt; 6 mm &amp; &#39;thin&#39;"));
    assert!(!html.contains("url(http"));
    assert!(html.contains("src=\"pictures/p&quot;1.png\""));
}

#[test]
fn pictures_outside_the_folder_are_not_linked() {
    let mut record = fixture();
    record.pictures.model = "https://example.com/x.png".into();
    record.pictures.exploded = "/etc/x.png".into();
    record.pieces[0].picture = "pictures/piece #1.png".into();
    let html = assembly_html(&record);
    assert!(!html.contains("example.com"));
    assert!(!html.contains("/etc/x.png"));
    assert!(html.contains("src=\"pictures/piece%20%231.png\""));
}

#[test]
fn an_empty_record_renders_with_dashes() {
    let mut record = fixture();
    record.pieces.clear();
    record.steps.clear();
    record.pareto.clear();
    record.settings.build_volume_mm = None;
    let html = assembly_html(&record);
    assert!(html.contains("<tr><td colspan=\"8\">—</td></tr>"));
    assert!(html.contains("<h2>Assembly</h2>\n<p>—</p>"));
    assert!(html.contains("<h2>Cuts versus overhang</h2>\n<p>—</p>"));
    assert!(html.contains("build_volume_mm:</dt><dd>—"));
    assert!(html.ends_with("</html>\n"));
}

#[test]
fn a_piece_without_a_number_or_a_reason_shows_a_dash() {
    let mut record = fixture();
    record.pieces[2].label_note = None;
    let html = assembly_html(&record);
    assert!(
        html.contains("<td>piece 2 across cut 2</td><td>—</td></tr>"),
        "{html}"
    );
}

#[test]
fn an_infeasible_result_shows_a_warning() {
    let mut record = fixture();
    record.feasible = false;
    let html = assembly_html(&record);
    assert!(html.contains("<div class=\"warning\""));
    assert!(html.contains("<dt>All pieces printable</dt><dd>no</dd>"));
}

#[test]
fn the_chosen_pareto_point_is_marked() {
    let html = assembly_html(&fixture());
    let svg = svg(&html);
    assert_eq!(svg.matches("class=\"point chosen\"").count(), 1);
    assert_eq!(svg.matches("class=\"point").count(), 4);
    assert!(svg.contains("chosen: 2 cuts, 81.7 mm²"));
    // The infeasible point is hollow.
    assert!(svg.contains("fill=\"none\" stroke=\"#999\""));
    assert!(svg.contains(">number of cuts<") && svg.contains(">overhang (mm²)<"));
}

#[test]
fn one_step_item_per_step() {
    let record = fixture();
    let html = assembly_html(&record);
    assert_eq!(
        html.matches("<li class=\"step\"").count(),
        record.steps.len()
    );
    assert!(html.contains("<li class=\"step\" value=\"1\">Start with"));
}

#[test]
fn a_join_to_several_pieces_names_them_all() {
    let mut record = fixture();
    record.steps[2].joins = serde_json::from_value(json!(
        [{"piece": 2, "cut": 2}, {"piece": 1, "cut": 3}, {"piece": 4, "cut": 5}]
    ))
    .unwrap();
    let html = assembly_html(&record);
    assert!(html.contains(
        "piece 3 to piece 2 along cut 2 (and to piece 1 along cut 3, and to piece 4 along cut 5)."
    ));
}

#[test]
fn a_step_with_pins_says_which_to_press_first_and_glued_joints_are_named() {
    let mut record = fixture();
    record.steps[1].pins = serde_json::from_value(json!(
        [{"count": 2, "diameter_mm": 5.0, "pin": "pins/pin-5.0x15.0mm-x2.stl", "into": 1, "cut": 1}]
    ))
    .unwrap();
    record.pins = serde_json::from_value(json!(
        [{"file": "pins/pin-5.0x15.0mm-x2.stl", "count": 2, "diameter_mm": 5.0, "length_mm": 15.0}]
    ))
    .unwrap();
    record.joints = serde_json::from_value(json!(
        [{"cut": 1, "pieces": [1, 2], "area_mm2": 800.0, "connectors": 2},
         {"cut": 2, "pieces": [2, 3], "area_mm2": 40.0, "connectors": 0}]
    ))
    .unwrap();
    let html = assembly_html(&record);
    assert!(
        html.contains("Press 2 pins of 5.0 mm into piece 1, then join "),
        "{html}"
    );
    assert!(html.contains("pin-5.0x15.0mm-x2.stl"));
    assert!(html.contains("Pins too tight? Raise <code>clearance_mm</code>"));
    assert!(html.contains("glue only: pieces 2 and 3 along cut 2."));
    // Without connectors, none of it.
    let plain = assembly_html(&fixture());
    assert!(!plain.contains("Press ") && !plain.contains("glue only"));
}
