//! The indexed triangle mesh every other module works on.

use std::sync::OnceLock;

use glam::{DMat3, DVec3};

use super::enclosed::enclosed_vertices;

/// Where a face of a mesh came from: the model's own surface, or the cap of a cut.
///
/// Later stages use the cut id to find which pieces mate along which cut and to put
/// labels on cut faces.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize)]
pub enum FaceOrigin {
    /// A face of the original model (possibly a fragment of one).
    #[default]
    Surface,
    /// A face of the cap that closes the section of cut number `.0`.
    Cap(u32),
    /// A wall or end of a connector hole drilled into the cap of cut number `.0`.
    Hole(u32),
}

/// A triangle mesh in f64 with shared vertices.
///
/// Invariants (kept by every constructor): every index in `faces` is below
/// `vertices.len()`, every vertex is finite, and `origins.len() == faces.len()`.
/// Faces are wound counter-clockwise seen from outside (right-hand rule gives the
/// outward normal) when the mesh is consistently oriented.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    vertices: Vec<DVec3>,
    faces: Vec<[u32; 3]>,
    origins: Vec<FaceOrigin>,
    /// [`Mesh::volume_and_centroid`], once asked: a piece is asked for it by the split,
    /// the objective and the pose search in turn. Cleared by every change of geometry.
    /// (Boxed, so that a mesh stays small to move.)
    mass: OnceLock<Box<(f64, DVec3)>>,
    /// Per vertex, whether it is enclosed by its neighbours and so a corner of no
    /// piece's convex hull (see `enclosed.rs`); `None` when not worked out or when no
    /// vertex is. Kept by a split for the vertices it leaves untouched, dropped by every
    /// change of geometry.
    enclosed: Option<Vec<bool>>,
}

/// Meshes are equal when their parts are; whether the volume was asked yet, or which
/// vertices are enclosed, is no part of the mesh.
impl PartialEq for Mesh {
    fn eq(&self, other: &Mesh) -> bool {
        self.vertices == other.vertices
            && self.faces == other.faces
            && self.origins == other.origins
    }
}

/// Axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Smallest corner.
    pub min: DVec3,
    /// Largest corner.
    pub max: DVec3,
}

impl Aabb {
    /// Edge lengths of the box.
    pub fn size(&self) -> DVec3 {
        self.max - self.min
    }

    /// Length of the box diagonal: the scale that tolerances are relative to.
    pub fn diagonal(&self) -> f64 {
        self.size().length()
    }

    /// Centre of the box.
    pub fn center(&self) -> DVec3 {
        (self.min + self.max) * 0.5
    }
}

impl Mesh {
    /// Builds a mesh of surface faces, checking indices and finiteness.
    pub fn new(vertices: Vec<DVec3>, faces: Vec<[u32; 3]>) -> Result<Mesh, InvalidMesh> {
        let origins = vec![FaceOrigin::Surface; faces.len()];
        Mesh::with_origins(vertices, faces, origins)
    }

    /// Builds a mesh whose faces carry the given origins, checking every invariant.
    pub fn with_origins(
        vertices: Vec<DVec3>,
        faces: Vec<[u32; 3]>,
        origins: Vec<FaceOrigin>,
    ) -> Result<Mesh, InvalidMesh> {
        if let Some(i) = vertices.iter().position(|v| !v.is_finite()) {
            return Err(InvalidMesh::NonFiniteVertex { vertex: i });
        }
        let n = vertices.len();
        if let Some(f) = faces
            .iter()
            .position(|f| f.iter().any(|&i| i as usize >= n))
        {
            return Err(InvalidMesh::IndexOutOfRange { face: f });
        }
        if origins.len() != faces.len() {
            return Err(InvalidMesh::OriginCount {
                faces: faces.len(),
                origins: origins.len(),
            });
        }
        Ok(Mesh {
            vertices,
            faces,
            origins,
            mass: OnceLock::new(),
            enclosed: None,
        })
    }

    /// Builds a mesh from parts the caller has already made valid.
    pub(crate) fn from_parts_unchecked(
        vertices: Vec<DVec3>,
        faces: Vec<[u32; 3]>,
        origins: Vec<FaceOrigin>,
    ) -> Mesh {
        debug_assert!(origins.len() == faces.len());
        debug_assert!(
            faces
                .iter()
                .all(|f| f.iter().all(|&i| (i as usize) < vertices.len()))
        );
        Mesh {
            vertices,
            faces,
            origins,
            mass: OnceLock::new(),
            enclosed: None,
        }
    }

    /// This mesh with its enclosed vertices marked (see [`Mesh::enclosed_vertices`]):
    /// worth it for a mesh that will be cut many times, whose pieces' hulls then skip them.
    pub fn with_enclosed_vertices(mut self) -> Mesh {
        let diagonal = self.aabb().map_or(0.0, |b| b.diagonal());
        let marks = enclosed_vertices(&self.vertices, &self.faces, diagonal);
        // None marked (a convex mesh): nothing for the splits to carry.
        self.enclosed = marks.iter().any(|&e| e).then_some(marks);
        self
    }

