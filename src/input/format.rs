//! Which format a file is (STL, OBJ or 3MF), told by its content and its name, and the
//! surface it holds as read, before any repair.

use std::collections::HashMap;
use std::path::Path;

use glam::DVec3;

use crate::mesh::threemf::{self, Item, Limits, Placed};
use crate::mesh::{Mesh, StlFormat, parse_obj, parse_stl};

use super::InputError;

/// The formats cleave reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// STL, binary or ASCII.
    Stl(StlFormat),
    /// Wavefront OBJ.
    Obj,
    /// A 3MF package.
    ThreeMf,
}

impl Format {
    /// Its name, as `cleave inspect` says it.
    pub fn name(self) -> &'static str {
        match self {
            Format::Stl(StlFormat::Binary) => "binary STL",
            Format::Stl(StlFormat::Ascii) => "ASCII STL",
            Format::Obj => "OBJ",
            Format::ThreeMf => "3MF",
        }
    }
}

/// The extensions of model files, lower case.
pub const MODEL_EXTENSIONS: [&str; 3] = ["stl", "obj", "3mf"];

/// Whether `name` ends in a model file's extension (`.stl`, `.obj`, `.3mf`, any case).
pub fn has_model_extension(name: &str) -> bool {
    extension(name).is_some_and(|e| MODEL_EXTENSIONS.contains(&e.as_str()))
}

fn extension(name: &str) -> Option<String> {
    let path = Path::new(name);
    path.file_stem()?;
    Some(path.extension()?.to_string_lossy().to_ascii_lowercase())
}

/// Whether the file at `path` is a zip (a 3MF whatever its name says), by its first
/// bytes: only such a file can hold several models.
pub fn is_package(path: &Path) -> bool {
    let mut magic = [0u8; 4];
    std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut magic))
        .is_ok()
        && magic == *ZIP_MAGIC
}

/// How every zip archive begins.
const ZIP_MAGIC: &[u8; 4] = b"PK\x03\x04";

/// A file's surface as read.
#[derive(Debug)]
pub struct Surface {
    /// The triangles, faces with a repeated corner dropped.
    pub mesh: Mesh,
    /// The format it was read as.
    pub format: Format,
    /// Faces dropped because two of their corners are one vertex.
    pub degenerate_dropped: usize,
}

/// What the bytes are: a zip is a 3MF whatever its name, then the extension decides,
/// and without a known one, text that defines vertices and faces is OBJ; the rest STL.
fn detect(bytes: &[u8], name: &str) -> Kind {
    if bytes.starts_with(ZIP_MAGIC) {
        return Kind::ThreeMf;
    }
    match extension(name).as_deref() {
        Some("3mf") => Kind::ThreeMf,
        Some("obj") => Kind::Obj,
        Some("stl") => Kind::Stl,
        _ if looks_like_obj(bytes) => Kind::Obj,
        _ => Kind::Stl,
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Stl,
    Obj,
    ThreeMf,
}

/// Text whose first statements are OBJ's (`v`, `f`, `o`, `g`, comments).
fn looks_like_obj(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(4096)];
    let Ok(text) =
        std::str::from_utf8(head).or_else(|e| std::str::from_utf8(&head[..e.valid_up_to()]))
    else {
        return false;
    };
    let mut statements = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'));
    statements.next().is_some_and(|l| {
        [
            "v ", "vn ", "vt ", "f ", "o ", "g ", "mtllib ", "usemtl ", "s ",
        ]
        .iter()
        .any(|p| l.starts_with(p))
    })
}

