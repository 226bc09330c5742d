//! Whether a model's shells overlap. Two solids that share room need a boolean union,
//! which cleave does not do (their cut pieces would hold the shared room twice); a
//! shell wound inward inside another is a cavity, and fine.

use std::collections::HashMap;

use glam::DVec3;

use super::{Aabb, Mesh, connected_components};

/// Two shells that overlap, by their place in [`connected_components`]' order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Overlap {
    /// The first shell (from 0).
    pub a: usize,
    /// The second shell (from 0), after `a`.
    pub b: usize,
}

/// The first pair of shells of `mesh` (a closed, outward solid) whose surfaces cross,
/// or one of which holds the other while both hold material; `None` when every shell
/// keeps to its own room.
pub fn overlapping_shells(mesh: &Mesh) -> Option<Overlap> {
    let shells = connected_components(mesh);
    if shells.len() < 2 {
        return None;
    }
    let boxes: Vec<Aabb> = shells
        .iter()
        .map(|s| s.aabb().expect("a shell has faces"))
        .collect();
    let solid: Vec<bool> = shells.iter().map(|s| s.signed_volume() > 0.0).collect();
    for a in 0..shells.len() {
        for b in a + 1..shells.len() {
            let Some(shared) = intersection(&boxes[a], &boxes[b]) else {
                continue;
            };
            let crossing = edges_cross(&shells[a], &shells[b], &shared)
                || edges_cross(&shells[b], &shells[a], &shared);
            // Surfaces that do not cross leave each shell wholly inside or outside the
            // other: one corner tells which. Inside is fine only for a cavity.
            let nested = || {
                solid[a]
                    && solid[b]
                    && (inside(shells[b].vertices()[0], &shells[a])
                        || inside(shells[a].vertices()[0], &shells[b]))
            };
            if crossing || nested() {
                return Some(Overlap { a, b });
            }
        }
    }
    None
}

/// The box two boxes share, if they share more than a face.
fn intersection(a: &Aabb, b: &Aabb) -> Option<Aabb> {
    let min = a.min.max(b.min);
    let max = a.max.min(b.max);
    (min.cmplt(max).all()).then_some(Aabb { min, max })
}

/// Whether an edge of `from` passes through a triangle of `to`, within `shared`.
fn edges_cross(from: &Mesh, to: &Mesh, shared: &Aabb) -> bool {
    let grid = Grid::of(to, shared);
    let v = from.vertices();
    from.faces().iter().any(|f| {
        (0..3).any(|k| {
            let (p, q) = (v[f[k] as usize], v[f[(k + 1) % 3] as usize]);
            let (lo, hi) = (p.min(q), p.max(q));
            if lo.cmpgt(shared.max).any() || hi.cmplt(shared.min).any() {
                return false;
            }
            grid.near(lo, hi)
                .any(|t| segment_crosses(p, q, to.triangle(t as usize)))
        })
    })
}

/// Triangles of a mesh, bucketed by the cells of a uniform grid their boxes touch.
struct Grid {
    origin: DVec3,
    cell: f64,
    cells: HashMap<[i64; 3], Vec<u32>>,
}

impl Grid {
    /// The triangles of `mesh` whose boxes meet `within`.
    fn of(mesh: &Mesh, within: &Aabb) -> Grid {
        let candidates: Vec<u32> = (0..mesh.face_count() as u32)
            .filter(|&t| {
                let [a, b, c] = mesh.triangle(t as usize);
                let (lo, hi) = (a.min(b).min(c), a.max(b).max(c));
                !(lo.cmpgt(within.max).any() || hi.cmplt(within.min).any())
            })
            .collect();
        // About one triangle per cell.
        let n = (candidates.len().max(1) as f64).cbrt();
        let cell = (within.size().max_element() / n).max(1e-9);
        let mut grid = Grid {
            origin: within.min,
            cell,
            cells: HashMap::new(),
        };
        for t in candidates {
            let [a, b, c] = mesh.triangle(t as usize);
            let (lo, hi) = (grid.key(a.min(b).min(c)), grid.key(a.max(b).max(c)));
            for x in lo[0]..=hi[0] {
                for y in lo[1]..=hi[1] {
                    for z in lo[2]..=hi[2] {
                        grid.cells.entry([x, y, z]).or_default().push(t);
                    }
                }
            }
        }
        grid
    }

    fn key(&self, p: DVec3) -> [i64; 3] {
        // Clamped, so that a large triangle or edge visits a bounded number of cells.
        ((p - self.origin) / self.cell)
            .floor()
            .clamp(DVec3::splat(-1.0), DVec3::splat(1e4))
            .as_i64vec3()
            .to_array()
    }

