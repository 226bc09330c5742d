//! Convex hull of points in general position: quickhull on f64, for `hull.rs`.
//!
//! Written here rather than taken from parry because parry's `try_convex_hull` was the
//! largest cost of a fitness evaluation (46 % of its instructions on the bunny, a third
//! of that zeroing freshly allocated memory), and `hull.rs` feeds it joggled points in
//! general position anyway, so no tolerance-based facet merging is needed inside the
//! hull: the merging stays in `hull.rs`. All working memory is reused per thread.
//!
//! The input must be in general position (no four points coplanar to rounding): on
//! anything else the result may be refused (`false`), never wrong in topology — every
//! answer is a closed, consistently wound triangulated sphere, checked as it is built.

use std::cell::RefCell;

use glam::DVec3;

const NONE: u32 = u32::MAX;

/// One triangle of the hull under construction.
#[derive(Clone, Copy, Debug)]
struct Face {
    /// Corners, counter-clockwise seen from outside.
    v: [u32; 3],
    /// Outward unit normal.
    n: DVec3,
    /// The plane is `n · x = d`.
    d: f64,
    /// The face across edge `v[k] → v[k + 1]`.
    adj: [u32; 3],
    /// First point of the outside set (linked through `Scratch::next`), or `NONE`.
    outside: u32,
    /// The outside point farthest from the plane, and its distance.
    far: u32,
    far_dist: f64,
    alive: bool,
}

/// Working memory of one hull, kept per thread between calls.
#[derive(Default)]
struct Scratch {
    faces: Vec<Face>,
    /// Next point in the same outside set, per point.
    next: Vec<u32>,
    /// Per face: the eye point it was last tested against, and whether it saw it.
    seen: Vec<(u32, bool)>,
    stack: Vec<u32>,
    visible: Vec<u32>,
    /// Horizon edges `(a, b, face beyond)`, `a → b` as wound in the visible face.
    horizon: Vec<(u32, u32, u32)>,
    /// Per point: the new face whose horizon edge starts there.
    start_of: Vec<u32>,
    /// A grown hull's points: the seed's and the added ones.
    points: Vec<DVec3>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// Convex hull of `points` as outward-wound triangles (indices into `points`), written
/// to `tris`, and for each triangle and edge `k` (corner k → k+1) the triangle across
/// it, written to `adj`. Returns `false` (and leaves `tris` unspecified) for flat or degenerate
/// input, or when rounding made the input too close to degenerate to build a sound hull.
pub(crate) fn convex_hull(
    points: &[DVec3],
    tris: &mut Vec<[u32; 3]>,
    adj: &mut Vec<[u32; 3]>,
) -> bool {
    tris.clear();
    adj.clear();
    if points.len() < 4 || points.len() >= NONE as usize {
        return false;
    }
    SCRATCH.with(|s| s.borrow_mut().build(points, tris, adj))
}

/// A finished hull kept to be grown by more points (see [`extend_hull`]): its
/// vertices and its triangles with their planes.
#[derive(Clone, Debug)]
pub(crate) struct Seed {
    points: Vec<DVec3>,
    faces: Vec<Face>,
}

impl Seed {
    /// The hull [`convex_hull`] gave as `tris` and `adj` over `points` (its vertices,
    /// renumbered), kept with the triangles facing most along `toward` first: the ones
    /// the points added later are expected to see, tried first when they are placed.
    /// `None` if a triangle has no normal.
    pub(crate) fn new(
        points: Vec<DVec3>,
        tris: &[[u32; 3]],
        adj: &[[u32; 3]],
        toward: DVec3,
    ) -> Option<Seed> {
        let mut faces = Vec::with_capacity(tris.len());
        for (&v, &a) in tris.iter().zip(adj) {
            let face = face(&points, v)?;
            faces.push(Face { adj: a, ..face });
        }
        let mut order: Vec<u32> = (0..faces.len() as u32).collect();
        order.sort_by(|&a, &b| {
            let key = |f: u32| faces[f as usize].n.dot(toward);
            key(b).total_cmp(&key(a)).then(a.cmp(&b))
        });
        let mut rank = vec![NONE; faces.len()];
        for (r, &f) in order.iter().enumerate() {
            rank[f as usize] = r as u32;
        }
        let faces = order
            .iter()
            .map(|&f| {
                let face = faces[f as usize];
                Face {
                    adj: face.adj.map(|g| rank[g as usize]),
                    ..face
                }
            })
            .collect();
        Some(Seed { points, faces })
    }
}

/// The convex hull of `seed`'s vertices and `more`, as [`convex_hull`] gives it, with
/// the seed's vertices numbered first and `more` after them. Cheaper than building it
/// afresh when `more` changes the seed's hull in few places. Returns `false` when
/// rounding made the input too close to degenerate.
pub(crate) fn extend_hull(
    seed: &Seed,
    more: &[DVec3],
    tris: &mut Vec<[u32; 3]>,
    adj: &mut Vec<[u32; 3]>,
) -> bool {
    tris.clear();
    adj.clear();
    if seed.points.len() + more.len() >= NONE as usize {
        return false;
    }
    SCRATCH.with(|s| s.borrow_mut().extend(seed, more, tris, adj))
}

/// The indices of the points `tris` uses, in order of first use, with `tris`
/// renumbered to positions in that list; `points` is how many there are.
pub(crate) fn first_use(points: usize, tris: &mut [[u32; 3]]) -> Vec<u32> {
    let mut local = vec![NONE; points];
    // A closed triangulated sphere has about half as many vertices as triangles.
    let mut used = Vec::with_capacity(tris.len() / 2 + 2);
    for t in tris {
        for i in t.iter_mut() {
            let slot = &mut local[*i as usize];
            if *slot == NONE {
                *slot = used.len() as u32;
                used.push(*i);
            }
            *i = *slot;
        }
    }
    used
}

/// A face through `v` (without neighbours or outside points), if it has a normal.
// Inlined: once per new face, sixteen million times per search of the full bunny,
// where the call cost a sixth of its instructions.
#[inline(always)]
fn face(p: &[DVec3], v: [u32; 3]) -> Option<Face> {
    let [a, b, c] = v.map(|i| p[i as usize]);
    let cross = (b - a).cross(c - a);
    let len = cross.length();
    if !(len > 0.0 && len.is_finite()) {
        return None;
    }
    let n = cross / len;
    Some(Face {
        v,
        n,
        d: n.dot(a),
        adj: [NONE; 3],
        outside: NONE,
        far: NONE,
        far_dist: 0.0,
        alive: true,
    })
}

/// Rounding of a distance `n · q − d`: a few ulps of the largest coordinate.
fn rounding<'a>(points: impl IntoIterator<Item = &'a DVec3>) -> f64 {
    let max_abs = points
        .into_iter()
        .fold(0.0f64, |m, q| m.max(q.abs().max_element()));
    8.0 * f64::EPSILON * max_abs
}

