//! The faces a piece can rest on: facets of its convex hull, with coplanar hull
//! triangles merged into one contact polygon each.
//!
//! parry's `try_convex_hull` returns triangles; a flat face of the model (a cut face,
//! the bottom of a box) comes back as many coplanar triangles, each of which alone
//! may be too small to hold the centre of mass. Merging them gives the real polygon.

use glam::{DVec2, DVec3};
use parry3d_f64::transformation::try_convex_hull;

use super::pose::PoseError;

/// How far (relative to the bounding-box diagonal) a hull vertex may lie from a facet's
/// plane and still belong to it.
///
/// Too small: a planar face stored in f32 (rounding ≈ 6e-8 of the coordinates, i.e.
/// ≈ 3e-6 mm on a 100 mm model) would fall apart into pieces. Too large: curved
/// surfaces would merge; adjacent hull triangles on a curved surface deviate from each
/// other's plane by their sagitta, L²/2R (≥ 5e-5 mm even for 0.1 mm triangles on a
/// 100 mm radius), so 1e-7 of the diagonal (1e-5 mm at 100 mm) keeps them apart.
pub(crate) const PLANE_TOL_REL: f64 = 1e-7;

/// Largest angle (radians) between a triangle's normal and its facet's normal.
///
/// Only a guard: the vertex distances above decide. The normal of a thin sliver is
/// noisy (rounding / height), so a tighter angle would split exactly planar cut faces
/// triangulated with slivers; 1e-3 rad (0.06°) is still far below the angle between
/// neighbours on any curved surface we tessellate (0.1 rad on a 5120-face sphere).
pub(crate) const ANGLE_TOL_RAD: f64 = 1e-3;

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
    /// This facet's boundary edges are `HullFacets::edges[edges.0..edges.1]`.
    edges: (u32, u32),
}

/// The merged facets of a convex hull.
#[derive(Clone, Debug)]
pub(crate) struct HullFacets {
    /// Hull vertices (a subset of the input points).
    pub vertices: Vec<DVec3>,
    /// Contact polygons, largest first.
    pub facets: Vec<Facet>,
    /// Boundary edges of all facets, counter-clockwise seen from outside.
    edges: Vec<[u32; 2]>,
    /// Bounding-box diagonal of the hull: the scale of every tolerance.
    pub diagonal: f64,
}

impl HullFacets {
    /// Signed distance from the projection of `p` onto facet `f`'s plane to the nearest
    /// edge of the polygon: positive inside, negative outside.
    pub fn support_margin(&self, f: usize, p: DVec3) -> f64 {
        let facet = &self.facets[f];
        let n = facet.normal;
        let q = p - (n.dot(p) - facet.offset) * n;
        let mut margin = f64::INFINITY;
        for &[a, b] in &self.edges[facet.edges.0 as usize..facet.edges.1 as usize] {
            let (a, b) = (self.vertices[a as usize], self.vertices[b as usize]);
            let e = b - a;
            let len = e.length();
            if len > 0.0 {
                margin = margin.min(n.dot(e.cross(q - a)) / len);
            }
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
    let (vertices, mut tris) = try_convex_hull(points)?;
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
    // parry documents counter-clockwise (outward) winding; turn it if not, rather than
    // trust it blindly, so normals point out.
    if vol6 < 0.0 {
        tris.iter_mut().for_each(|t| t.swap(1, 2));
    }
    let volume = vol6.abs() / 6.0;
    // A planar input comes back as a doubled flat polygon.
    if volume.is_nan() || volume <= FLAT_VOLUME_REL * diagonal.powi(3) {
        return Err(PoseError::Flat { volume_mm3: volume });
    }

    let cross: Vec<DVec3> = tris
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            (b - a).cross(c - a)
        })
        .collect();
    let adj = adjacency(&tris);

