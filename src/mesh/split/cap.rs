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

/// A closed plane section: its triangles and how many regions (an outer boundary with
/// the holes in it) they make.
pub(crate) struct Section {
    /// The triangles, facing `+n`.
    pub triangles: Vec<[u32; 3]>,
    /// The regions, each triangulated as one connected patch.
    pub regions: usize,
}

/// Triangulates the section bounded by `open` (directed edges, counter-clockwise around
/// material seen from `+n`). Returned triangles face `+n`.
pub(crate) fn triangulate(
    open: &[(u32, u32)],
    n: DVec3,
    position: &impl Fn(u32) -> DVec3,
) -> Result<Section, CapError> {
    if open.is_empty() {
        return Ok(Section {
            triangles: Vec::new(),
            regions: 0,
        });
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
    let regions = nest(&loops);
    for (outer, holes) in &regions {
        triangulate_region(
            &loops[*outer],
            holes.iter().map(|&h| &loops[h]),
            &mut triangles,
        )?;
    }
    Ok(Section {
        triangles,
        regions: regions.len(),
    })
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
    // Edges not yet in a loop: room for the next loop's points, so that a long loop
    // does not regrow its vectors point by point.
    let mut free_edges = edges.len();
    for first in 0..edges.len() {
        if used[first] {
            continue;
        }
        used[first] = true;
        let (start, mut at) = edges[first];
        let mut ids = Vec::with_capacity(free_edges);
        ids.push(start);
        let mut prev_pt = to_2d(start);
        let mut at_pt = to_2d(at);
        let mut pts = Vec::with_capacity(free_edges);
        pts.push(prev_pt);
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
        free_edges -= ids.len();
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
fn nest(loops: &[Loop]) -> Vec<(usize, Vec<usize>)> {
    let mut standalone = Vec::new();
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
            if outer.area2 <= best.map_or(f64::INFINITY, |b| b.1) && contains_loop(outer, hole) {
                best = Some((r, outer.area2));
            }
        }
        match best {
            Some((r, _)) => regions[r].1.push(h),
            // A clockwise loop in no outer boundary bounds no material: the section
            // of a self-intersecting or inverted part of the surface. Capping it by
            // itself, wound as it runs, still closes the piece and keeps the volumes
            // of both sides adding up.
            None => standalone.push(h),
        }
    }
    regions.extend(standalone.into_iter().map(|h| (h, Vec::new())));
    regions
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
    holes: impl Iterator<Item = &'a Loop> + Clone,
    out: &mut Vec<[u32; 3]>,
) -> Result<(), CapError> {
    let holes_again = holes.clone();
    // Local positions: the outer loop, then each hole. `next[i]` is the loop successor.
    let origin = outer.pts[0];
    let tolerance = (outer.max - outer.min).length() * 1e-9;
    // Sized up front from the loops' lengths, so that none of them regrows.
    let total = outer.pts.len() + holes.clone().map(|h| h.pts.len()).sum::<usize>();
    let mut pts: Vec<DVec2> = Vec::with_capacity(total);
    let mut ids: Vec<u32> = Vec::with_capacity(total);
    let mut next: Vec<u32> = Vec::with_capacity(total);
    // What earcut sees: the points that are not (nearly) collinear, by local index.
    let mut kept: Vec<u32> = Vec::with_capacity(total);
    let mut hole_starts: Vec<u32> = Vec::new();
    let mut tris: Vec<[u32; 3]> = Vec::with_capacity(total + 2 * holes.clone().count());
    for (k, lp) in std::iter::once(outer).chain(holes).enumerate() {
        let start = pts.len() as u32;
        let len = lp.pts.len() as u32;
        for (i, (&p, &id)) in lp.pts.iter().zip(&lp.ids).enumerate() {
            pts.push(p - origin);
            ids.push(id);
            next.push(start + (i as u32 + 1) % len);
        }
        let corners = corners(&pts[start as usize..], tolerance);
        if corners.len() < 3 {
            // A loop of no area: close it with a fan of flat triangles, which keeps
            // the piece watertight and covers nothing.
            tris.extend((1..len - 1).map(|i| [start, start + i, start + i + 1]));
            continue;
        }
        if k > 0 {
            hole_starts.push(kept.len() as u32);
        }
        kept.extend(corners.iter().map(|&c| start + c));
    }
    // (A flat outer loop with real holes cannot happen; verification would catch it.)
    if kept.len() >= 3 && hole_starts.first() != Some(&0) {
        let mut flat: Vec<u32> = Vec::with_capacity(3 * total);
        earcut::Earcut::new().earcut(
            kept.iter().map(|&i| pts[i as usize].to_array()),
            &hole_starts,
            &mut flat,
        );
        let mut region: Vec<[u32; 3]> = flat
            .chunks_exact(3)
            .map(|t| {
                [
                    kept[t[0] as usize],
                    kept[t[1] as usize],
                    kept[t[2] as usize],
                ]
            })
            .collect();
        // earcut's winding is not part of its contract: make it run like the outer
        // loop (counter-clockwise, except for a stand-alone clockwise loop).
        let area2: f64 = region
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| pts[i as usize]);
                (b - a).perp_dot(c - a)
            })
            .sum();
        if area2 * outer.area2 < 0.0 {
            for t in &mut region {
                t.swap(1, 2);
            }
        }
        tris.extend(region);
    }
    let vertices = pts.len();
    let tris = restore_dropped_points(tris, &next)
        .filter(|(t, edges)| match edges {
            Some(edges) => edges.close(&next),
            None => Edges::of(t, vertices).close(&next),
        })
        .map(|(t, _)| t)
        .or_else(|| {
            // earcut needs a simple polygon; a surface that folds through itself can
            // give a section that crosses itself. Ear clipping every loop on its own
            // always uses each loop edge once, so the piece still closes; over a hole
            // the outer loop's triangles and the hole's, wound against them, overlap.
            let mut tris = Vec::new();
            let mut start = 0;
            for lp in std::iter::once(outer).chain(holes_again) {
                let ring: Vec<u32> = (start..start + lp.pts.len() as u32).collect();
                clip_ears(&pts, ring, lp.area2.signum(), &mut tris);
                start += lp.pts.len() as u32;
            }
            Edges::of(&tris, vertices).close(&next).then_some(tris)
        })
        .ok_or(CapError::Triangulation { vertices })?;
    out.extend(tris.iter().map(|t| t.map(|i| ids[i as usize])));
    Ok(())
}