impl Scratch {
    /// Working memory cleared for a hull of `points` points.
    fn reset(&mut self, points: usize) {
        self.faces.clear();
        self.seen.clear();
        self.next.clear();
        self.next.resize(points, NONE);
        self.start_of.clear();
        self.start_of.resize(points, NONE);
    }

    fn extend(
        &mut self,
        seed: &Seed,
        more: &[DVec3],
        tris: &mut Vec<[u32; 3]>,
        adj: &mut Vec<[u32; 3]>,
    ) -> bool {
        let mut p = std::mem::take(&mut self.points);
        p.clear();
        p.extend_from_slice(&seed.points);
        p.extend_from_slice(more);
        self.reset(p.len());
        let eps = rounding(&p);
        self.faces.extend_from_slice(&seed.faces);
        self.seen.resize(seed.faces.len(), (NONE, false));
        for (i, &q) in p.iter().enumerate().skip(seed.points.len()) {
            assign_to(&mut self.faces, &mut self.next, q, i as u32, eps);
        }
        let ok = self.grow(&p, eps, tris, adj);
        self.points = p;
        ok
    }

    fn build(&mut self, p: &[DVec3], tris: &mut Vec<[u32; 3]>, adj: &mut Vec<[u32; 3]>) -> bool {
        self.reset(p.len());
        let eps = rounding(p);
        let Some([a, b, c, d]) = initial_simplex(p, eps) else {
            return false;
        };
        let orient = (p[b as usize] - p[a as usize])
            .cross(p[c as usize] - p[a as usize])
            .dot(p[d as usize] - p[a as usize]);
        // Wound so that every face looks away from the fourth corner.
        let (b, c) = if orient > 0.0 { (c, b) } else { (b, c) };
        for v in [[a, b, c], [a, d, b], [a, c, d], [b, d, c]] {
            if !self.push_face(p, v) {
                return false;
            }
        }
        // Faces across each edge of the tetrahedron: the one holding the reversed edge.
        for f in 0..4 {
            for k in 0..3 {
                let (x, y) = (self.faces[f].v[k], self.faces[f].v[(k + 1) % 3]);
                let g = (0..4).find(|&g| {
                    let w = self.faces[g].v;
                    (0..3).any(|j| w[j] == y && w[(j + 1) % 3] == x)
                });
                let Some(g) = g else { return false };
                self.faces[f].adj[k] = g as u32;
            }
        }
        for i in 0..p.len() as u32 {
            if i != a && i != b && i != c && i != d {
                assign_to(&mut self.faces[..4], &mut self.next, p[i as usize], i, eps);
            }
        }
        self.grow(p, eps, tris, adj)
    }

