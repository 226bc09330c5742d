//! Repair, as slicers do, of a surface that is almost a solid: corners a hair apart
//! welded, faces of no area and repeated faces dropped, faces turned to agree with
//! their neighbours, and holes closed. What was done is counted, so a user can judge.
//!
//! What cannot be repaired safely is refused: an edge shared by more than two faces
//! (the surface branches), a shell that cannot be oriented at all. Several closed
//! shells stay one model; whether they overlap (which would need a boolean union) is
//! not checked here.

use std::collections::HashMap;

use glam::{DVec2, DVec3};

use super::Mesh;

/// Corners closer than this fraction of the model's diagonal are one point.
const WELD_FRACTION: f64 = 1e-5;
/// A closed shell whose volume is below this times its area to the power 1.5 has no
/// room inside (a cube has 0.068, a slab a thousandth as thick as it is wide 0.0004).
const FLAT: f64 = 1e-3;

/// What repair did to a surface.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RepairReport {
    /// Corners merged with another within the weld tolerance.
    pub vertices_welded: usize,
    /// Faces dropped: no area after welding, or repeated.
    pub faces_removed: usize,
    /// Faces turned over to agree with their neighbours.
    pub flipped: usize,
    /// Holes closed.
    pub holes_filled: usize,
    /// Area of the faces that close them (mm²).
    pub filled_area_mm2: f64,
    /// Closed shells in the repaired model.
    pub shells: usize,
}

impl RepairReport {
    /// Whether repair changed anything.
    pub fn changed(&self) -> bool {
        self.vertices_welded + self.faces_removed + self.flipped + self.holes_filled > 0
    }
}

/// Why a surface cannot be repaired safely.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Unrepairable {
    /// An edge is shared by more than two faces: the surface branches there.
    #[error(
        "{0} edges are shared by more than two faces (the surface branches); repair it in a mesh editor"
    )]
    Branching(usize),
    /// A shell's faces cannot all agree on a side (a Möbius-like surface).
    #[error("a shell has no consistent inside and outside; repair it in a mesh editor")]
    NonOrientable,
    /// Closed, nothing encloses any room: a surface, not a solid.
    #[error("closed, it encloses no volume (a surface, not a solid)")]
    NoSolid,
}

/// Repairs `mesh` into a closed surface with consistently wound faces; what was done.
///
/// The result may still be inside out as a whole: [`super::into_solid`] turns it.
pub fn repair(mesh: &Mesh) -> Result<(Mesh, RepairReport), Unrepairable> {
    let mut report = RepairReport::default();
    let diagonal = mesh.aabb().map_or(0.0, |b| b.diagonal());
    let (vertices, remap, welded) = weld(mesh.vertices(), diagonal * WELD_FRACTION);
    report.vertices_welded = welded;
    let mut faces = Vec::with_capacity(mesh.face_count());
    for f in mesh.faces() {
        let f = f.map(|i| remap[i as usize]);
        if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
            report.faces_removed += 1;
        } else {
            faces.push(f);
        }
    }
    let before = faces.len();
    faces = drop_repeated(faces);
    report.faces_removed += before - faces.len();
    let branching = edge_faces(&faces).values().filter(|f| f.len() > 2).count();
    if branching > 0 {
        return Err(Unrepairable::Branching(branching));
    }
    report.flipped = orient(&mut faces)?;
    let fills = fill_holes(&vertices, &faces);
    let originals = faces.len();
    let sizes: Vec<usize> = fills.iter().map(Vec::len).collect();
    faces.extend(fills.into_iter().flatten());
    let area: Vec<f64> = faces
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            (b - a).cross(c - a).length() / 2.0
        })
        .collect();
    // Closing a stray patch (faces that hung on to the rest only through what was
    // missing) gives a shell with no room inside: a fragment, not part of the model.
    let (shell_of, shells) = shells(&faces);
    let mut volume = vec![0.0; shells];
    let mut shell_area = vec![0.0; shells];
    let mut filled = vec![false; shells];
    for (f, t) in faces.iter().enumerate() {
        let [a, b, c] = t.map(|i| vertices[i as usize]);
        volume[shell_of[f]] += a.dot(b.cross(c)) / 6.0;
        shell_area[shell_of[f]] += area[f];
        filled[shell_of[f]] |= f >= originals;
    }
    let fragment: Vec<bool> = (0..shells)
        .map(|s| filled[s] && volume[s].abs() < FLAT * shell_area[s].powf(1.5))
        .collect();
    // A hole's faces are one region, so they are all in one shell.
    let mut start = originals;
    for size in sizes {
        if !fragment[shell_of[start]] {
            report.holes_filled += 1;
            report.filled_area_mm2 += area[start..start + size].iter().sum::<f64>();
        }
        start += size;
    }
    report.faces_removed += (0..originals).filter(|&f| fragment[shell_of[f]]).count();
    let kept: Vec<[u32; 3]> = faces
        .into_iter()
        .zip(&shell_of)
        .filter(|(_, s)| !fragment[**s])
        .map(|(t, _)| t)
        .collect();
    let (vertices, faces) = if fragment.contains(&true) {
        compact(vertices, kept)
    } else {
        (vertices, kept)
    };
    if faces.is_empty() {
        return Err(Unrepairable::NoSolid);
    }
    let mesh = Mesh::new(vertices, faces).map_err(|_| Unrepairable::NoSolid)?;
    // Counted as the cut counts bodies.
    report.shells = super::connected_components(&mesh).len();
    Ok((mesh, report))
}

