//! Plane split with capping: cut a closed mesh by a plane into two closed meshes.
//!
//! The steps, in order:
//! 1. classify every vertex against the plane (`Neg`, `On`, `Pos`), snapping vertices
//!    within `snap` of the plane onto it;
//! 2. give every face to one side, splitting the faces that cross the plane; the new
//!    vertex of a split edge is made once and shared by both faces that own the edge,
//!    so both halves stay watertight;
//! 3. close the section: the in-plane edges left open on the negative side chain into
//!    loops, loops nest into regions (outer boundary plus holes), and each region is
//!    triangulated once; the negative half gets the cap facing `+normal`, the positive
//!    half the same triangles reversed.

mod cap;

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use glam::DVec3;

use super::components::solid_components;
use super::{FaceOrigin, Mesh, connected_components};

pub use cap::CapError;
pub(crate) use cap::clip_ears;
pub(crate) use cap::triangulate as triangulate_section;

/// An oriented plane: the points `p` with `normal · (p − point) = 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// A point on the plane.
    pub point: DVec3,
    /// Unit normal; the positive side is the one it points to.
    pub normal: DVec3,
}

impl Plane {
    /// A plane through `point` with the direction of `normal`, or `None` if the normal is
    /// zero or not finite.
    pub fn new(point: DVec3, normal: DVec3) -> Option<Plane> {
        let normal = normal.try_normalize()?;
        point.is_finite().then_some(Plane { point, normal })
    }

    /// Signed distance of `p` from the plane (positive on the normal's side).
    #[inline]
    pub fn signed_distance(&self, p: DVec3) -> f64 {
        self.normal.dot(p - self.point)
    }
}

/// How a split came out.
#[derive(Clone, Debug)]
// `Both` is the answer to nearly every split and is taken apart at once: boxing its
// meshes would add two allocations a split to save stack space nobody keeps.
#[allow(clippy::large_enum_variant)]
pub enum Split {
    /// The plane crosses the solid: the closed parts on each side.
    Both {
        /// Everything on the side opposite to the normal.
        negative: Mesh,
        /// Everything on the side the normal points to.
        positive: Mesh,
    },
    /// The mesh lies entirely on the negative side (touching the plane at most).
    Negative,
    /// The mesh lies entirely on the positive side (touching the plane at most).
    Positive,
}

/// Why a split could not produce closed halves.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SplitError {
    /// The section could not be closed (happens only for open or self-intersecting input).
    #[error("cannot close the cut section: {0}")]
    Cap(#[from] CapError),
}

/// The snap distance to use for a mesh: vertices this close to a cutting plane are
/// moved onto it.
///
/// Too small and a vertex a rounding error away from the plane produces sliver faces and
/// near-duplicate cap points; too large and features thinner than the tolerance are
/// flattened. A millionth of the model's size is far below any printer's resolution
/// (0.1 µm on a 100 mm part) and far above f32 rounding of STL coordinates relative to
/// the plane arithmetic.
pub fn snap_tolerance(mesh: &Mesh) -> f64 {
    mesh.aabb().map_or(0.0, |b| b.diagonal() * 1e-6)
}

const NEG: i8 = -1;
const ON: i8 = 0;
const POS: i8 = 1;

/// Splits a closed, consistently oriented mesh by `plane`.
///
/// The cap faces of this cut are tagged `FaceOrigin::Cap(cut)`; faces keep the origin
/// they had, so caps of earlier cuts stay recognisable. `snap` is the distance under
/// which a vertex counts as lying on the plane (see [`snap_tolerance`]).
pub fn split(mesh: &Mesh, plane: &Plane, cut: u32, snap: f64) -> Result<Split, SplitError> {
    split_with(mesh, plane, cut, snap, None).map(|(split, _)| split)
}

/// [`split`], and whether each half is known to be one connected piece when `mesh` is:
/// true when no vertex lay on the plane and the section is one region (an outer
/// boundary with the holes in it).
///
/// Why that suffices: every connected part of a half's surface reaches the plane, or it
/// would be a separate part of `mesh`. With no vertex on the plane it reaches it only
/// through faces the plane crosses, whose new vertices all lie on the section's loops,
/// and the cap of one region joins all its loops. A vertex on the plane could join two
/// parts of `mesh` that meet there and nowhere else (a pinch), so it leaves the
/// question to the caller.
pub(crate) fn split_whole(
    mesh: &Mesh,
    plane: &Plane,
    cut: u32,
    snap: f64,
) -> Result<(Split, bool), SplitError> {
    split_with(mesh, plane, cut, snap, None)
}

/// One half of a split, with the index in the input mesh of each of its vertices
/// (`u32::MAX` for a vertex the cut made).
pub(crate) type TrackedHalf = (Mesh, Vec<u32>);

