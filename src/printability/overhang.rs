//! Overhang area of a mesh for one build direction.
//!
//! A face overhangs for the build direction `up` when its unit outward normal `n` has
//! `n · up < -cos(θc)` (strictly), unless it rests on the bed: all three of its vertices
//! within `bed_tolerance_mm` of the mesh's lowest vertex along `up`.

use std::borrow::Cow;

use glam::DVec3;

use crate::mesh::Mesh;

/// Settings of the overhang rule.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OverhangOptions {
    /// A face overhangs when its normal is strictly within this angle of straight down (degrees).
    pub critical_angle_deg: f64,
    /// Faces with all vertices this close to the lowest vertex rest on the bed (mm).
    pub bed_tolerance_mm: f64,
}

impl Default for OverhangOptions {
    fn default() -> Self {
        OverhangOptions {
            critical_angle_deg: 45.0,
            // About one layer: a face that low is printed onto the bed, not onto air.
            bed_tolerance_mm: 0.2,
        }
    }
}

impl OverhangOptions {
    /// Returns these options with another critical angle (degrees).
    pub fn with_critical_angle_deg(mut self, deg: f64) -> Self {
        self.critical_angle_deg = deg;
        self
    }

    /// Returns these options with another bed tolerance (mm).
    pub fn with_bed_tolerance_mm(mut self, mm: f64) -> Self {
        self.bed_tolerance_mm = mm;
        self
    }
}

/// Downward-facing area of a mesh for one build direction, split by what holds it up.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Overhang {
    /// Area that would need support material (mm²).
    pub overhang_mm2: f64,
    /// Area of the downward faces that rest on the bed instead (mm²): the bed contact.
    pub bed_mm2: f64,
}

/// Overhang area of `mesh` printed with build direction `up` (normalised here).
///
/// Builds an [`OverhangEvaluator`] for one call; build one yourself to ask many directions.
pub fn overhang_area(mesh: &Mesh, up: DVec3, opts: &OverhangOptions) -> f64 {
    OverhangEvaluator::new(mesh, opts).area(up)
}

/// Which faces of `mesh` overhang for build direction `up`, face by face: for pictures
/// and reports, where one direction is asked once.
pub fn overhanging_faces(mesh: &Mesh, up: DVec3, opts: &OverhangOptions) -> Vec<bool> {
    let up = up.normalize_or(DVec3::Z);
    let low = mesh
        .faces()
        .iter()
        .flatten()
        .map(|&i| mesh.vertices()[i as usize].dot(up))
        .fold(f64::INFINITY, f64::min);
    let cos_critical = opts.critical_angle_deg.to_radians().cos();
    (0..mesh.face_count())
        .map(|f| {
            let c = mesh.face_cross(f);
            let down = c.length() > 0.0 && c.normalize().dot(up) < -cos_critical;
            down && !mesh
                .triangle(f)
                .iter()
                .all(|p| p.dot(up) - low <= opts.bed_tolerance_mm)
        })
        .collect()
}

/// Per-mesh precomputation that answers overhang queries for many directions quickly:
/// each face's unit normal and area, in one pass, in face order.
///
/// A query is one streaming pass over them; only faces whose normal passes the
/// critical-angle test look at their corner heights (the bed test).
///
/// Why no more than that: the pose search asks about seven directions per piece on
/// average (its stable facets), so building this is most of the cost. Binning the
/// faces by normal (a cube map of cones, so that a query could skip whole bins) made
/// a query 2.6× faster on the full bunny but took 50 ns a face to build, against
/// 11 ns now: more than seven queries gained.
#[derive(Clone, Debug)]
pub struct OverhangEvaluator<'m> {
    /// `[nx, ny, nz, area]` per face of the mesh; a zero-area face has a zero normal,
    /// which no test passes.
    normal_area: Vec<[f64; 4]>,
    /// The mesh's faces and vertices.
    faces: &'m [[u32; 3]],
    mesh_vertices: &'m [DVec3],
    /// The vertices that can touch the bed or be a corner of the hull: those a face
    /// uses (unused vertices are not part of the solid), less those the mesh marks as
    /// enclosed by their neighbours. The mesh's own when that is all of them.
    used: Cow<'m, [DVec3]>,
    /// Faces with an area.
    face_count: usize,
    cos_critical: f64,
    bed_tolerance: f64,
}