/// Merges points closer than `tolerance` (on a grid of that cell size, looking into the
/// neighbouring cells); the kept points, each old index's new one, and how many merged.
fn weld(points: &[DVec3], tolerance: f64) -> (Vec<DVec3>, Vec<u32>, usize) {
    if tolerance <= 0.0 || !tolerance.is_finite() {
        return (points.to_vec(), (0..points.len() as u32).collect(), 0);
    }
    let cell = |p: DVec3| (p / tolerance).floor().as_i64vec3().to_array();
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::with_capacity(points.len());
    let mut kept: Vec<DVec3> = Vec::with_capacity(points.len());
    let mut remap = Vec::with_capacity(points.len());
    let mut merged = 0;
    for &p in points {
        let c = cell(p);
        let mut found = None;
        'search: for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(ids) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                        && let Some(&i) = ids
                            .iter()
                            .find(|&&i| kept[i as usize].distance(p) <= tolerance)
                    {
                        found = Some(i);
                        break 'search;
                    }
                }
            }
        }
        let i = match found {
            Some(i) => {
                merged += 1;
                i
            }
            None => {
                let i = kept.len() as u32;
                kept.push(p);
                grid.entry(c).or_default().push(i);
                i
            }
        };
        remap.push(i);
    }
    (kept, remap, merged)
}

/// Drops repeated faces: a copy wound the same way goes; a pair wound opposite ways is
/// a wall of no thickness between two bodies, and both go.
fn drop_repeated(faces: Vec<[u32; 3]>) -> Vec<[u32; 3]> {
    let key = |f: &[u32; 3]| {
        let mut k = *f;
        k.sort_unstable();
        k
    };
    let mut seen: HashMap<[u32; 3], Vec<usize>> = HashMap::with_capacity(faces.len());
    for (i, f) in faces.iter().enumerate() {
        seen.entry(key(f)).or_default().push(i);
    }
    let mut keep = vec![true; faces.len()];
    for ids in seen.values().filter(|ids| ids.len() > 1) {
        let first = faces[ids[0]];
        let same = |f: &[u32; 3]| (0..3).any(|r| [f[r], f[(r + 1) % 3], f[(r + 2) % 3]] == first);
        let opposite = ids.iter().filter(|&&i| !same(&faces[i])).count();
        for &i in &ids[1..] {
            keep[i] = false;
        }
        if opposite % 2 == 1 {
            keep[ids[0]] = false;
        }
    }
    faces
        .into_iter()
        .zip(keep)
        .filter_map(|(f, k)| k.then_some(f))
        .collect()
}