/// The negative and positive halves of [`split`], tracked; `None` when the plane
/// misses the solid (touching it at most).
pub(crate) fn split_tracked(
    mesh: &Mesh,
    plane: &Plane,
    cut: u32,
    snap: f64,
) -> Result<Option<[TrackedHalf; 2]>, SplitError> {
    let mut sources = [Vec::new(), Vec::new()];
    let (Split::Both { negative, positive }, _) =
        split_with(mesh, plane, cut, snap, Some(&mut sources))?
    else {
        return Ok(None);
    };
    let original = mesh.vertices().len() as u32;
    for s in &mut sources {
        for v in s.iter_mut().filter(|v| **v >= original) {
            *v = u32::MAX;
        }
    }
    let [neg_sources, pos_sources] = sources;
    Ok(Some([(negative, neg_sources), (positive, pos_sources)]))
}

/// [`split_whole`], with each half's vertex sources (pool ids) written to `sources` when
/// asked.
fn split_with(
    mesh: &Mesh,
    plane: &Plane,
    cut: u32,
    snap: f64,
    sources: Option<&mut [Vec<u32>; 2]>,
) -> Result<(Split, bool), SplitError> {
    // 1. Classify and snap.
    let n = plane.normal;
    let verts = mesh.vertices();
    let mut dist: Vec<f64> = verts.iter().map(|&v| plane.signed_distance(v)).collect();
    let mut side: Vec<i8> = Vec::with_capacity(verts.len());
    let (mut any_neg, mut any_pos, mut any_on) = (false, false, false);
    for d in &mut dist {
        let s = if d.abs() <= snap {
            *d = 0.0;
            any_on = true;
            ON
        } else if *d < 0.0 {
            any_neg = true;
            NEG
        } else {
            any_pos = true;
            POS
        };
        side.push(s);
    }
    if !any_neg {
        return Ok((Split::Positive, true));
    }
    if !any_pos {
        return Ok((Split::Negative, true));
    }

    // 2. Distribute faces. Vertices get global ids: originals keep theirs, split
    // vertices are numbered after them.
    // A plane crosses a closed surface of F faces along a few √F of them: room for
    // that many new vertices and section edges saves their regrowing.
    let crossed = 4 * (mesh.face_count() as f64).sqrt() as usize + 16;
    let mut b = Builder {
        verts,
        dist: &dist,
        side: &side,
        n,
        extra: Vec::with_capacity(crossed),
        edge_vertex: HashMap::with_capacity_and_hasher(crossed, Default::default()),
        // Most faces of a cell lie wholly on one side: room for all on both saves the
        // regrowing, which cost more than the memory.
        faces: [
            Vec::with_capacity(mesh.face_count() + 64),
            Vec::with_capacity(mesh.face_count() + 64),
        ],
        neg_plane_edges: Vec::with_capacity(crossed),
    };
    for (&face, &origin) in mesh.faces().iter().zip(mesh.origins()) {
        b.distribute(face, origin);
    }

    // 3. Close the section.
    let open = open_plane_edges(&b.neg_plane_edges);
    let position = |id: u32| b.position(id);
    let cap::Section {
        triangles: cap,
        regions,
    } = cap::triangulate(&open, n, &position)?;

    let Builder {
        extra,
        faces: [mut neg_faces, mut pos_faces],
        ..
    } = b;
    let origin = FaceOrigin::Cap(cut);
    for t in &cap {
        neg_faces.push((*t, origin));
        pos_faces.push(([t[0], t[2], t[1]], origin));
    }

    let mut pool: Vec<DVec3> = Vec::with_capacity(verts.len() + extra.len());
    pool.extend(verts.iter().zip(&dist).map(|(&v, &d)| {
        // Snapped vertices are moved exactly onto the plane, so the cap is flat.
        if d == 0.0 {
            v - n * plane.signed_distance(v)
        } else {
            v
        }
    }));
    pool.extend_from_slice(&extra);
    let enclosed = still_enclosed(mesh, &side, pool.len());
    let enclosed = enclosed.as_deref();
    let (neg_sources, pos_sources) = match sources {
        Some([n, p]) => (Some(n), Some(p)),
        None => (None, None),
    };
    let halves = Split::Both {
        negative: compact(&pool, enclosed, &neg_faces, neg_sources),
        positive: compact(&pool, enclosed, &pos_faces, pos_sources),
    };
    Ok((halves, !any_on && regions == 1))
}

