//! Closing a plane section: chain open edges into loops, nest loops into regions, and
//! triangulate each region so that every loop edge is used exactly once.

use glam::{DVec2, DVec3};

/// Why a section could not be capped.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CapError {
    /// An open edge chain does not come back to where it started.
    #[error("the section boundary does not close (at vertex {vertex})")]
    OpenChain {
        /// Where the chain stopped.
        vertex: u32,
    },
    /// A hole of the section lies in no outer boundary.
    #[error("a hole in the section lies outside every outer boundary")]
    UnnestedHole,
    /// The triangulation of one region missed or repeated boundary edges.
    #[error("triangulating a section region of {vertices} vertices left it open")]
    Triangulation {
        /// Vertices of the region (outer boundary plus holes).
        vertices: usize,
    },
}

/// One closed chain of section edges, in global vertex ids, with 2D positions.
struct Loop {
    ids: Vec<u32>,
    pts: Vec<DVec2>,
    /// Twice the signed area: positive for outer boundaries (counter-clockwise seen
    /// from `+normal`), negative for holes.
    area2: f64,
    min: DVec2,
    max: DVec2,
}

/// Triangulates the section bounded by `open` (directed edges, counter-clockwise around
/// material seen from `+n`). Returned triangles face `+n`.
pub(super) fn triangulate(
    open: &[(u32, u32)],
    n: DVec3,
    position: &impl Fn(u32) -> DVec3,
) -> Result<Vec<[u32; 3]>, CapError> {
    if open.is_empty() {
        return Ok(Vec::new());
    }
    // A right-handed basis (u, v, n): counter-clockwise in (u, v) is counter-clockwise
    // seen from +n.
    let u = n.any_orthonormal_vector();
    let v = n.cross(u);
    let to_2d = |id: u32| {
        let p = position(id);
        DVec2::new(p.dot(u), p.dot(v))
    };
    let loops = chain_loops(open, &to_2d)?;
    let mut triangles = Vec::with_capacity(open.len() * 2);
    for (outer, holes) in nest(&loops)? {
        triangulate_region(&loops[outer], holes.iter().map(|&h| &loops[h]), &mut triangles)?;
    }
    Ok(triangles)
}

/// Chains directed edges into closed loops.
///
/// Where several open edges leave one vertex (the section touches itself there), the
/// chain takes the sharpest left turn: that keeps islands that touch at a corner apart
/// and keeps every loop free of crossings.
fn chain_loops(open: &[(u32, u32)], to_2d: &impl Fn(u32) -> DVec2) -> Result<Vec<Loop>, CapError> {
    let mut edges = open.to_vec();
    edges.sort_unstable();
    let mut used = vec![false; edges.len()];
    let out_range = |a: u32| {
        let lo = edges.partition_point(|e| e.0 < a);
        let hi = edges.partition_point(|e| e.0 <= a);
        lo..hi
    };
    let mut loops = Vec::new();
    for first in 0..edges.len() {
        if used[first] {
            continue;
        }
        used[first] = true;
        let (start, mut at) = edges[first];
        let mut ids = vec![start];
        let mut prev_pt = to_2d(start);
        let mut at_pt = to_2d(at);
        let mut pts = vec![prev_pt];
        while at != start {
            if ids.len() > edges.len() {
                return Err(CapError::OpenChain { vertex: at });
            }
            ids.push(at);
            pts.push(at_pt);
            let choice = {
                let mut free = out_range(at).filter(|&e| !used[e]);
                match (free.next(), free.next()) {
                    (None, _) => return Err(CapError::OpenChain { vertex: at }),
                    (Some(e), None) => e,
                    // Angles are only worth computing when there is a choice to make.
                    (Some(e0), Some(e1)) => [e0, e1]
                        .into_iter()
                        .chain(free)
                        .map(|e| (e, turn_angle(prev_pt, at_pt, to_2d(edges[e].1))))
                        .max_by(|a, b| a.1.total_cmp(&b.1))
                        .map_or(e0, |(e, _)| e),
                }
            };
            let e = choice;
            used[e] = true;
            prev_pt = at_pt;
            at = edges[e].1;
            at_pt = to_2d(at);
        }
        loops.push(make_loop(ids, pts));
    }
    Ok(loops)
}