/// Each undirected edge's faces.
fn edge_faces(faces: &[[u32; 3]]) -> HashMap<(u32, u32), Vec<usize>> {
    let mut map: HashMap<(u32, u32), Vec<usize>> = HashMap::with_capacity(faces.len() * 3 / 2);
    for (i, f) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            map.entry((a.min(b), a.max(b))).or_default().push(i);
        }
    }
    map
}

/// Whether face `f` runs the edge from `a` to `b`.
fn runs(f: &[u32; 3], a: u32, b: u32) -> bool {
    (0..3).any(|k| f[k] == a && f[(k + 1) % 3] == b)
}

/// Turns faces so that neighbours agree, per shell keeping the winding most of its
/// faces have; how many were turned.
fn orient(faces: &mut [[u32; 3]]) -> Result<usize, Unrepairable> {
    let edges = edge_faces(faces);
    let mut neighbours: Vec<Vec<(usize, u32, u32)>> = vec![Vec::new(); faces.len()];
    for (&(a, b), fs) in &edges {
        if let [f, g] = fs[..] {
            neighbours[f].push((g, a, b));
            neighbours[g].push((f, a, b));
        }
    }
    // `flip[f]`: whether f must turn to agree with its shell's first face.
    let mut flip: Vec<Option<bool>> = vec![None; faces.len()];
    let mut total = 0;
    for seed in 0..faces.len() {
        if flip[seed].is_some() {
            continue;
        }
        flip[seed] = Some(false);
        let mut shell = vec![seed];
        let mut stack = vec![seed];
        while let Some(f) = stack.pop() {
            let f_flip = flip[f] == Some(true);
            for &(g, a, b) in &neighbours[f] {
                // Neighbours agree when they run their shared edge in opposite directions.
                let f_runs = runs(&faces[f], a, b) != f_flip;
                let g_runs_same = runs(&faces[g], a, b) == f_runs;
                let g_flip = g_runs_same;
                match flip[g] {
                    None => {
                        flip[g] = Some(g_flip);
                        shell.push(g);
                        stack.push(g);
                    }
                    Some(x) if x != g_flip => return Err(Unrepairable::NonOrientable),
                    Some(_) => {}
                }
            }
        }
        let turned = shell.iter().filter(|&&f| flip[f] == Some(true)).count();
        // Keep the majority's winding: fewer faces turned.
        let turn_turned = turned * 2 <= shell.len();
        for &f in &shell {
            if (flip[f] == Some(true)) == turn_turned {
                faces[f].swap(1, 2);
            }
        }
        total += turned.min(shell.len() - turned);
    }
    Ok(total)
}

/// The faces that close each hole: each loop of one-sided edges is triangulated in the
/// plane that fits it best, by ear clipping that never fails.
fn fill_holes(vertices: &[DVec3], faces: &[[u32; 3]]) -> Vec<Vec<[u32; 3]>> {
    // A one-sided edge a→b leaves a hole whose boundary runs b→a.
    let edges = edge_faces(faces);
    let mut next: HashMap<u32, Vec<u32>> = HashMap::new();
    for (&(a, b), fs) in &edges {
        if let [f] = fs[..] {
            let (from, to) = if runs(&faces[f], a, b) {
                (b, a)
            } else {
                (a, b)
            };
            next.entry(from).or_default().push(to);
        }
    }
    let rings: Vec<Vec<u32>> = rings(next).into_iter().filter(|r| r.len() >= 3).collect();
    let holes_of = nesting(vertices, &rings);
    let mut fills = Vec::new();
    for (i, ring) in rings.iter().enumerate() {
        let Some(holes) = &holes_of[i] else {
            // A hole in another loop's region: closed with it.
            continue;
        };
        let inner: Vec<&[u32]> = holes.iter().map(|&h| rings[h].as_slice()).collect();
        match close_with_holes(vertices, ring, &inner) {
            Some(fill) => fills.push(fill),
            // The region could not be triangulated as one: each loop on its own.
            None => {
                fills.push(close(vertices, ring));
                fills.extend(inner.iter().map(|r| close(vertices, r)));
            }
        }
    }
    fills
}

