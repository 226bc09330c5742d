use std::io::Write;

use glam::{DMat3, DVec3};

use super::*;
use crate::mesh::Mesh;

/// A package holding `model` as its model part (and the usual relationships).
fn package(model: &str) -> Vec<u8> {
    package_with(&[("3D/3dmodel.model", model.as_bytes())], true)
}

fn package_with(parts: &[(&str, &[u8])], rels: bool) -> Vec<u8> {
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let deflated = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    if rels {
        zip.start_file("_rels/.rels", deflated).unwrap();
        write!(
            zip,
            "<Relationships xmlns=\"http://schemas.openxmlformats.org/package/2006/relationships\">\
             <Relationship Target=\"/3D/3dmodel.model\" Id=\"r\" Type=\"{MODEL_REL_TYPE}\"/>\
             </Relationships>"
        )
        .unwrap();
    }
    for (name, bytes) in parts {
        zip.start_file(*name, deflated).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap().into_inner()
}

const TETRA: &str = r#"<mesh><vertices>
  <vertex x="0" y="0" z="0"/><vertex x="10" y="0" z="0"/>
  <vertex x="0" y="10" z="0"/><vertex x="0" y="0" z="10"/>
 </vertices><triangles>
  <triangle v1="0" v2="2" v3="1"/><triangle v1="0" v2="1" v3="3"/>
  <triangle v1="0" v2="3" v3="2"/><triangle v1="1" v2="2" v3="3"/>
 </triangles></mesh>"#;

fn model(unit: &str, resources: &str, build: &str) -> String {
    format!(
        "<?xml version=\"1.0\"?><model unit=\"{unit}\" xmlns=\"{CORE_NS}\">\
         <resources>{resources}</resources><build>{build}</build></model>"
    )
}

fn read(bytes: &[u8]) -> Result<Vec<Item>, ThreeMfError> {
    read_items(bytes, &Limits::default())
}

fn volume(item: &Item) -> f64 {
    Mesh::new(item.vertices.clone(), item.faces.clone())
        .unwrap()
        .signed_volume()
}

#[test]
fn units_scale_to_millimetres() {
    for (unit, mm) in [
        ("millimeter", 1.0),
        ("micron", 0.001),
        ("centimeter", 10.0),
        ("inch", 25.4),
        ("meter", 1000.0),
    ] {
        let bytes = package(&model(
            unit,
            &format!("<object id=\"1\" type=\"model\">{TETRA}</object>"),
            "<item objectid=\"1\"/>",
        ));
        let items = read(&bytes).unwrap();
        assert_eq!(items.len(), 1);
        let expected = 1000.0 / 6.0 * mm * mm * mm;
        assert!(
            (volume(&items[0]) - expected).abs() < expected * 1e-12,
            "{unit}"
        );
        assert_eq!(items[0].name, "object 1");
    }
}

#[test]
fn components_and_items_are_placed_by_their_transforms() {
    // Object 2 holds object 1 twice: as it is, and moved 20 mm along x; the item
    // moves the whole 5 mm up and mirrors it in y, which must not turn it inside out.
    let resources = format!(
        "<object id=\"1\" type=\"model\">{TETRA}</object>\
         <object id=\"2\" type=\"model\" name=\"pair\"><components>\
          <component objectid=\"1\"/>\
          <component objectid=\"1\" transform=\"1 0 0 0 1 0 0 0 1 20 0 0\"/>\
         </components></object>"
    );
    let bytes = package(&model(
        "millimeter",
        &resources,
        "<item objectid=\"2\" transform=\"1 0 0 0 -1 0 0 0 1 0 0 5\"/>",
    ));
    let items = read(&bytes).unwrap();
    let item = &items[0];
    assert_eq!(item.name, "pair");
    assert_eq!(item.faces.len(), 8);
    assert!((volume(item) - 2.0 * 1000.0 / 6.0).abs() < 1e-9);
    let max_x = item.vertices.iter().map(|v| v.x).fold(f64::MIN, f64::max);
    let min_y = item.vertices.iter().map(|v| v.y).fold(f64::MAX, f64::min);
    let min_z = item.vertices.iter().map(|v| v.z).fold(f64::MAX, f64::min);
    assert_eq!((max_x, min_y, min_z), (30.0, -10.0, 5.0));
}

#[test]
fn a_component_in_another_part_is_read_from_there() {
    // As Bambu Studio and OrcaSlicer write projects: the mesh in its own part.
    let object = model(
        "millimeter",
        &format!("<object id=\"7\" type=\"model\">{TETRA}</object>"),
        "",
    );
    let root = format!(
        "<?xml version=\"1.0\"?><model unit=\"millimeter\" xmlns=\"{CORE_NS}\" \
         xmlns:p=\"http://schemas.microsoft.com/3dmanufacturing/production/2015/06\">\
         <resources><object id=\"1\" type=\"model\"><components>\
         <component p:path=\"/3D/Objects/object_1.model\" objectid=\"7\"/>\
         </components></object></resources><build><item objectid=\"1\"/></build></model>"
    );
    let bytes = package_with(
        &[
            ("3D/3dmodel.model", root.as_bytes()),
            ("3D/Objects/object_1.model", object.as_bytes()),
        ],
        true,
    );
    let items = read(&bytes).unwrap();
    assert_eq!(items[0].faces.len(), 4);
}

#[test]
fn written_packages_read_back_exactly() {
    let cube = crate::mesh::cuboid(DVec3::ZERO, DVec3::new(10.0, 20.0, 30.0));
    let mut bytes = std::io::Cursor::new(Vec::new());
    let quarter = DMat3::from_cols(DVec3::Y, -DVec3::X, DVec3::Z);
    write_3mf(
        &mut bytes,
        &[
            Placed {
                name: "a & <b>",
                mesh: &cube,
                rotation: DMat3::IDENTITY,
                translation: DVec3::ZERO,
            },
            Placed {
                name: "turned",
                mesh: &cube,
                rotation: quarter,
                translation: DVec3::new(100.0, 0.0, 0.0),
            },
        ],
    )
    .unwrap();
    let items = read(bytes.get_ref()).unwrap();
    assert_eq!(items.len(), 2);
    assert_eq!(items[0].name, "a & <b>");
    assert_eq!(items[0].vertices, cube.vertices());
    assert_eq!(items[0].faces, cube.faces());
    let turned: Vec<DVec3> = cube
        .vertices()
        .iter()
        .map(|v| DVec3::new(100.0 - v.y, v.x, v.z))
        .collect();
    assert_eq!(items[1].vertices, turned);
    assert!((volume(&items[1]) - 6000.0).abs() < 1e-9);
}

#[test]
fn items_apart_are_models_of_their_own_and_items_touching_one() {
    let cube = |x: f64| {
        let m = crate::mesh::cuboid(DVec3::new(x, 0.0, 0.0), DVec3::new(x + 10.0, 10.0, 10.0));
        Item {
            name: format!("at {x}"),
            vertices: m.vertices().to_vec(),
            faces: m.faces().to_vec(),
        }
    };
    let apart = group_items(vec![cube(0.0), cube(30.0), cube(60.0)]);
    assert_eq!(apart.len(), 3);
    // The first touches the second, which touches the fourth; the third stands apart.
    let grouped = group_items(vec![cube(0.0), cube(10.0), cube(50.0), cube(20.0)]);
    let names: Vec<&str> = grouped.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["at 0", "at 50"]);
    assert_eq!(grouped[0].faces.len(), 36);
    assert_eq!(grouped[0].vertices.len(), 24);
    assert!(grouped[0].faces.iter().flatten().all(|&v| v < 24));
}

