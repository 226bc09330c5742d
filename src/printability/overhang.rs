//! Overhang area of a mesh for one build direction.
//!
//! A face overhangs for the build direction `up` when its unit outward normal `n` has
//! `n · up < -cos(θc)` (strictly), unless it rests on the bed: all three of its vertices
//! within `bed_tolerance_mm` of the mesh's lowest vertex along `up`.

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

/// Per-mesh precomputation that answers overhang queries for many directions quickly.
///
/// (A single pass in face order without bins was tried: 4× cheaper to build, and the
/// pose search asks about seven directions a piece on average; but a nearly round
/// piece has thousands of stable facets, each a query, and the synthetic sphere took
/// 4.6–5.3 s instead of 3.9–4.0.)
///
/// Faces are sorted into bins by normal direction (a cube map), each bin with the cone
/// that holds its normals. A query skips every bin whose cone lies wholly outside the
/// critical cone around straight down and drops the per-face normal test for bins
/// wholly inside it; only faces that pass look at their corner heights (the bed test).
/// One pass, no allocation; the answer is exactly that of the face-by-face rule.
#[derive(Clone, Debug)]
pub struct OverhangEvaluator {
    /// `[nx, ny, nz, area]` per kept face, grouped by bin: one stream for the hot loop.
    normal_area: Vec<[f64; 4]>,
    /// Corners of each kept face, indices into `vertices`.
    faces: Vec<[u32; 3]>,
    /// The vertices used by at least one face (unused vertices are not part of the solid).
    vertices: Vec<DVec3>,
    /// The vertices that can be corners of the convex hull: `vertices` less those the
    /// mesh marks as enclosed by their neighbours (see [`Mesh::enclosed_vertices`]), in
    /// the same order; empty when the mesh marks none.
    hull_points: Vec<DVec3>,
    bins: Vec<Bin>,
    cos_critical: f64,
    bed_tolerance: f64,
}