/// A loop's plane: Newell's normal (the loop runs counter-clockwise around it, and its
/// length is twice the enclosed area) and its centroid.
fn plane_of(vertices: &[DVec3], ring: &[u32]) -> (DVec3, DVec3) {
    let pts: Vec<DVec3> = ring.iter().map(|&i| vertices[i as usize]).collect();
    let mut normal = DVec3::ZERO;
    for (k, p) in pts.iter().enumerate() {
        let q = pts[(k + 1) % pts.len()];
        normal += DVec3::new(
            (p.y - q.y) * (p.z + q.z),
            (p.z - q.z) * (p.x + q.x),
            (p.x - q.x) * (p.y + q.y),
        );
    }
    let centroid = pts.iter().copied().sum::<DVec3>() / pts.len() as f64;
    (normal, centroid)
}

/// For each loop, the loops that are holes in its region (`None` when it is itself
/// such a hole). A loop B is a hole of A when it runs the other way round, lies near
/// A's plane and inside A's outline: the surface between them is missing, as where a
/// base was cut away around a pocket, and closing each loop on its own would seal the
/// pocket.
fn nesting(vertices: &[DVec3], rings: &[Vec<u32>]) -> Vec<Option<Vec<usize>>> {
    let planes: Vec<(DVec3, DVec3)> = rings.iter().map(|r| plane_of(vertices, r)).collect();
    let area = |i: usize| planes[i].0.length() / 2.0;
    let mut order: Vec<usize> = (0..rings.len()).collect();
    order.sort_by(|&a, &b| area(b).total_cmp(&area(a)));
    let mut holes_of: Vec<Option<Vec<usize>>> = vec![Some(Vec::new()); rings.len()];
    for (k, &j) in order.iter().enumerate() {
        let (nj, cj) = planes[j];
        let parent = order[..k].iter().copied().find(|&i| {
            let (ni, ci) = planes[i];
            let Some(n) = ni.try_normalize() else {
                return false;
            };
            holes_of[i].is_some()
                && ni.dot(nj) < 0.0
                && (cj - ci).dot(n).abs() < 0.05 * area(i).sqrt()
                && inside(vertices, &rings[i], n, &rings[j])
        });
        if let Some(i) = parent {
            holes_of[j] = None;
            if let Some(h) = holes_of[i].as_mut() {
                h.push(j);
            }
        }
    }
    holes_of
}

/// A basis `(u, v)` of the plane with normal `n`, with `u × v = n`.
fn basis(n: DVec3) -> (DVec3, DVec3) {
    let u = n.any_orthonormal_vector();
    (u, n.cross(u))
}

/// Whether every point of `inner` lies inside `outer`, both seen along `n`.
fn inside(vertices: &[DVec3], outer: &[u32], n: DVec3, inner: &[u32]) -> bool {
    let (u, v) = basis(n);
    let flat = |i: &u32| {
        let p = vertices[*i as usize];
        DVec2::new(p.dot(u), p.dot(v))
    };
    let poly: Vec<DVec2> = outer.iter().map(flat).collect();
    inner.iter().map(flat).all(|p| {
        // Even-odd crossings of a ray towards +u.
        let mut odd = false;
        for k in 0..poly.len() {
            let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
            if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
                odd = !odd;
            }
        }
        odd
    })
}