    /// Adds the outside points of the faces to the hull until none is left, then writes
    /// the hull out.
    fn grow(
        &mut self,
        p: &[DVec3],
        eps: f64,
        tris: &mut Vec<[u32; 3]>,
        adj: &mut Vec<[u32; 3]>,
    ) -> bool {
        // Every iteration takes one point out of the outside sets for good, so the loop
        // ends; faces before `cursor` are dead or have empty outside sets (points only
        // ever move to faces made after them).
        let mut cursor = 0;
        while cursor < self.faces.len() {
            let f = &self.faces[cursor];
            if !f.alive || f.outside == NONE {
                cursor += 1;
                continue;
            }
            if !self.add_point(p, cursor as u32, eps) {
                return false;
            }
        }
        // The live faces renumbered, so that their neighbours can be told by output index.
        let mut index = std::mem::take(&mut self.stack);
        index.clear();
        let mut count = 0;
        index.extend(self.faces.iter().map(|f| {
            let i = if f.alive { count } else { NONE };
            count += u32::from(f.alive);
            i
        }));
        tris.reserve(count as usize);
        adj.reserve(count as usize);
        for f in self.faces.iter().filter(|f| f.alive) {
            tris.push(f.v);
            adj.push(f.adj.map(|g| index[g as usize]));
        }
        self.stack = index;
        true
    }

    /// Appends the face `v` with its plane; `false` if it has no normal.
    #[inline(always)]
    fn push_face(&mut self, p: &[DVec3], v: [u32; 3]) -> bool {
        let Some(face) = face(p, v) else {
            return false;
        };
        self.faces.push(face);
        self.seen.push((NONE, false));
        true
    }

    /// Adds the farthest outside point of face `f` to the hull.
    fn add_point(&mut self, p: &[DVec3], f: u32, eps: f64) -> bool {
        let eye = self.faces[f as usize].far;
        let e = p[eye as usize];
        // The faces that see the eye, grown from `f` across edges, and the horizon
        // around them.
        self.visible.clear();
        self.horizon.clear();
        self.stack.clear();
        self.stack.push(f);
        self.seen[f as usize] = (eye, true);
        while let Some(g) = self.stack.pop() {
            self.visible.push(g);
            let face = self.faces[g as usize];
            for k in 0..3 {
                let h = face.adj[k];
                let (stamp, sees) = self.seen[h as usize];
                let sees = if stamp == eye {
                    sees
                } else {
                    let other = &self.faces[h as usize];
                    let sees = other.n.dot(e) - other.d > 0.0;
                    self.seen[h as usize] = (eye, sees);
                    if sees {
                        self.stack.push(h);
                    }
                    sees
                };
                if !sees {
                    self.horizon.push((face.v[k], face.v[(k + 1) % 3], h));
                }
            }
        }

        if self.horizon.len() < 3 {
            return false;
        }
        // A cone of new faces from the horizon to the eye.
        let first = self.faces.len();
        for i in 0..self.horizon.len() {
            let (a, b, beyond) = self.horizon[i];
            let nf = self.faces.len() as u32;
            if self.start_of[a as usize] != NONE || !self.push_face(p, [a, b, eye]) {
                return self.reset_starts(first);
            }
            self.start_of[a as usize] = nf;
            self.faces[nf as usize].adj[0] = beyond;
            let w = self.faces[beyond as usize].v;
            let Some(k) = (0..3).find(|&k| w[k] == b && w[(k + 1) % 3] == a) else {
                return self.reset_starts(first);
            };
            self.faces[beyond as usize].adj[k] = nf;
        }
        // Each new face meets the next one around the horizon along its edge b → eye;
        // a horizon that is not one simple loop leaves a gap here.
        for nf in first..self.faces.len() {
            let b = self.faces[nf].v[1];
            let g = self.start_of[b as usize];
            if g == NONE || self.faces[g as usize].adj[2] != NONE {
                return self.reset_starts(first);
            }
            self.faces[nf].adj[1] = g;
            self.faces[g as usize].adj[2] = nf as u32;
        }
        self.reset_starts(first);
        // Two horizon loops (a visible region with a hole) would pass the test above.
        let (mut at, mut steps) = (first as u32, 0);
        loop {
            at = self.faces[at as usize].adj[1];
            steps += 1;
            if at == first as u32 || steps > self.horizon.len() {
                break;
            }
        }
        if steps != self.horizon.len() {
            return false;
        }

        // The visible faces go; their outside points move to the new faces or, above
        // none of them, are inside now.
        for vi in 0..self.visible.len() {
            let g = self.visible[vi] as usize;
            self.faces[g].alive = false;
            let mut i = self.faces[g].outside;
            self.faces[g].outside = NONE;
            // The new faces and the links borrowed once for the whole set.
            let (new_faces, links) = (&mut self.faces[first..], &mut self.next);
            while i != NONE {
                let next = links[i as usize];
                if i != eye {
                    assign_to(new_faces, links, p[i as usize], i, eps);
                }
                i = next;
            }
        }
        true
    }

