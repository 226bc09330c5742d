//! Quadric decimation of a closed mesh for the search, with meshoptimizer.
//!
//! The search cuts the simplified copy and needs every piece closed, so a simplified
//! mesh is only handed out when it is itself closed and oriented; otherwise the caller
//! gets the input back and the search runs on full resolution (slower, but right).

use std::collections::HashMap;

use glam::DVec3;

use super::{Mesh, topology};

/// Below this many faces decimation saves little time and risks losing the shape.
const MIN_FACES: usize = 100;

/// meshopt stops collapsing once the surface would move by more than this fraction of
/// the mesh extent. Organic scans reach 10 % of their vertices at about 0.002 and never
/// meet it; low-poly CAD parts do, and keep their shape instead of reaching the count
/// (an arch of 144 faces lost 39 % of its volume with no bound, under 1 % with this one).
const MAX_RELATIVE_ERROR: f32 = 0.01;

/// Multipliers of the requested vertex fraction tried in turn when a result is not
/// closed: a gentler target usually avoids the collapse that broke it.
const RETRY_FACTORS: [f64; 5] = [1.0, 1.25, 1.5, 2.0, 3.0];

/// The outcome of [`simplify`].
#[derive(Clone, Debug)]
pub struct Simplified {
    /// The simplified mesh, or the input itself when `fell_back` (or when too small).
    pub mesh: Mesh,
    /// `mesh` is closed and consistently oriented.
    pub closed: bool,
    /// Vertex fraction finally asked of meshopt (1.0 when the input came back
    /// unchanged); the error bound may stop it with more vertices left.
    pub target_fraction: f64,
    /// The input came back unchanged because no closed simplification was found
    /// (or the input itself is not closed).
    pub fell_back: bool,
}

/// Decimates a closed mesh to about `vertex_fraction` of its vertices, keeping it closed.
///
/// Collapses that would move the surface by more than 1 % of the mesh extent are not
/// made, so a low-poly model may keep more vertices than asked.
///
/// Faces of the result are all [`FaceOrigin::Surface`](super::FaceOrigin). Inputs with
/// fewer than 100 faces, or a fraction of 1 or more, come back unchanged without
/// `fell_back`; an open input comes back unchanged with it.
pub fn simplify(mesh: &Mesh, vertex_fraction: f64) -> Simplified {
    let unchanged = |closed, fell_back| Simplified {
        mesh: mesh.clone(),
        closed,
        target_fraction: 1.0,
        fell_back,
    };
    let t = topology(mesh);
    if !(t.is_closed() && t.is_oriented()) || mesh.is_empty() {
        return unchanged(false, true);
    }
    let fraction = if vertex_fraction.is_nan() {
        1.0
    } else {
        vertex_fraction.max(0.0)
    };
    if mesh.face_count() < MIN_FACES || fraction >= 1.0 {
        return unchanged(true, false);
    }
    let positions: Vec<[f32; 3]> = mesh
        .vertices()
        .iter()
        .map(|v| v.as_vec3().to_array())
        .collect();
    // meshoptimizer is unchecked C++: give it only finite f32 positions (a finite f64
    // beyond f32's range would not be) and indices the Mesh invariant keeps in range.
    if positions.iter().flatten().any(|x| !x.is_finite()) {
        return unchanged(true, true);
    }
    let Ok(adapter) = meshopt::VertexDataAdapter::new(meshopt::typed_to_bytes(&positions), 12, 0)
    else {
        return unchanged(true, true);
    };
    let indices: Vec<u32> = mesh.faces().iter().flatten().copied().collect();
    let used_vertices = count_used(mesh);
    let volume = mesh.signed_volume();
    for factor in RETRY_FACTORS {
        let f = fraction * factor;
        if f >= 1.0 {
            break;
        }
        // A closed surface has F ≈ 2V, so V·f vertices take about 2·V·f triangles.
        let target_triangles = ((used_vertices as f64 * f).round() as usize).max(2) * 2;
        let out = meshopt::simplify(
            &indices,
            &adapter,
            target_triangles * 3,
            MAX_RELATIVE_ERROR,
            meshopt::SimplifyOptions::None,
            None,
        );
        // LockBorder would not help: a closed mesh has no border to lock. A volume that
        // changed sign means the surface folded through itself: as broken as an open one.
        if let Some(m) = rebuild(mesh.vertices(), &out)
            && m.signed_volume() * volume > 0.0
        {
            return Simplified {
                mesh: m,
                closed: true,
                target_fraction: f,
                fell_back: false,
            };
        }
    }
    unchanged(true, true)
}

fn count_used(mesh: &Mesh) -> usize {
    let mut used = vec![false; mesh.vertices().len()];
    for &i in mesh.faces().iter().flatten() {
        used[i as usize] = true;
    }
    used.into_iter().filter(|&u| u).count()
}

/// Turns meshopt's output into a compact mesh, or `None` if it is not closed and oriented.
fn rebuild(vertices: &[DVec3], indices: &[u32]) -> Option<Mesh> {
    let faces = drop_duplicate_triangles(indices);
    // meshopt indexes the original vertex array: keep only the vertices still used, in
    // order of first use, taking the exact f64 positions (meshopt does not move them).
    let mut remap: HashMap<u32, u32> = HashMap::with_capacity(faces.len() / 2 + 3);
    let mut kept = Vec::with_capacity(faces.len() / 2 + 3);
    let faces: Vec<[u32; 3]> = faces
        .into_iter()
        .map(|f| {
            f.map(|i| {
                *remap.entry(i).or_insert_with(|| {
                    kept.push(vertices[i as usize]);
                    kept.len() as u32 - 1
                })
            })
        })
        .collect();
    let m = Mesh::new(kept, faces).ok()?;
    let t = topology(&m);
    (!m.is_empty() && t.is_closed() && t.is_oriented()).then_some(m)
}