    /// Per vertex, whether it lies strictly inside the convex hull of its neighbours, so
    /// that no piece keeping it whole has it as a hull corner; `None` when not worked
    /// out, or when none is.
    pub fn enclosed_vertices(&self) -> Option<&[bool]> {
        self.enclosed.as_deref()
    }

    /// This mesh with the given marks of enclosed vertices (one per vertex), as a split
    /// or a separation into components carries them over.
    pub(crate) fn with_enclosed(mut self, enclosed: Option<Vec<bool>>) -> Mesh {
        debug_assert!(
            enclosed
                .as_ref()
                .is_none_or(|e| e.len() == self.vertices.len())
        );
        self.enclosed = enclosed;
        self
    }

    /// Vertex positions.
    pub fn vertices(&self) -> &[DVec3] {
        &self.vertices
    }

    /// Faces as triples of vertex indices.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// The origin of each face, parallel to [`Mesh::faces`].
    pub fn origins(&self) -> &[FaceOrigin] {
        &self.origins
    }

    /// Takes the mesh apart.
    pub fn into_parts(self) -> (Vec<DVec3>, Vec<[u32; 3]>, Vec<FaceOrigin>) {
        (self.vertices, self.faces, self.origins)
    }

    /// Number of faces.
    pub fn face_count(&self) -> usize {
        self.faces.len()
    }

    /// True when the mesh has no faces.
    pub fn is_empty(&self) -> bool {
        self.faces.is_empty()
    }