    /// Clears `start_of` for the new faces from `first` on; returns `false` (so a
    /// failure can return through it).
    fn reset_starts(&mut self, first: usize) -> bool {
        for f in first..self.faces.len() {
            self.start_of[self.faces[f].v[0] as usize] = NONE;
        }
        false
    }
}

/// Puts point `i` (at `q`) into the outside set of the first of `faces` it lies more
/// than `eps` above; a point above none of them is inside the hull and dropped.
/// Inlined: it runs once per point and visible face, tens of millions of times per
/// search.
#[inline(always)]
fn assign_to(faces: &mut [Face], next: &mut [u32], q: DVec3, i: u32, eps: f64) {
    for face in faces {
        let dist = face.n.dot(q) - face.d;
        if dist > eps {
            next[i as usize] = face.outside;
            face.outside = i;
            if dist > face.far_dist {
                face.far_dist = dist;
                face.far = i;
            }
            return;
        }
    }
}

/// Four points spanning a tetrahedron well above rounding: the two farthest apart of
/// the axis extremes, the point farthest from their line, the point farthest from
/// their plane.
fn initial_simplex(p: &[DVec3], eps: f64) -> Option<[u32; 4]> {
    // The extremes' coordinates kept beside their indices: one load per point, not one
    // per comparison.
    let mut ext = [0usize; 6];
    let (mut lo, mut hi) = (p[0], p[0]);
    for (i, q) in p.iter().enumerate() {
        for axis in 0..3 {
            if q[axis] < lo[axis] {
                lo[axis] = q[axis];
                ext[2 * axis] = i;
            }
            if q[axis] > hi[axis] {
                hi[axis] = q[axis];
                ext[2 * axis + 1] = i;
            }
        }
    }
    let mut pair = (ext[0], ext[1]);
    let mut best = -1.0;
    for i in 0..6 {
        for j in i + 1..6 {
            let d = p[ext[i]].distance_squared(p[ext[j]]);
            if d > best {
                best = d;
                pair = (ext[i], ext[j]);
            }
        }
    }
    let (a, b) = pair;
    if best.sqrt() <= eps {
        return None;
    }
    let dir = p[b] - p[a];
    let (c, line2) = farthest(p, |q| dir.cross(q - p[a]).length_squared());
    if line2.sqrt() / dir.length() <= eps {
        return None;
    }
    let n = dir.cross(p[c] - p[a]).normalize();
    let (d, dist) = farthest(p, |q| n.dot(q - p[a]).abs());
    if dist <= eps {
        return None;
    }
    Some([a as u32, b as u32, c as u32, d as u32])
}

