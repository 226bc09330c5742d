//! The faces a piece can rest on: facets of its convex hull, with coplanar hull
//! triangles merged into one contact polygon each.
//!
//! The hull (our quickhull in `quickhull.rs`, parry's `try_convex_hull` where ours
//! refuses) comes as triangles; a flat face of the model (a cut face, the bottom of a
//! box) comes back as many coplanar triangles, each of which alone may be too small to
//! hold the centre of mass. Merging them gives the real polygon.
//!
//! Neither quickhull is robust when a flat face holds more points than its corners
//! (a fan centre, points along an edge: every cut face), so both are given slightly
//! moved points (see [`JOGGLE_REL`]). Even then a triangulation of a flat face, read with
//! the original points, contains zero-area triangles between collinear points, whose
//! normals are pure rounding. So only vertex distances decide which triangles form a
//! facet, the interior of the hull decides which way it faces, and the contact polygon
//! is the convex hull of the facet's corners, not the outline of its triangles.

use glam::{DVec2, DVec3};
use parry3d_f64::transformation::{ConvexHullError, try_convex_hull};

use super::error::PoseError;
use super::quickhull::{Seed, convex_hull, extend_hull, first_use};

/// How far (relative to the bounding-box diagonal) a hull vertex may lie from a facet's
/// plane and still belong to it.
///
/// Too small: a planar face stored in f32 (rounding ≈ 6e-8 of the coordinates, i.e.
/// ≈ 3e-6 mm on a 100 mm model) would fall apart into pieces. Too large: curved
/// surfaces would merge; adjacent hull triangles on a curved surface deviate from each
/// other's plane by their sagitta, L²/2R (≥ 5e-5 mm even for 0.1 mm triangles on a
/// 100 mm radius), so 1e-7 of the diagonal (1e-5 mm at 100 mm) keeps them apart.
///
/// This test alone decides: no angle test on the triangle's normal is added. Corners
/// within `tol` of the plane already bound the tilt of a triangle of area A and
/// perimeter P by about tol·P/A, which is tiny for any triangle whose normal means
/// something; for a sliver the normal is rounding noise (a zero-area triangle across a
/// fan-triangulated disc came out 0.09 rad off), and rejecting it on its normal split
/// the disc in two.
pub(crate) const PLANE_TOL_REL: f64 = 1e-7;

/// How far (relative to the diagonal, per coordinate) each point is moved, pseudo-randomly,
/// before parry builds the hull: qhull's "joggle".
///
/// parry's quickhull is not robust to exactly coplanar points, which every cut face and
/// every flat face with an inner point (a fan centre, a point along an edge) brings: it
/// then returns dents to inner points, folded triangles, and even faces with hull
/// vertices far in front of them (13.6 mm on a 40 mm hemisphere cut through its disc
/// centre). Moved points are in general position, far above its ≈1e-14 decision
/// threshold; the hull is then answered with the original points, so exactly planar
/// faces stay exactly planar, and the triangulation, convex for the moved points, is
/// convex for the originals to within twice this, well inside [`PLANE_TOL_REL`].
const JOGGLE_REL: f64 = 1e-8;

/// A hull volume below this fraction of diagonal³ means the points are coplanar.
const FLAT_VOLUME_REL: f64 = 1e-12;

const NONE: u32 = u32::MAX;

/// One contact polygon: coplanar hull triangles merged.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Facet {
    /// Outward unit normal (area-weighted over the merged triangles).
    pub normal: DVec3,
    /// The plane is `normal · x = offset`; `offset` is the largest over the facet's vertices.
    pub offset: f64,
    /// Area of the polygon (mm²).
    pub area: f64,
    /// The polygon's corners are `HullFacets::corners[corners.0..corners.1]`.
    corners: (u32, u32),
}

/// The merged facets of a convex hull.
#[derive(Clone, Debug)]
pub(crate) struct HullFacets {
    /// Hull vertices (a subset of the input points).
    pub vertices: Vec<DVec3>,
    /// Contact polygons, in order of their largest triangle, largest first.
    pub facets: Vec<Facet>,
    /// Corners of all contact polygons (indices into `vertices`), each polygon convex
    /// and counter-clockwise seen from outside.
    corners: Vec<u32>,
    /// Bounding-box diagonal of the hull: the scale of every tolerance.
    pub diagonal: f64,
}