/// Signed angle of the turn from direction `a→b` to `b→c`, in (−π, π].
fn turn_angle(a: DVec2, b: DVec2, c: DVec2) -> f64 {
    let d1 = b - a;
    let d2 = c - b;
    d1.perp_dot(d2).atan2(d1.dot(d2))
}

fn make_loop(ids: Vec<u32>, pts: Vec<DVec2>) -> Loop {
    let o = pts[0];
    let mut area2 = 0.0;
    let mut min = o;
    let mut max = o;
    for i in 0..pts.len() {
        let a = pts[i] - o;
        let b = pts[(i + 1) % pts.len()] - o;
        area2 += a.perp_dot(b);
        min = min.min(pts[i]);
        max = max.max(pts[i]);
    }
    Loop {
        ids,
        pts,
        area2,
        min,
        max,
    }
}

/// Groups loops into regions: each outer boundary with the holes directly inside it.
///
/// A hole belongs to the smallest outer boundary that contains it; an island inside a
/// hole is an outer boundary of its own, so islands in holes come out right.
fn nest(loops: &[Loop]) -> Result<Vec<(usize, Vec<usize>)>, CapError> {
    let mut regions: Vec<(usize, Vec<usize>)> = (0..loops.len())
        .filter(|&i| loops[i].area2 > 0.0)
        .map(|i| (i, Vec::new()))
        .collect();
    for (h, hole) in loops.iter().enumerate() {
        if hole.area2 > 0.0 {
            continue;
        }
        let mut best: Option<(usize, f64)> = None;
        for (r, (o, _)) in regions.iter().enumerate() {
            let outer = &loops[*o];
            if outer.area2 <= best.map_or(f64::INFINITY, |b| b.1)
                && contains_loop(outer, hole)
            {
                best = Some((r, outer.area2));
            }
        }
        match best {
            Some((r, _)) => regions[r].1.push(h),
            // A hole of zero area (a flat sliver of the section) encloses nothing and
            // needs no cap.
            None if hole.area2 == 0.0 => {}
            None => return Err(CapError::UnnestedHole),
        }
    }
    Ok(regions)
}

/// Whether `inner` lies inside `outer`. Loops of a valid section never cross, so one
/// vertex of `inner` that is not also a vertex of `outer` decides.
fn contains_loop(outer: &Loop, inner: &Loop) -> bool {
    if inner.min.x < outer.min.x
        || inner.min.y < outer.min.y
        || inner.max.x > outer.max.x
        || inner.max.y > outer.max.y
    {
        return false;
    }
    let probe = inner
        .ids
        .iter()
        .position(|id| !outer.ids.contains(id))
        .map(|i| inner.pts[i])
        // Every vertex shared: test the middle of an edge instead.
        .unwrap_or_else(|| (inner.pts[0] + inner.pts[1 % inner.pts.len()]) * 0.5);
    point_in_polygon(probe, &outer.pts)
}

