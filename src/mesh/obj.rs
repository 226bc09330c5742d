//! Reading Wavefront OBJ: every face of every object and group, polygons fanned into
//! triangles, as one mesh. Materials, normals and texture coordinates are ignored.

use glam::DVec3;

/// Why bytes are not an OBJ file cleave can read.
#[derive(Debug, thiserror::Error)]
pub enum ObjError {
    /// The reader refused the text (a bad number, an index past the vertices).
    #[error("bad OBJ file: {0}")]
    Parse(String),
    /// Well-formed, but without a single face.
    #[error("the OBJ file has no faces (only points or lines, or nothing)")]
    NoFaces,
    /// A vertex with a NaN or infinite coordinate.
    #[error("bad OBJ file: a vertex (v) line has a NaN or infinite coordinate")]
    NonFinite,
    /// More corners than a mesh holds.
    #[error("the OBJ file has more than 2^32 corners")]
    TooLarge,
}

/// The corners and triangles of the OBJ text in `bytes`.
pub fn parse_obj(bytes: &[u8]) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), ObjError> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let mut reader = std::io::BufReader::new(bytes);
    // Materials live in other files, which cleave neither needs nor opens.
    let (models, _) = tobj::load_obj_buf(&mut reader, &options, |_| {
        Ok((Vec::new(), Default::default()))
    })
    .map_err(|e| ObjError::Parse(describe(&e)))?;
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    for model in &models {
        let base = u32::try_from(vertices.len()).map_err(|_| ObjError::TooLarge)?;
        let mesh = &model.mesh;
        vertices.extend(
            mesh.positions
                .chunks_exact(3)
                .map(|p| DVec3::new(p[0], p[1], p[2])),
        );
        u32::try_from(vertices.len()).map_err(|_| ObjError::TooLarge)?;
        faces.extend(
            mesh.indices
                .chunks_exact(3)
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }
    if faces.is_empty() {
        return Err(ObjError::NoFaces);
    }
    if vertices.iter().any(|v| !v.is_finite()) {
        return Err(ObjError::NonFinite);
    }
    Ok((vertices, faces))
}

/// tobj's error in the words a user reads.
fn describe(e: &tobj::LoadError) -> String {
    use tobj::LoadError as E;
    match e {
        E::ReadError => "the text cannot be read (not UTF-8?)".to_owned(),
        E::PositionParseError => "a vertex (v) line has a bad number".to_owned(),
        E::NormalParseError => "a normal (vn) line has a bad number".to_owned(),
        E::TexcoordParseError => "a texture (vt) line has a bad number".to_owned(),
        E::FaceParseError => "a face (f) line is malformed".to_owned(),
        E::FaceVertexOutOfBounds => "a face refers to a vertex that is not defined".to_owned(),
        E::FaceTexCoordOutOfBounds | E::FaceNormalOutOfBounds | E::FaceColorOutOfBounds => {
            "a face refers to a normal or texture coordinate that is not defined".to_owned()
        }
        other => other.to_string(),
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
        vn 0 0 1\n\
        f 1 4 3 2\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n\
        o top\n\
        f -4//1 -3//1 -2//1 -1//1\n";

    #[test]
    fn quads_are_fanned_and_objects_merged() {
        let (v, f) = parse_obj(CUBE.as_bytes()).unwrap();
        assert_eq!(f.len(), 12);
        let mesh = crate::mesh::Mesh::new(v, f).unwrap();
        assert!((mesh.signed_volume() - 1000.0).abs() < 1e-9);
        // Each object has its own copy of the corners; read as a model, they are one.
        let read = crate::input::read_surface(CUBE.as_bytes(), "cube.obj").unwrap();
        assert_eq!(read.mesh.vertices().len(), 8);
        let t = crate::mesh::topology(&read.mesh);
        assert!(t.is_closed() && t.is_oriented(), "{t:?}");
    }

    #[test]
    fn bad_files_say_what_is_wrong() {
        for (text, words) in [
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
                "refers to a vertex that is not defined",
            ),
            ("v 0 0 0\nv 1 0 0\n", "has no faces"),
            ("", "has no faces"),
            ("v 0 zero 0\nf 1 1 1\n", "bad number"),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", "malformed"),
        ] {
            let e = parse_obj(text.as_bytes()).unwrap_err().to_string();
            assert!(e.contains(words), "{text:?}: {e}");
            assert_eq!(e.lines().count(), 1, "{e}");
        }
    }
}
