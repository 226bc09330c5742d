//! STL input and output: binary or ASCII in (vertices welded), binary out.

use std::collections::HashMap;
use std::collections::hash_map::Entry;
use std::fs;
use std::io::{self, BufWriter, Cursor, Write};
use std::path::{Path, PathBuf};

use glam::DVec3;

use super::{FaceOrigin, Mesh};

/// Binary STL: an 80-byte header, a u32 triangle count, then one 50-byte record per
/// triangle (normal, three corners, a u16 attribute).
const HEADER_BYTES: usize = 80;
const PREFIX_BYTES: usize = 84;
const RECORD_BYTES: usize = 50;

/// Written into the header of our files; it must not start with "solid", which would
/// make naive readers take the file for ASCII.
const OUR_HEADER: &[u8] = b"binary STL written by cleave";

/// Which of the two STL encodings a file used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum StlFormat {
    /// 50-byte little-endian records after an 84-byte prefix.
    Binary,
    /// `solid … facet normal … vertex … endsolid` text.
    Ascii,
}

/// A loaded STL file: the welded mesh and what loading it found.
#[derive(Clone, Debug)]
pub struct StlFile {
    /// The welded mesh, degenerate facets dropped.
    pub mesh: Mesh,
    /// The encoding the file used.
    pub format: StlFormat,
    /// Number of facets in the file, degenerate ones included.
    pub facets: usize,
    /// Facets dropped because two corners welded into one vertex.
    pub degenerate_dropped: usize,
}

/// An STL file that could not be loaded, with the path it came from.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", .path.display())]
pub struct StlError {
    /// The file that was read.
    pub path: PathBuf,
    /// What went wrong.
    pub kind: StlErrorKind,
}

/// Why bytes are not a usable STL file.
#[derive(Debug, thiserror::Error)]
pub enum StlErrorKind {
    /// The file could not be read (the OS reason is in the message).
    #[error("cannot read the file: {0}")]
    Io(io::Error),
    /// The file has no bytes at all.
    #[error("the file is empty")]
    Empty,
    /// Fewer bytes than the 84 of a binary STL prefix, and not ASCII STL.
    #[error("{bytes} bytes is too short for an STL file (binary STL needs at least 84)")]
    TooShort {
        /// Size of the file.
        bytes: usize,
    },
    /// A binary STL whose header promises more triangles than the file holds.
    #[error(
        "truncated binary STL: header says {declared} triangles ({expected_bytes} bytes) \
         but the file has {actual_bytes} bytes"
    )]
    Truncated {
        /// Triangle count from the header.
        declared: u32,
        /// File size that count implies.
        expected_bytes: u64,
        /// Actual file size.
        actual_bytes: u64,
    },
    /// Neither binary STL (size does not fit) nor ASCII STL (no leading `solid`).
    #[error("not an STL file: it neither starts with \"solid\" nor has the size of a binary STL")]
    NotStl,
    /// Malformed text inside an ASCII STL.
    #[error("bad ASCII STL{}: {reason}", at_line(*.line))]
    Ascii {
        /// 1-based line of the problem, when known.
        line: Option<usize>,
        /// What was wrong there.
        reason: String,
    },
    /// A facet corner has a NaN or infinite coordinate.
    #[error("facet {} (counting from 1) has a NaN or infinite coordinate", .facet + 1)]
    NonFinite {
        /// 0-based index of the facet in the file.
        facet: usize,
    },
    /// No facets, or none left once degenerate ones are dropped.
    #[error("{}", no_facets(*.degenerate))]
    NoFacets {
        /// How many degenerate facets were dropped (0: the file had none at all).
        degenerate: usize,
    },
    /// More distinct vertices than a `u32` index can address.
    #[error("{vertices} distinct vertices: more than a mesh can index")]
    TooLarge {
        /// Distinct vertices reached when indexing overflowed.
        vertices: usize,
    },
}