/// Crossing-number test.
fn point_in_polygon(p: DVec2, poly: &[DVec2]) -> bool {
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Triangulates one region (outer loop plus holes) with earcut and appends the
/// triangles, in global ids and facing `+n`, to `out`.
fn triangulate_region<'a>(
    outer: &'a Loop,
    holes: impl Iterator<Item = &'a Loop>,
    out: &mut Vec<[u32; 3]>,
) -> Result<(), CapError> {
    // Local positions: the outer loop, then each hole. `next[i]` is the loop successor.
    let origin = outer.pts[0];
    let mut data: Vec<[f64; 2]> = Vec::new();
    let mut ids: Vec<u32> = Vec::new();
    let mut next: Vec<u32> = Vec::new();
    let mut hole_starts: Vec<u32> = Vec::new();
    for (k, lp) in std::iter::once(outer).chain(holes).enumerate() {
        let start = data.len() as u32;
        if k > 0 {
            hole_starts.push(start);
        }
        let len = lp.pts.len() as u32;
        for (i, (&p, &id)) in lp.pts.iter().zip(&lp.ids).enumerate() {
            let q = p - origin;
            data.push([q.x, q.y]);
            ids.push(id);
            next.push(start + (i as u32 + 1) % len);
        }
    }
    let mut tris: Vec<u32> = Vec::new();
    earcut::Earcut::new().earcut(data.iter().copied(), &hole_starts, &mut tris);
    let mut tris: Vec<[u32; 3]> = tris.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();

    // earcut's winding is not part of its contract: make it counter-clockwise.
    let area2: f64 = tris
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| DVec2::from(data[i as usize]));
            (b - a).perp_dot(c - a)
        })
        .sum();
    if area2 < 0.0 {
        for t in &mut tris {
            t.swap(1, 2);
        }
    }
    let tris = restore_dropped_points(tris, &next)
        .ok_or(CapError::Triangulation { vertices: data.len() })?;
    if !covers_boundary_once(&tris, &next) {
        return Err(CapError::Triangulation { vertices: data.len() });
    }
    out.extend(tris.iter().map(|t| t.map(|i| ids[i as usize])));
    Ok(())
}

/// Puts back the loop points earcut skipped.
///
/// earcut drops points that are collinear with their neighbours or duplicate them
/// (mapbox's `filterPoints`), so a boundary edge `p→q` of its triangulation can span a
/// chain `p→c1→…→q` of loop edges. Cut sections are full of such points (a plane
/// crossing a flat side splits many edges along one line), and skipping one would leave
/// a T-junction, so each triangle `(p, q, x)` on such an edge becomes the fan
/// `(p, c1, x), (c1, c2, x), …, (ck, q, x)`. The dropped points lie on the segment
/// `p–q`, so the fan covers the same area.
fn restore_dropped_points(tris: Vec<[u32; 3]>, next: &[u32]) -> Option<Vec<[u32; 3]>> {
    let mut directed: Vec<(u32, u32)> = tris
        .iter()
        .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
        .collect();
    directed.sort_unstable();
    // Gaps are judged on earcut's own edges only: the fan edges added below are interior
    // by construction.
    let mut gaps: Vec<(u32, u32)> = directed
        .iter()
        .filter(|&&(p, q)| next[p as usize] != q && directed.binary_search(&(q, p)).is_err())
        .copied()
        .collect();
    if gaps.is_empty() {
        return Some(tris);
    }
    gaps.sort_unstable();
    let mut done = Vec::with_capacity(tris.len() + next.len());
    let mut work = tris;
    while let Some(t) = work.pop() {
        let gap = (0..3).find(|&k| gaps.binary_search(&(t[k], t[(k + 1) % 3])).is_ok());
        let Some(k) = gap else {
            done.push(t);
            continue;
        };
        let [p, q, x] = [t[k], t[(k + 1) % 3], t[(k + 2) % 3]];
        let mut a = p;
        let mut steps = 0;
        while a != q {
            let b = next[a as usize];
            work.push([a, b, x]);
            a = b;
            steps += 1;
            if steps > next.len() {
                return None;
            }
        }
    }
    Some(done)
}

/// Whether every loop edge is used by exactly one triangle and every other triangle edge
/// is matched by its reverse: the cap closes the section with no gap or overlap.
fn covers_boundary_once(tris: &[[u32; 3]], next: &[u32]) -> bool {
    let mut directed: Vec<(u32, u32)> = tris
        .iter()
        .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
        .collect();
    directed.sort_unstable();
    if directed.windows(2).any(|w| w[0] == w[1]) {
        return false;
    }
    let mut loop_edges_seen = 0;
    for &(a, b) in &directed {
        let reversed = directed.binary_search(&(b, a)).is_ok();
        if next[a as usize] == b {
            // A loop edge with its reverse present would mean two cap triangles overlap.
            if reversed {
                return false;
            }
            loop_edges_seen += 1;
        } else if !reversed {
            return false;
        }
    }
    loop_edges_seen == next.len()
}