/// Working memory of [`OverhangEvaluator::new`], kept per thread between calls.
#[derive(Default)]
struct Scratch {
    /// Per kept face: its bin, cross product and that vector's length, renumbered corners.
    per_face: Vec<(u32, [f64; 4], [u32; 3])>,
    /// Mesh vertex → index into `vertices`.
    remap: Vec<u32>,
    /// The face arrays of the last evaluator dropped on this thread, for the next one:
    /// a fresh pair came zeroed, 2.5 % of a search's instructions.
    spare: (Vec<[f64; 4]>, Vec<[u32; 3]>),
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

impl Drop for OverhangEvaluator {
    fn drop(&mut self) {
        let spare = (
            std::mem::take(&mut self.normal_area),
            std::mem::take(&mut self.faces),
        );
        // `try_`, so that a drop never panics: not while the thread's locals are torn
        // down, nor if a drop ever came while `new` holds the scratch.
        let _ = SCRATCH.try_with(|cell| {
            if let Ok(mut scratch) = cell.try_borrow_mut() {
                scratch.spare = spare;
            }
        });
    }
}

/// A run of faces whose normals lie within angle `a` of `axis`.
#[derive(Clone, Copy, Debug)]
struct Bin {
    axis: DVec3,
    cos_a: f64,
    sin_a: f64,
    start: u32,
    end: u32,
}

/// Cone tests decide a whole bin only with this much room in the cosine (≈ 1e-9 rad),
/// far above the rounding of the few products involved; anything closer is decided
/// face by face, so binning never changes an answer.
const CONE_MARGIN: f64 = 1e-9;

impl OverhangEvaluator {
    /// Precomputes normals, areas and normal bins of `mesh` for the rule in `opts`.
    pub fn new(mesh: &Mesh, opts: &OverhangOptions) -> Self {
        let faces_in = mesh.faces();
        // About 32 faces per bin: few enough bins that testing them is cheap, small
        // enough cones that most bins are decided whole.
        let k = ((faces_in.len() as f64 / (6.0 * 32.0)).sqrt().round() as u32).clamp(1, 16);
        let half = 0.5 * k as f64;
        // Cube-map cell of a normal: the face of the cube its major axis points to,
        // then a k × k grid on that face.
        let bin_of = |[x, y, z]: [f64; 3]| {
            let (ax, ay, az) = (x.abs(), y.abs(), z.abs());
            let (side, major, u, v) = if ax >= ay && ax >= az {
                (u32::from(x < 0.0), ax, y, z)
            } else if ay >= az {
                (2 + u32::from(y < 0.0), ay, z, x)
            } else {
                (4 + u32::from(z < 0.0), az, x, y)
            };
            let scale = half / major;
            // u·scale + half lies in [0, k]; `as` saturates, `min` folds the k edge in.
            let cell = |c: f64| ((c * scale + half) as u32).min(k - 1);
            (side * k + cell(u)) * k + cell(v)
        };
        let k = k as usize;
        let mut count = vec![0u32; 6 * k * k + 1];
        let mut vertices = Vec::with_capacity(mesh.vertices().len());
        let enclosed = mesh.enclosed_vertices();
        let mut hull_points = Vec::with_capacity(if enclosed.is_some() {
            mesh.vertices().len()
        } else {
            0
        });
        // One pass over the faces into per-thread scratch (bin, cross product and its
        // length, corners renumbered in face order), then a scatter into bin order that
        // normalises: in one loop the division waited on the square root, the longest
        // chain of the build, and the scatter reads each face once where a list of
        // indices made it read them twice.
        let (normal_area, faces) = SCRATCH.with(|cell| {
            let scratch = &mut *cell.borrow_mut();
            let (per_face, remap) = (&mut scratch.per_face, &mut scratch.remap);
            per_face.clear();
            remap.clear();
            remap.resize(mesh.vertices().len(), u32::MAX);
            for (f, &tri) in faces_in.iter().enumerate() {
                let c = mesh.face_cross(f);
                let len2 = c.length_squared();
                // A zero-area face has no normal and adds no area: it can never count.
                if !(len2 > 0.0 && len2.is_finite()) {
                    continue;
                }
                // The cell depends only on ratios of the components: the raw cross
                // product will do.
                let b = bin_of(c.to_array());
                count[b as usize + 1] += 1;
                // A loop, not `map(…)`: rustc left that closure a call per corner.
                let mut t = tri;
                for i in &mut t {
                    let r = &mut remap[*i as usize];
                    if *r == u32::MAX {
                        *r = vertices.len() as u32;
                        let p = mesh.vertices()[*i as usize];
                        vertices.push(p);
                        if enclosed.is_some_and(|e| !e[*i as usize]) {
                            hull_points.push(p);
                        }
                    }
                    *i = *r;
                }
                per_face.push((b, [c.x, c.y, c.z, len2.sqrt()], t));
            }
            for b in 1..count.len() {
                count[b] += count[b - 1];
            }
            let kept = per_face.len();
            let mut slot = count.clone();
            let (mut normal_area, mut faces) = std::mem::take(&mut scratch.spare);
            // The scatter below writes every slot, so old contents may stay; a spare
            // much larger than this mesh would only hold memory while it is in use.
            if normal_area.capacity() > 4 * kept + 1024 {
                (normal_area, faces) = Default::default();
            }
            // `resize` fills only what is new (and truncates a longer spare).
            normal_area.resize(kept, [0.0; 4]);
            faces.resize(kept, [0; 3]);
            // Faces keep their mesh order within a bin: the order the areas are added.
            for &(b, [x, y, z, len], t) in per_face.iter() {
                let s = slot[b as usize] as usize;
                slot[b as usize] += 1;
                normal_area[s] = [x / len, y / len, z / len, 0.5 * len];
                faces[s] = t;
            }
            (normal_area, faces)
        });

        let used = count.windows(2).filter(|w| w[0] != w[1]).count();
        let mut bins = Vec::with_capacity(used);
        for b in 0..6 * k * k {
            let (start, end) = (count[b], count[b + 1]);
            if start == end {
                continue;
            }
            let run = &normal_area[start as usize..end as usize];
            let sum: DVec3 = run.iter().map(|n| DVec3::new(n[0], n[1], n[2])).sum();
            let axis = sum.normalize_or(DVec3::new(run[0][0], run[0][1], run[0][2]));
            // Widen the cone a little so that rounding cannot leave a normal outside it.
            let cos_a = run
                .iter()
                .map(|n| axis.dot(DVec3::new(n[0], n[1], n[2])))
                .fold(1.0, f64::min)
                - 1e-12;
            let cos_a = cos_a.clamp(-1.0, 1.0);
            bins.push(Bin {
                axis,
                cos_a,
                sin_a: (1.0 - cos_a * cos_a).max(0.0).sqrt(),
                start,
                end,
            });
        }

        let theta = opts.critical_angle_deg.to_radians();
        OverhangEvaluator {
            normal_area,
            faces,
            hull_points,
            vertices,
            bins,
            cos_critical: theta.cos(),
            bed_tolerance: opts.bed_tolerance_mm,
        }
    }

    /// The vertices used by the mesh's faces (those that can touch the bed).
    pub fn vertices(&self) -> &[DVec3] {
        &self.vertices
    }

    /// The vertices that can be corners of the mesh's convex hull: [`Self::vertices`]
    /// less any the mesh marks as enclosed by their neighbours, which no hull has as a
    /// corner (see [`Mesh::enclosed_vertices`]).
    pub fn hull_points(&self) -> &[DVec3] {
        if self.hull_points.is_empty() {
            &self.vertices
        } else {
            &self.hull_points
        }
    }