    /// Triangles in the cells the box `[lo, hi]` touches (some more than once).
    fn near(&self, lo: DVec3, hi: DVec3) -> impl Iterator<Item = u32> + '_ {
        let (lo, hi) = (self.key(lo), self.key(hi));
        (lo[0]..=hi[0]).flat_map(move |x| {
            (lo[1]..=hi[1]).flat_map(move |y| {
                (lo[2]..=hi[2])
                    .filter_map(move |z| self.cells.get(&[x, y, z]))
                    .flatten()
                    .copied()
            })
        })
    }
}

/// Whether the segment `p`–`q` passes through the inside of the triangle (touching
/// an edge or a corner, or lying in its plane, does not count).
fn segment_crosses(p: DVec3, q: DVec3, [a, b, c]: [DVec3; 3]) -> bool {
    const EPS: f64 = 1e-9;
    match ray_hit(p, q - p, [a, b, c]) {
        Some((t, u, v)) => t > EPS && t < 1.0 - EPS && u > EPS && v > EPS && u + v < 1.0 - EPS,
        None => false,
    }
}

/// Möller–Trumbore: where the ray `origin + t·dir` meets the triangle's plane, as
/// `(t, u, v)` (barycentric `u`, `v`); `None` when it runs parallel to it.
fn ray_hit(origin: DVec3, dir: DVec3, [a, b, c]: [DVec3; 3]) -> Option<(f64, f64, f64)> {
    let (e1, e2) = (b - a, c - a);
    let h = dir.cross(e2);
    let det = e1.dot(h);
    if det.abs() < 1e-12 * e1.length() * e2.length() * dir.length() {
        return None;
    }
    let s = origin - a;
    let u = s.dot(h) / det;
    let qv = s.cross(e1);
    let v = dir.dot(qv) / det;
    let t = e2.dot(qv) / det;
    Some((t, u, v))
}

/// Whether `p` lies inside the closed surface `mesh`: the parity of a ray's crossings,
/// along a direction no model's edges or faces line up with.
fn inside(p: DVec3, mesh: &Mesh) -> bool {
    let dir = DVec3::new(0.577_215_664_9, 0.618_033_988_7, 0.533_012_345_6);
    let crossings = (0..mesh.face_count())
        .filter(|&t| {
            ray_hit(p, dir, mesh.triangle(t))
                .is_some_and(|(t, u, v)| t > 0.0 && u >= 0.0 && v >= 0.0 && u + v <= 1.0)
        })
        .count();
    crossings % 2 == 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::cuboid;

    fn merged(shells: &[Mesh]) -> Mesh {
        let mut v = Vec::new();
        let mut f = Vec::new();
        for s in shells {
            let base = v.len() as u32;
            v.extend_from_slice(s.vertices());
            f.extend(s.faces().iter().map(|t| t.map(|k| k + base)));
        }
        Mesh::new(v, f).unwrap()
    }

    fn cube(at: DVec3, size: f64) -> Mesh {
        cuboid(at, at + DVec3::splat(size))
    }

    #[test]
    fn shells_apart_or_side_by_side_do_not_overlap() {
        let apart = merged(&[cube(DVec3::ZERO, 10.0), cube(DVec3::X * 20.0, 10.0)]);
        assert_eq!(overlapping_shells(&apart), None);
        // Face to face, corners not shared: touching is not overlapping.
        let touching = merged(&[
            cube(DVec3::ZERO, 10.0),
            cube(DVec3::new(10.0, 3.0, 3.0), 4.0),
        ]);
        assert_eq!(overlapping_shells(&touching), None);
        assert_eq!(overlapping_shells(&cube(DVec3::ZERO, 1.0)), None);
    }

    #[test]
    fn crossing_and_nested_solids_overlap_and_a_cavity_does_not() {
        let crossing = merged(&[cube(DVec3::ZERO, 10.0), cube(DVec3::splat(5.0), 10.0)]);
        assert_eq!(overlapping_shells(&crossing), Some(Overlap { a: 0, b: 1 }));
        // A plus sign: no corner of either bar is inside the other.
        let bar_x = cuboid(DVec3::new(-10.0, -1.0, -1.0), DVec3::new(10.0, 1.0, 1.0));
        let bar_y = cuboid(DVec3::new(-1.5, -10.0, -0.5), DVec3::new(1.5, 10.0, 0.5));
        assert!(overlapping_shells(&merged(&[bar_x, bar_y])).is_some());
        let nested = merged(&[cube(DVec3::ZERO, 10.0), cube(DVec3::splat(3.0), 4.0)]);
        assert!(overlapping_shells(&nested).is_some());
        let mut pocket = cube(DVec3::splat(3.0), 4.0);
        pocket.flip_winding();
        let hollow = merged(&[cube(DVec3::ZERO, 10.0), pocket]);
        assert_eq!(overlapping_shells(&hollow), None);
    }
}