fn at_line(line: Option<usize>) -> String {
    line.map(|l| format!(" at line {l}")).unwrap_or_default()
}

fn no_facets(degenerate: usize) -> String {
    if degenerate == 0 {
        "the file has no facets".to_owned()
    } else {
        format!("all {degenerate} facets are degenerate (two corners at the same point)")
    }
}

/// Reads and parses an STL file, welding coincident vertices.
pub fn read_stl(path: &Path) -> Result<StlFile, StlError> {
    let with_path = |kind| StlError {
        path: path.to_owned(),
        kind,
    };
    let bytes = fs::read(path).map_err(|e| with_path(StlErrorKind::Io(e)))?;
    parse_stl(&bytes).map_err(with_path)
}

/// Parses binary or ASCII STL bytes, welding coincident vertices.
///
/// The format is told by size, not by a leading "solid": many CAD exporters write
/// binary files whose header starts with "solid", and stl_io 0.11 takes those for ASCII.
/// That is why binary records are decoded here and only ASCII goes through stl_io.
pub fn parse_stl(bytes: &[u8]) -> Result<StlFile, StlErrorKind> {
    if bytes.is_empty() {
        return Err(StlErrorKind::Empty);
    }
    let declared = (bytes.len() >= PREFIX_BYTES)
        .then(|| u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]));
    let expected_bytes = declared.map(|n| PREFIX_BYTES as u64 + RECORD_BYTES as u64 * n as u64);
    // Trailing bytes after the records (padding some exporters add) are accepted. ASCII
    // text cannot pass this test below 7 GB: its count bytes are ≥ 0x09 each, n ≥ 1.5e8.
    if let (Some(n), Some(e)) = (declared, expected_bytes)
        && bytes.len() as u64 >= e
    {
        return parse_binary(bytes, n);
    }
    let truncated = || StlErrorKind::Truncated {
        declared: declared.unwrap_or(0),
        expected_bytes: expected_bytes.unwrap_or(0),
        actual_bytes: bytes.len() as u64,
    };
    if let Some((start, skipped_lines)) = ascii_start(bytes) {
        // Text never holds NUL, while the count of a binary file below 16 M triangles has
        // a zero high byte: such a file is a cut-off binary one with a "solid" header.
        if bytes.len() >= PREFIX_BYTES && bytes[HEADER_BYTES..PREFIX_BYTES].contains(&0) {
            return Err(truncated());
        }
        return parse_ascii(&bytes[start..], skipped_lines);
    }
    if bytes.len() < PREFIX_BYTES {
        return Err(StlErrorKind::TooShort { bytes: bytes.len() });
    }
    // A text prefix (an OBJ, a note) would give an absurd count: say what it is instead.
    if bytes[..PREFIX_BYTES]
        .iter()
        .all(|&b| b.is_ascii_graphic() || b.is_ascii_whitespace())
    {
        return Err(StlErrorKind::NotStl);
    }
    Err(truncated())
}

/// Collects facets into an indexed mesh, welding corners with identical coordinates.
#[derive(Default)]
struct Welder {
    index: HashMap<[u32; 3], u32>,
    vertices: Vec<DVec3>,
    faces: Vec<[u32; 3]>,
    facets: usize,
    degenerate: usize,
}

impl Welder {
    fn with_capacity(facets: usize) -> Welder {
        // A closed mesh has about half as many vertices as faces.
        Welder {
            index: HashMap::with_capacity(facets / 2),
            vertices: Vec::with_capacity(facets / 2),
            faces: Vec::with_capacity(facets),
            ..Welder::default()
        }
    }