impl HullFacets {
    /// Signed distance from the projection of `p` onto facet `f`'s plane to the nearest
    /// edge of the polygon: positive inside, negative outside (−∞ for a polygon with
    /// fewer than three corners).
    pub fn support_margin(&self, f: usize, p: DVec3) -> f64 {
        let facet = &self.facets[f];
        let corners = &self.corners[facet.corners.0 as usize..facet.corners.1 as usize];
        if corners.len() < 3 {
            return f64::NEG_INFINITY;
        }
        let n = facet.normal;
        let q = p - (n.dot(p) - facet.offset) * n;
        let mut margin = f64::INFINITY;
        let mut a = self.vertices[corners[corners.len() - 1] as usize];
        for &i in corners {
            let b = self.vertices[i as usize];
            let e = b - a;
            let len = e.length();
            if len > 0.0 {
                margin = margin.min(n.dot(e.cross(q - a)) / len);
            }
            a = b;
        }
        margin
    }

    /// Distance from `p` to facet `f`'s plane, positive when `p` is inside the hull.
    pub fn depth(&self, f: usize, p: DVec3) -> f64 {
        self.facets[f].offset - self.facets[f].normal.dot(p)
    }
}

/// Convex hull of `points` with coplanar triangles merged (see [`PLANE_TOL_REL`]).
pub(crate) fn hull_facets(points: &[DVec3]) -> Result<HullFacets, PoseError> {
    if points.len() < 4 {
        return Err(PoseError::TooFewPoints {
            points: points.len(),
        });
    }
    merge_facets(joggled_hull(points)?)
}

/// The corners of the convex hull of `points`: fewer points with the same hull (all of
/// them when the hull cannot be built, as for flat input).
fn hull_corners(points: &[DVec3]) -> Vec<DVec3> {
    match points.len() >= 4 {
        true => joggled_hull(points).map_or_else(|_| points.to_vec(), |(corners, ..)| corners),
        false => points.to_vec(),
    }
}

/// A hull built once and grown by other points many times: the polish's band adds each
/// candidate's cut part to the hull of what lies beyond every plane of its batch
/// (`search::near`). Growing it adds only the points that change it, where building
/// afresh would find all of the seed's corners again.
#[derive(Clone, Debug)]
pub(crate) struct HullSeed {
    /// The hull's corners (as [`hull_corners`] gives them).
    corners: Vec<DVec3>,
    /// The same hull on the joggled corners, with how they were moved and the first
    /// jitter index their joggle left unused; `None` where our quickhull refused them.
    grown: Option<(Seed, Joggle, u64)>,
}

impl HullSeed {
    /// The hull of `points`, whose later additions are expected to lie along `toward`
    /// (a hint for where to look first).
    pub(crate) fn new(points: &[DVec3], toward: DVec3) -> HullSeed {
        let joggle = Joggle::of(points);
        let moved = joggle.moved(points, 0);
        let (mut tris, mut adj) = (Vec::new(), Vec::new());
        if points.len() >= 4 && convex_hull(&moved, &mut tris, &mut adj) {
            let used = first_use(points.len(), &mut tris);
            let corners = used.iter().map(|&i| points[i as usize]).collect();
            let moved_corners = used.iter().map(|&i| moved[i as usize]).collect();
            if let Some(seed) = Seed::new(moved_corners, &tris, &adj, toward) {
                return HullSeed {
                    corners,
                    grown: Some((seed, joggle, points.len() as u64)),
                };
            }
        }
        HullSeed {
            corners: hull_corners(points),
            grown: None,
        }
    }

    /// [`hull_facets`] of the seed's corners and `more`, grown from the seed (built
    /// afresh where that cannot be done).
    pub(crate) fn grown_facets(&self, more: &[DVec3]) -> Result<HullFacets, PoseError> {
        let mut all = self.corners.clone();
        all.extend_from_slice(more);
        let Some((seed, joggle, next_jitter)) = &self.grown else {
            return hull_facets(&all);
        };
        let moved = joggle.moved(more, *next_jitter);
        let (mut tris, mut adj) = (Vec::new(), Vec::new());
        if !extend_hull(seed, &moved, &mut tris, &mut adj) {
            return hull_facets(&all);
        }
        let vertices = renumbered(&all, &mut tris);
        merge_facets((vertices, tris, adj))
    }
}

