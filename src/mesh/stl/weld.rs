//! Welding facets into an indexed mesh: corners with identical coordinates become one
//! vertex.

use std::collections::HashMap;
use std::collections::hash_map::Entry;

use glam::DVec3;

use super::error::StlErrorKind;
use super::file::{StlFile, StlFormat};
use crate::mesh::{FaceOrigin, Mesh};

/// Collects facets into an indexed mesh, welding corners with identical coordinates.
#[derive(Default)]
pub(super) struct Welder {
    index: HashMap<[u32; 3], u32>,
    vertices: Vec<DVec3>,
    faces: Vec<[u32; 3]>,
    pub(super) facets: usize,
    degenerate: usize,
}

impl Welder {
    pub(super) fn with_capacity(facets: usize) -> Welder {
        // A closed mesh has about half as many vertices as faces.
        Welder {
            index: HashMap::with_capacity(facets / 2),
            vertices: Vec::with_capacity(facets / 2),
            faces: Vec::with_capacity(facets),
            ..Welder::default()
        }
    }

    /// Adds the next facet of the file.
    pub(super) fn add(&mut self, corners: [[f32; 3]; 3]) -> Result<(), StlErrorKind> {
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

    pub(super) fn finish(self, format: StlFormat) -> Result<StlFile, StlErrorKind> {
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
