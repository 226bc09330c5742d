//! Engraving: a shallow recess of given outlines cut into a flat region of a closed
//! mesh (a cut face), with the result closed again.
//!
//! The region's faces are replaced: the region is triangulated anew with the outlines
//! as holes, and each outline gets walls and a floor `depth` below the surface. The
//! holes' vertices are the walls' top vertices, so the result is watertight by
//! construction; this is exact where a mesh boolean would have to rediscover the
//! intersection of a recess with a plane it lies on.

use std::collections::HashSet;

use glam::{DVec2, DVec3};

use super::split::triangulate_section;
use super::{FaceOrigin, Mesh, check_closed};

/// Why an engraving was not made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EngraveError {
    /// An outline vertex is not inside the flat region, clear of its edges.
    #[error("the outline leaves the flat face")]
    OutsideRegion,
    /// The part is too thin behind the face for a recess this deep.
    #[error("the part is only {available_mm:.2} mm thick behind the face")]
    TooThin {
        /// Material behind the thinnest outline point (mm).
        available_mm: f64,
    },
    /// The new faces did not close the mesh (a bug, reported rather than written).
    #[error("the engraved mesh would not be closed")]
    Open,
}

/// A flat region of a mesh: some of its faces, all in one plane.
#[derive(Clone, Debug)]
pub struct FlatRegion {
    /// The faces.
    pub faces: Vec<usize>,
    /// A point of the plane.
    pub point: DVec3,
    /// The faces' unit outward normal.
    pub normal: DVec3,
}

/// The roomiest spot of a flat region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Room {
    /// Its centre, on the plane.
    pub centre: DVec3,
    /// Radius of the largest disc around the centre that stays inside the region.
    pub radius: f64,
}

impl FlatRegion {
    /// The faces of `mesh` that cap cut `cut`, or `None` if it has none. Cap faces lie
    /// on the cut's plane by construction.
    pub fn of_cut(mesh: &Mesh, cut: u32) -> Option<FlatRegion> {
        let faces: Vec<usize> = (0..mesh.face_count())
            .filter(|&f| mesh.origins()[f] == FaceOrigin::Cap(cut))
            .collect();
        let cross: DVec3 = faces.iter().map(|&f| mesh.face_cross(f)).sum();
        let normal = cross.try_normalize()?;
        let point = mesh.triangle(*faces.first()?)[0];
        Some(FlatRegion {
            faces,
            point,
            normal,
        })
    }