/// Triangles that close the region inside `outer` and outside each of `holes` (which
/// run the other way), in `outer`'s plane; `None` unless they use every loop edge once
/// in its direction and pair every other edge.
fn close_with_holes(vertices: &[DVec3], outer: &[u32], holes: &[&[u32]]) -> Option<Vec<[u32; 3]>> {
    if holes.is_empty() {
        return Some(close(vertices, outer));
    }
    let (n, _) = plane_of(vertices, outer);
    let (u, v) = basis(n.try_normalize()?);
    let ids: Vec<u32> = outer
        .iter()
        .chain(holes.iter().flat_map(|h| h.iter()))
        .copied()
        .collect();
    let mut starts = Vec::with_capacity(holes.len());
    let mut at = outer.len();
    for h in holes {
        starts.push(at as u32);
        at += h.len();
    }
    let flat: Vec<[f64; 2]> = ids
        .iter()
        .map(|&i| {
            let p = vertices[i as usize];
            [p.dot(u), p.dot(v)]
        })
        .collect();
    let mut out: Vec<u32> = Vec::new();
    earcut::Earcut::new().earcut(flat.iter().copied(), &starts, &mut out);
    let tris: Vec<[u32; 3]> = out
        .chunks_exact(3)
        .map(|t| {
            let [a, b, c] = [t[0], t[1], t[2]].map(|k| DVec2::from(flat[k as usize]));
            // Counter-clockwise around the outer loop's normal, as the loop runs.
            if (b - a).perp_dot(c - a) < 0.0 {
                [ids[t[0] as usize], ids[t[2] as usize], ids[t[1] as usize]]
            } else {
                [ids[t[0] as usize], ids[t[1] as usize], ids[t[2] as usize]]
            }
        })
        .collect();
    let loops = std::iter::once(outer).chain(holes.iter().copied());
    covers(loops, &tris).then_some(tris)
}

/// Whether `tris` use every edge of `loops` once, in the loop's direction, and every
/// other edge once each way.
fn covers<'a>(loops: impl Iterator<Item = &'a [u32]>, tris: &[[u32; 3]]) -> bool {
    let mut count: HashMap<(u32, u32), i32> = HashMap::new();
    for t in tris {
        for k in 0..3 {
            *count.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    for l in loops {
        for k in 0..l.len() {
            let e = (l[k], l[(k + 1) % l.len()]);
            match count.get_mut(&e) {
                Some(c) if *c == 1 => *c = 0,
                _ => return false,
            }
        }
    }
    count
        .iter()
        .all(|(&(a, b), &c)| c == 0 || (c == 1 && count.get(&(b, a)) == Some(&1)))
}

/// Each face's shell (faces joined through shared edges), and how many shells.
fn shells(faces: &[[u32; 3]]) -> (Vec<usize>, usize) {
    let edges = edge_faces(faces);
    let mut shell = vec![usize::MAX; faces.len()];
    let mut count = 0;
    for seed in 0..faces.len() {
        if shell[seed] != usize::MAX {
            continue;
        }
        shell[seed] = count;
        let mut stack = vec![seed];
        while let Some(f) = stack.pop() {
            let t = faces[f];
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                for &g in &edges[&(a.min(b), a.max(b))] {
                    if shell[g] == usize::MAX {
                        shell[g] = count;
                        stack.push(g);
                    }
                }
            }
        }
        count += 1;
    }
    (shell, count)
}

/// The vertices `faces` use, renumbered in their order.
fn compact(vertices: Vec<DVec3>, faces: Vec<[u32; 3]>) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let mut new = vec![u32::MAX; vertices.len()];
    let mut kept = Vec::with_capacity(vertices.len());
    let faces = faces
        .into_iter()
        .map(|t| {
            t.map(|i| {
                if new[i as usize] == u32::MAX {
                    new[i as usize] = kept.len() as u32;
                    kept.push(vertices[i as usize]);
                }
                new[i as usize]
            })
        })
        .collect();
    (kept, faces)
}

/// The hole boundary's loops. Where two holes share a corner, the walk through it
/// comes back to a corner it passed: that part is a loop of its own, so no loop
/// passes a corner twice (its triangles would then have a corner twice).
fn rings(mut next: HashMap<u32, Vec<u32>>) -> Vec<Vec<u32>> {
    let mut starts: Vec<u32> = next.keys().copied().collect();
    starts.sort_unstable();
    let mut rings = Vec::new();
    for start in starts {
        'walk: while next.get(&start).is_some_and(|n| !n.is_empty()) {
            let mut path = vec![start];
            let mut at = start;
            loop {
                // Every corner of a hole has as many boundary edges in as out; one
                // without a way on is a chain that cannot be closed: left open.
                let Some(to) = next.get_mut(&at).and_then(Vec::pop) else {
                    break 'walk;
                };
                if to == start {
                    rings.push(path);
                    break;
                }
                if let Some(j) = path.iter().position(|&v| v == to) {
                    rings.push(path.split_off(j));
                    path.push(to);
                } else {
                    path.push(to);
                }
                at = to;
            }
        }
    }
    rings
}