/// The error `read` gives for `bytes`, as a user reads it.
fn error(bytes: &[u8]) -> String {
    let e = read(bytes).unwrap_err().to_string();
    assert_eq!(e.lines().count(), 1, "{e}");
    e
}

#[test]
fn broken_packages_say_what_is_wrong_in_one_line() {
    let object = format!("<object id=\"1\" type=\"model\">{TETRA}</object>");
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (
            b"solid x\nendsolid x\n".to_vec(),
            "not a 3MF file: it is not a zip archive",
        ),
        (
            package_with(&[("3D/other.model", b"<model/>")], false),
            "no model part 3D/3dmodel.model",
        ),
        (
            package("<model><resources><object id=\"1\">"),
            "not valid XML",
        ),
        (
            package("<model><resources></oops></model>"),
            "not valid XML",
        ),
        (package("<resources/>"), "no <model> element"),
        (
            package(&model("millimeter", &object, "<item objectid=\"9\"/>")),
            "has no object 9",
        ),
        (
            package(&model("millimeter", &object, "")),
            "places no object on its build plate",
        ),
        (
            package(&model("furlong", &object, "<item objectid=\"1\"/>")),
            "unknown unit \"furlong\"",
        ),
        (
            package(&model(
                "millimeter",
                &object.replace("x=\"10\"", "x=\"NaN\""),
                "<item objectid=\"1\"/>",
            )),
            "vertex 1 of object 1 has no finite x",
        ),
        (
            package(&model(
                "millimeter",
                &object.replace("v3=\"3\"", "v3=\"4\""),
                "<item objectid=\"1\"/>",
            )),
            "refers to a vertex it does not have (4 vertices)",
        ),
        (
            package(&model(
                "millimeter",
                &object,
                "<item objectid=\"1\" transform=\"1 0 0\"/>",
            )),
            "bad transform \"1 0 0\"",
        ),
        (
            package(&model(
                "millimeter",
                "<object id=\"1\"><components><component objectid=\"2\"/></components></object>\
                 <object id=\"2\"><components><component objectid=\"1\"/></components></object>",
                "<item objectid=\"1\"/>",
            )),
            "contains itself through its components",
        ),
        (
            package(&model(
                "millimeter",
                &format!("{object}{object}"),
                "<item objectid=\"1\"/>",
            )),
            "object 1 is defined twice",
        ),
    ];
    for (bytes, words) in cases {
        let e = error(&bytes);
        assert!(e.contains(words), "wanted {words:?} in: {e}");
    }
}

