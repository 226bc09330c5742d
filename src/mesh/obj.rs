//! Reading Wavefront OBJ: every face of every object and group, polygons fanned into
//! triangles, as one mesh. Materials, normals, texture coordinates, lines and points
//! are ignored.
//!
//! Written here rather than on tobj: fuzzing tobj 4.0.5 found a panic (an overflow on
//! a relative texture index, `f 1/1 2/1 6/-3`), and the geometry OBJ needs is a few
//! lines of text handling that can say which line is wrong.

use glam::DVec3;

/// Why bytes are not an OBJ file cleave can read.
#[derive(Debug, thiserror::Error)]
pub enum ObjError {
    /// A line that cannot be read.
    #[error("bad OBJ file: line {line}: {what}")]
    Line {
        /// 1-based line number.
        line: usize,
        /// What is wrong there.
        what: String,
    },
    /// Well-formed, but without a single face.
    #[error("the OBJ file has no faces (only points or lines, or nothing)")]
    NoFaces,
    /// More corners than a mesh holds.
    #[error("the OBJ file has more than 2^32 corners")]
    TooLarge,
}

/// The corners and triangles of the OBJ text in `bytes`.
pub fn parse_obj(bytes: &[u8]) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), ObjError> {
    let text = String::from_utf8_lossy(bytes);
    let mut vertices: Vec<DVec3> = Vec::new();
    // Corners by position index as written (resolved at the end: some exporters write
    // faces before the vertices they use).
    let mut faces: Vec<([i64; 3], usize)> = Vec::new();
    let mut statement = String::new();
    let mut first_line = 0;
    for (k, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("");
        if statement.is_empty() {
            first_line = k + 1;
        }
        // A trailing backslash continues the statement on the next line.
        if let Some(head) = line.trim_end().strip_suffix('\\') {
            statement.push_str(head);
            statement.push(' ');
            continue;
        }
        statement.push_str(line);
        let at = first_line;
        let bad = |what: String| ObjError::Line { line: at, what };
        let mut words = statement.split_whitespace();
        match words.next() {
            Some("v") => {
                let mut xyz = [0.0; 3];
                for c in &mut xyz {
                    let word = words
                        .next()
                        .ok_or_else(|| bad("a vertex needs three coordinates".to_owned()))?;
                    *c = word
                        .parse::<f64>()
                        .ok()
                        .filter(|c| c.is_finite())
                        .ok_or_else(|| bad(format!("\"{word}\" is not a finite number")))?;
                }
                if vertices.len() == u32::MAX as usize {
                    return Err(ObjError::TooLarge);
                }
                vertices.push(DVec3::from_array(xyz));
            }
            Some("f") => {
                let corners = words
                    .map(|word| corner(word, vertices.len()).map_err(&bad))
                    .collect::<Result<Vec<i64>, _>>()?;
                if corners.len() < 3 {
                    return Err(bad(format!(
                        "a face needs at least three corners, this one has {}",
                        corners.len()
                    )));
                }
                for pair in corners[1..].windows(2) {
                    faces.push(([corners[0], pair[0], pair[1]], at));
                }
            }
            _ => {}
        }
        statement.clear();
    }
    if faces.is_empty() {
        return Err(ObjError::NoFaces);
    }
    let n = vertices.len() as i64;
    let faces = faces
        .into_iter()
        .map(|(f, line)| {
            f.iter()
                .map(|&v| {
                    u32::try_from(v)
                        .ok()
                        .filter(|_| v < n)
                        .ok_or_else(|| ObjError::Line {
                            line,
                            what: format!(
                                "a face refers to vertex {}, but the file defines {n}",
                                v + 1
                            ),
                        })
                })
                .collect::<Result<Vec<u32>, _>>()
                .map(|c| [c[0], c[1], c[2]])
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((vertices, faces))
}

/// The 0-based position index of a face corner (`v`, `v/vt`, `v//vn`, `v/vt/vn`);
/// a negative index counts back from the `defined` vertices so far.
fn corner(word: &str, defined: usize) -> Result<i64, String> {
    let index = word.split('/').next().unwrap_or("");
    let k: i64 = index
        .parse()
        .map_err(|_| format!("\"{word}\" is not a face corner"))?;
    match k {
        0 => Err("a face corner has index 0 (OBJ counts from 1)".to_owned()),
        k if k > 0 => Ok(k - 1),
        k => {
            let from_end = k.unsigned_abs();
            if from_end > defined as u64 {
                Err(format!(
                    "a face corner counts back {from_end} vertices, but only {defined} come before it"
                ))
            } else {
                Ok(defined as i64 - from_end as i64)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 10 mm cube as six quads, in two objects, the second by negative indices.
    const CUBE: &str = "# a cube\n\
        o bottom_and_sides\n\
        v 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\n\
        v 0 0 10\nv 10 0 10\nv 10 10 10\nv 0 10 10\n\
        vn 0 0 1\nvt 0 0\n\
        f 1 4 3 2\nf 1/1 2/1 6/1 5/1\nf 2//1 3//1 7//1 6//1\nf 3/1/1 4/1/1 8/1/1 7/1/1\n\
        f 4 1 \\\n 5 8\n\
        o top\n\
        f -4//1 -3//1 -2//1 -1//1 # the lid\n";

    #[test]
    fn quads_are_fanned_and_objects_merged() {
        let (v, f) = parse_obj(CUBE.as_bytes()).unwrap();
        assert_eq!((v.len(), f.len()), (8, 12));
        let mesh = crate::mesh::Mesh::new(v, f).unwrap();
        assert!((mesh.signed_volume() - 1000.0).abs() < 1e-9);
        let t = crate::mesh::topology(&mesh);
        assert!(t.is_closed() && t.is_oriented(), "{t:?}");
    }

    #[test]
    fn bad_files_say_which_line_is_wrong() {
        for (text, words) in [
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
                "line 4: a face refers to vertex 9, but the file defines 3",
            ),
            ("v 0 0 0\nv 1 0 0\n", "has no faces"),
            ("", "has no faces"),
            (
                "v 0 zero 0\nf 1 1 1\n",
                "line 1: \"zero\" is not a finite number",
            ),
            ("v 0 nan 0\n", "line 1: \"nan\" is not a finite number"),
            ("v 0 0\n", "line 1: a vertex needs three coordinates"),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n",
                "line 4: \"x\" is not a face corner",
            ),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",
                "at least three corners, this one has 2",
            ),
            ("v 0 0 0\nf 0 1 1\n", "index 0"),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 6/-3 -2 -1\n",
                "line 4: a face refers to vertex 6",
            ),
            (
                "v 0 0 0\nf -1 -2 -3\n",
                "counts back 2 vertices, but only 1 come before it",
            ),
        ] {
            let e = parse_obj(text.as_bytes()).unwrap_err().to_string();
            assert!(e.contains(words), "{text:?}: {e}");
            assert_eq!(e.lines().count(), 1, "{e}");
        }
    }

    #[test]
    fn faces_may_come_before_their_vertices() {
        let (v, f) = parse_obj(b"f 1 3 2\nv 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap();
        assert_eq!((v.len(), f), (3, vec![[0, 2, 1]]));
    }
}
