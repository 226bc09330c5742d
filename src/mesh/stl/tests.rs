use super::*;
use std::io;

use glam::DVec3;

use crate::mesh::trimesh::tests::cuboid;
use crate::mesh::{Mesh, topology};
use proptest::prelude::*;

type Tri = [[f32; 3]; 3];

/// A unit tetrahedron, outward wound.
const TETRA: [Tri; 4] = [
    [[0., 0., 0.], [0., 1., 0.], [1., 0., 0.]],
    [[0., 0., 0.], [1., 0., 0.], [0., 0., 1.]],
    [[0., 0., 0.], [0., 0., 1.], [0., 1., 0.]],
    [[1., 0., 0.], [0., 1., 0.], [0., 0., 1.]],
];

fn binary(header: &[u8], tris: &[Tri]) -> Vec<u8> {
    let mut out = vec![0u8; HEADER_BYTES];
    out[..header.len()].copy_from_slice(header);
    out.extend((tris.len() as u32).to_le_bytes());
    for t in tris {
        out.extend([0u8; 12]);
        out.extend(t.iter().flatten().flat_map(|x| x.to_le_bytes()));
        out.extend([0u8; 2]);
    }
    out
}

fn ascii(first_line: &str, tris: &[Tri]) -> String {
    let mut s = format!("{first_line}\n");
    for t in tris {
        s += "  facet normal 0 0 0\n    outer loop\n";
        for v in t {
            s += &format!("      vertex {} {} {}\n", v[0], v[1], v[2]);
        }
        s += "    endloop\n  endfacet\n";
    }
    s + "endsolid\n"
}

fn kind(bytes: impl AsRef<[u8]>) -> StlErrorKind {
    parse_stl(bytes.as_ref()).expect_err("should not parse")
}

fn cube() -> Mesh {
    cuboid(DVec3::new(0.1, -0.2, 0.3), DVec3::new(1.7, 2.9, 33.3))
}

fn assert_same_geometry(a: &Mesh, b: &Mesh) {
    assert_eq!(a.face_count(), b.face_count());
    assert_eq!(a.vertices().len(), b.vertices().len());
    for f in 0..a.face_count() {
        for (p, q) in a.triangle(f).into_iter().zip(b.triangle(f)) {
            assert!((p - q).length() <= 1e-6 * p.length().max(1.0), "{p} vs {q}");
        }
    }
}

#[test]
fn round_trip_through_bytes() {
    let m = cube();
    let mut bytes = Vec::new();
    write_stl_to(&mut bytes, &m).unwrap();
    assert_eq!(bytes.len(), PREFIX_BYTES + RECORD_BYTES * 12);
    assert!(!bytes.starts_with(b"solid"));
    let back = parse_stl(&bytes).unwrap();
    assert_eq!(back.format, StlFormat::Binary);
    assert_eq!((back.facets, back.degenerate_dropped), (12, 0));
    assert_same_geometry(&m, &back.mesh);
    assert!(crate::mesh::check_closed(&back.mesh).is_ok());
}

#[test]
fn written_normals_point_outward() {
    let mut bytes = Vec::new();
    write_stl_to(&mut bytes, &cuboid(DVec3::ZERO, DVec3::ONE)).unwrap();
    // First face is on z = min: its normal is -z.
    let n: Vec<f32> = (0..3)
        .map(|j| {
            let o = PREFIX_BYTES + 4 * j;
            f32::from_le_bytes(bytes[o..o + 4].try_into().unwrap())
        })
        .collect();
    assert_eq!(n, [0.0, 0.0, -1.0]);
}

#[test]
fn round_trip_through_a_file_leaves_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("piece.stl");
    let m = cube();
    write_stl(&path, &m).unwrap();
    write_stl(&path, &m).unwrap(); // replacing an existing file works too
    let back = read_stl(&path).unwrap();
    assert_same_geometry(&m, &back.mesh);
    let names: Vec<_> = fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["piece.stl"]);
}

#[test]
fn write_into_missing_directory_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let err = write_stl(&dir.path().join("no/such/piece.stl"), &cube()).unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::NotFound);
}

#[test]
fn binary_with_solid_header_is_binary() {
    let bytes = binary(b"solid part exported by SomeCAD", &TETRA);
    let f = parse_stl(&bytes).unwrap();
    assert_eq!(f.format, StlFormat::Binary);
    assert_eq!((f.mesh.face_count(), f.mesh.vertices().len()), (4, 4));
    assert!(crate::mesh::check_closed(&f.mesh).is_ok());
    assert!((f.mesh.signed_volume() - 1.0 / 6.0).abs() < 1e-12);
}

#[test]
fn binary_with_trailing_padding_is_accepted() {
    let mut bytes = binary(b"", &TETRA);
    bytes.extend([0u8; 7]);
    assert_eq!(parse_stl(&bytes).unwrap().mesh.face_count(), 4);
}