#[test]
fn a_part_that_inflates_past_the_limit_is_refused() {
    let limits = Limits {
        max_part_bytes: 1 << 20,
        max_triangles: 1000,
    };
    // Four megabytes of spaces inside the model: a few kilobytes deflated.
    let padded = model(
        "millimeter",
        &format!(
            "<object id=\"1\" type=\"model\">{TETRA}</object>{}",
            " ".repeat(4 << 20)
        ),
        "<item objectid=\"1\"/>",
    );
    let bytes = package(&padded);
    assert!(bytes.len() < 64 << 10, "{}", bytes.len());
    let e = read_items(&bytes, &limits).unwrap_err();
    assert!(matches!(e, ThreeMfError::PartTooLarge { .. }), "{e}");
    assert_eq!(
        e.to_string(),
        "3D/3dmodel.model inflates to more than 1 MB, more than cleave unpacks from one part"
    );
    // A package that lies about the size: the bytes are counted as they inflate.
    let mut lying = bytes.clone();
    let headers: Vec<usize> = find_all(&bytes, b"PK\x01\x02")
        .chain(find_all(&bytes, b"PK\x03\x04"))
        .collect();
    for at in headers {
        let size_at = if lying[at + 2] == 1 { at + 24 } else { at + 22 };
        let size = u32::from_le_bytes(lying[size_at..size_at + 4].try_into().unwrap());
        if size > 1 << 20 {
            lying[size_at..size_at + 4].copy_from_slice(&1000u32.to_le_bytes());
        }
    }
    let e = read_items(&lying, &limits).unwrap_err();
    assert!(
        matches!(
            e,
            ThreeMfError::PartTooLarge { .. }
                | ThreeMfError::Unpack { .. }
                | ThreeMfError::Xml { .. }
        ),
        "{e}"
    );
    // Components that repeat each other: the triangles are counted as they are placed.
    let mut resources = format!("<object id=\"1\" type=\"model\">{TETRA}</object>");
    for k in 2..=12 {
        resources.push_str(&format!(
            "<object id=\"{k}\"><components>{}</components></object>",
            format!("<component objectid=\"{}\"/>", k - 1).repeat(10)
        ));
    }
    let bomb = package(&model("millimeter", &resources, "<item objectid=\"12\"/>"));
    let e = read(&bomb).unwrap_err();
    assert!(matches!(e, ThreeMfError::TooManyTriangles { .. }), "{e}");
}

fn find_all<'a>(haystack: &'a [u8], needle: &'a [u8]) -> impl Iterator<Item = usize> + 'a {
    haystack
        .windows(needle.len())
        .enumerate()
        .filter(move |(_, w)| *w == needle)
        .map(|(k, _)| k)
}