/// Drops every triangle whose vertex set occurs more than once.
///
/// meshoptimizer sometimes leaves a back-to-back pair (the same three vertices, wound
/// both ways): a zero-volume sliver whose edges are used four times. Without the pair
/// the surface around it is closed again.
fn drop_duplicate_triangles(indices: &[u32]) -> Vec<[u32; 3]> {
    let key = |t: &[u32]| {
        let mut k = [t[0], t[1], t[2]];
        k.sort_unstable();
        k
    };
    let mut seen: HashMap<[u32; 3], u32> = HashMap::with_capacity(indices.len() / 3);
    for t in indices.chunks_exact(3) {
        *seen.entry(key(t)).or_default() += 1;
    }
    indices
        .chunks_exact(3)
        .filter(|t| seen[&key(t)] == 1)
        .map(|t| [t[0], t[1], t[2]])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::trimesh::tests::cuboid;
    use std::time::Instant;

    /// A UV sphere: closed, outward wound, `2 + rings·(segments)` vertices.
    fn sphere(rings: u32, segments: u32) -> Mesh {
        let mut v = vec![DVec3::Z, -DVec3::Z];
        for r in 1..rings {
            let theta = std::f64::consts::PI * r as f64 / rings as f64;
            for s in 0..segments {
                let phi = std::f64::consts::TAU * s as f64 / segments as f64;
                v.push(DVec3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                ));
            }
        }
        let at = |r: u32, s: u32| 2 + (r - 1) * segments + s % segments;
        let mut f = Vec::new();
        for s in 0..segments {
            f.push([0, at(1, s), at(1, s + 1)]);
            f.push([1, at(rings - 1, s + 1), at(rings - 1, s)]);
            for r in 1..rings - 1 {
                f.push([at(r, s), at(r + 1, s), at(r + 1, s + 1)]);
                f.push([at(r, s), at(r + 1, s + 1), at(r, s + 1)]);
            }
        }
        Mesh::new(v, f).unwrap()
    }

    #[test]
    fn sphere_simplifies_closed() {
        let m = sphere(40, 80);
        assert!(m.signed_volume() > 0.0);
        let s = simplify(&m, 0.1);
        assert!(s.closed && !s.fell_back);
        let ratio = s.mesh.vertices().len() as f64 / m.vertices().len() as f64;
        assert!((0.08..=0.15).contains(&ratio), "ratio {ratio}");
        assert!(crate::mesh::check_closed(&s.mesh).is_ok());
    }

    #[test]
    fn open_mesh_comes_back_unchanged() {
        let (v, mut f, _) = sphere(20, 20).into_parts();
        f.pop();
        let open = Mesh::new(v, f).unwrap();
        let s = simplify(&open, 0.1);
        assert!(s.fell_back && !s.closed);
        assert_eq!(s.mesh, open);
        assert_eq!(s.target_fraction, 1.0);
    }

    #[test]
    fn small_mesh_comes_back_unchanged() {
        let cube = cuboid(DVec3::ZERO, DVec3::ONE);
        let s = simplify(&cube, 0.1);
        assert!(s.closed && !s.fell_back);
        assert_eq!(s.mesh, cube);
    }

    #[test]
    fn back_to_back_pair_is_dropped() {
        let idx = [0, 1, 2, 3, 4, 5, 3, 5, 4, 6, 7, 8];
        assert_eq!(drop_duplicate_triangles(&idx), [[0, 1, 2], [6, 7, 8]]);
    }

    fn check_tenth(name: &str) {
        let Some(m) = crate::test_meshes::load(name) else {
            return;
        };
        let start = Instant::now();
        let s = simplify(&m, 0.1);
        let ms = start.elapsed().as_secs_f64() * 1e3;
        let (v0, v1) = (m.vertices().len(), s.mesh.vertices().len());
        let (vol0, vol1) = (m.signed_volume(), s.mesh.signed_volume());
        eprintln!(
            "{name}: V {v0} F {} -> V {v1} F {} ({:.1} %), fraction {}, volume {:+.3} %, {ms:.1} ms",
            m.face_count(),
            s.mesh.face_count(),
            100.0 * v1 as f64 / v0 as f64,
            s.target_fraction,
            100.0 * (vol1 - vol0) / vol0,
        );
        assert!(s.closed && !s.fell_back, "{name} fell back");
        assert!(crate::mesh::check_closed(&s.mesh).is_ok());
        let ratio = v1 as f64 / v0 as f64;
        assert!(
            (0.10..=0.15).contains(&ratio),
            "{name}: vertex ratio {ratio}"
        );
        assert!(
            ((vol1 - vol0) / vol0).abs() < 0.02,
            "{name}: volume {vol0} -> {vol1}"
        );
    }

    #[test]
    fn low_poly_cad_part_keeps_its_shape() {
        let Some(m) = crate::test_meshes::load("synthetic/arch.stl") else {
            return;
        };
        let s = simplify(&m, 0.1);
        assert!(s.closed && !s.fell_back);
        assert!(s.mesh.face_count() < m.face_count());
        let (vol0, vol1) = (m.signed_volume(), s.mesh.signed_volume());
        assert!(
            ((vol1 - vol0) / vol0).abs() < 0.02,
            "volume {vol0} -> {vol1}"
        );
    }

    #[test]
    fn bunny_to_a_tenth() {
        check_tenth("bunny.stl");
    }

    #[test]
    fn horse_to_a_tenth() {
        check_tenth("horse.stl");
    }

    #[test]
    fn dolphin_to_a_tenth() {
        check_tenth("dolphin.stl");
    }
}