/// Triangles that close `ring` (wound along it), in the plane that fits it best.
fn close(vertices: &[DVec3], ring: &[u32]) -> Vec<[u32; 3]> {
    let (normal, _) = plane_of(vertices, ring);
    let (u, v) = basis(normal.try_normalize().unwrap_or(DVec3::Z));
    let flat: Vec<DVec2> = ring
        .iter()
        .map(|&i| {
            let p = vertices[i as usize];
            DVec2::new(p.dot(u), p.dot(v))
        })
        .collect();
    let mut local = Vec::with_capacity(ring.len() - 2);
    super::split::clip_ears(&flat, (0..ring.len() as u32).collect(), 1.0, &mut local);
    local
        .into_iter()
        .map(|t| t.map(|i| ring[i as usize]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{cuboid, into_solid, topology};

    fn open_cube() -> Mesh {
        let (v, mut f, _) = cuboid(DVec3::ZERO, DVec3::splat(10.0)).into_parts();
        // The top's two triangles gone: a square hole of 100 mm².
        let top: Vec<usize> = (0..f.len())
            .filter(|&i| f[i].iter().all(|&k| v[k as usize].z == 10.0))
            .collect();
        for i in top.into_iter().rev() {
            f.remove(i);
        }
        Mesh::new(v, f).unwrap()
    }

    #[test]
    fn a_missing_cap_is_closed_and_its_area_counted() {
        let (m, r) = repair(&open_cube()).unwrap();
        assert_eq!(r.holes_filled, 1);
        assert!((r.filled_area_mm2 - 100.0).abs() < 1e-9, "{r:?}");
        assert_eq!(r.shells, 1);
        let m = into_solid(m).unwrap();
        assert!((m.signed_volume() - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn corners_a_hair_apart_are_welded_and_flipped_faces_turned() {
        let (mut v, mut f, _) = cuboid(DVec3::ZERO, DVec3::splat(10.0)).into_parts();
        // A copy of corner 0 a micrometre off, used by one face; and one face turned.
        v.push(v[0] + DVec3::splat(1e-5));
        let last = v.len() as u32 - 1;
        let i = f.iter().position(|t| t.contains(&0)).unwrap();
        for k in f[i].iter_mut() {
            if *k == 0 {
                *k = last;
            }
        }
        f[3].swap(1, 2);
        // A repeated face and a face of no area.
        f.push(f[5]);
        f.push([1, 1, 2]);
        let broken = Mesh::new(v, f).unwrap();
        assert!(!topology(&broken).is_closed());
        let (m, r) = repair(&broken).unwrap();
        assert_eq!(r.vertices_welded, 1);
        assert_eq!(r.faces_removed, 2);
        assert_eq!(r.flipped, 1);
        assert_eq!(r.holes_filled, 0);
        let m = into_solid(m).unwrap();
        assert!((m.signed_volume() - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn a_branching_edge_is_refused() {
        let (v, mut f, _) = cuboid(DVec3::ZERO, DVec3::splat(10.0)).into_parts();
        let mut v = v;
        v.push(DVec3::new(5.0, 5.0, 30.0));
        let tip = v.len() as u32 - 1;
        // A fin on an existing edge: three faces on it.
        let [a, b, _] = f[0];
        f.push([a, b, tip]);
        let e = repair(&Mesh::new(v, f).unwrap()).unwrap_err();
        assert!(matches!(e, Unrepairable::Branching(n) if n >= 1), "{e}");
    }

    #[test]
    fn a_clean_solid_is_left_as_it_is() {
        let m = cuboid(DVec3::ZERO, DVec3::splat(10.0));
        let (r_mesh, r) = repair(&m).unwrap();
        assert!(!r.changed(), "{r:?}");
        assert_eq!(r_mesh.faces(), m.faces());
    }
}
