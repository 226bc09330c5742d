//! Vertices enclosed by their neighbours: those no piece's convex hull can have as a
//! corner, found once on the model so that every piece's hull is built from fewer
//! points.
//!
//! A vertex `v` whose neighbours' directions `u − v` surround it (no plane through
//! `v` has them all on one side) lies strictly inside the convex hull of its
//! neighbours, so it is a corner of no convex hull of points that include them: of no
//! piece that keeps `v` with its whole star. Saddles and the noise of a scanned
//! surface are like that: about 40 % of the bunny's vertices.
//!
//! A split keeps the mark only for vertices whose faces all lie strictly on one side
//! of the plane (`split.rs`): their neighbours are still there, unmoved. Any other
//! change of the geometry drops the marks.

use glam::DVec3;
use rayon::prelude::*;

/// How far (relative to the bounding-box diagonal) neighbours must lie on each side of
/// every plane through the vertex and two of its neighbours: ten times the joggle of
/// the hull (`hull.rs`), so a marked vertex is inside by more than the hull's own
/// rounding and leaving it out changes no facet.
const MARGIN_REL: f64 = 1e-7;

/// Per vertex of the mesh given by `vertices` and `faces`: whether it is enclosed by
/// its neighbours (see the module doc). `diagonal` is the mesh's bounding-box diagonal.
pub(crate) fn enclosed_vertices(
    vertices: &[DVec3],
    faces: &[[u32; 3]],
    diagonal: f64,
) -> Vec<bool> {
    // Each face's three directed edges, grouped by their first corner: a vertex's
    // neighbours (once each on a closed manifold surface; a repeat changes nothing).
    let n = vertices.len();
    let mut start = vec![0u32; n + 1];
    for f in faces {
        for &v in f {
            start[v as usize + 1] += 1;
        }
    }
    for v in 0..n {
        start[v + 1] += start[v];
    }
    let mut fill = start.clone();
    let mut targets = vec![0u32; start[n] as usize];
    for f in faces {
        for k in 0..3 {
            let (a, b) = (f[k] as usize, f[(k + 1) % 3]);
            targets[fill[a] as usize] = b;
            fill[a] += 1;
        }
    }
    let margin = MARGIN_REL * diagonal;
    // About 1 µs a vertex: worth both cores on a full model (35 k vertices).
    (0..n)
        .into_par_iter()
        .map_init(Vec::new, |w: &mut Vec<DVec3>, v| {
            let p = vertices[v];
            w.clear();
            w.extend(
                targets[start[v] as usize..start[v + 1] as usize]
                    .iter()
                    .map(|&u| vertices[u as usize] - p),
            );
            surrounded(w, margin)
        })
        .collect()
}

/// Whether no plane through the origin has all of `w` on one side, with `margin` to
/// spare: every plane spanned by two of them has one on each side farther than that.
///
/// A set of directions that some closed half-space holds is held by one whose plane
/// contains two of them (a facet of the cone they span), so the planes through pairs
/// are the only ones to try.
fn surrounded(w: &[DVec3], margin: f64) -> bool {
    let mut any_plane = false;
    for (i, a) in w.iter().enumerate() {
        for b in &w[i + 1..] {
            let n = a.cross(*b);
            let len = n.length();
            if len.is_nan() || len <= 0.0 {
                continue;
            }
            let n = n / len;
            let (mut above, mut below) = (false, false);
            for c in w {
                let d = n.dot(*c);
                above |= d > margin;
                below |= d < -margin;
            }
            if !(above && below) {
                return false;
            }
            any_plane = true;
        }
    }
    any_plane
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fan around a centre vertex 0 at the origin, the ring at heights `z`.
    fn fan(z: &[f64]) -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let m = z.len();
        let mut v = vec![DVec3::ZERO];
        for (k, &h) in z.iter().enumerate() {
            let a = std::f64::consts::TAU * k as f64 / m as f64;
            v.push(DVec3::new(a.cos(), a.sin(), h));
        }
        let f = (0..m as u32)
            .map(|k| [0, 1 + k, 1 + (k + 1) % m as u32])
            .collect();
        (v, f)
    }

    #[test]
    fn a_saddle_is_enclosed_and_a_peak_a_dimple_and_a_flat_vertex_are_not() {
        let diagonal = 3.0;
        let mark = |z: &[f64]| {
            let (v, f) = fan(z);
            enclosed_vertices(&v, &f, diagonal)[0]
        };
        assert!(mark(&[0.3, -0.3, 0.3, -0.3, 0.3, -0.3]));
        // Every neighbour below: a peak, a corner of any hull.
        assert!(!mark(&[-0.3; 6]));
        // Every neighbour above: a dimple. It cannot be a hull corner either, but its
        // neighbours alone do not show it, and an unmarked vertex is only slower.
        assert!(!mark(&[0.3; 6]));
        // Flat: on the hull's boundary when the flat is a facet.
        assert!(!mark(&[0.0; 6]));
        // A saddle shallower than the margin is left alone.
        assert!(!mark(&[1e-8, -1e-8, 1e-8, -1e-8, 1e-8, -1e-8]));
    }

    #[test]
    fn no_corner_of_a_box_is_enclosed() {
        let m = crate::mesh::cuboid(DVec3::ZERO, DVec3::new(3.0, 2.0, 1.0));
        let d = m.aabb().unwrap().diagonal();
        assert!(
            enclosed_vertices(m.vertices(), m.faces(), d)
                .iter()
                .all(|&e| !e)
        );
    }
}