    /// Adds the next facet of the file.
    fn add(&mut self, corners: [[f32; 3]; 3]) -> Result<(), StlErrorKind> {
        let facet = self.facets;
        self.facets += 1;
        if corners.iter().flatten().any(|x| !x.is_finite()) {
            return Err(StlErrorKind::NonFinite { facet });
        }
        // Weld on the bit pattern, but -0.0 and 0.0 are one point: adding 0.0 turns -0.0
        // into 0.0, so both sides of a seam at a zero coordinate still share vertices.
        let keys = corners.map(|c| c.map(|x| (x + 0.0).to_bits()));
        if keys[0] == keys[1] || keys[1] == keys[2] || keys[0] == keys[2] {
            // Repeated corners: a face with no area and a one-sided edge. Checked before
            // welding so its corners add no vertex to the mesh.
            self.degenerate += 1;
            return Ok(());
        }
        let mut face = [0; 3];
        for (slot, (key, c)) in face.iter_mut().zip(keys.into_iter().zip(corners)) {
            *slot = match self.index.entry(key) {
                Entry::Occupied(e) => *e.get(),
                Entry::Vacant(e) => {
                    let i =
                        u32::try_from(self.vertices.len()).map_err(|_| StlErrorKind::TooLarge {
                            vertices: self.vertices.len(),
                        })?;
                    self.vertices
                        .push(DVec3::new(c[0].into(), c[1].into(), c[2].into()));
                    *e.insert(i)
                }
            };
        }
        // Zero-area faces with three distinct corners stay: dropping them would open
        // the surface along their edges.
        self.faces.push(face);
        Ok(())
    }

    fn finish(self, format: StlFormat) -> Result<StlFile, StlErrorKind> {
        if self.faces.is_empty() {
            return Err(StlErrorKind::NoFacets {
                degenerate: self.degenerate,
            });
        }
        // Every index was handed out for a vertex pushed, and every vertex is finite.
        let origins = vec![FaceOrigin::Surface; self.faces.len()];
        Ok(StlFile {
            mesh: Mesh::from_parts_unchecked(self.vertices, self.faces, origins),
            format,
            facets: self.facets,
            degenerate_dropped: self.degenerate,
        })
    }
}

/// Decodes `declared` records; the caller has checked that the bytes hold them all.
fn parse_binary(bytes: &[u8], declared: u32) -> Result<StlFile, StlErrorKind> {
    let mut weld = Welder::with_capacity(declared as usize);
    let records = bytes[PREFIX_BYTES..].chunks_exact(RECORD_BYTES);
    for rec in records.take(declared as usize) {
        // The stored normal (bytes 0..12) is ignored: exporters often write zeros or
        // garbage there, and the winding says which side is out.
        let f = |o: usize| f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]);
        let corner = |k: usize| [f(12 + 12 * k), f(16 + 12 * k), f(20 + 12 * k)];
        weld.add([corner(0), corner(1), corner(2)])?;
    }
    weld.finish(StlFormat::Binary)
}

/// Where an ASCII STL starts: after an optional BOM and whitespace, a `solid` keyword
/// followed by whitespace or the end. Returns its offset and the lines skipped before it.
fn ascii_start(bytes: &[u8]) -> Option<(usize, usize)> {
    let body = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let ws = body.iter().take_while(|b| b.is_ascii_whitespace()).count();
    let rest = &body[ws..];
    let after = rest.strip_prefix(b"solid")?;
    if after.first().is_some_and(|b| !b.is_ascii_whitespace()) {
        return None;
    }
    let skipped = body[..ws].iter().filter(|&&b| b == b'\n').count();
    Some((bytes.len() - rest.len(), skipped))
}

