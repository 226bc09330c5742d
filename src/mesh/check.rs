//! Topology checks: is a mesh closed, is it consistently oriented.

use super::Mesh;

/// What the edge structure of a mesh says about it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Topology {
    /// Undirected edges used by exactly one face (holes in the surface).
    pub boundary_edges: usize,
    /// Undirected edges used by more than two faces.
    pub nonmanifold_edges: usize,
    /// Edges shared by two faces that run the same way (winding flips across them).
    pub misoriented_edges: usize,
}

impl Topology {
    /// Every edge is shared by exactly two faces.
    pub fn is_closed(&self) -> bool {
        self.boundary_edges == 0 && self.nonmanifold_edges == 0
    }

    /// No two neighbouring faces disagree on winding.
    pub fn is_oriented(&self) -> bool {
        self.misoriented_edges == 0
    }
}

/// Why a mesh is not a closed, consistently oriented surface.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "mesh is not closed and oriented: {} boundary, {} non-manifold and {} misoriented edges",
    .0.boundary_edges, .0.nonmanifold_edges, .0.misoriented_edges
)]
pub struct TopologyError(pub Topology);

/// Counts boundary, non-manifold and misoriented edges.
pub fn topology(mesh: &Mesh) -> Topology {
    // Key every directed edge by its undirected pair plus one bit for direction, then
    // sort: each undirected edge becomes a run whose length and bits tell its story.
    let mut keys: Vec<u64> = Vec::with_capacity(mesh.face_count() * 3);
    for f in mesh.faces() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            let (lo, hi, dir) = if a < b { (a, b, 0) } else { (b, a, 1) };
            keys.push(((lo as u64) << 33) | ((hi as u64) << 1) | dir);
        }
    }
    keys.sort_unstable();
    let mut t = Topology::default();
    let mut i = 0;
    while i < keys.len() {
        let edge = keys[i] >> 1;
        let mut j = i;
        let mut forward = 0;
        while j < keys.len() && keys[j] >> 1 == edge {
            forward += (keys[j] & 1 == 0) as usize;
            j += 1;
        }
        match j - i {
            1 => t.boundary_edges += 1,
            2 if forward != 1 => t.misoriented_edges += 1,
            2 => {}
            _ => t.nonmanifold_edges += 1,
        }
        i = j;
    }
    t
}

/// Succeeds when every edge is shared by exactly two faces running opposite ways.
pub fn check_closed(mesh: &Mesh) -> Result<(), TopologyError> {
    let t = topology(mesh);
    if t.is_closed() && t.is_oriented() {
        Ok(())
    } else {
        Err(TopologyError(t))
    }
}

/// Why a mesh cannot be cut or printed as a solid.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum NotSolid {
    /// The surface has holes or edges shared by more than two faces.
    #[error(
        "the mesh is not watertight ({} open and {} non-manifold edges); repair it first",
        .0.boundary_edges, .0.nonmanifold_edges
    )]
    Open(Topology),
    /// Neighbouring faces disagree on which side is outside.
    #[error("the mesh's faces are not consistently wound ({} edges disagree); repair it first", .0.misoriented_edges)]
    Misoriented(Topology),
    /// The surface encloses no volume.
    #[error("the mesh encloses no volume")]
    NoVolume,
}

/// Checks that `mesh` is a closed, consistently oriented solid and turns it outward if
/// the file had it inside out (negative volume), which some exporters do.
pub fn into_solid(mut mesh: Mesh) -> Result<Mesh, NotSolid> {
    let t = topology(&mesh);
    if !t.is_closed() {
        return Err(NotSolid::Open(t));
    }
    if !t.is_oriented() {
        return Err(NotSolid::Misoriented(t));
    }
    let volume = mesh.signed_volume();
    if volume == 0.0 || !volume.is_finite() {
        return Err(NotSolid::NoVolume);
    }
    if volume < 0.0 {
        mesh.flip_winding();
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::trimesh::tests::cuboid;
    use glam::DVec3;

    #[test]
    fn cube_is_closed() {
        assert!(check_closed(&cuboid(DVec3::ZERO, DVec3::ONE)).is_ok());
    }

    #[test]
    fn missing_face_leaves_three_boundary_edges() {
        let (v, mut f, _) = cuboid(DVec3::ZERO, DVec3::ONE).into_parts();
        f.pop();
        let t = topology(&Mesh::new(v, f).unwrap());
        assert_eq!(t.boundary_edges, 3);
        assert!(!t.is_closed());
    }

    #[test]
    fn inside_out_solid_is_turned_right() {
        let mut m = cuboid(DVec3::ZERO, DVec3::ONE);
        m.flip_winding();
        let m = into_solid(m).unwrap();
        assert!(m.signed_volume() > 0.0);
    }

    #[test]
    fn one_flipped_face_is_misoriented() {
        let (v, mut f, _) = cuboid(DVec3::ZERO, DVec3::ONE).into_parts();
        f[0].swap(1, 2);
        let t = topology(&Mesh::new(v, f).unwrap());
        assert!(t.is_closed());
        assert_eq!(t.misoriented_edges, 3);
    }
}