thread_local! {
    /// Per vertex of the mesh: whether a face uses it (reused between calls).
    static USED: std::cell::RefCell<Vec<bool>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl<'m> OverhangEvaluator<'m> {
    /// Precomputes normals and areas of `mesh` for the rule in `opts`.
    pub fn new(mesh: &'m Mesh, opts: &OverhangOptions) -> Self {
        let vertices = mesh.vertices();
        let mut face_count = 0;
        let (normal_area, used) = USED.with(|cell| {
            let used = &mut *cell.borrow_mut();
            used.clear();
            used.resize(vertices.len(), false);
            let normal_area: Vec<[f64; 4]> = (0..mesh.face_count())
                .map(|f| {
                    let c = mesh.face_cross(f);
                    let len2 = c.length_squared();
                    // A zero-area face has no normal and adds no area: it can never count.
                    if !(len2 > 0.0 && len2.is_finite()) {
                        return [0.0; 4];
                    }
                    face_count += 1;
                    for &i in &mesh.faces()[f] {
                        used[i as usize] = true;
                    }
                    let len = len2.sqrt();
                    [c.x / len, c.y / len, c.z / len, 0.5 * len]
                })
                .collect();
            // A vertex enclosed by its neighbours can be no hull corner, and so never
            // the lowest point either: neither the hull nor the floor needs it.
            if let Some(enclosed) = mesh.enclosed_vertices() {
                for (u, &e) in used.iter_mut().zip(enclosed) {
                    *u &= !e;
                }
            }
            let used: Cow<'m, [DVec3]> = if used.iter().all(|&u| u) {
                Cow::Borrowed(vertices)
            } else {
                Cow::Owned(
                    vertices
                        .iter()
                        .zip(used.iter())
                        .filter_map(|(v, &u)| u.then_some(*v))
                        .collect(),
                )
            };
            (normal_area, used)
        });
        OverhangEvaluator {
            normal_area,
            faces: mesh.faces(),
            mesh_vertices: vertices,
            used,
            face_count,
            cos_critical: opts.critical_angle_deg.to_radians().cos(),
            bed_tolerance: opts.bed_tolerance_mm,
        }
    }

    /// The vertices that can touch the bed and be corners of the convex hull: those the
    /// mesh's faces use, less any it marks as enclosed (see [`Mesh::enclosed_vertices`]).
    pub fn vertices(&self) -> &[DVec3] {
        &self.used
    }

    /// Number of faces taken into account (the non-degenerate ones).
    pub fn face_count(&self) -> usize {
        self.face_count
    }

    /// Height of the lowest used vertex along `up` (unit), or 0 for a mesh without faces.
    pub fn floor(&self, up: DVec3) -> f64 {
        lowest(&self.used, up)
    }

    /// Overhang area for build direction `up`; a zero `up` counts nothing.
    pub fn area(&self, up: DVec3) -> f64 {
        self.evaluate(up).overhang_mm2
    }

    /// Overhang and bed contact for build direction `up` (normalised here).
    pub fn evaluate(&self, up: DVec3) -> Overhang {
        let up = up.normalize_or_zero();
        self.evaluate_with_floor(up, self.floor(up))
    }

    /// Overhang and bed contact for unit `up` with a known lowest height `floor`.
    pub fn evaluate_with_floor(&self, up: DVec3, floor: f64) -> Overhang {
        self.evaluate_bounded(up, floor, f64::INFINITY)
            .unwrap_or_default()
    }

    /// Like [`Self::evaluate_with_floor`], but gives up (returns `None`) as soon as the
    /// overhang exceeds `bound`: a search that only wants candidates better than its
    /// best so far skips the rest of the faces.
    pub fn evaluate_bounded(&self, up: DVec3, floor: f64, bound: f64) -> Option<Overhang> {
        let limit = -self.cos_critical;
        let top_of_bed = floor + self.bed_tolerance;
        let mut overhang = 0.0;
        let mut bed = 0.0;
        // Eight faces at a time: the normal test as a branch-free mask, then the few
        // faces that pass (one in seven for a random surface), so the common chunk of
        // upward faces costs one predictable branch.
        const CHUNK: usize = 8;
        for (chunk, faces) in self.normal_area.chunks(CHUNK).zip(self.faces.chunks(CHUNK)) {
            let mut mask = 0u32;
            for (j, na) in chunk.iter().enumerate() {
                let down = na[0] * up.x + na[1] * up.y + na[2] * up.z < limit;
                mask |= u32::from(down) << j;
            }
            while mask != 0 {
                let j = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                let h = |i: u32| self.mesh_vertices[i as usize].dot(up);
                let [a, b, c] = faces[j];
                let on_bed = h(a) <= top_of_bed && h(b) <= top_of_bed && h(c) <= top_of_bed;
                if on_bed {
                    bed += chunk[j][3];
                } else {
                    overhang += chunk[j][3];
                    if overhang > bound {
                        return None;
                    }
                }
            }
        }
        Some(Overhang {
            overhang_mm2: overhang,
            bed_mm2: bed,
        })
    }
}

impl OverhangEvaluator<'_> {
    /// How far (in cosine) unit `up` is from changing any face's overhang status: the
    /// smallest `|n · up + cos θc|` over the faces with an area.
    pub(crate) fn clearance(&self, up: DVec3) -> f64 {
        let c = self.cos_critical;
        self.normal_area
            .iter()
            .filter(|n| n[3] > 0.0)
            .map(|n| (n[0] * up.x + n[1] * up.y + n[2] * up.z + c).abs())
            .fold(f64::INFINITY, f64::min)
    }
}

/// Lowest height of `points` along `up`, or 0 when there are none.
pub(crate) fn lowest(points: &[DVec3], up: DVec3) -> f64 {
    // Four independent minima: no loop-carried dependency on one register.
    let mut m = [f64::INFINITY; 4];
    let mut chunks = points.chunks_exact(4);
    for c in &mut chunks {
        for j in 0..4 {
            let h = c[j].dot(up);
            m[j] = if h < m[j] { h } else { m[j] };
        }
    }
    for p in chunks.remainder() {
        m[0] = m[0].min(p.dot(up));
    }
    let m = m[0].min(m[1]).min(m[2]).min(m[3]);
    if m.is_finite() { m } else { 0.0 }
}

#[cfg(test)]
#[path = "overhang_tests.rs"]
mod tests;