/// The facets of a triangulated hull (see [`Hull`]).
fn merge_facets((vertices, tris, adj): Hull) -> Result<HullFacets, PoseError> {
    let (lo, hi) = vertices
        .iter()
        .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(*v), hi.max(*v))
        });
    let diagonal = (hi - lo).length();
    let centre = (lo + hi) * 0.5;
    let vol6: f64 = tris
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize] - centre);
            a.dot(b.cross(c))
        })
        .sum();
    let volume = vol6.abs() / 6.0;
    // A planar input comes back as a hull as thin as the joggle, flat again once read
    // with the original points.
    if volume.is_nan() || volume <= FLAT_VOLUME_REL * diagonal.powi(3) {
        return Err(PoseError::Flat { volume_mm3: volume });
    }
    // The mean of the hull's vertices lies strictly inside a hull with volume: every
    // facet faces away from it, whichever way parry wound the facet's triangles.
    let interior = vertices.iter().sum::<DVec3>() / vertices.len() as f64;

    let cross: Vec<DVec3> = tris
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            (b - a).cross(c - a)
        })
        .collect();

    // Grow each facet from the largest triangle not yet taken, testing every candidate
    // against the seed's plane (not its neighbour's), so a curved surface cannot creep
    // into one facet a little at a time. (Sorted by the bits of the squared area, the
    // same order as the values for non-negative floats.)
    let mut order: Vec<(u64, u32)> = (0..tris.len() as u32)
        .map(|t| (!cross[t as usize].length_squared().to_bits(), t))
        .collect();
    order.sort_unstable();
    let plane_tol = PLANE_TOL_REL * diagonal;
    let mut region = vec![NONE; tris.len()];
    // Sized for the worst case up front, so that none of them regrows.
    let mut members: Vec<u32> = Vec::with_capacity(tris.len());
    let mut stack: Vec<u32> = Vec::with_capacity(tris.len());
    let mut points: Vec<(DVec2, u32)> = Vec::with_capacity(3 * tris.len());
    // Per hull vertex, the last facet whose polygon took it as a corner.
    let mut taken = vec![NONE; vertices.len()];
    let mut facets = Vec::with_capacity(tris.len());
    let mut corners = Vec::with_capacity(3 * tris.len());
    for &(_, seed) in &order {
        if region[seed as usize] != NONE {
            continue;
        }
        let r = facets.len() as u32;
        let seed_cross = cross[seed as usize];
        let seed_len = seed_cross.length();
        if seed_len.is_nan() || seed_len <= 0.0 {
            // Only zero-area triangles are left: they bound nothing a piece can rest on.
            break;
        }
        let a0 = vertices[tris[seed as usize][0] as usize];
        // Outward: away from the interior (a folded triangle is wound inward).
        let n0 = if seed_cross.dot(interior - a0) > 0.0 {
            -seed_cross / seed_len
        } else {
            seed_cross / seed_len
        };
        let d0 = n0.dot(a0);
        members.clear();
        stack.clear();
        region[seed as usize] = r;
        stack.push(seed);
        while let Some(t) = stack.pop() {
            members.push(t);
            for &nb in &adj[t as usize] {
                if nb == NONE || region[nb as usize] != NONE {
                    continue;
                }
                // Distance alone decides (see `PLANE_TOL_REL`): not the triangle's normal,
                // which is noise for a sliver, nor its winding, which parry may fold.
                let in_plane = tris[nb as usize]
                    .iter()
                    .all(|&i| (n0.dot(vertices[i as usize]) - d0).abs() <= plane_tol);
                if in_plane {
                    region[nb as usize] = r;
                    stack.push(nb);
                }
            }
        }
        // Each triangle counted facing out, however it was wound.
        let sum: DVec3 = members
            .iter()
            .map(|&t| {
                let c = cross[t as usize];
                if n0.dot(c) < 0.0 { -c } else { c }
            })
            .sum();
        // Divide rather than `normalize` (which multiplies by a rounded reciprocal), so a
        // facet in an axis plane gets an exactly axis-aligned normal.
        let len = sum.length();
        let normal = if len > 0.0 { sum / len } else { n0 };
        let offset = members
            .iter()
            .flat_map(|&t| tris[t as usize].map(|i| normal.dot(vertices[i as usize])))
            .fold(f64::NEG_INFINITY, f64::max);
        let start = corners.len() as u32;
        let area;
        if let [t] = members[..] {
            // A lone triangle is its own polygon.
            let [a, b, c] = tris[t as usize];
            let ccw = normal.dot(cross[t as usize]) >= 0.0;
            corners.extend(if ccw { [a, b, c] } else { [a, c, b] });
            area = 0.5 * cross[t as usize].length();
        } else {
            // The convex hull of the corners in the facet's plane: right whatever slivers
            // or folds parry's triangulation of the face contains.
            let u = normal.any_orthonormal_vector();
            let v = normal.cross(u);
            points.clear();
            for &t in &members {
                for i in tris[t as usize] {
                    // Each corner once: marked with the facet that took it.
                    if taken[i as usize] != r {
                        taken[i as usize] = r;
                        let p = vertices[i as usize];
                        points.push((DVec2::new(p.dot(u), p.dot(v)), i));
                    }
                }
            }
            let polygon = convex_hull_2d(&mut points, |&(p, _)| p);
            let n = polygon.len();
            area = 0.5
                * (0..n)
                    .map(|k| polygon[k].0.perp_dot(polygon[(k + 1) % n].0))
                    .sum::<f64>();
            corners.extend(polygon.iter().map(|&(_, i)| i));
        }
        facets.push(Facet {
            normal,
            offset,
            area,
            corners: (start, corners.len() as u32),
        });
    }
    Ok(HullFacets {
        vertices,
        facets,
        corners,
        diagonal,
    })
}

