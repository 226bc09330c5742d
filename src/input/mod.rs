//! Reading a model a user gave: the file's bytes, within a size limit, in any format
//! cleave reads (see [`format`]), into a closed, outward solid at a printable scale.
//!
//! Every refusal is one line a user understands; the file itself is never changed.

use std::io::Read;
use std::path::Path;

use crate::mesh::threemf::ThreeMfError;
use crate::mesh::{
    InvalidMesh, Mesh, NotSolid, ObjError, RepairReport, StlErrorKind, Topology, Unrepairable,
    into_solid, repair, topology,
};

mod format;

pub use format::{
    Format, MODEL_EXTENSIONS, SplitModel, Surface, has_model_extension, is_package, read_surface,
    split_models,
};

/// Largest input read by default (bytes): a 512 MB binary STL holds about ten million
/// triangles, far more than any printable model needs.
pub const DEFAULT_MAX_INPUT_BYTES: u64 = 512 * 1024 * 1024;

/// Smallest model accepted, across its largest extent (mm). Below this nothing prints,
/// and such a size almost always means a file in metres or inches.
pub const MIN_MODEL_SIZE_MM: f64 = 0.1;

/// A model ready to be cut.
#[derive(Clone, Debug)]
pub struct Model {
    /// The closed, outward-wound mesh.
    pub mesh: Mesh,
    /// The file's size (bytes).
    pub bytes: u64,
    /// What repair did, when the file was not a closed solid as it came.
    pub repair: Option<RepairReport>,
}

/// Why a file is not a model cleave can cut.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The file could not be opened or read.
    #[error("cannot read the file: {0}")]
    Io(std::io::Error),
    /// The file is larger than the configured limit.
    #[error(
        "the file is {} MB, more than the {} MB cleave reads (max_input_mb)",
        mb(*size),
        mb(*limit)
    )]
    TooLarge {
        /// Its size (bytes).
        size: u64,
        /// The limit (bytes).
        limit: u64,
    },
    /// The bytes are not a usable STL file.
    #[error("{0}")]
    Stl(StlErrorKind),
    /// The bytes are not a usable OBJ file.
    #[error("{0}")]
    Obj(ObjError),
    /// The bytes are not a usable 3MF file.
    #[error("{0}")]
    ThreeMf(ThreeMfError),
    /// The file defines no triangle at all.
    #[error("the file has no triangles")]
    NoTriangles,
    /// The corners or faces cannot form a mesh (a NaN coordinate, say).
    #[error("{0}")]
    Mesh(InvalidMesh),
    /// A 3MF whose build places several separate models, read as one.
    #[error(
        "the 3MF file places {} separate models ({}); each is a model of its own",
        names.len(),
        names.join(", ")
    )]
    SeveralModels {
        /// Their names, in build order.
        names: Vec<String>,
    },
    /// The mesh is not a closed solid.
    #[error("{0}")]
    NotSolid(NotSolid),
    /// The mesh is not a closed solid, and repair cannot make it one safely.
    #[error("{} and cannot be repaired: {why}", what_is_wrong(topology))]
    Unrepairable {
        /// What is wrong with the surface as it came.
        topology: Topology,
        /// Why repair cannot make it a solid.
        why: Unrepairable,
    },
    /// Two of the model's shells share room, which only a boolean union resolves.
    #[error(
        "shells {} and {} of the model overlap: they need a boolean union, which cleave \
         does not do (merge them in a mesh editor first)",
        .0.a + 1,
        .0.b + 1
    )]
    Overlapping(crate::mesh::Overlap),
    /// The model is too small to print: probably in other units.
    #[error(
        "the model is {} mm across: is it in metres? scale it first (cleave reads STL in millimetres)",
        size_text(*size_mm)
    )]
    TooSmall {
        /// Its largest extent (mm).
        size_mm: f64,
    },
}

/// "the mesh is not watertight (3 open and 0 non-manifold edges)", or the winding.
fn what_is_wrong(t: &Topology) -> String {
    if t.is_closed() {
        format!(
            "the mesh's faces are not consistently wound ({} edges disagree)",
            t.misoriented_edges
        )
    } else {
        format!(
            "the mesh is not watertight ({} open and {} non-manifold edges)",
            t.boundary_edges, t.nonmanifold_edges
        )
    }
}

fn mb(bytes: u64) -> String {
    let mb = bytes as f64 / (1024.0 * 1024.0);
    if mb >= 10.0 {
        format!("{mb:.0}")
    } else {
        format!("{mb:.1}")
    }
}

/// A small length with enough digits to be read, without exponent notation.
fn size_text(mm: f64) -> String {
    if mm <= 0.0 || !mm.is_finite() {
        return "0".to_owned();
    }
    // Two significant digits, trailing zeros dropped: 0.00001, 0.05, 0.073.
    let digits = ((-mm.log10()).ceil().max(0.0) as usize + 1).min(12);
    let text = format!("{mm:.digits$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        text
    }
}