#[test]
fn ascii_with_bare_solid_line() {
    let f = parse_stl(ascii("solid", &TETRA).as_bytes()).unwrap();
    assert_eq!(f.format, StlFormat::Ascii);
    assert_eq!((f.facets, f.mesh.vertices().len()), (4, 4));
    assert!(crate::mesh::check_closed(&f.mesh).is_ok());
}

#[test]
fn ascii_with_bom_crlf_and_named_solid() {
    let text = format!("\u{feff}\n  {}", ascii("solid tetra", &TETRA)).replace('\n', "\r\n");
    let f = parse_stl(text.as_bytes()).unwrap();
    assert_eq!(f.mesh.face_count(), 4);
    let bare = ascii("solid", &TETRA).replace('\n', "\r\n");
    assert_eq!(parse_stl(bare.as_bytes()).unwrap().mesh.face_count(), 4);
}

#[test]
fn ascii_with_several_solids_keeps_them_all() {
    let text = ascii("solid a", &TETRA[..2]) + &ascii("solid b", &TETRA[2..]);
    let f = parse_stl(text.as_bytes()).unwrap();
    assert_eq!((f.facets, f.mesh.vertices().len()), (4, 4));
    assert!(crate::mesh::check_closed(&f.mesh).is_ok());
}

#[test]
fn ascii_text_after_endsolid() {
    let junk = ascii("solid", &TETRA) + "exported by something\n\x1a";
    assert_eq!(parse_stl(junk.as_bytes()).unwrap().facets, 4);
    // Facets outside any solid would be lost: refuse rather than drop them.
    let stray = ascii("solid", &TETRA) + &ascii("solid", &TETRA)[6..];
    let k = kind(stray);
    assert!(
        matches!(k, StlErrorKind::Ascii { line: Some(31), .. }),
        "{k}"
    );
}

#[test]
fn welds_exact_duplicates_and_signed_zeros() {
    let mut tris = TETRA;
    tris[3][0][1] = -0.0; // (1, -0, 0) is the vertex (1, 0, 0)
    let f = parse_stl(&binary(b"", &tris)).unwrap();
    assert_eq!(f.mesh.vertices().len(), 4);
    assert!(topology(&f.mesh).is_closed());
}

#[test]
fn drops_repeated_corners_keeps_zero_area() {
    let collinear = [[0., 0., 0.], [1., 0., 0.], [2., 0., 0.]];
    let repeated = [[5., 5., 5.], [5., 5., 5.], [6., 0., 0.]];
    let f = parse_stl(&binary(b"", &[TETRA[0], repeated, collinear])).unwrap();
    assert_eq!(
        (f.facets, f.degenerate_dropped, f.mesh.face_count()),
        (3, 1, 2)
    );
    // The dropped facet's corners add no vertex.
    assert_eq!(f.mesh.vertices().len(), 4);
}

#[test]
fn empty_file() {
    assert!(matches!(kind(b""), StlErrorKind::Empty));
}

#[test]
fn ten_bytes() {
    assert!(matches!(
        kind([7u8; 10]),
        StlErrorKind::TooShort { bytes: 10 }
    ));
}

#[test]
fn truncated_binary() {
    let mut bytes = binary(b"", &TETRA);
    bytes.truncate(PREFIX_BYTES + 2 * RECORD_BYTES + 10);
    assert!(matches!(
        kind(&bytes),
        StlErrorKind::Truncated {
            declared: 4,
            expected_bytes: 284,
            actual_bytes: 194
        }
    ));
    // Same with a "solid" header: the NUL in the count gives it away as binary.
    let mut bytes = binary(b"solid x", &TETRA);
    bytes.truncate(200);
    assert!(matches!(
        kind(&bytes),
        StlErrorKind::Truncated { declared: 4, .. }
    ));
}

#[test]
fn header_claims_more_triangles() {
    let mut bytes = binary(b"", &TETRA);
    bytes[80..84].copy_from_slice(&4_000_000_000u32.to_le_bytes());
    let k = kind(&bytes);
    assert!(
        matches!(
            k,
            StlErrorKind::Truncated {
                declared: 4_000_000_000,
                ..
            }
        ),
        "{k}"
    );
}

#[test]
fn text_that_is_not_stl() {
    let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".repeat(5);
    assert!(matches!(kind(obj), StlErrorKind::NotStl));
}