/// Parses ASCII text that starts with `solid`. A file may hold several solids one after
/// another (some exporters write one per part); they all go into one mesh.
fn parse_ascii(text: &[u8], skipped_lines: usize) -> Result<StlFile, StlErrorKind> {
    let mut weld = Welder::default();
    let mut pos = 0;
    let mut line = skipped_lines + 1;
    loop {
        let (len, lines) = solid_block(&text[pos..]);
        parse_solid(&text[pos..pos + len], line, &mut weld)?;
        pos += len;
        line += lines;
        let ws = text[pos..]
            .iter()
            .take_while(|b| b.is_ascii_whitespace())
            .count();
        line += text[pos..pos + ws].iter().filter(|&&b| b == b'\n').count();
        pos += ws;
        let rest = &text[pos..];
        if rest.is_empty() {
            break;
        }
        if first_word(rest) == Some("solid") {
            continue;
        }
        // Other trailing text is ignored, as stl_io does, unless it holds facets that
        // would be lost without a word.
        if rest.windows(5).any(|w| w == b"facet") {
            return Err(StlErrorKind::Ascii {
                line: Some(line),
                reason: "facets after endsolid, outside any solid".to_owned(),
            });
        }
        break;
    }
    weld.finish(StlFormat::Ascii)
}

/// Length in bytes (through its `endsolid` line, or to the end) and line count of the
/// solid that `text` starts with.
fn solid_block(text: &[u8]) -> (usize, usize) {
    let mut pos = 0;
    let mut lines = 0;
    for l in text.split_inclusive(|&b| b == b'\n') {
        pos += l.len();
        lines += 1;
        if lines > 1 && first_word(l) == Some("endsolid") {
            break;
        }
    }
    (pos, lines)
}

/// The first word of the first line of `text`, split as stl_io splits (Unicode spaces).
fn first_word(text: &[u8]) -> Option<&str> {
    let line = text.split(|&b| b == b'\n').next()?;
    std::str::from_utf8(line).ok()?.split_whitespace().next()
}

/// Parses one `solid … endsolid` block with stl_io, whose first line is `first_line`.
fn parse_solid(block: &[u8], first_line: usize, weld: &mut Welder) -> Result<(), StlErrorKind> {
    // stl_io insists on "solid <name>" with a space; a bare "solid" (or "solid\tname",
    // or a name that is not UTF-8) gets a normalised first line. Line numbers are
    // unaffected. A first line stl_io cannot read would send it to its binary reader.
    let header_end = block
        .iter()
        .position(|&b| b == b'\n')
        .map_or(block.len(), |i| i + 1);
    let normalised;
    let plain = block.starts_with(b"solid ") && std::str::from_utf8(&block[..header_end]).is_ok();
    let input = if plain {
        block
    } else {
        normalised = [b"solid cleave\n", &block[header_end..]].concat();
        &normalised
    };
    let mut cursor = Cursor::new(input);
    let reader = stl_io::create_stl_reader(&mut cursor).map_err(|e| StlErrorKind::Ascii {
        line: Some(first_line),
        reason: e.to_string(),
    })?;
    let facets_before = weld.facets;
    for (k, t) in reader.enumerate() {
        match t {
            Ok(t) => weld.add(t.vertices.map(|v| v.0))?,
            Err(e) => return Err(locate_ascii_error(block, first_line, facets_before, k, &e)),
        }
    }
    Ok(())
}

/// What each of the seven lines of an ASCII facet must hold: first word, words, and
/// where its three numbers start.
const FACET_LINES: [(&str, usize, usize); 7] = [
    ("facet normal", 5, 2),
    ("outer loop", 2, 0),
    ("vertex", 4, 1),
    ("vertex", 4, 1),
    ("vertex", 4, 1),
    ("endloop", 1, 0),
    ("endfacet", 1, 0),
];

