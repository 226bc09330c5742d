//! Whether every joint of a piece can hold a connector: the search's quick test.
//!
//! A joint is an island of a cut face. It holds a connector when a disc of the least
//! footprint (the smallest pin's hole plus the minimum wall) fits inside it. The test
//! tries the centroids of the island's cap triangles, largest first, and stops at the
//! first with room: a fat island answers at its first triangle, and only a thin one
//! pays for the full search. It can miss a spot between centroids, so it errs toward
//! "no room"; the connectors placed after the cut are the final word.

use std::cell::RefCell;

use glam::DVec3;

use super::nearest_on_segment;
use crate::mesh::{FaceOrigin, Mesh};

/// Marks an empty slot of the edge table.
const NONE: u32 = u32::MAX;

/// Centroids tried per island, of its largest triangles: a cap is triangulated without
/// inner points, so a roomy island's largest triangles span its middle.
const CANDIDATES: usize = 12;

/// Working memory of [`joint_shortfall`], kept per thread between calls: the test runs
/// for every piece the search scores, and its dozen small vectors per call cost more
/// than the test itself.
#[derive(Default)]
struct Scratch {
    /// `(cut, face)` per cap face.
    by_cut: Vec<(u32, usize)>,
    /// Directed edges `(a, b, island member)` of one cut's cap faces.
    edges: Vec<(u32, u32, u32)>,
    /// Open-addressing table from an edge to the last member that has it.
    table: Vec<(u64, u32)>,
    parent: Vec<u32>,
    /// Per member, its island, numbered by the island's first member.
    island: Vec<u32>,
    /// Boundary edges (by position in `edges`).
    boundary: Vec<u32>,
    /// Members, and boundary edges, grouped by island.
    members: Vec<u32>,
    grouped_boundary: Vec<u32>,
    /// Per island, where its members and boundary edges start (counting sort).
    member_start: Vec<u32>,
    boundary_start: Vec<u32>,
    /// Per member of one island: its doubled area squared and its centroid.
    candidates: Vec<(f64, DVec3)>,
    /// One island's boundary edges as `(a, b − a, |b − a|²)`.
    segments: Vec<(DVec3, DVec3, f64)>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// How far short of holding a connector the joints of `mesh` fall: for each island of
/// each cut face, `1 − r / radius` where `r` is the largest clear radius found (0 when a
/// disc of `radius` fits), summed.
pub fn joint_shortfall(mesh: &Mesh, radius: f64) -> f64 {
    if radius <= 0.0 {
        return 0.0;
    }
    SCRATCH.with(|cell| {
        let scratch = &mut *cell.borrow_mut();
        let mut by_cut = std::mem::take(&mut scratch.by_cut);
        by_cut.clear();
        by_cut.extend(
            mesh.origins()
                .iter()
                .enumerate()
                .filter_map(|(f, o)| match o {
                    FaceOrigin::Cap(c) => Some((*c, f)),
                    _ => None,
                }),
        );
        by_cut.sort_unstable();
        let mut total = 0.0;
        let mut start = 0;
        while start < by_cut.len() {
            let cut = by_cut[start].0;
            let end = start + by_cut[start..].partition_point(|&(c, _)| c == cut);
            total += scratch.cut_shortfall(mesh, &by_cut[start..end], radius);
            start = end;
        }
        scratch.by_cut = by_cut;
        total
    })
}

impl Scratch {
    /// The shortfall of the islands one cut's cap faces (`faces`, as `(cut, face)`) form.
    fn cut_shortfall(&mut self, mesh: &Mesh, faces: &[(u32, usize)], radius: f64) -> f64 {
        // Directed edges with their face (by position in `faces`), in a hash table keyed
        // by the edge (open addressing, linear probing): the twin of `a → b` is `b → a`.
        // Chains per start vertex cost quadratic time at the fans the cap triangulation
        // makes, and sorting the edges cost more still.
        let edges = &mut self.edges;
        edges.clear();
        for (k, &(_, f)) in faces.iter().enumerate() {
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
        let table = &mut self.table;
        table.clear();
        table.resize(1 << bits, (u64::MAX, NONE));
        for &(a, b, k) in edges.iter() {
            let e = key(a, b);
            let mut s = slot(e);
            // A repeated edge keeps the last face that has it.
            while table[s].0 != u64::MAX && table[s].0 != e {
                s = (s + 1) & mask;
            }
            table[s] = (e, k);
        }
        let twin = |a: u32, b: u32| {
            let e = key(b, a);
            let mut s = slot(e);
            loop {
                match table[s] {
                    (u64::MAX, _) => return None,
                    (x, k) if x == e => return Some(k),
                    _ => s = (s + 1) & mask,
                }
            }
        };
        // Islands: faces joined across shared edges. Each set's root is its first
        // member, so islands numbered in the order of their roots come out in the order
        // of their first faces.
        let parent = &mut self.parent;
        parent.clear();
        parent.extend(0..faces.len() as u32);
        fn root(parent: &mut [u32], mut i: u32) -> u32 {
            while parent[i as usize] != i {
                parent[i as usize] = parent[parent[i as usize] as usize];
                i = parent[i as usize];
            }
            i
        }
        let boundary = &mut self.boundary;
        boundary.clear();
        for (e, &(a, b, k)) in edges.iter().enumerate() {
            match twin(a, b) {
                Some(other) => {
                    let (r1, r2) = (root(parent, k), root(parent, other));
                    parent[r1.max(r2) as usize] = r1.min(r2);
                }
                None => boundary.push(e as u32),
            }
        }
        let island = &mut self.island;
        island.clear();
        let mut islands = 0u32;
        for k in 0..faces.len() as u32 {
            let r = root(parent, k);
            let id = if r == k {
                islands += 1;
                islands - 1
            } else {
                island[r as usize]
            };
            island.push(id);
        }
        let islands = islands as usize;
        group_by_island(
            islands,
            (0..faces.len() as u32).map(|k| (island[k as usize], k)),
            &mut self.member_start,
            &mut self.members,
        );
        group_by_island(
            islands,
            boundary
                .iter()
                .map(|&e| (island[edges[e as usize].2 as usize], e)),
            &mut self.boundary_start,
            &mut self.grouped_boundary,
        );
        let mut total = 0.0;
        for r in 0..islands {
            let segments = &mut self.segments;
            segments.clear();
            let (s0, s1) = (self.boundary_start[r], self.boundary_start[r + 1]);
            segments.extend(
                self.grouped_boundary[s0 as usize..s1 as usize]
                    .iter()
                    .map(|&e| {
                        let (a, b, _) = edges[e as usize];
                        let (a, b) = (mesh.vertices()[a as usize], mesh.vertices()[b as usize]);
                        (a, b - a, (b - a).length_squared())
                    }),
            );
            let candidates = &mut self.candidates;
            candidates.clear();
            let (m0, m1) = (self.member_start[r], self.member_start[r + 1]);
            candidates.extend(self.members[m0 as usize..m1 as usize].iter().map(|&k| {
                let [a, b, c] = mesh.triangle(faces[k as usize].1);
                ((b - a).cross(c - a).length_squared(), (a + b + c) / 3.0)
            }));
            let area: f64 = candidates.iter().map(|m| 0.5 * m.0.sqrt()).sum();
            // No disc of the radius fits in less area than its own.
            let mut best: f64 = if area < std::f64::consts::PI * radius * radius {
                (area / std::f64::consts::PI).sqrt()
            } else {
                let tried = candidates.len().min(CANDIDATES);
                if tried < candidates.len() {
                    candidates.select_nth_unstable_by(tried, |x, y| y.0.total_cmp(&x.0));
                }
                candidates[..tried].sort_by(|x, y| y.0.total_cmp(&x.0));
                // Squared, and a candidate given up once it is no roomier than the best
                // so far: the square root is monotonic, so the largest clearance is
                // the root of the largest squared one, and a candidate's nearest
                // segment can only come nearer.
                let mut best_squared = f64::NEG_INFINITY;
                for &(_, c) in &candidates[..tried] {
                    best_squared = best_squared.max(clearance_squared(c, segments, best_squared));
                    if best_squared.sqrt() >= radius {
                        break;
                    }
                }
                best_squared.sqrt()
            };
            best = best.min(radius);
            total += 1.0 - best / radius;
        }
        total
    }
}

/// Counting sort: the values of `items` (`(island, value)`) into `out`, grouped by
/// island in input order within each; island `r`'s are `out[start[r]..start[r + 1]]`.
fn group_by_island(
    islands: usize,
    items: impl Iterator<Item = (u32, u32)> + Clone,
    start: &mut Vec<u32>,
    out: &mut Vec<u32>,
) {
    // Most cuts leave a piece one island: its values are the input, in order.
    if islands == 1 {
        out.clear();
        out.extend(items.map(|(_, v)| v));
        start.clear();
        start.extend([0, out.len() as u32]);
        return;
    }
    start.clear();
    start.resize(islands + 1, 0);
    for (r, _) in items.clone() {
        start[r as usize + 1] += 1;
    }
    for r in 1..start.len() {
        start[r] += start[r - 1];
    }
    out.clear();
    out.resize(start[islands] as usize, 0);
    // Each island's start serves as its cursor, ending at the next island's start ...
    for (r, v) in items {
        out[start[r as usize] as usize] = v;
        start[r as usize] += 1;
    }
    // ... so one step to the right restores the starts.
    start.rotate_right(1);
    start[0] = 0;
}

/// Squared distance from `p` to the nearest of `segments` (see [`Scratch::segments`]),
/// or, once that is known to be at most `enough`, some value at most `enough`.
///
/// The distance to each segment as [`super::segment_distance`] takes it, less its root.
fn clearance_squared(p: DVec3, segments: &[(DVec3, DVec3, f64)], enough: f64) -> f64 {
    let mut nearest = f64::INFINITY;
    for &(a, ab, length_squared) in segments {
        nearest = nearest.min(p.distance_squared(nearest_on_segment(p, a, ab, length_squared)));
        if nearest <= enough {
            break;
        }
    }
    nearest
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
