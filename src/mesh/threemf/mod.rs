//! 3MF in and out: the core specification's mesh objects, components and build items.
//!
//! `read` turns a package into the meshes its build places; `write` writes objects
//! with their placements, the subset every slicer opens. Slicer project metadata
//! (PrusaSlicer's configs, Bambu's plates) is neither read nor written.

mod archive;
mod read;
mod write;

pub use read::{Item, read_items};
pub use write::{Placed, write_3mf};

/// The core specification's XML namespace.
pub(crate) const CORE_NS: &str = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02";

/// The relationship type that names a package's model part.
pub(crate) const MODEL_REL_TYPE: &str =
    "http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel";

/// How much a package may hold before it is refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Largest inflated size of any one part (bytes).
    pub max_part_bytes: u64,
    /// Most triangles, and most corners, the whole build may place, repeated
    /// components included.
    pub max_triangles: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            // The XML of a ten-million-triangle mesh, about what a 512 MB binary STL holds.
            max_part_bytes: 2 << 30,
            max_triangles: 20_000_000,
        }
    }
}

/// Why bytes are not a 3MF package cleave can read.
#[derive(Debug, thiserror::Error)]
pub enum ThreeMfError {
    /// Not a zip archive at all.
    #[error("not a 3MF file: it is not a zip archive ({0})")]
    NotZip(String),
    /// The package has no model part where its relationships say, or none at all.
    #[error("not a 3MF file: it has no model part {0}")]
    NoModelPart(String),
    /// A part inflates beyond the limit: a zip bomb, or far more than any model.
    #[error(
        "{part} inflates to more than {} MB, more than cleave unpacks from one part",
        limit >> 20
    )]
    PartTooLarge {
        /// The part.
        part: String,
        /// The limit (bytes).
        limit: u64,
    },
    /// A part cannot be inflated (a damaged archive, an unsupported compression).
    #[error("{part} cannot be unpacked: {reason}")]
    Unpack {
        /// The part.
        part: String,
        /// The archive's reason.
        reason: String,
    },
    /// A part is not well-formed XML.
    #[error("{part} is not valid XML{}: {reason}", offset.map(|o| format!(" (at byte {o})")).unwrap_or_default())]
    Xml {
        /// The part.
        part: String,
        /// Where the parser stopped, when known.
        offset: Option<u64>,
        /// The parser's reason.
        reason: String,
    },
    /// Well-formed XML that breaks the 3MF model's rules.
    #[error("{part}: {what}")]
    Invalid {
        /// The part.
        part: String,
        /// What is wrong.
        what: String,
    },
    /// A build item or component names an object that is not defined.
    #[error("{part} has no object {id}, which the model refers to")]
    MissingObject {
        /// The part that should hold it.
        part: String,
        /// The object id.
        id: u32,
    },
    /// Components that contain each other.
    #[error("{part}: object {id} contains itself through its components")]
    Cycle {
        /// The part.
        part: String,
        /// An object on the loop.
        id: u32,
    },
    /// The build places more triangles than the limit.
    #[error("the build places more than {limit} triangles, more than cleave reads")]
    TooManyTriangles {
        /// The limit.
        limit: u64,
    },
    /// Nothing is placed on the build plate.
    #[error("the 3MF file places no object on its build plate")]
    EmptyBuild,
}

/// Groups build items into models: items whose bounding boxes overlap or touch were
/// placed together as one assembly and form one model (named after the first); items
/// that stand apart are models of their own. Build order is kept.
pub fn group_items(items: Vec<Item>) -> Vec<Item> {
    // Touching within a micrometre counts: an assembly's parts meet at faces.
    const TOUCH_MM: f64 = 1e-3;
    let boxes: Vec<Option<(glam::DVec3, glam::DVec3)>> = items
        .iter()
        .map(|item| {
            let first = *item.vertices.first()?;
            Some(
                item.vertices
                    .iter()
                    .fold((first, first), |(lo, hi), &v| (lo.min(v), hi.max(v))),
            )
        })
        .collect();
    let mut group: Vec<usize> = (0..items.len()).collect();
    fn root(group: &mut [usize], mut k: usize) -> usize {
        while group[k] != k {
            group[k] = group[group[k]];
            k = group[k];
        }
        k
    }
    for a in 0..items.len() {
        for b in a + 1..items.len() {
            let (Some((alo, ahi)), Some((blo, bhi))) = (boxes[a], boxes[b]) else {
                continue;
            };
            let apart =
                (alo - bhi).max_element() > TOUCH_MM || (blo - ahi).max_element() > TOUCH_MM;
            if !apart {
                let (ra, rb) = (root(&mut group, a), root(&mut group, b));
                group[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    let mut models: Vec<Item> = Vec::new();
    let mut slot: std::collections::HashMap<usize, usize> = std::collections::HashMap::new();
    for (k, item) in items.into_iter().enumerate() {
        let r = root(&mut group, k);
        match slot.get(&r) {
            Some(&m) => {
                let model = &mut models[m];
                let base = model.vertices.len() as u32;
                model.vertices.extend(item.vertices);
                model
                    .faces
                    .extend(item.faces.iter().map(|f| f.map(|v| v + base)));
            }
            None => {
                slot.insert(r, models.len());
                models.push(item);
            }
        }
    }
    models
}

#[cfg(test)]
mod tests;