/// A triangulated hull: its vertices, its triangles, and per triangle and edge `k`
/// (corner k → k+1) the triangle across it.
type Hull = (Vec<DVec3>, Vec<[u32; 3]>, Vec<[u32; 3]>);

/// The convex hull of the points each moved by a tiny pseudo-random offset, answered
/// with the original points (see [`JOGGLE_REL`]): our quickhull (see `quickhull.rs`),
/// or parry's where ours refuses the input (flat, or too close to degenerate).
fn joggled_hull(points: &[DVec3]) -> Result<Hull, PoseError> {
    let moved = Joggle::of(points).moved(points, 0);
    let (mut tris, mut adj) = (Vec::new(), Vec::new());
    if convex_hull(&moved, &mut tris, &mut adj) {
        let vertices = renumbered(points, &mut tris);
        return Ok((vertices, tris, adj));
    }
    parry_joggled_hull(points, &moved)
}

/// The points `tris` use, in order of first use, with `tris` renumbered to them.
fn renumbered(points: &[DVec3], tris: &mut [[u32; 3]]) -> Vec<DVec3> {
    first_use(points.len(), tris)
        .iter()
        .map(|&i| points[i as usize])
        .collect()
}

/// parry's hull of the joggled points.
fn parry_joggled_hull(points: &[DVec3], moved: &[DVec3]) -> Result<Hull, PoseError> {
    let (vertices, tris) = parry_hull(points, moved)?;
    let adj = adjacency(&tris);
    Ok((vertices, tris, adj))
}

/// How points are moved by a tiny pseudo-random offset (see [`JOGGLE_REL`]).
#[derive(Clone, Copy, Debug)]
struct Joggle {
    /// Subtracted first, so that distances to hull planes round relative to the size,
    /// not the position.
    centre: DVec3,
    step: f64,
}

impl Joggle {
    /// The joggle for `points`: centred on their box, sized by its diagonal.
    fn of(points: &[DVec3]) -> Joggle {
        let (lo, hi) = points
            .iter()
            .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(*v), hi.max(*v))
            });
        Joggle {
            centre: (lo + hi) * 0.5,
            step: JOGGLE_REL * (hi - lo).length(),
        }
    }

    /// `points` moved, the first by jitter number `first`, the next by the next.
    fn moved(&self, points: &[DVec3], first: u64) -> Vec<DVec3> {
        points
            .iter()
            .zip(first..)
            .map(|(&p, i)| (p - self.centre) + self.step * jitter(i))
            .collect()
    }
}