/// The marks of enclosed vertices (see `Mesh::enclosed_vertices`) that still hold after
/// the split, per vertex of the pool of `pool_len` (originals, then split vertices): a
/// vertex keeps its mark only when every face holding it lies strictly on one side,
/// so that its neighbours stay and none moves onto the plane. Split vertices are new.
fn still_enclosed(mesh: &Mesh, side: &[i8], pool_len: usize) -> Option<Vec<bool>> {
    let marks = mesh.enclosed_vertices()?;
    let mut keep = Vec::with_capacity(pool_len);
    keep.extend_from_slice(marks);
    for f in mesh.faces() {
        let s = f.map(|v| side[v as usize]);
        if s[0] == ON || s[0] != s[1] || s[1] != s[2] {
            for &v in f {
                keep[v as usize] = false;
            }
        }
    }
    keep.resize(pool_len, false);
    Some(keep)
}

/// The pieces on each side of a cut: the connected components of each half.
#[derive(Clone, Debug, Default)]
pub struct Pieces {
    /// Components on the side opposite to the normal.
    pub negative: Vec<Mesh>,
    /// Components on the side the normal points to.
    pub positive: Vec<Mesh>,
}

/// Splits `mesh` by `plane` and separates each side into connected components.
///
/// When the plane misses the solid, the whole mesh (as its components) is on one side.
pub fn split_pieces(mesh: &Mesh, plane: &Plane, cut: u32, snap: f64) -> Result<Pieces, SplitError> {
    let diagonal = mesh.aabb().map_or(0.0, |b| b.diagonal());
    Ok(match split(mesh, plane, cut, snap)? {
        Split::Both { negative, positive } => Pieces {
            negative: solid_components(negative, diagonal),
            positive: solid_components(positive, diagonal),
        },
        Split::Negative => Pieces {
            negative: connected_components(mesh),
            positive: Vec::new(),
        },
        Split::Positive => Pieces {
            negative: Vec::new(),
            positive: connected_components(mesh),
        },
    })
}

/// Per-split working state for step 2.
struct Builder<'a> {
    verts: &'a [DVec3],
    dist: &'a [f64],
    side: &'a [i8],
    n: DVec3,
    /// Positions of split vertices; global id = `verts.len() + index`.
    extra: Vec<DVec3>,
    /// Split vertex of each crossing edge, keyed by its sorted endpoints.
    edge_vertex: HashMap<u64, u32, BuildHasherDefault<EdgeHasher>>,
    /// Faces of the negative (0) and positive (1) side, in global ids.
    faces: [Vec<([u32; 3], FaceOrigin)>; 2],
    /// Directed edges of negative-side faces with both ends on the plane.
    neg_plane_edges: Vec<(u32, u32)>,
}

impl Builder<'_> {
    fn on_plane(&self, id: u32) -> bool {
        id as usize >= self.verts.len() || self.side[id as usize] == ON
    }

    fn position(&self, id: u32) -> DVec3 {
        let i = id as usize;
        match self.verts.get(i) {
            Some(&v) => v - self.n * self.dist[i],
            None => self.extra[i - self.verts.len()],
        }
    }

    fn side_of(&self, id: u32) -> i8 {
        self.side[id as usize]
    }

    /// The shared vertex where edge `a`–`b` (on opposite sides) meets the plane.
    fn edge_vertex(&mut self, a: u32, b: u32) -> u32 {
        let (lo, hi) = (a.min(b), a.max(b));
        let key = (u64::from(lo) << 32) | u64::from(hi);
        if let Some(&v) = self.edge_vertex.get(&key) {
            return v;
        }
        // Interpolate from the sorted endpoints so the position does not depend on which
        // face asked first.
        let (lo, hi) = (lo as usize, hi as usize);
        let t = self.dist[lo] / (self.dist[lo] - self.dist[hi]);
        let p = self.verts[lo].lerp(self.verts[hi], t);
        let id = (self.verts.len() + self.extra.len()) as u32;
        self.extra.push(p);
        self.edge_vertex.insert(key, id);
        id
    }

    fn emit(&mut self, s: i8, tri: [u32; 3], origin: FaceOrigin) {
        if s == NEG {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                if self.on_plane(a) && self.on_plane(b) {
                    self.neg_plane_edges.push((a, b));
                }
            }
        }
        self.faces[(s == POS) as usize].push((tri, origin));
    }

    fn distribute(&mut self, face: [u32; 3], origin: FaceOrigin) {
        let s = [
            self.side_of(face[0]),
            self.side_of(face[1]),
            self.side_of(face[2]),
        ];
        // Compared one by one: `contains` on three bytes went through `memchr`.
        let has_neg = s[0] == NEG || s[1] == NEG || s[2] == NEG;
        let has_pos = s[0] == POS || s[1] == POS || s[2] == POS;
        // Only a face with two corners on the plane can have an edge in it.
        let on = u8::from(s[0] == ON) + u8::from(s[1] == ON) + u8::from(s[2] == ON);
        match (has_neg, has_pos) {
            (true, false) | (false, true) if on < 2 => {
                self.faces[usize::from(has_pos)].push((face, origin));
            }
            (false, false) => {
                // Lies in the plane: it bounds the side its outward normal points away
                // from, so a face looking along +normal closes the negative half.
                let cross = {
                    let [a, b, c] = face.map(|v| self.position(v));
                    (b - a).cross(c - a)
                };
                let s = if cross.dot(self.n) > 0.0 { NEG } else { POS };
                self.emit(s, face, origin);
            }
            (true, false) => self.emit(NEG, face, origin),
            (false, true) => self.emit(POS, face, origin),
            (true, true) => {
                if let Some(k) = s.iter().position(|&x| x == ON) {
                    // One corner on the plane, the other two on opposite sides.
                    let [z, p, q] = rotate(face, k);
                    let x = self.edge_vertex(p, q);
                    self.emit(self.side_of(p), [z, p, x], origin);
                    self.emit(self.side_of(q), [z, x, q], origin);
                } else {
                    // One corner alone on its side: a triangle there, a quad on the other.
                    let k = (0..3).find(|&k| s[k] != s[(k + 1) % 3] && s[k] != s[(k + 2) % 3]);
                    let [a, b, c] = rotate(face, k.unwrap_or(0));
                    let x = self.edge_vertex(a, b);
                    let y = self.edge_vertex(a, c);
                    self.emit(self.side_of(a), [a, x, y], origin);
                    let sb = self.side_of(b);
                    // Either diagonal of the convex quad x-b-c-y is valid; the shorter one
                    // gives better-shaped triangles.
                    let xc = self.position(x).distance_squared(self.position(c));
                    let by = self.position(b).distance_squared(self.position(y));
                    if xc <= by {
                        self.emit(sb, [x, b, c], origin);
                        self.emit(sb, [x, c, y], origin);
                    } else {
                        self.emit(sb, [x, b, y], origin);
                        self.emit(sb, [b, c, y], origin);
                    }
                }
            }
        }
    }
}

