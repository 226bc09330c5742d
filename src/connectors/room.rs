//! Whether every joint of a piece can hold a connector: the search's quick test.
//!
//! A joint is an island of a cut face. It holds a connector when a disc of the least
//! footprint (the smallest pin's hole plus the minimum wall) fits inside it. The test
//! tries the centroids of the island's cap triangles, largest first, and stops at the
//! first with room: a fat island answers at its first triangle, and only a thin one
//! pays for the full search. It can miss a spot between centroids, so it errs toward
//! "no room"; the connectors placed after the cut are the final word.

use glam::DVec3;

use super::segment_distance;
use crate::mesh::{FaceOrigin, Mesh};

/// Marks an empty slot of the edge table.
const NONE: u32 = u32::MAX;

/// Centroids tried per island, of its largest triangles: a cap is triangulated without
/// inner points, so a roomy island's largest triangles span its middle.
const CANDIDATES: usize = 12;

/// How far short of holding a connector the joints of `mesh` fall: for each island of
/// each cut face, `1 − r / radius` where `r` is the largest clear radius found (0 when a
/// disc of `radius` fits), summed.
pub fn joint_shortfall(mesh: &Mesh, radius: f64) -> f64 {
    let faces: Vec<(u32, usize)> = mesh
        .origins()
        .iter()
        .enumerate()
        .filter_map(|(f, o)| match o {
            FaceOrigin::Cap(c) => Some((*c, f)),
            _ => None,
        })
        .collect();
    if faces.is_empty() || radius <= 0.0 {
        return 0.0;
    }
    let mut by_cut = faces;
    by_cut.sort_unstable();
    let mut total = 0.0;
    let mut start = 0;
    while start < by_cut.len() {
        let cut = by_cut[start].0;
        let end = start + by_cut[start..].partition_point(|&(c, _)| c == cut);
        let group: Vec<usize> = by_cut[start..end].iter().map(|&(_, f)| f).collect();
        total += cut_shortfall(mesh, &group, radius);
        start = end;
    }
    total
}

/// The shortfall of the islands one cut's cap faces form.
fn cut_shortfall(mesh: &Mesh, faces: &[usize], radius: f64) -> f64 {
    // Directed edges with their face (by position in `faces`), in a hash table keyed
    // by the edge (open addressing, linear probing): the twin of `a → b` is `b → a`.
    // Chains per start vertex cost quadratic time at the fans the cap triangulation
    // makes, and sorting the edges cost more still.
    let mut edges: Vec<(u32, u32, u32)> = Vec::with_capacity(3 * faces.len());
    for (k, &f) in faces.iter().enumerate() {
        let [a, b, c] = mesh.faces()[f];
        edges.extend([(a, b, k as u32), (b, c, k as u32), (c, a, k as u32)]);
    }
    let bits = (2 * edges.len())
        .next_power_of_two()
        .trailing_zeros()
        .max(1);
    let mask = (1usize << bits) - 1;
    let key = |a: u32, b: u32| (u64::from(a) << 32) | u64::from(b);
    let slot = |k: u64| (k.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - bits)) as usize;
    let mut table: Vec<(u64, u32)> = vec![(u64::MAX, NONE); 1 << bits];
    for &(a, b, k) in &edges {
        let e = key(a, b);
        let mut s = slot(e);
        // A repeated edge keeps the last face that has it.
        while table[s].0 != u64::MAX && table[s].0 != e {
            s = (s + 1) & mask;
        }
        table[s] = (e, k);
    }
    let twins: Vec<Option<u32>> = edges
        .iter()
        .map(|&(a, b, _)| {
            let e = key(b, a);
            let mut s = slot(e);
            loop {
                match table[s] {
                    (u64::MAX, _) => return None,
                    (x, k) if x == e => return Some(k),
                    _ => s = (s + 1) & mask,
                }
            }
        })
        .collect();
    // Islands: faces joined across shared edges.
    let mut parent: Vec<u32> = (0..faces.len() as u32).collect();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            parent[i as usize] = parent[parent[i as usize] as usize];
            i = parent[i as usize];
        }
        i
    }
    let mut boundary: Vec<(u32, DVec3, DVec3)> = Vec::with_capacity(edges.len());
    for (&(a, b, k), twin) in edges.iter().zip(twins) {
        match twin {
            Some(other) => {
                let (r1, r2) = (root(&mut parent, k), root(&mut parent, other));
                parent[r1.max(r2) as usize] = r1.min(r2);
            }
            None => boundary.push((k, mesh.vertices()[a as usize], mesh.vertices()[b as usize])),
        }
    }
    let island: Vec<u32> = (0..faces.len() as u32)
        .map(|k| root(&mut parent, k))
        .collect();
    let mut roots: Vec<u32> = island.clone();
    roots.sort_unstable();
    roots.dedup();
    let mut total = 0.0;
    for r in roots {
        let segments: Vec<(DVec3, DVec3)> = boundary
            .iter()
            .filter(|s| island[s.0 as usize] == r)
            .map(|s| (s.1, s.2))
            .collect();
        let mut members: Vec<(f64, DVec3)> = (0..faces.len())
            .filter(|&k| island[k] == r)
            .map(|k| {
                let [a, b, c] = mesh.triangle(faces[k]);
                ((b - a).cross(c - a).length_squared(), (a + b + c) / 3.0)
            })
            .collect();
        let area: f64 = members.iter().map(|m| 0.5 * m.0.sqrt()).sum();
        // No disc of the radius fits in less area than its own.
        let mut best: f64 = if area < std::f64::consts::PI * radius * radius {
            (area / std::f64::consts::PI).sqrt()
        } else {
            let tried = members.len().min(CANDIDATES);
            if tried < members.len() {
                members.select_nth_unstable_by(tried, |x, y| y.0.total_cmp(&x.0));
            }
            members[..tried].sort_by(|x, y| y.0.total_cmp(&x.0));
            let mut best = 0.0f64;
            for &(_, c) in &members[..tried] {
                best = best.max(clearance(c, &segments));
                if best >= radius {
                    break;
                }
            }
            best
        };
        best = best.min(radius);
        total += 1.0 - best / radius;
    }
    total
}

/// Distance from `p` to the nearest of `segments`.
fn clearance(p: DVec3, segments: &[(DVec3, DVec3)]) -> f64 {
    segments
        .iter()
        .map(|&(a, b)| segment_distance(p, a, b))
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Plane, Split, cuboid, split};

    /// The lower half of a box of `w` × 40 × 20 cut at z = 10: a `w` × 40 cut face.
    fn half(w: f64) -> Mesh {
        let b = cuboid(DVec3::ZERO, DVec3::new(w, 40.0, 20.0));
        let plane = Plane::new(DVec3::new(0.0, 0.0, 10.0), DVec3::Z).unwrap();
        match split(&b, &plane, 0, 1e-9).unwrap() {
            Split::Both { negative, .. } => negative,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_wide_face_holds_a_connector_and_a_thin_one_falls_short() {
        assert_eq!(joint_shortfall(&half(30.0), 3.25), 0.0);
        // A 4 mm strip: the clear radius is at most 2 mm of the 3.25 needed.
        let thin = joint_shortfall(&half(4.0), 3.25);
        assert!(thin > 0.3 && thin <= 1.0, "{thin}");
        // No cut face, nothing to hold.
        assert_eq!(joint_shortfall(&cuboid(DVec3::ZERO, DVec3::ONE), 3.25), 0.0);
    }
}