/// Ear clipping that never fails: takes a valid ear (a convex corner with no other
/// point inside) when there is one, else the most convex corner, so it always gives
/// `n − 2` triangles that use every ring edge once. Triangles are wound like `sign`.
pub(crate) fn clip_ears(pts: &[DVec2], mut ring: Vec<u32>, sign: f64, out: &mut Vec<[u32; 3]>) {
    let sign = if sign < 0.0 { -1.0 } else { 1.0 };
    let corner = |ring: &[u32], i: usize| {
        let n = ring.len();
        let (a, b, c) = (ring[(i + n - 1) % n], ring[i], ring[(i + 1) % n]);
        let [pa, pb, pc] = [a, b, c].map(|k| pts[k as usize]);
        (a, b, c, sign * (pb - pa).perp_dot(pc - pb))
    };
    let mut at = 0;
    while ring.len() > 3 {
        let n = ring.len();
        let mut chosen = None;
        let mut most_convex = (0, f64::NEG_INFINITY);
        for step in 0..n {
            let i = (at + step) % n;
            let (a, b, c, turn) = corner(&ring, i);
            if turn > most_convex.1 {
                most_convex = (i, turn);
            }
            if turn <= 0.0 {
                continue;
            }
            let [pa, pb, pc] = [a, b, c].map(|k| pts[k as usize]);
            let blocked = ring.iter().any(|&k| {
                k != a && k != b && k != c && {
                    let p = pts[k as usize];
                    let s1 = sign * (pb - pa).perp_dot(p - pa);
                    let s2 = sign * (pc - pb).perp_dot(p - pb);
                    let s3 = sign * (pa - pc).perp_dot(p - pc);
                    s1 > 0.0 && s2 > 0.0 && s3 > 0.0
                }
            });
            if !blocked {
                chosen = Some(i);
                break;
            }
        }
        let i = chosen.unwrap_or(most_convex.0);
        let (a, b, c, _) = corner(&ring, i);
        out.push([a, b, c]);
        ring.remove(i);
        at = i % ring.len();
    }
    if let [a, b, c] = ring[..] {
        out.push([a, b, c]);
    }
}