    /// Number of faces taken into account (the non-degenerate ones).
    pub fn face_count(&self) -> usize {
        self.faces.len()
    }

    /// Height of the lowest used vertex along `up` (unit), or 0 for a mesh without faces.
    pub fn floor(&self, up: DVec3) -> f64 {
        lowest(&self.vertices, up)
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
        let cos_c = self.cos_critical;
        let mut overhang = 0.0;
        let mut bed = 0.0;
        for bin in &self.bins {
            // β = angle between the bin axis and straight down; the bin's normals lie
            // within [β − a, β + a] of straight down.
            let cos_b = (-bin.axis.dot(up)).clamp(-1.0, 1.0);
            let sin_b = (1.0 - cos_b * cos_b).max(0.0).sqrt();
            // Wholly outside the critical cone: β − a > θc.
            if cos_b < bin.cos_a && cos_b * bin.cos_a + sin_b * bin.sin_a < cos_c - CONE_MARGIN {
                continue;
            }
            // Wholly inside: β + a < θc (β and a both below 90°, so β + a < 180°).
            let inside = cos_b > 0.0
                && bin.cos_a > 0.0
                && cos_b * bin.cos_a - sin_b * bin.sin_a > cos_c + CONE_MARGIN;
            let range = bin.start as usize..bin.end as usize;
            for (na, face) in self.normal_area[range.clone()]
                .iter()
                .zip(&self.faces[range])
            {
                if !inside && na[0] * up.x + na[1] * up.y + na[2] * up.z >= limit {
                    continue;
                }
                let h = |i: u32| self.vertices[i as usize].dot(up);
                let [a, b, c] = *face;
                let on_bed = h(a) <= top_of_bed && h(b) <= top_of_bed && h(c) <= top_of_bed;
                if on_bed {
                    bed += na[3];
                } else {
                    overhang += na[3];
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

impl OverhangEvaluator {
    /// How far (in cosine) unit `up` is from changing any face's overhang status: the
    /// smallest `|n · up + cos θc|` over the faces.
    pub(crate) fn clearance(&self, up: DVec3) -> f64 {
        let c = self.cos_critical;
        self.normal_area
            .iter()
            .map(|n| (n[0] * up.x + n[1] * up.y + n[2] * up.z + c).abs())
            .fold(f64::INFINITY, f64::min)
    }
}

/// The overhang questions the pose search asks of a solid: answered by one
/// [`OverhangEvaluator`], or by [`Parts`] of a solid whose faces are split among several.
pub(crate) trait OverhangQuery {
    /// Faces taken into account.
    fn face_count(&self) -> usize;
    /// As [`OverhangEvaluator::evaluate_bounded`].
    fn evaluate_bounded(&self, up: DVec3, floor: f64, bound: f64) -> Option<Overhang>;
    /// As [`OverhangEvaluator::clearance`].
    fn clearance(&self, up: DVec3) -> f64;

    /// As [`OverhangEvaluator::evaluate_with_floor`].
    fn evaluate_with_floor(&self, up: DVec3, floor: f64) -> Overhang {
        self.evaluate_bounded(up, floor, f64::INFINITY)
            .unwrap_or_default()
    }
}

impl OverhangQuery for OverhangEvaluator {
    fn face_count(&self) -> usize {
        OverhangEvaluator::face_count(self)
    }

    fn evaluate_bounded(&self, up: DVec3, floor: f64, bound: f64) -> Option<Overhang> {
        OverhangEvaluator::evaluate_bounded(self, up, floor, bound)
    }

    fn clearance(&self, up: DVec3) -> f64 {
        OverhangEvaluator::clearance(self, up)
    }
}

/// A solid whose faces are split among several evaluators (each face in exactly one):
/// its overhang is the sum of theirs, added part by part, so it agrees with one
/// evaluator of all the faces up to rounding, not bit for bit.
pub(crate) struct Parts<'a>(pub &'a [&'a OverhangEvaluator]);

impl OverhangQuery for Parts<'_> {
    fn face_count(&self) -> usize {
        self.0.iter().map(|e| e.face_count()).sum()
    }

    fn evaluate_bounded(&self, up: DVec3, floor: f64, bound: f64) -> Option<Overhang> {
        let mut sum = Overhang::default();
        for part in self.0 {
            let o = part.evaluate_bounded(up, floor, bound - sum.overhang_mm2)?;
            sum.overhang_mm2 += o.overhang_mm2;
            sum.bed_mm2 += o.bed_mm2;
        }
        Some(sum)
    }

    fn clearance(&self, up: DVec3) -> f64 {
        self.0
            .iter()
            .map(|e| e.clearance(up))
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