#[test]
fn garbage_in_ascii_gives_its_line() {
    let text = ascii("solid t", &TETRA).replace("vertex 1 0 0\n", "vertex 1 banana 0\n");
    let k = kind(text);
    assert!(
        matches!(&k, StlErrorKind::Ascii { line: Some(6), .. }),
        "{k}"
    );
    assert!(k.to_string().contains("\"banana\" is not a number"), "{k}");

    // The second facet's "outer loop" (facet on line 9).
    let mut text = ascii("solid t", &TETRA);
    let second = text.match_indices("outer loop").nth(1).unwrap().0;
    text.replace_range(second..second + 10, "outer space");
    let k = kind(text);
    assert!(
        matches!(&k, StlErrorKind::Ascii { line: Some(10), .. }),
        "{k}"
    );

    let k = kind("solid t\nfacet normal 0 0 1\nouter loop\n");
    assert!(
        matches!(&k, StlErrorKind::Ascii { line: Some(3), .. }),
        "{k}"
    );
    let no_end = ascii("solid t", &TETRA).replace("endsolid\n", "");
    let k = kind(no_end);
    assert_eq!(
        k.to_string(),
        "bad ASCII STL at line 29: the file ends without endsolid"
    );
    let k = kind("solid t\nhello world\n");
    assert!(
        matches!(&k, StlErrorKind::Ascii { line: Some(2), .. }),
        "{k}"
    );
}

#[test]
fn nan_coordinate() {
    let mut tris = TETRA;
    tris[2][1][0] = f32::NAN;
    assert!(matches!(
        kind(binary(b"", &tris)),
        StlErrorKind::NonFinite { facet: 2 }
    ));
    let text = ascii("solid", &TETRA).replace("vertex 0 1 0\n", "vertex NaN 1 0\n");
    assert!(matches!(kind(text), StlErrorKind::NonFinite { facet: 0 }));
}

#[test]
fn infinite_coordinate() {
    let mut tris = TETRA;
    tris[3][2][2] = f32::NEG_INFINITY;
    let k = kind(binary(b"", &tris));
    assert!(matches!(k, StlErrorKind::NonFinite { facet: 3 }));
    assert_eq!(
        k.to_string(),
        "facet 4 (counting from 1) has a NaN or infinite coordinate"
    );
    // 1e39 overflows f32.
    let text = ascii("solid", &TETRA).replace("vertex 0 0 1\n", "vertex 0 0 1e39\n");
    assert!(matches!(kind(text), StlErrorKind::NonFinite { facet: 1 }));
}

#[test]
fn zero_faces() {
    assert!(matches!(
        kind(binary(b"", &[])),
        StlErrorKind::NoFacets { degenerate: 0 }
    ));
    let k = kind("solid empty\nendsolid empty\n");
    assert!(matches!(k, StlErrorKind::NoFacets { degenerate: 0 }));
}

#[test]
fn all_faces_degenerate() {
    let tris = [[[1., 2., 3.], [1., 2., 3.], [4., 5., 6.]]; 3];
    let k = kind(binary(b"", &tris));
    assert!(matches!(k, StlErrorKind::NoFacets { degenerate: 3 }));
    assert!(k.to_string().contains("all 3 facets are degenerate"));
}

#[test]
fn messages_name_the_file() {
    let e = StlError {
        path: "bunny.stl".into(),
        kind: StlErrorKind::Truncated {
            declared: 6962,
            expected_bytes: 348_184,
            actual_bytes: 1000,
        },
    };
    assert_eq!(
        e.to_string(),
        "bunny.stl: truncated binary STL: header says 6962 triangles (348184 bytes) \
         but the file has 1000 bytes"
    );
    let e = read_stl(Path::new("/nonexistent/bunny.stl")).unwrap_err();
    assert!(matches!(e.kind, StlErrorKind::Io(_)));
    let msg = e.to_string();
    assert!(
        msg.starts_with("/nonexistent/bunny.stl: cannot read the file: "),
        "{msg}"
    );
    assert!(msg.contains("No such file"), "{msg}");
}

/// A byte edit: position (as a fraction of the length) and new value.
fn edits() -> impl Strategy<Value = Vec<(prop::sample::Index, u8)>> {
    prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8)
}

fn mutate(
    mut bytes: Vec<u8>,
    edits: &[(prop::sample::Index, u8)],
    cut: Option<prop::sample::Index>,
) -> Vec<u8> {
    for (at, b) in edits {
        let i = at.index(bytes.len());
        bytes[i] = *b;
    }
    if let Some(cut) = cut {
        bytes.truncate(cut.index(bytes.len() + 1));
    }
    bytes
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let _ = parse_stl(&bytes);
    }

    #[test]
    fn mutated_binary_never_panics(
        edits in edits(),
        cut in proptest::option::of(any::<prop::sample::Index>()),
        solid in any::<bool>(),
    ) {
        let header: &[u8] = if solid { b"solid x" } else { b"" };
        let _ = parse_stl(&mutate(binary(header, &TETRA), &edits, cut));
    }

    #[test]
    fn mutated_ascii_never_panics(
        edits in edits(),
        cut in proptest::option::of(any::<prop::sample::Index>()),
    ) {
        let text = ascii("solid", &TETRA) + &ascii("solid two", &TETRA);
        let _ = parse_stl(&mutate(text.into_bytes(), &edits, cut));
    }
}