/// Reads the one model in `bytes` (`name` is the file's name, for its extension).
///
/// A 3MF whose build places several separate models is refused here: [`split_models`]
/// makes one file of each first.
pub fn read_surface(bytes: &[u8], name: &str) -> Result<Surface, InputError> {
    let (vertices, faces, format) = match detect(bytes, name) {
        Kind::Stl => {
            let file = parse_stl(bytes).map_err(InputError::Stl)?;
            return Ok(Surface {
                mesh: file.mesh,
                format: Format::Stl(file.format),
                degenerate_dropped: file.degenerate_dropped,
            });
        }
        Kind::Obj => {
            let (v, f) = parse_obj(bytes).map_err(InputError::Obj)?;
            (v, f, Format::Obj)
        }
        Kind::ThreeMf => {
            let mut models = read_3mf_models(bytes)?;
            if models.len() > 1 {
                return Err(InputError::SeveralModels {
                    names: models.into_iter().map(|m| m.name).collect(),
                });
            }
            let model = models
                .pop()
                .ok_or(InputError::ThreeMf(threemf::ThreeMfError::EmptyBuild))?;
            (model.vertices, model.faces, Format::ThreeMf)
        }
    };
    let (vertices, faces) = weld_exact(vertices, faces);
    let before = faces.len();
    let faces: Vec<[u32; 3]> = faces
        .into_iter()
        .filter(|[a, b, c]| a != b && b != c && a != c)
        .collect();
    let degenerate_dropped = before - faces.len();
    if faces.is_empty() {
        return Err(InputError::NoTriangles);
    }
    let mesh = Mesh::new(vertices, faces).map_err(InputError::Mesh)?;
    Ok(Surface {
        mesh,
        format,
        degenerate_dropped,
    })
}

/// Corners with identical coordinates made one vertex, as STL's are (OBJ groups and
/// 3MF components each carry their own copy of the corners they share), and corners
/// no face uses dropped (they would count in the model's size and hull).
fn weld_exact(vertices: Vec<DVec3>, faces: Vec<[u32; 3]>) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let mut index: HashMap<[u64; 3], u32> = HashMap::with_capacity(vertices.len());
    let mut welded = Vec::with_capacity(vertices.len());
    let faces = faces
        .into_iter()
        .map(|f| {
            f.map(|k| {
                let Some(&v) = vertices.get(k as usize) else {
                    // Left for `Mesh::new` to refuse.
                    return u32::MAX;
                };
                // By the exact bits, as STL's welder does (so −0 and +0 stay two).
                *index
                    .entry(v.to_array().map(f64::to_bits))
                    .or_insert_with(|| {
                        welded.push(v);
                        (welded.len() - 1) as u32
                    })
            })
        })
        .collect();
    (welded, faces)
}

fn read_3mf_models(bytes: &[u8]) -> Result<Vec<Item>, InputError> {
    let items = threemf::read_items(bytes, &Limits::default()).map_err(InputError::ThreeMf)?;
    let models = threemf::group_items(items);
    if models.iter().all(|m| m.faces.is_empty()) {
        return Err(InputError::NoTriangles);
    }
    Ok(models.into_iter().filter(|m| !m.faces.is_empty()).collect())
}

/// One model of a file that holds several.
#[derive(Debug)]
pub struct SplitModel {
    /// Its name, from the 3MF object (unique within the file, safe in a file name).
    pub name: String,
    /// A 3MF file holding only this model, placed as the original placed it.
    pub bytes: Vec<u8>,
}

/// The models of a 3MF whose build places several apart (see
/// [`threemf::group_items`]), each as a file of its own; `None` for a file that holds
/// one model (or is no 3MF), which is read as it is.
pub fn split_models(bytes: &[u8], name: &str) -> Result<Option<Vec<SplitModel>>, InputError> {
    if detect(bytes, name) != Kind::ThreeMf {
        return Ok(None);
    }
    let models = read_3mf_models(bytes)?;
    if models.len() < 2 {
        return Ok(None);
    }
    let mut taken = std::collections::HashSet::new();
    let mut split = Vec::with_capacity(models.len());
    for (k, model) in models.into_iter().enumerate() {
        let base = file_safe(&model.name).unwrap_or_else(|| format!("object-{}", k + 1));
        let mut unique = base.clone();
        let mut n = 2;
        while !taken.insert(unique.to_lowercase()) {
            unique = format!("{base}-{n}");
            n += 1;
        }
        let mesh = Mesh::new(model.vertices, model.faces).map_err(InputError::Mesh)?;
        let mut out = std::io::Cursor::new(Vec::new());
        threemf::write_3mf(
            &mut out,
            &[Placed {
                name: &model.name,
                mesh: &mesh,
                rotation: glam::DMat3::IDENTITY,
                translation: glam::DVec3::ZERO,
            }],
        )
        .map_err(InputError::Io)?;
        split.push(SplitModel {
            name: unique,
            bytes: out.into_inner(),
        });
    }
    Ok(Some(split))
}