/// parry's hull of the `moved` points, answered with the original `points`.
fn parry_hull(points: &[DVec3], moved: &[DVec3]) -> Result<(Vec<DVec3>, Vec<[u32; 3]>), PoseError> {
    let (hull, tris) = try_convex_hull(moved)?;
    // parry returns copies of the points it used, reordered: find each one's original
    // through a hash table of the moved points (open addressing, linear probing).
    let same =
        |a: DVec3, b: DVec3| a.to_array().map(f64::to_bits) == b.to_array().map(f64::to_bits);
    let bits = (2 * moved.len()).next_power_of_two().trailing_zeros();
    let slot = |p: DVec3| {
        let [x, y, z] = p.to_array().map(f64::to_bits);
        let h = (x ^ y.rotate_left(21) ^ z.rotate_left(42)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        (h >> (64 - bits)) as usize
    };
    let mask = (1usize << bits) - 1;
    let mut table = vec![NONE; 1 << bits];
    for (i, &p) in moved.iter().enumerate() {
        let mut s = slot(p);
        while table[s] != NONE {
            s = (s + 1) & mask;
        }
        table[s] = i as u32;
    }
    let vertices = hull
        .iter()
        .map(|&p| {
            let mut s = slot(p);
            loop {
                match table[s] {
                    NONE => {
                        return Err(PoseError::Hull(ConvexHullError::InternalError(
                            "a hull vertex is none of the points",
                        )));
                    }
                    i if same(moved[i as usize], p) => return Ok(points[i as usize]),
                    _ => s = (s + 1) & mask,
                }
            }
        })
        .collect::<Result<_, _>>()?;
    Ok((vertices, tris))
}

/// A deterministic pseudo-random point of the cube [−1, 1]³ for each `i`: one SplitMix64
/// output, 21 bits per coordinate.
fn jitter(i: u64) -> DVec3 {
    let mut z = i.wrapping_add(1).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    let unit = |bits: u64| (bits & 0x1f_ffff) as f64 * (2.0 / (1u64 << 21) as f64) - 1.0;
    DVec3::new(unit(z), unit(z >> 21), unit(z >> 42))
}

/// For each triangle and each edge `k` (corner k → k+1), the triangle across it, or
/// `NONE` when the edge is not shared by exactly two triangles running opposite ways.
fn adjacency(tris: &[[u32; 3]]) -> Vec<[u32; 3]> {
    // A hash table of undirected edges (open addressing, linear probing), each with the
    // directed edges (`3 · triangle + k`) seen on it: two, or `MANY` for more.
    const MANY: u32 = NONE - 1;
    let bits = (3 * tris.len()).next_power_of_two().trailing_zeros().max(1);
    let mask = (1usize << bits) - 1;
    let mut table: Vec<(u64, u32, u32)> = vec![(u64::MAX, NONE, NONE); 1 << bits];
    for (t, tri) in tris.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            let key = ((a.min(b) as u64) << 32) | a.max(b) as u64;
            let mut s = (key.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - bits)) as usize;
            let e = (t as u32) * 3 + k as u32;
            loop {
                let entry = &mut table[s];
                if entry.0 == u64::MAX {
                    *entry = (key, e, NONE);
                    break;
                }
                if entry.0 == key {
                    entry.2 = if entry.2 == NONE { e } else { MANY };
                    break;
                }
                s = (s + 1) & mask;
            }
        }
    }
    let mut adj = vec![[NONE; 3]; tris.len()];
    for &(_, e1, e2) in &table {
        if e2 == NONE || e2 == MANY {
            continue;
        }
        let (t1, k1) = ((e1 / 3) as usize, (e1 % 3) as usize);
        let (t2, k2) = ((e2 / 3) as usize, (e2 % 3) as usize);
        // Opposite directions only: the same direction means a flipped triangle.
        if tris[t1][k1] == tris[t2][(k2 + 1) % 3] {
            adj[t1][k1] = t2 as u32;
            adj[t2][k2] = t1 as u32;
        }
    }
    adj
}