/// Indices of the points of a closed polygon that are real corners: neither within
/// `tolerance` of the line through their neighbours nor duplicates.
///
/// earcut decides collinearity by an exact zero test, so a straight run of section
/// points that zig-zags by rounding error (a plane crossing a flat face) can give it
/// slivers of both windings; taking those points out beforehand and fanning them back
/// in afterwards (see [`restore_dropped_points`]) gives it clean input.
fn corners(pts: &[DVec2], tolerance: f64) -> Vec<u32> {
    let n = pts.len();
    let mut kept: Vec<u32> = Vec::with_capacity(n);
    // Start from the point farthest from the first one: it is certainly a corner.
    let first = (0..n)
        .max_by(|&a, &b| {
            let da = pts[a].distance_squared(pts[0]);
            let db = pts[b].distance_squared(pts[0]);
            da.total_cmp(&db)
        })
        .unwrap_or(0);
    kept.push(first as u32);
    for step in 1..n {
        let i = (first + step) % n;
        let prev = pts[*kept.last().unwrap_or(&0) as usize];
        let next = pts[(i + 1) % n];
        let p = pts[i];
        let base = next - prev;
        let len = base.length();
        let off_line = if len > tolerance {
            base.perp_dot(p - prev).abs() / len
        } else {
            p.distance(prev)
        };
        if off_line > tolerance && p.distance(prev) > tolerance {
            kept.push(i as u32);
        }
    }
    kept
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
///
/// With the answer come its edges when nothing had to be restored (they are earcut's).
fn restore_dropped_points(
    tris: Vec<[u32; 3]>,
    next: &[u32],
) -> Option<(Vec<[u32; 3]>, Option<Edges>)> {
    let edges = Edges::of(&tris, next.len());
    // Gaps are judged on earcut's own edges only: the fan edges added below are interior
    // by construction.
    let mut gaps: Vec<(u32, u32)> = edges
        .directed
        .iter()
        .filter(|&&(p, q, reversed)| next[p as usize] != q && !reversed)
        .map(|&(p, q, _)| (p, q))
        .collect();
    if gaps.is_empty() {
        return Some((tris, Some(edges)));
    }
    // For the binary searches below.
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
    Some((done, None))
}

/// The directed edges of a region's triangles (in local vertex numbers), each with
/// whether its reverse is among them.
///
/// Found by grouping the edges by their lower end (a counting sort) and marking, per
/// group, the other ends seen in each direction: linear in the edges. Sorted edge keys
/// with a binary search per edge took 3 % of the full bunny's instructions, this 1.2 %.
struct Edges {
    /// `(tail, head, reversed)`, grouped by `min(tail, head)`.
    directed: Vec<(u32, u32, bool)>,
    /// Whether some directed edge is there more than once.
    repeated: bool,
}

impl Edges {
    /// The edges of `tris`, whose corners are below `vertices`.
    fn of(tris: &[[u32; 3]], vertices: usize) -> Edges {
        let directed = || {
            tris.iter()
                .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
        };
        // Group g is edges[start[g + 1]..start[g + 2]] while filling, edges[start[g]..
        // start[g + 1]] after.
        let mut start = vec![0u32; vertices + 2];
        for (a, b) in directed() {
            start[a.min(b) as usize + 2] += 1;
        }
        for g in 2..start.len() {
            start[g] += start[g - 1];
        }
        let mut edges = vec![(0, 0, false); 3 * tris.len()];
        for (a, b) in directed() {
            let slot = &mut start[a.min(b) as usize + 1];
            edges[*slot as usize] = (a, b, false);
            *slot += 1;
        }
        // `up[w] == g`: the edge g → w is in group g; `down[w] == g`: w → g is.
        let (mut up, mut down) = (vec![NO_GROUP; vertices], vec![NO_GROUP; vertices]);
        let mut repeated = false;
        for g in 0..vertices {
            let group = &mut edges[start[g] as usize..start[g + 1] as usize];
            let g = g as u32;
            for &mut (a, b, _) in group.iter_mut() {
                let (mark, w) = if a == g { (&mut up, b) } else { (&mut down, a) };
                repeated |= mark[w as usize] == g;
                mark[w as usize] = g;
            }
            for (a, b, reversed) in group.iter_mut() {
                // An edge from a vertex to itself is its own reverse.
                *reversed = *a == *b
                    || if *a == g {
                        down[*b as usize] == g
                    } else {
                        up[*a as usize] == g
                    };
            }
        }
        Edges {
            directed: edges,
            repeated,
        }
    }

    /// Whether the triangles close the region bounded by loop successors `next`: every
    /// loop edge is used by exactly one triangle and every other triangle edge is
    /// matched by its reverse, with no gap or overlap.
    fn close(&self, next: &[u32]) -> bool {
        if self.repeated {
            return false;
        }
        let mut loop_edges_seen = 0;
        for &(a, b, reversed) in &self.directed {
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
}

/// No group: a vertex number no region has.
const NO_GROUP: u32 = u32::MAX;