    /// The faces of `mesh` that cap cut `cut`, one region per island (faces joined
    /// through shared edges): each island of a cut is its own joint.
    pub fn islands_of_cut(mesh: &Mesh, cut: u32) -> Vec<FlatRegion> {
        let Some(all) = FlatRegion::of_cut(mesh, cut) else {
            return Vec::new();
        };
        // Union-find over the region's faces, joined across each edge both share.
        let mut parent: Vec<usize> = (0..all.faces.len()).collect();
        fn root(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        let mut by_edge: std::collections::HashMap<(u32, u32), usize> = Default::default();
        for (k, &f) in all.faces.iter().enumerate() {
            let [a, b, c] = mesh.faces()[f];
            for (x, y) in [(a, b), (b, c), (c, a)] {
                if let Some(&other) = by_edge.get(&(y, x)) {
                    let (r1, r2) = (root(&mut parent, k), root(&mut parent, other));
                    parent[r1.max(r2)] = r1.min(r2);
                }
                by_edge.insert((x, y), k);
            }
        }
        let mut islands: Vec<(usize, Vec<usize>)> = Vec::new();
        for (k, &f) in all.faces.iter().enumerate() {
            let r = root(&mut parent, k);
            match islands.iter_mut().find(|(root, _)| *root == r) {
                Some((_, faces)) => faces.push(f),
                None => islands.push((r, vec![f])),
            }
        }
        islands
            .into_iter()
            .map(|(_, faces)| FlatRegion {
                point: mesh.triangle(faces[0])[0],
                faces,
                normal: all.normal,
            })
            .collect()
    }

    /// The region's boundary in its plane, ready for clearance queries.
    pub fn outline(&self, mesh: &Mesh) -> Outline {
        let (u, v) = self.basis();
        Outline {
            point: self.point,
            normal: self.normal,
            u,
            v,
            segments: self.segments(mesh),
        }
    }

    /// Area of the region (mm²).
    pub fn area(&self, mesh: &Mesh) -> f64 {
        self.faces
            .iter()
            .map(|&f| 0.5 * mesh.face_cross(f).length())
            .sum()
    }

    /// A right-handed basis `(u, v)` of the plane: `u × v = normal`.
    fn basis(&self) -> (DVec3, DVec3) {
        let u = self.normal.any_orthonormal_vector();
        (u, self.normal.cross(u))
    }

    /// The region's boundary: directed edges used by one of its faces only.
    fn boundary(&self, mesh: &Mesh) -> Vec<(u32, u32)> {
        let edges: HashSet<(u32, u32)> = self
            .faces
            .iter()
            .flat_map(|&f| {
                let [a, b, c] = mesh.faces()[f];
                [(a, b), (b, c), (c, a)]
            })
            .collect();
        let mut open: Vec<(u32, u32)> = edges
            .iter()
            .copied()
            .filter(|&(a, b)| !edges.contains(&(b, a)))
            .collect();
        open.sort_unstable();
        open
    }

    /// The boundary as 2D segments in the plane's basis.
    fn segments(&self, mesh: &Mesh) -> Vec<(DVec2, DVec2)> {
        let (u, v) = self.basis();
        let to_2d = |i: u32| {
            let p = mesh.vertices()[i as usize] - self.point;
            DVec2::new(p.dot(u), p.dot(v))
        };
        self.boundary(mesh)
            .into_iter()
            .map(|(a, b)| (to_2d(a), to_2d(b)))
            .collect()
    }

    /// The point of the region farthest from its edges (approximately: a grid search
    /// refined around the best cell), or `None` for an empty region.
    pub fn roomiest(&self, mesh: &Mesh) -> Option<Room> {
        let segments = self.segments(mesh);
        let (lo, hi) = segments.iter().fold(
            (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
            |(lo, hi), (a, b)| (lo.min(a.min(*b)), hi.max(a.max(*b))),
        );
        if !lo.is_finite() || !hi.is_finite() {
            return None;
        }
        const GRID: usize = 40;
        let mut best: Option<(DVec2, f64)> = None;
        let (mut centre, mut half) = ((lo + hi) / 2.0, (hi - lo) / 2.0);
        // Each round searches a grid over the box, then shrinks the box around the best
        // point to a few cells of the previous grid.
        for _ in 0..4 {
            for i in 0..=GRID {
                for j in 0..=GRID {
                    let t = DVec2::new(i as f64, j as f64) / GRID as f64 * 2.0 - DVec2::ONE;
                    let p = centre + half * t;
                    let d = clearance(p, &segments);
                    if d > best.map_or(0.0, |b| b.1) {
                        best = Some((p, d));
                    }
                }
            }
            let Some((p, _)) = best else { break };
            centre = p;
            half *= 4.0 / GRID as f64;
        }
        let (p, radius) = best?;
        let (u, v) = self.basis();
        Some(Room {
            centre: self.point + u * p.x + v * p.y,
            radius,
        })
    }
}

/// A flat region's boundary as 2D segments in a basis `(u, v)` of its plane.
#[derive(Clone, Debug)]
pub struct Outline {
    /// Origin of the 2D coordinates, on the plane.
    pub point: DVec3,
    /// The region's unit outward normal.
    pub normal: DVec3,
    /// First basis vector of the plane.
    pub u: DVec3,
    /// Second basis vector (`u × v = normal`).
    pub v: DVec3,
    /// The boundary edges, holes included.
    pub segments: Vec<(DVec2, DVec2)>,
}

impl Outline {
    /// `p` (on or near the plane) in the plane's coordinates.
    pub fn to_2d(&self, p: DVec3) -> DVec2 {
        let d = p - self.point;
        DVec2::new(d.dot(self.u), d.dot(self.v))
    }

    /// The point of the plane at 2D coordinates `q`.
    pub fn to_3d(&self, q: DVec2) -> DVec3 {
        self.point + self.u * q.x + self.v * q.y
    }

    /// Distance from `q` to the boundary when `q` is inside the region, else 0.
    pub fn clearance(&self, q: DVec2) -> f64 {
        clearance(q, &self.segments)
    }

    /// The 2D bounding box `(lo, hi)` of the boundary.
    pub fn bounds(&self) -> (DVec2, DVec2) {
        self.segments.iter().fold(
            (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
            |(lo, hi), (a, b)| (lo.min(a.min(*b)), hi.max(a.max(*b))),
        )
    }
}

/// Distance from `p` to the nearest segment if `p` is inside the region (even-odd over
/// all boundary segments, which handles holes), else 0.
fn clearance(p: DVec2, segments: &[(DVec2, DVec2)]) -> f64 {
    let mut inside = false;
    // Squared, with one root at the end: the root is monotonic, so the least root is
    // the root of the least square, bit for bit, and a joint's ~3,000 grid points each
    // met every segment of both outlines.
    let mut nearest2 = f64::INFINITY;
    for &(a, b) in segments {
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        let ab = b - a;
        let t = ((p - a).dot(ab) / ab.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
        nearest2 = nearest2.min(p.distance_squared(a + ab * t));
    }
    if inside { nearest2.sqrt() } else { 0.0 }
}

/// Engraves `outlines` `depth` deep into `region` of `mesh`.
///
/// Each outline is a convex polygon of points on the region's plane, counter-clockwise
/// seen from outside, inside the region and clear of every other outline. The part
/// must have at least `depth + backing` of material behind every outline point.
pub fn engrave(
    mesh: &Mesh,
    region: &FlatRegion,
    outlines: &[Vec<DVec3>],
    depth: f64,
    backing: f64,
) -> Result<Mesh, EngraveError> {
    let n = region.normal;
    if leaves_region(mesh, region, outlines.iter().flatten()) {
        return Err(EngraveError::OutsideRegion);
    }
    let in_region: HashSet<usize> = region.faces.iter().copied().collect();
    let behind = outlines
        .iter()
        .flatten()
        .map(|&p| material_behind(mesh, &in_region, p, -n))
        .fold(f64::INFINITY, f64::min);
    if behind < depth + backing {
        return Err(EngraveError::TooThin {
            available_mm: behind,
        });
    }
    let recesses: Vec<Recess> = outlines
        .iter()
        .map(|outline| Recess {
            outline: outline.clone(),
            depth,
            apex: None,
        })
        .collect();
    // Checked above: the outlines lie in the region.
    sunk(
        mesh,
        region,
        &in_region,
        &recesses,
        mesh.origins()[region.faces[0]],
    )
}

/// One recess sunk into a flat region: a convex outline on the region's plane
/// (counter-clockwise seen from outside) taken `depth` along the inward normal, and
/// closed there by a flat floor or by a fan to `apex` (a pointed end deeper still).
#[derive(Clone, Debug, PartialEq)]
pub struct Recess {
    /// The opening, on the plane.
    pub outline: Vec<DVec3>,
    /// How deep the walls go (mm).
    pub depth: f64,
    /// The tip of a pointed end, or `None` for a flat floor.
    pub apex: Option<DVec3>,
}

/// Sinks `recesses` into `region` of `mesh`, their walls and ends tagged `walls`; the
/// region is triangulated anew with the openings as holes. The caller checks that
/// there is material around them; each opening must lie inside the region, clear of
/// its edges and of the other openings.
pub fn sink(
    mesh: &Mesh,
    region: &FlatRegion,
    recesses: &[Recess],
    walls: FaceOrigin,
) -> Result<Mesh, EngraveError> {
    if leaves_region(mesh, region, recesses.iter().flat_map(|r| &r.outline)) {
        return Err(EngraveError::OutsideRegion);
    }
    let in_region: HashSet<usize> = region.faces.iter().copied().collect();
    sunk(mesh, region, &in_region, recesses, walls)
}

/// [`sink`] once the openings are known to lie in the region (`in_region`: its faces).
fn sunk(
    mesh: &Mesh,
    region: &FlatRegion,
    in_region: &HashSet<usize>,
    recesses: &[Recess],
    walls: FaceOrigin,
) -> Result<Mesh, EngraveError> {
    let n = region.normal;
    let cut = mesh.origins()[region.faces[0]];
    let (mut vertices, old_faces, old_origins) = mesh.clone().into_parts();
    let mut faces = Vec::with_capacity(old_faces.len() + recesses.len() * 64);
    let mut origins = Vec::with_capacity(faces.capacity());
    for (f, (face, origin)) in old_faces.iter().zip(&old_origins).enumerate() {
        if !in_region.contains(&f) {
            faces.push(*face);
            origins.push(*origin);
        }
    }
    // The region's own boundary, then each opening as a hole (clockwise seen from
    // outside) of the new surface.
    let mut open = region.boundary(mesh);
    let mut rings: Vec<(u32, u32, usize, Option<u32>)> = Vec::new();
    for recess in recesses {
        let k = recess.outline.len();
        let top = vertices.len() as u32;
        vertices.extend(recess.outline.iter().copied());
        let bottom = vertices.len() as u32;
        vertices.extend(recess.outline.iter().map(|&p| p - n * recess.depth));
        let apex = recess.apex.map(|a| {
            vertices.push(a);
            vertices.len() as u32 - 1
        });
        rings.push((top, bottom, k, apex));
        open.extend((0..k as u32).map(|i| (top + (i + 1) % k as u32, top + i)));
    }
    let surface = triangulate_section(&open, n, &|i: u32| vertices[i as usize])
        .map_err(|_| EngraveError::Open)?;
    for f in surface.triangles {
        faces.push(f);
        origins.push(cut);
    }
    let mut push = |f: [u32; 3]| {
        faces.push(f);
        origins.push(walls);
    };
    for (top, bottom, k, apex) in rings {
        let k = k as u32;
        for i in 0..k {
            let j = (i + 1) % k;
            // Walls face into the recess; the edge top i → top j is the reverse of the
            // hole edge the surface uses.
            push([top + i, top + j, bottom + j]);
            push([top + i, bottom + j, bottom + i]);
        }
        // The end faces out of the part, like the surface it sinks below.
        match apex {
            None => {
                for i in 1..k - 1 {
                    push([bottom, bottom + i, bottom + i + 1]);
                }
            }
            Some(apex) => {
                for i in 0..k {
                    push([apex, bottom + i, bottom + (i + 1) % k]);
                }
            }
        }
    }
    let engraved = Mesh::with_origins(vertices, faces, origins).map_err(|_| EngraveError::Open)?;
    check_closed(&engraved).map_err(|_| EngraveError::Open)?;
    Ok(engraved)
}

/// Whether any of `points` is outside `region` or on its edge (to rounding).
fn leaves_region<'a>(
    mesh: &Mesh,
    region: &FlatRegion,
    mut points: impl Iterator<Item = &'a DVec3>,
) -> bool {
    let outline = region.outline(mesh);
    let scale = mesh.aabb().map_or(1.0, |b| b.diagonal().max(1e-9));
    points.any(|&p| outline.clearance(outline.to_2d(p)) <= 1e-6 * scale)
}

/// How far a ray from `p` along `dir` runs inside the part before it leaves through
/// a face outside `skip` (infinity if it never does).
fn material_behind(mesh: &Mesh, skip: &HashSet<usize>, p: DVec3, dir: DVec3) -> f64 {
    let mut nearest = f64::INFINITY;
    for f in 0..mesh.face_count() {
        if skip.contains(&f) {
            continue;
        }
        let [a, b, c] = mesh.triangle(f);
        // Möller–Trumbore.
        let (e1, e2) = (b - a, c - a);
        let h = dir.cross(e2);
        let det = e1.dot(h);
        if det.abs() < 1e-15 {
            continue;
        }
        let s = p - a;
        let bu = s.dot(h) / det;
        if !(0.0..=1.0).contains(&bu) {
            continue;
        }
        let q = s.cross(e1);
        let bv = dir.dot(q) / det;
        if bv < 0.0 || bu + bv > 1.0 {
            continue;
        }
        let t = e2.dot(q) / det;
        if t > 0.0 {
            nearest = nearest.min(t);
        }
    }
    nearest
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Plane, cuboid, split};

    /// A 40 × 30 × 20 box cut at z = 10: the lower half, its cap on top (cut 0).
    fn capped_half() -> Mesh {
        let cube = cuboid(DVec3::ZERO, DVec3::new(40.0, 30.0, 20.0));
        let plane = Plane {
            point: DVec3::new(0.0, 0.0, 10.0),
            normal: DVec3::Z,
        };
        match split(&cube, &plane, 0, 1e-9).unwrap() {
            crate::mesh::Split::Both { negative, .. } => negative,
            other => panic!("{other:?}"),
        }
    }

    fn square(c: DVec3, r: f64) -> Vec<DVec3> {
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(x, y)| c + DVec3::new(x * r, y * r, 0.0))
            .collect()
    }

    #[test]
    fn the_roomiest_spot_of_a_rectangle_is_its_middle() {
        let half = capped_half();
        let region = FlatRegion::of_cut(&half, 0).unwrap();
        assert!((region.normal - DVec3::Z).length() < 1e-12);
        let room = region.roomiest(&half).unwrap();
        assert!((room.radius - 15.0).abs() < 0.1, "{room:?}");
        assert!((room.centre.y - 15.0).abs() < 0.1 && (room.centre.z - 10.0).abs() < 1e-9);
    }

    #[test]
    fn an_engraving_is_closed_and_removes_exactly_its_volume() {
        let half = capped_half();
        let region = FlatRegion::of_cut(&half, 0).unwrap();
        let outlines = [
            square(DVec3::new(10.0, 15.0, 10.0), 2.0),
            square(DVec3::new(25.0, 15.0, 10.0), 3.0),
        ];
        let engraved = engrave(&half, &region, &outlines, 0.4, 0.5).unwrap();
        check_closed(&engraved).unwrap();
        let removed = half.signed_volume() - engraved.signed_volume();
        let want = (16.0 + 36.0) * 0.4;
        assert!((removed - want).abs() < 1e-9, "{removed} vs {want}");
        // The surface area grows by the walls only.
        let walls = (16.0 + 24.0) * 0.4;
        assert!((engraved.area() - half.area() - walls).abs() < 1e-9);
    }

    #[test]
    fn outlines_off_the_face_or_too_deep_are_refused() {
        let half = capped_half();
        let region = FlatRegion::of_cut(&half, 0).unwrap();
        let over_edge = [square(DVec3::new(1.0, 15.0, 10.0), 2.0)];
        assert_eq!(
            engrave(&half, &region, &over_edge, 0.4, 0.5),
            Err(EngraveError::OutsideRegion)
        );
        let inside = [square(DVec3::new(20.0, 15.0, 10.0), 2.0)];
        assert!(matches!(
            engrave(&half, &region, &inside, 9.8, 0.5),
            Err(EngraveError::TooThin { available_mm }) if (available_mm - 10.0).abs() < 1e-9
        ));
    }
}