/// Convex hull of `items` placed at `pos`, counter-clockwise, without collinear points
/// (Andrew's monotone chain; sorts `items`).
fn convex_hull_2d<T: Copy>(items: &mut [T], pos: impl Fn(&T) -> DVec2) -> Vec<T> {
    items.sort_unstable_by(|a, b| {
        let (a, b) = (pos(a), pos(b));
        a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y))
    });
    // The chain from `start` on: the lower hull first, then the upper one after it, in
    // one vector sized for both (each pass pushes at most every point once).
    let chain = |h: &mut Vec<T>, start: usize, q: T| {
        let p = pos(&q);
        while h.len() >= start + 2 {
            let (a, b) = (pos(&h[h.len() - 2]), pos(&h[h.len() - 1]));
            if (b - a).perp_dot(p - a) > 0.0 {
                break;
            }
            h.pop();
        }
        h.push(q);
    };
    let mut hull = Vec::with_capacity(items.len() + 1);
    for &q in items.iter() {
        chain(&mut hull, 0, q);
    }
    // Each chain's last point is the other's first.
    hull.pop();
    let start = hull.len();
    for &q in items.iter().rev() {
        chain(&mut hull, start, q);
    }
    hull.pop();
    hull
}

/// True when `p` lies inside the convex hull of `points` by more than `margin`.
///
/// Andrew's monotone chain; fewer than three non-collinear points hold nothing.
pub(crate) fn planar_hull_contains(points: &mut [DVec2], p: DVec2, margin: f64) -> bool {
    if points.len() < 3 {
        return false;
    }
    let hull = convex_hull_2d(points, |&q| q);
    if hull.len() < 3 {
        return false;
    }
    (0..hull.len()).all(|i| {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let e = b - a;
        let len = e.length();
        len > 0.0 && e.perp_dot(p - a) / len > margin
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Mesh, Plane, Split, snap_tolerance, split};
    use crate::test_meshes::{load, synthetic_solid};

    /// The facets of `points` from parry's hull, as before the quickhull.
    fn parry_facets(points: &[DVec3]) -> HullFacets {
        merge_facets(parry_joggled_hull(points, &Joggle::of(points).moved(points, 0)).unwrap())
            .unwrap()
    }

    /// Every facet of `a` matches one of `b` (normal, offset, area, corners), one to one.
    /// Corners may differ by points on the other polygon's edges: where a hull vertex lies
    /// on an edge of a facet (a split vertex on a cut's outline), whether the joggle left
    /// it on the hull or a rounding inside decides whether it is a corner.
    fn assert_same_facets(a: &HullFacets, b: &HullFacets, what: &str) {
        assert_eq!(a.facets.len(), b.facets.len(), "{what}: facet count");
        let tol = 1e-9 * a.diagonal;
        let mut taken = vec![false; b.facets.len()];
        for (f, fa) in a.facets.iter().enumerate() {
            let found = (0..b.facets.len()).find(|&g| {
                let fb = &b.facets[g];
                !taken[g]
                    && (fa.normal - fb.normal).length() < 1e-9
                    && (fa.offset - fb.offset).abs() < tol
                    && (fa.area - fb.area).abs() < 1e-9 * (1.0 + fa.area)
                    && same_outline(a, f, b, g, tol)
                    && same_outline(b, g, a, f, tol)
            });
            let g = found.unwrap_or_else(|| panic!("{what}: facet {f} {fa:?} not in parry's"));
            taken[g] = true;
        }
    }

    /// Every corner of facet `f` of `a` is a corner of facet `g` of `b` or lies on its
    /// outline (within `tol`).
    fn same_outline(a: &HullFacets, f: usize, b: &HullFacets, g: usize, tol: f64) -> bool {
        let (s, e) = a.facets[f].corners;
        let (t, u) = b.facets[g].corners;
        let theirs = &b.corners[t as usize..u as usize];
        a.corners[s as usize..e as usize].iter().all(|&i| {
            let p = a.vertices[i as usize];
            theirs.iter().any(|&j| b.vertices[j as usize] == p)
                || b.support_margin(g, p).abs() < tol
        })
    }

    fn halves(mesh: &Mesh) -> Vec<Mesh> {
        let b = mesh.aabb().unwrap();
        let mut out = vec![mesh.clone()];
        for (k, n) in [DVec3::Z, DVec3::X, DVec3::new(1.0, 2.0, -0.5)]
            .iter()
            .enumerate()
        {
            let p = b.center() + b.size() * 0.1 * k as f64;
            let plane = Plane::new(p, *n).unwrap();
            if let Ok(Split::Both { negative, positive }) =
                split(mesh, &plane, 0, snap_tolerance(mesh))
            {
                out.extend([negative, positive]);
            }
        }
        out
    }

    #[test]
    fn quickhull_gives_parrys_facets_on_the_test_shapes_and_their_halves() {
        let mut meshes: Vec<(String, Mesh)> = Vec::new();
        for name in ["sphere", "t_shape", "mushroom", "jack", "torus", "open_box"] {
            let Some(m) = synthetic_solid(name) else {
                return;
            };
            meshes.push((name.to_string(), m));
        }
        if let Some(m) = load("decimated/bunny_10pct.stl") {
            meshes.push(("bunny".to_string(), crate::mesh::into_solid(m).unwrap()));
        }
        for (name, m) in &meshes {
            for (k, piece) in halves(m).iter().enumerate() {
                let ours = hull_facets(piece.vertices()).unwrap();
                let theirs = parry_facets(piece.vertices());
                assert_same_facets(&ours, &theirs, &format!("{name} piece {k}"));
            }
        }
    }

    /// Growing a hull gives the facets of one built afresh: points beyond one plane
    /// grown onto the hull of those before it (as the polish's band grows a side's
    /// hull), points inside it among them, and coplanar points on both.
    #[test]
    fn a_grown_hull_has_the_facets_of_one_built_afresh() {
        let mut clouds: Vec<(String, Vec<DVec3>)> = Vec::new();
        for name in ["sphere", "t_shape", "torus"] {
            let Some(m) = synthetic_solid(name) else {
                return;
            };
            clouds.push((name.to_string(), m.vertices().to_vec()));
        }
        if let Some(m) = load("decimated/bunny_10pct.stl") {
            let m = crate::mesh::into_solid(m).unwrap();
            for (k, piece) in halves(&m).iter().enumerate() {
                clouds.push((format!("bunny piece {k}"), piece.vertices().to_vec()));
            }
        }
        let mut grid = Vec::new();
        for x in 0..6 {
            for y in 0..6 {
                for z in 0..6 {
                    grid.push(DVec3::new(x as f64, y as f64 * 0.7, z as f64 * 1.3));
                }
            }
        }
        clouds.push(("grid".to_string(), grid));
        for (name, cloud) in &clouds {
            let (lo, hi) = cloud
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p.z), hi.max(p.z))
                });
            let cut = lo + 0.6 * (hi - lo);
            let (seed, more): (Vec<DVec3>, Vec<DVec3>) = cloud.iter().partition(|p| p.z < cut);
            let grown = HullSeed::new(&seed, DVec3::Z);
            assert!(
                grown.grown.is_some(),
                "{name}: our quickhull refused the seed"
            );
            // Some of the seed's own points again: inside its hull, or on it.
            let mut more = more;
            more.extend(seed.iter().step_by(7));
            let mut all = seed.clone();
            all.extend_from_slice(&more);
            let afresh = hull_facets(&all).unwrap();
            assert_same_facets(&grown.grown_facets(&more).unwrap(), &afresh, name);
        }
        // A flat seed (as thin as the joggle), and one too small to have a hull, which
        // is built afresh with what comes.
        let flat: Vec<DVec3> = (0..20)
            .map(|i| DVec3::new(f64::from(i % 5), f64::from(i / 5), 0.0))
            .collect();
        let top = [DVec3::new(1.0, 1.0, 2.0), DVec3::new(3.0, 2.0, 1.0)];
        for (seed, grows) in [(&flat[..], true), (&flat[..3], false)] {
            let grown = HullSeed::new(seed, DVec3::Z);
            assert_eq!(grown.grown.is_some(), grows);
            let mut all = grown.corners.clone();
            all.extend_from_slice(&top);
            assert_same_facets(
                &grown.grown_facets(&top).unwrap(),
                &hull_facets(&all).unwrap(),
                "flat seed",
            );
        }
    }

    #[test]
    fn quickhull_gives_parrys_facets_on_a_grid_of_coplanar_points() {
        // Every lattice point of a 6 × 6 × 6 cube: each face holds 36 coplanar points.
        let mut pts = Vec::new();
        for x in 0..6 {
            for y in 0..6 {
                for z in 0..6 {
                    pts.push(DVec3::new(x as f64, y as f64, z as f64) * 1.7);
                }
            }
        }
        let ours = hull_facets(&pts).unwrap();
        assert_eq!(ours.facets.len(), 6);
        assert_same_facets(&ours, &parry_facets(&pts), "grid");
    }
}