/// The first point with the highest `score`, and the score.
fn farthest(p: &[DVec3], score: impl Fn(DVec3) -> f64) -> (usize, f64) {
    let mut best = (0usize, -1.0);
    for (i, &q) in p.iter().enumerate() {
        let s = score(q);
        if s > best.1 {
            best = (i, s);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Euler's formula and edge pairing: a closed, consistently wound sphere.
    fn assert_closed(tris: &[[u32; 3]]) {
        let mut edges: Vec<(u32, u32)> = tris
            .iter()
            .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
            .collect();
        edges.sort_unstable();
        for w in edges.windows(2) {
            assert_ne!(w[0], w[1], "edge used twice the same way");
        }
        for &(a, b) in &edges {
            assert!(edges.binary_search(&(b, a)).is_ok(), "open edge {a}→{b}");
        }
        let mut verts: Vec<u32> = tris.iter().flatten().copied().collect();
        verts.sort_unstable();
        verts.dedup();
        assert_eq!(verts.len() + tris.len() - edges.len() / 2, 2);
    }

    fn pseudo_random(n: usize) -> Vec<DVec3> {
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut r = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        (0..n).map(|_| DVec3::new(r(), r(), r())).collect()
    }

    #[test]
    fn random_points_lie_inside_a_closed_hull() {
        let pts = pseudo_random(2000);
        let (mut tris, mut adj) = (Vec::new(), Vec::new());
        assert!(convex_hull(&pts, &mut tris, &mut adj));
        assert_closed(&tris);
        for (t, tri) in tris.iter().enumerate() {
            for k in 0..3 {
                let other = tris[adj[t][k] as usize];
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                assert!((0..3).any(|j| other[j] == b && other[(j + 1) % 3] == a));
            }
        }
        for t in &tris {
            let [a, b, c] = t.map(|i| pts[i as usize]);
            let n = (b - a).cross(c - a).normalize();
            for q in &pts {
                assert!(n.dot(*q - a) <= 1e-12, "a point outside the hull");
            }
        }
    }

    #[test]
    fn points_on_a_sphere_are_all_hull_vertices() {
        let pts: Vec<DVec3> = pseudo_random(500)
            .into_iter()
            .map(|p| p.normalize() * 7.0 + DVec3::new(100.0, -3.0, 5.0))
            .collect();
        let mut tris = Vec::new();
        assert!(convex_hull(&pts, &mut tris, &mut Vec::new()));
        assert_closed(&tris);
        assert_eq!(tris.len(), 2 * pts.len() - 4);
    }

    /// A triangle as its corners, turned to start at the least: the same triangle
    /// whatever its numbering.
    fn corners(p: &[DVec3], t: [u32; 3]) -> [[u64; 3]; 3] {
        let c = t.map(|i| p[i as usize].to_array().map(f64::to_bits));
        let k = (0..3).min_by_key(|&k| c[k]).unwrap();
        [c[k], c[(k + 1) % 3], c[(k + 2) % 3]]
    }

    /// Points beyond a plane added to the hull of those before it (some of which come
    /// again, inside it or on it) give the hull built afresh, triangle for triangle:
    /// in general position the hull's triangulation is unique.
    #[test]
    fn a_grown_hull_is_the_hull_built_afresh() {
        let pts = pseudo_random(1500);
        let (before, mut beyond): (Vec<DVec3>, Vec<DVec3>) =
            pts.iter().partition(|p| p.x + 0.3 * p.y < 0.2);
        beyond.extend(before.iter().step_by(5));
        let (mut tris, mut adj) = (Vec::new(), Vec::new());
        assert!(convex_hull(&before, &mut tris, &mut adj));
        // The seed's vertices, renumbered in order of first use.
        let vertices: Vec<DVec3> = first_use(before.len(), &mut tris)
            .iter()
            .map(|&i| before[i as usize])
            .collect();
        let seed = Seed::new(vertices.clone(), &tris, &adj, DVec3::X).unwrap();
        let (mut grown, mut grown_adj) = (Vec::new(), Vec::new());
        assert!(extend_hull(&seed, &beyond, &mut grown, &mut grown_adj));
        assert_closed(&grown);
        let all: Vec<DVec3> = vertices.iter().chain(&beyond).copied().collect();
        for (t, tri) in grown.iter().enumerate() {
            for k in 0..3 {
                let other = grown[grown_adj[t][k] as usize];
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                assert!((0..3).any(|j| other[j] == b && other[(j + 1) % 3] == a));
            }
        }
        let mut afresh = Vec::new();
        let mut whole = before.clone();
        whole.extend_from_slice(&beyond);
        assert!(convex_hull(&whole, &mut afresh, &mut Vec::new()));
        let mut a: Vec<_> = grown.iter().map(|&t| corners(&all, t)).collect();
        let mut b: Vec<_> = afresh.iter().map(|&t| corners(&whole, t)).collect();
        a.sort_unstable();
        b.sort_unstable();
        assert_eq!(a, b);
    }

    #[test]
    fn flat_input_is_refused() {
        let pts: Vec<DVec3> = pseudo_random(50)
            .into_iter()
            .map(|p| DVec3::new(p.x, p.y, 0.0))
            .collect();
        assert!(!convex_hull(&pts, &mut Vec::new(), &mut Vec::new()));
        assert!(!convex_hull(&pts[..3], &mut Vec::new(), &mut Vec::new()));
    }
}