/// stl_io's errors carry no line, so find the bad line of facet `k` of the block
/// (the one stl_io failed on) by checking its seven lines the way stl_io reads them.
fn locate_ascii_error(
    block: &[u8],
    first_line: usize,
    facets_before: usize,
    k: usize,
    err: &io::Error,
) -> StlErrorKind {
    let facet = facets_before + k;
    let mut lines = block
        .split(|&b| b == b'\n')
        .enumerate()
        .skip(1)
        .map(|(i, l)| (first_line + i, l))
        .filter(|(_, l)| !l.iter().all(|b| b.is_ascii_whitespace()));
    // Skip the k facets stl_io read, remembering the last line for "ends early".
    let mut last_line = first_line;
    for (line_no, _) in lines.by_ref().take(7 * k) {
        last_line = line_no;
    }
    for (n, (expect, words, numbers)) in FACET_LINES.into_iter().enumerate() {
        let Some((line_no, raw)) = lines.next() else {
            let reason = if n == 0 {
                "the file ends without endsolid".to_owned()
            } else {
                format!("the file ends inside facet {}", facet + 1)
            };
            return StlErrorKind::Ascii {
                line: Some(last_line),
                reason,
            };
        };
        last_line = line_no;
        let bad = |reason: String| StlErrorKind::Ascii {
            line: Some(line_no),
            reason,
        };
        let Ok(text) = std::str::from_utf8(raw) else {
            return bad("the line is not UTF-8 text".to_owned());
        };
        let tokens: Vec<&str> = text.split_whitespace().collect();
        let keyword: Vec<&str> = expect.split(' ').collect();
        if tokens.len() != words || tokens[..keyword.len()] != keyword[..] {
            let shape = if numbers > 0 { " x y z" } else { "" };
            return bad(format!(
                "expected \"{expect}{shape}\", found \"{}\"",
                excerpt(text)
            ));
        }
        let coordinates = if numbers > 0 {
            &tokens[numbers..numbers + 3]
        } else {
            &[][..]
        };
        for tok in coordinates {
            match tok.parse::<f32>() {
                Err(_) => return bad(format!("\"{}\" is not a number", excerpt(tok))),
                Ok(x) if !x.is_finite() && expect == "vertex" => {
                    return StlErrorKind::NonFinite { facet };
                }
                Ok(x) if !x.is_finite() => {
                    return bad(format!("non-finite facet normal \"{}\"", excerpt(tok)));
                }
                Ok(_) => {}
            }
        }
    }
    StlErrorKind::Ascii {
        line: None,
        reason: err.to_string(),
    }
}

/// The start of a line for an error message, with control characters escaped.
fn excerpt(text: &str) -> String {
    let short: String = text.trim().chars().take(40).collect();
    let short = short.escape_debug().to_string();
    if text.trim().chars().count() > 40 {
        short + "…"
    } else {
        short
    }
}

/// Writes `mesh` as binary STL, atomically: a crash leaves the old file or the new one,
/// never half of one.
pub fn write_stl(path: &Path, mesh: &Mesh) -> io::Result<()> {
    crate::atomic::write_with(path, |file| write_stl_to(file, mesh))
}

/// Writes `mesh` as binary STL (f32) with per-face normals computed from the geometry.
pub fn write_stl_to(w: &mut impl Write, mesh: &Mesh) -> io::Result<()> {
    let count = u32::try_from(mesh.face_count()).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            "too many faces for a binary STL",
        )
    })?;
    // A finite f64 beyond f32's range would be written as infinity: an unreadable file.
    if mesh.vertices().iter().any(|v| !v.as_vec3().is_finite()) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "a vertex coordinate is beyond the range of f32",
        ));
    }
    let mut w = BufWriter::new(w);
    let mut header = [0u8; HEADER_BYTES];
    header[..OUR_HEADER.len()].copy_from_slice(OUR_HEADER);
    w.write_all(&header)?;
    w.write_all(&count.to_le_bytes())?;
    for f in 0..mesh.face_count() {
        let [a, b, c] = mesh.triangle(f);
        let normal = (b - a).cross(c - a).normalize_or_zero();
        let mut rec = [0u8; RECORD_BYTES];
        for (k, v) in [normal, a, b, c].into_iter().enumerate() {
            for (j, x) in v.as_vec3().to_array().into_iter().enumerate() {
                let o = 12 * k + 4 * j;
                rec[o..o + 4].copy_from_slice(&x.to_le_bytes());
            }
        }
        w.write_all(&rec)?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::topology;
    use crate::mesh::trimesh::tests::cuboid;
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
}