    // Grow each facet from the largest triangle not yet taken, testing every candidate
    // against the seed's plane (not its neighbour's), so a curved surface cannot creep
    // into one facet a little at a time.
    let mut order: Vec<u32> = (0..tris.len() as u32).collect();
    order.sort_unstable_by(|&a, &b| {
        cross[b as usize]
            .length_squared()
            .total_cmp(&cross[a as usize].length_squared())
            .then(a.cmp(&b))
    });
    let plane_tol = PLANE_TOL_REL * diagonal;
    let cos_tol = ANGLE_TOL_RAD.cos();
    let mut region = vec![NONE; tris.len()];
    let mut members: Vec<u32> = Vec::new();
    let mut stack: Vec<u32> = Vec::new();
    let mut facets = Vec::new();
    let mut edges = Vec::new();
    for &seed in &order {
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
        let n0 = seed_cross / seed_len;
        let d0 = n0.dot(vertices[tris[seed as usize][0] as usize]);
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
                let c = cross[nb as usize];
                let in_plane = tris[nb as usize]
                    .iter()
                    .all(|&i| (n0.dot(vertices[i as usize]) - d0).abs() <= plane_tol);
                let aligned = n0.dot(c) >= cos_tol * c.length();
                if in_plane && aligned {
                    region[nb as usize] = r;
                    stack.push(nb);
                }
            }
        }
        let sum: DVec3 = members.iter().map(|&t| cross[t as usize]).sum();
        // Divide rather than `normalize` (which multiplies by a rounded reciprocal), so a
        // facet in an axis plane gets an exactly axis-aligned normal.
        let len = sum.length();
        let normal = if len > 0.0 { sum / len } else { n0 };
        let start = edges.len() as u32;
        let mut offset = f64::NEG_INFINITY;
        let mut area = 0.0;
        for &t in &members {
            let tri = tris[t as usize];
            area += 0.5 * cross[t as usize].length();
            for k in 0..3 {
                offset = offset.max(normal.dot(vertices[tri[k] as usize]));
                let nb = adj[t as usize][k];
                if nb == NONE || region[nb as usize] != r {
                    edges.push([tri[k], tri[(k + 1) % 3]]);
                }
            }
        }
        facets.push(Facet {
            normal,
            offset,
            area,
            edges: (start, edges.len() as u32),
        });
    }
    Ok(HullFacets {
        vertices,
        facets,
        edges,
        diagonal,
    })
}

/// For each triangle and each edge `k` (corner k → k+1), the triangle across it, or
/// `NONE` when the edge is not shared by exactly two triangles running opposite ways.
fn adjacency(tris: &[[u32; 3]]) -> Vec<[u32; 3]> {
    // Key each directed edge by its undirected pair, then sort: partners become neighbours.
    let mut keys: Vec<(u64, u32)> = Vec::with_capacity(tris.len() * 3);
    for (t, tri) in tris.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            let key = ((a.min(b) as u64) << 32) | a.max(b) as u64;
            keys.push((key, (t as u32) * 3 + k as u32));
        }
    }
    keys.sort_unstable();
    let mut adj = vec![[NONE; 3]; tris.len()];
    let mut i = 0;
    while i < keys.len() {
        let mut j = i + 1;
        while j < keys.len() && keys[j].0 == keys[i].0 {
            j += 1;
        }
        if j - i == 2 {
            let (e1, e2) = (keys[i].1, keys[i + 1].1);
            let (t1, k1) = ((e1 / 3) as usize, (e1 % 3) as usize);
            let (t2, k2) = ((e2 / 3) as usize, (e2 % 3) as usize);
            // Opposite directions only: the same direction means a flipped triangle.
            if tris[t1][k1] == tris[t2][(k2 + 1) % 3] {
                adj[t1][k1] = t2 as u32;
                adj[t2][k2] = t1 as u32;
            }
        }
        i = j;
    }
    adj
}

/// True when `p` lies inside the convex hull of `points` by more than `margin`.
///
/// Andrew's monotone chain; fewer than three non-collinear points hold nothing.
pub(crate) fn planar_hull_contains(points: &mut [DVec2], p: DVec2, margin: f64) -> bool {
    if points.len() < 3 {
        return false;
    }
    points.sort_unstable_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let chain = |pts: &mut dyn Iterator<Item = DVec2>| {
        let mut h: Vec<DVec2> = Vec::new();
        for q in pts {
            while h.len() >= 2
                && (h[h.len() - 1] - h[h.len() - 2]).perp_dot(q - h[h.len() - 2]) <= 0.0
            {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
        h
    };
    let mut hull = chain(&mut points.iter().copied());
    hull.extend(chain(&mut points.iter().rev().copied()));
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