/// `face` rotated so that corner `k` comes first (winding unchanged).
fn rotate(face: [u32; 3], k: usize) -> [u32; 3] {
    [face[k], face[(k + 1) % 3], face[(k + 2) % 3]]
}

/// The in-plane edges of the negative side that no other negative face closes,
/// reversed so that they run counter-clockwise around the section seen from `+normal`.
///
/// On a closed input these are exactly the edges where the negative side meets the
/// positive side in the plane, so the same cap closes both halves.
fn open_plane_edges(edges: &[(u32, u32)]) -> Vec<(u32, u32)> {
    let mut sorted = edges.to_vec();
    sorted.sort_unstable();
    edges
        .iter()
        .filter(|&&(a, b)| sorted.binary_search(&(b, a)).is_err())
        .map(|&(a, b)| (b, a))
        .collect()
}

/// A multiplicative hash of an edge key (two vertex ids): SipHash's resistance to
/// chosen keys buys nothing here and cost a tenth of a split.
#[derive(Default)]
struct EdgeHasher(u64);

impl Hasher for EdgeHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }

    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

/// Builds a mesh from faces in global ids, keeping only the vertices they use; the
/// global id of each kept vertex goes to `sources` when asked.
fn compact(
    pool: &[DVec3],
    enclosed: Option<&[bool]>,
    faces: &[([u32; 3], FaceOrigin)],
    sources: Option<&mut Vec<u32>>,
) -> Mesh {
    let mut map = vec![u32::MAX; pool.len()];
    // A closed half has about half as many vertices as faces.
    let mut vertices = Vec::with_capacity(faces.len() / 2 + 16);
    // The global id of each kept vertex, in its new order: what the marks and the
    // sources follow, without a pass over the whole pool for each.
    let mut kept: Vec<u32> = Vec::with_capacity(faces.len() / 2 + 16);
    // Collected from exact-size iterators rather than pushed face by face: no capacity
    // test per face, and the origins become a plain copy.
    let out: Vec<[u32; 3]> = faces
        .iter()
        .map(|(tri, _)| {
            // A loop, not `tri.map(…)`: rustc left that closure a call per corner.
            let mut t = *tri;
            for v in &mut t {
                let slot = &mut map[*v as usize];
                if *slot == u32::MAX {
                    *slot = vertices.len() as u32;
                    vertices.push(pool[*v as usize]);
                    kept.push(*v);
                }
                *v = *slot;
            }
            t
        })
        .collect();
    let origins: Vec<FaceOrigin> = faces.iter().map(|&(_, origin)| origin).collect();
    // The marks follow the vertices to their new numbers.
    let enclosed = enclosed.map(|marks| kept.iter().map(|&old| marks[old as usize]).collect());
    if let Some(sources) = sources {
        *sources = kept;
    }
    Mesh::from_parts_unchecked(vertices, out, origins).with_enclosed(enclosed)
}

#[cfg(test)]
mod tests;