    /// The three corner positions of face `f`.
    #[inline]
    pub fn triangle(&self, f: usize) -> [DVec3; 3] {
        let [a, b, c] = self.faces[f];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Twice-area vector of face `f` (its direction is the face normal).
    #[inline]
    pub fn face_cross(&self, f: usize) -> DVec3 {
        let [a, b, c] = self.triangle(f);
        (b - a).cross(c - a)
    }

    /// Bounding box of the vertices that faces use, or `None` for an empty mesh.
    pub fn aabb(&self) -> Option<Aabb> {
        if self.vertices.is_empty() {
            return None;
        }
        let mut min = DVec3::splat(f64::INFINITY);
        let mut max = DVec3::splat(f64::NEG_INFINITY);
        for v in &self.vertices {
            min = min.min(*v);
            max = max.max(*v);
        }
        Some(Aabb { min, max })
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        (0..self.faces.len())
            .map(|f| self.face_cross(f).length())
            .sum::<f64>()
            * 0.5
    }

    /// Area of the faces whose origin satisfies `keep`.
    pub fn area_where(&self, keep: impl Fn(FaceOrigin) -> bool) -> f64 {
        (0..self.faces.len())
            .filter(|&f| keep(self.origins[f]))
            .map(|f| self.face_cross(f).length())
            .sum::<f64>()
            * 0.5
    }

    /// Signed volume (positive when faces are wound outward). Meaningful for closed meshes.
    pub fn signed_volume(&self) -> f64 {
        self.volume_and_centroid().0
    }

    /// Signed volume and the centre of mass of the enclosed solid (uniform density).
    ///
    /// Tetrahedra are taken against the bounding-box centre rather than the origin, so
    /// a model far from the origin loses no precision to cancellation.
    pub fn volume_and_centroid(&self) -> (f64, DVec3) {
        **self
            .mass
            .get_or_init(|| Box::new(self.compute_volume_and_centroid()))
    }

    fn compute_volume_and_centroid(&self) -> (f64, DVec3) {
        let o = self.aabb().map(|b| b.center()).unwrap_or(DVec3::ZERO);
        let mut six_vol = 0.0;
        let mut moment = DVec3::ZERO;
        for f in 0..self.faces.len() {
            let [a, b, c] = self.triangle(f);
            let (a, b, c) = (a - o, b - o, c - o);
            let v = a.dot(b.cross(c));
            six_vol += v;
            moment += (a + b + c) * v;
        }
        let vol = six_vol / 6.0;
        let centroid = if six_vol.abs() > 0.0 {
            o + moment / (4.0 * six_vol)
        } else {
            o
        };
        (vol, centroid)
    }

    /// Reverses the winding of every face (turns an inside-out mesh right).
    pub fn flip_winding(&mut self) {
        self.mass = OnceLock::new();
        self.enclosed = None;
        for f in &mut self.faces {
            f.swap(1, 2);
        }
    }

    /// Applies `p ↦ rotation · p + translation` to every vertex.
    ///
    /// A proper rotation keeps the winding outward; callers must not pass reflections.
    pub fn transform(&mut self, rotation: DMat3, translation: DVec3) {
        self.mass = OnceLock::new();
        self.enclosed = None;
        for v in &mut self.vertices {
            *v = rotation * *v + translation;
        }
    }

    /// Rewrites every face's origin (for renumbering cuts).
    pub fn map_origins(&mut self, f: impl Fn(FaceOrigin) -> FaceOrigin) {
        for o in &mut self.origins {
            *o = f(*o);
        }
    }

    /// Moves every vertex by `offset`.
    pub fn translate(&mut self, offset: DVec3) {
        self.mass = OnceLock::new();
        self.enclosed = None;
        for v in &mut self.vertices {
            *v += offset;
        }
    }
}

/// A mesh whose parts break an invariant of [`Mesh`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidMesh {
    /// A vertex has a NaN or infinite coordinate.
    #[error("vertex {vertex} has a NaN or infinite coordinate")]
    NonFiniteVertex {
        /// Index of the first such vertex.
        vertex: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to a vertex that does not exist")]
    IndexOutOfRange {
        /// Index of the first such face.
        face: usize,
    },
    /// The origins list does not match the faces list.
    #[error("{origins} face origins given for {faces} faces")]
    OriginCount {
        /// Number of faces.
        faces: usize,
        /// Number of origins.
        origins: usize,
    },
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Two meshes as one (their vertex ids shifted apart).
    pub(crate) fn merged(a: Mesh, b: Mesh) -> Mesh {
        let (mut v, mut f, _) = a.into_parts();
        let off = v.len() as u32;
        let (bv, bf, _) = b.into_parts();
        v.extend(bv);
        f.extend(bf.iter().map(|t| t.map(|i| i + off)));
        Mesh::new(v, f).unwrap()
    }

    /// An axis-aligned box `[min, max]`, outward wound: 12 faces, 8 vertices.
    pub(crate) fn cuboid(min: DVec3, max: DVec3) -> Mesh {
        let v = (0..8)
            .map(|i| {
                DVec3::new(
                    if i & 1 == 0 { min.x } else { max.x },
                    if i & 2 == 0 { min.y } else { max.y },
                    if i & 4 == 0 { min.z } else { max.z },
                )
            })
            .collect();
        let f = vec![
            [0, 2, 1],
            [1, 2, 3], // z = min
            [4, 5, 6],
            [5, 7, 6], // z = max
            [0, 1, 4],
            [1, 5, 4], // y = min
            [2, 6, 3],
            [3, 6, 7], // y = max
            [0, 4, 2],
            [2, 4, 6], // x = min
            [1, 3, 5],
            [3, 7, 5], // x = max
        ];
        Mesh::new(v, f).unwrap()
    }

    #[test]
    fn unit_cube_has_known_measures() {
        let m = cuboid(DVec3::ZERO, DVec3::ONE);
        assert!((m.signed_volume() - 1.0).abs() < 1e-12);
        assert!((m.area() - 6.0).abs() < 1e-12);
        let (_, c) = m.volume_and_centroid();
        assert!((c - DVec3::splat(0.5)).length() < 1e-12);
    }

    #[test]
    fn flipped_cube_has_negative_volume() {
        let mut m = cuboid(DVec3::ZERO, DVec3::new(2.0, 3.0, 4.0));
        m.flip_winding();
        assert!((m.signed_volume() + 24.0).abs() < 1e-9);
    }

    #[test]
    fn volume_asked_before_a_change_is_not_stale_after_it() {
        let mut m = cuboid(DVec3::ZERO, DVec3::new(2.0, 3.0, 4.0));
        let before = m.volume_and_centroid();
        assert!((before.0 - 24.0).abs() < 1e-9);
        m.translate(DVec3::X);
        assert!((m.volume_and_centroid().1 - before.1 - DVec3::X).length() < 1e-12);
        m.transform(
            DMat3::from_rotation_z(std::f64::consts::FRAC_PI_2),
            DVec3::ZERO,
        );
        assert!((m.volume_and_centroid().1 - DVec3::new(-1.5, 2.0, 2.0)).length() < 1e-12);
        m.flip_winding();
        assert!((m.signed_volume() + 24.0).abs() < 1e-9);
        // A copy that never asked equals one that did.
        let (v, f, o) = m.clone().into_parts();
        assert_eq!(Mesh::with_origins(v, f, o).unwrap(), m);
    }

    #[test]
    fn constructor_rejects_bad_parts() {
        assert_eq!(
            Mesh::new(vec![DVec3::NAN], vec![]),
            Err(InvalidMesh::NonFiniteVertex { vertex: 0 })
        );
        assert_eq!(
            Mesh::new(vec![DVec3::ZERO; 3], vec![[0, 1, 3]]),
            Err(InvalidMesh::IndexOutOfRange { face: 0 })
        );
    }
}