/// `name` with what is unsafe in a file name replaced, or `None` when nothing is left.
fn file_safe(name: &str) -> Option<String> {
    let safe: String = name
        .trim()
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    let safe = safe.trim_matches(|c| c == '.' || c == '_').to_owned();
    (!safe.is_empty()).then_some(safe)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_format_is_told_by_content_then_name() {
        let zip = b"PK\x03\x04rest";
        assert_eq!(detect(zip, "model.stl"), Kind::ThreeMf);
        assert_eq!(detect(b"solid x", "model.3MF"), Kind::ThreeMf);
        assert_eq!(detect(b"v 0 0 0", "model.OBJ"), Kind::Obj);
        assert_eq!(detect(b"# made by hand\n\nv 0 0 0\n", "upload"), Kind::Obj);
        assert_eq!(detect(b"solid x\nfacet", "upload"), Kind::Stl);
        assert_eq!(detect(b"v 0 0 0", "model.stl"), Kind::Stl);
        for name in ["a.stl", "B.OBJ", "c.3Mf"] {
            assert!(has_model_extension(name), "{name}");
        }
        for name in ["a.step", "stl", "a.stl.part", ".obj"] {
            assert!(!has_model_extension(name), "{name}");
        }
    }

    #[test]
    fn obj_corners_that_are_not_numbers_are_refused() {
        let text = "v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
        let e = read_surface(text.as_bytes(), "x.obj")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "bad OBJ file: line 2: \"nan\" is not a finite number");
    }

    #[test]
    fn faces_that_repeat_a_corner_are_dropped_and_counted() {
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n\
                    f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\nf 1 1 2\n";
        let s = read_surface(text.as_bytes(), "x.obj").unwrap();
        assert_eq!((s.mesh.face_count(), s.degenerate_dropped), (4, 1));
        assert_eq!(s.format, Format::Obj);
    }

    #[test]
    fn separate_models_are_split_into_files_of_their_own() {
        let a = crate::mesh::cuboid(glam::DVec3::ZERO, glam::DVec3::splat(10.0));
        let mut b = a.clone();
        b.translate(glam::DVec3::new(50.0, 0.0, 0.0));
        let mut bytes = std::io::Cursor::new(Vec::new());
        let placed = |name, mesh| Placed {
            name,
            mesh,
            rotation: glam::DMat3::IDENTITY,
            translation: glam::DVec3::ZERO,
        };
        threemf::write_3mf(
            &mut bytes,
            &[placed("left/one", &a), placed("left/one", &b)],
        )
        .unwrap();
        let bytes = bytes.into_inner();
        let e = read_surface(&bytes, "two.3mf").unwrap_err().to_string();
        assert_eq!(
            e,
            "the 3MF file places 2 separate models (left/one, left/one); each is a model of its own"
        );
        let split = split_models(&bytes, "two.3mf").unwrap().unwrap();
        let names: Vec<&str> = split.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["left_one", "left_one-2"]);
        let second = read_surface(&split[1].bytes, "x.3mf").unwrap();
        assert_eq!(second.mesh.aabb(), b.aabb());
        assert_eq!(second.mesh.signed_volume(), b.signed_volume());
        assert_eq!(second.format, Format::ThreeMf);
        // A file of one model is read as it is.
        assert!(split_models(&split[0].bytes, "x.3mf").unwrap().is_none());
    }
}