/// Reads the model in `path`, refusing a file larger than `max_bytes` before reading it.
pub fn read_model(path: &Path, max_bytes: u64) -> Result<Model, InputError> {
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    parse_model(&read_bytes(path, max_bytes)?, &name)
}

/// Whether a surface that is not a closed solid as it comes is repaired or refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Repair {
    /// Repaired as slicers do ([`crate::mesh::repair`]), and what was done reported.
    Allowed,
    /// Refused, as a file that needs repair.
    Refused,
}

/// Reads a file whole, refusing one larger than `max_bytes` before reading it.
pub fn read_bytes(path: &Path, max_bytes: u64) -> Result<Vec<u8>, InputError> {
    let file = std::fs::File::open(path).map_err(InputError::Io)?;
    let size = file.metadata().map_err(InputError::Io)?.len();
    if size > max_bytes {
        return Err(InputError::TooLarge {
            size,
            limit: max_bytes,
        });
    }
    let mut bytes = Vec::with_capacity(size as usize);
    // A file that grows while it is read is still held to the limit.
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(InputError::Io)?;
    if bytes.len() as u64 > max_bytes {
        return Err(InputError::TooLarge {
            size: bytes.len() as u64,
            limit: max_bytes,
        });
    }
    Ok(bytes)
}

/// Turns a file's bytes into a model, repairing it if need be; `name` is the file's
/// name, whose extension helps tell its format.
pub fn parse_model(bytes: &[u8], name: &str) -> Result<Model, InputError> {
    parse_model_with(bytes, name, Repair::Allowed)
}

/// Turns a file's bytes into a model; a surface that is not a closed solid is repaired
/// or refused, as `repair` says.
pub fn parse_model_with(bytes: &[u8], name: &str, repair_it: Repair) -> Result<Model, InputError> {
    let surface = read_surface(bytes, name)?;
    let t = topology(&surface.mesh);
    let (mesh, report) = if (t.is_closed() && t.is_oriented()) || repair_it == Repair::Refused {
        (surface.mesh, None)
    } else {
        let (mesh, report) =
            repair(&surface.mesh).map_err(|why| InputError::Unrepairable { topology: t, why })?;
        (mesh, Some(report))
    };
    let mesh = into_solid(mesh).map_err(InputError::NotSolid)?;
    if let Some(overlap) = crate::mesh::overlapping_shells(&mesh) {
        return Err(InputError::Overlapping(overlap));
    }
    let size_mm = mesh.aabb().map_or(0.0, |b| b.size().max_element());
    if size_mm < MIN_MODEL_SIZE_MM {
        return Err(InputError::TooSmall { size_mm });
    }
    Ok(Model {
        mesh,
        bytes: bytes.len() as u64,
        repair: report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube_stl(size: f64) -> Vec<u8> {
        let cube = crate::mesh::cuboid(glam::DVec3::ZERO, glam::DVec3::splat(size));
        let mut bytes = Vec::new();
        crate::mesh::write_stl_to(&mut bytes, &cube).unwrap();
        bytes
    }

    #[test]
    fn a_cube_in_metres_is_refused_with_its_size() {
        let e = parse_model(&cube_stl(1e-5), "c.stl").unwrap_err();
        assert!(matches!(e, InputError::TooSmall { .. }), "{e}");
        assert_eq!(
            e.to_string(),
            "the model is 0.00001 mm across: is it in metres? scale it first \
             (cleave reads STL in millimetres)"
        );
        assert!(parse_model(&cube_stl(0.2), "c.stl").is_ok());
        assert!(parse_model(&cube_stl(20.0), "c.stl").is_ok());
    }

    #[test]
    fn a_file_over_the_limit_is_refused_before_it_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.stl");
        let f = std::fs::File::create(&path).unwrap();
        // Sparse: a gigabyte that takes no disk and must not be read into memory.
        f.set_len(1 << 30).unwrap();
        let e = read_model(&path, DEFAULT_MAX_INPUT_BYTES).unwrap_err();
        assert_eq!(
            e.to_string(),
            "the file is 1024 MB, more than the 512 MB cleave reads (max_input_mb)"
        );
        std::fs::write(&path, cube_stl(10.0)).unwrap();
        assert!(read_model(&path, DEFAULT_MAX_INPUT_BYTES).is_ok());
        assert!(matches!(
            read_model(&path, 100),
            Err(InputError::TooLarge { size: 684, .. })
        ));
    }

    #[test]
    fn not_an_stl_says_so_once() {
        let e = parse_model(&[b'x'; 200], "x.stl").unwrap_err();
        let text = e.to_string();
        assert!(text.starts_with("not an STL file:"), "{text}");
        assert_eq!(text.matches("not an STL").count(), 1, "{text}");
    }
}
