//! The best print pose of a piece and its placement on the bed.
//!
//! A piece prints resting on a facet of its convex hull (coplanar hull triangles merged,
//! see `hull.rs`), and only in a pose where its centre of mass lies over that facet.
//! Among those stable poses the best has the least overhang; poses within
//! [`PoseOptions::tie_tolerance_mm2`] of the least go to the one with the larger bed
//! contact, then to the larger contact polygon.
//!
//! "Bed contact" is the area of the downward faces that rest on the bed (those the
//! overhang rule excuses), not the area of the hull facet: an open box standing on its
//! rim touches the bed with the rim only. A facet spanning a concavity (the three arm
//! ends of a jack) can be stable with no contact area at all.
//!
//! [`PoseMode::Unconstrained`] searches the whole sphere of directions instead (a
//! Fibonacci sphere plus every facet normal, then a pattern search around the best
//! few), for comparison with what tilting without balance would buy.

use std::cmp::Ordering;

use glam::{DMat3, DQuat, DVec2, DVec3};

use super::error::PoseError;
use super::fit::{Fit, fit, yaw_rotation};
use super::hull::{HullFacets, hull_facets, planar_hull_contains};
use super::overhang::{Overhang, OverhangEvaluator, OverhangOptions, OverhangQuery, lowest};
use crate::mesh::Mesh;

/// The centre of mass must project this far (relative to the diagonal) inside the
/// contact polygon: "strictly inside", with room only for rounding, so a centre of
/// mass exactly over an edge is not called stable.
const STABILITY_MARGIN_REL: f64 = 1e-9;

/// Directions on the Fibonacci sphere that the unconstrained search starts from.
const SPHERE_DIRECTIONS: usize = 3000;
/// How many of the best directions the unconstrained search refines.
const REFINE_SEEDS: usize = 8;
/// Refinement steps per seed; the radius halves after each step that finds nothing better.
const REFINE_ROUNDS: usize = 10;
/// Directions tried on each refinement circle.
const REFINE_SPOKES: usize = 12;
/// Tied directions compared by clearance (each comparison is one pass over the faces).
const CLEARANCE_PEERS: usize = 256;

/// Which poses [`best_pose`] may choose.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PoseMode {
    /// Resting on a hull facet with the centre of mass over it (what a printer can do).
    #[default]
    Stable,
    /// Any direction on the sphere, balanced or not (for comparison only).
    Unconstrained,
}

/// Settings of the pose search.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseOptions {
    /// The overhang rule.
    pub overhang: OverhangOptions,
    /// Poses within this much overhang of the least are ties, won by the larger contact (mm²).
    pub tie_tolerance_mm2: f64,
    /// Which poses are allowed.
    pub mode: PoseMode,
    /// The printer's build volume (x, y, z in mm); `None` for no limit. In stable mode
    /// only poses in which the piece fits count, turned about +Z as needed.
    pub build_volume: Option<DVec3>,
}

impl Default for PoseOptions {
    fn default() -> Self {
        PoseOptions {
            overhang: OverhangOptions::default(),
            tie_tolerance_mm2: 1.0,
            mode: PoseMode::Stable,
            build_volume: None,
        }
    }
}

impl PoseOptions {
    /// Returns these options with another pose mode.
    pub fn with_mode(mut self, mode: PoseMode) -> Self {
        self.mode = mode;
        self
    }

    /// Returns these options with another overhang rule.
    pub fn with_overhang(mut self, overhang: OverhangOptions) -> Self {
        self.overhang = overhang;
        self
    }

    /// Returns these options with a build volume to fit (mm), or none.
    pub fn with_build_volume(mut self, build_volume: Option<DVec3>) -> Self {
        self.build_volume = build_volume;
        self
    }
}

/// A print pose of a piece.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Pose {
    /// Build direction, in the mesh's own frame (unit).
    pub up: DVec3,
    /// Proper rotation taking `up` to +Z, turned about +Z so the piece fits the build
    /// volume when one is set (otherwise the smallest such rotation).
    pub rotation: DMat3,
    /// Overhang area in this pose (mm²).
    pub overhang_mm2: f64,
    /// Area of the downward faces resting on the bed (within the bed tolerance) (mm²).
    pub contact_area_mm2: f64,
    /// The centre of mass lies strictly over the contact polygon (in
    /// [`PoseMode::Unconstrained`]: over the hull of the vertices within the bed tolerance):
    /// inside it by more than a rounding margin of 1e-9 of the piece's size. Exactly over
    /// an edge or a corner is not stable: the slightest push tips it.
    pub stable: bool,
    /// How far the piece overshoots the build volume in this pose, as
    /// `max(w/X, d/Y, h/Z) − 1`; 0 when it fits or no build volume is set.
    pub oversize: f64,
}

/// The best print pose of `mesh` (see the module doc), or why there is none.
///
/// In [`PoseMode::Stable`] only facets with the centre of mass strictly inside them are
/// candidates (see [`Pose::stable`]): a facet with the centre of mass exactly over one
/// of its edges is passed over, however little overhang it would leave.
///
/// In [`PoseMode::Stable`], if rounding leaves no facet with the centre of mass
/// strictly inside it (only possible when it sits exactly over an edge, or for an
/// open mesh whose "centre of mass" is meaningless), the facet whose plane is closest
/// to the centre of mass is returned with `stable: false`: for a closed solid that is
/// the facet it would physically settle on.
pub fn best_pose(mesh: &Mesh, opts: &PoseOptions) -> Result<Pose, PoseError> {
    let eval = OverhangEvaluator::new(mesh, &opts.overhang);
    if eval.face_count() == 0 {
        return Err(PoseError::Empty);
    }
    let hull = hull_facets(eval.hull_points())?;
    let com = centre_of_mass(mesh, hull.diagonal);
    Ok(search(&eval, &hull, com, opts))
}

/// [`best_pose`] of a solid known by parts: the overhang of its faces, its hull, and
/// its centre of mass, which must be that of a solid (not of a flat or open surface,
/// for which [`best_pose`] falls back to the surface's centre).
pub(crate) fn best_pose_on(
    overhang: &impl OverhangQuery,
    hull: &HullFacets,
    centre_of_mass: DVec3,
    opts: &PoseOptions,
) -> Result<Pose, PoseError> {
    if overhang.face_count() == 0 {
        return Err(PoseError::Empty);
    }
    Ok(search(overhang, hull, centre_of_mass, opts))
}

fn search<E: OverhangQuery>(eval: &E, hull: &HullFacets, com: DVec3, opts: &PoseOptions) -> Pose {
    let search = Search {
        eval,
        hull,
        com,
        tie: opts.tie_tolerance_mm2.max(0.0),
        bed_tolerance: opts.overhang.bed_tolerance_mm,
        build: opts.build_volume,
    };
    match opts.mode {
        PoseMode::Stable => search.stable(),
        PoseMode::Unconstrained => search.unconstrained(),
    }
}

/// Rotation and translation (`p ↦ rotation · p + translation`) that put `mesh` in
/// `pose`, resting on z = 0 with its bounding box centred on x = y = 0.
pub fn place_on_bed(mesh: &Mesh, pose: &Pose) -> (DMat3, DVec3) {
    let r = pose.rotation;
    let mut lo = DVec3::INFINITY;
    let mut hi = DVec3::NEG_INFINITY;
    for v in mesh.vertices() {
        let p = r * *v;
        lo = lo.min(p);
        hi = hi.max(p);
    }
    if !lo.is_finite() {
        return (r, DVec3::ZERO);
    }
    let t = DVec3::new(-0.5 * (lo.x + hi.x), -0.5 * (lo.y + hi.y), -lo.z);
    (r, t)
}

/// The smallest proper rotation taking unit `up` to +Z.
///
/// The half-way quaternion (up × Z, 1 + up · Z), normalised, as in glam's
/// `from_rotation_arc`, but without its shortcut to the identity once `up · Z` rounds to 1
/// (`up` within 2e-8 rad of +Z is then left where it is), and with 1 + z computed
/// without cancellation next to −Z.
fn rotation_to_z(up: DVec3) -> DMat3 {
    let DVec3 { x, y, z } = up;
    let w = if z >= 0.0 {
        1.0 + z
    } else {
        (x * x + y * y) / (1.0 - z)
    };
    let q = DQuat::from_xyzw(y, -x, 0.0, w);
    if q.length_squared() > 0.0 {
        DMat3::from_quat(q.normalize())
    } else {
        // Exactly −Z: any half turn about a horizontal axis.
        DMat3::from_rotation_x(std::f64::consts::PI)
    }
}

/// Centre of mass of the solid; for a mesh enclosing no volume (open or flat), the
/// area-weighted centre of its surface, the best guess there is.
fn centre_of_mass(mesh: &Mesh, diagonal: f64) -> DVec3 {
    let (volume, c) = mesh.volume_and_centroid();
    if volume.abs() > 1e-12 * diagonal.powi(3) {
        return c;
    }
    let mut sum = DVec3::ZERO;
    let mut area = 0.0;
    for f in 0..mesh.face_count() {
        let a = 0.5 * mesh.face_cross(f).length();
        let [p, q, r] = mesh.triangle(f);
        sum += (p + q + r) * (a / 3.0);
        area += a;
    }
    if area > 0.0 { sum / area } else { c }
}

/// One evaluated build direction.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    up: DVec3,
    result: Overhang,
    /// Area of the contact polygon: the last tie-break, so that a pose on a big facet
    /// beats one on a sliver when neither touches the bed with a face.
    polygon_mm2: f64,
    /// How the piece fits the build volume this way up, once that has been worked out.
    fit: Option<Fit>,
}

struct Search<'a, E> {
    eval: &'a E,
    hull: &'a HullFacets,
    com: DVec3,
    tie: f64,
    bed_tolerance: f64,
    build: Option<DVec3>,
}

impl<E: OverhangQuery> Search<'_, E> {
    fn stable(&self) -> Pose {
        let hull = self.hull;
        let margin = STABILITY_MARGIN_REL * hull.diagonal;
        // Facets are largest first: big flat faces are the likely winners, and a good
        // early bound lets the evaluator give up on the rest sooner.
        let mut best = f64::INFINITY;
        let mut kept: Vec<Candidate> = Vec::new();
        let mut least_oversized: Option<(usize, Fit)> = None;
        for (f, facet) in hull.facets.iter().enumerate() {
            if hull.support_margin(f, self.com) <= margin {
                continue;
            }
            let up = -facet.normal;
            let fit = self.fit(up);
            if let Some(fit) = fit.filter(|fit| fit.excess > 0.0) {
                if least_oversized.is_none_or(|(_, least)| fit.excess < least.excess) {
                    least_oversized = Some((f, fit));
                }
                continue;
            }
            if let Some(result) = self
                .eval
                .evaluate_bounded(up, -facet.offset, best + self.tie)
            {
                best = best.min(result.overhang_mm2);
                kept.push(Candidate {
                    up,
                    result,
                    polygon_mm2: facet.area,
                    fit,
                });
            }
        }
        if let Some(c) = choose(&kept, self.tie) {
            return self.pose(c, true);
        }
        // Stable poses exist but none fits: the one that overshoots least, so the
        // caller can tell how far from fitting the piece is.
        if let Some((f, fit)) = least_oversized {
            let facet = &hull.facets[f];
            let up = -facet.normal;
            let result = self.eval.evaluate_with_floor(up, -facet.offset);
            let c = Candidate {
                up,
                result,
                polygon_mm2: facet.area,
                fit: Some(fit),
            };
            return self.pose(c, true);
        }
        let fallback = (0..hull.facets.len()).min_by(|&a, &b| {
            hull.depth(a, self.com)
                .abs()
                .total_cmp(&hull.depth(b, self.com).abs())
        });
        let Some(f) = fallback else {
            // No facets at all cannot come out of a hull with volume; answer plainly.
            return self.pose(self.candidate(DVec3::Z, 0.0), false);
        };
        let facet = &hull.facets[f];
        let up = -facet.normal;
        let result = self.eval.evaluate_with_floor(up, -facet.offset);
        self.pose(
            Candidate {
                up,
                result,
                polygon_mm2: facet.area,
                fit: None,
            },
            false,
        )
    }

    fn unconstrained(&self) -> Pose {
        let mut best = f64::INFINITY;
        let mut kept: Vec<Candidate> = Vec::new();
        let mut consider = |up: DVec3, kept: &mut Vec<Candidate>| {
            let floor = lowest(&self.hull.vertices, up);
            if let Some(result) = self.eval.evaluate_bounded(up, floor, best + self.tie) {
                best = best.min(result.overhang_mm2);
                kept.push(Candidate {
                    up,
                    result,
                    polygon_mm2: 0.0,
                    fit: None,
                });
            }
        };
        for k in 0..SPHERE_DIRECTIONS {
            consider(fibonacci(k, SPHERE_DIRECTIONS), &mut kept);
        }
        // Flat faces are exactly where the area jumps; the sphere alone would miss them.
        for facet in &self.hull.facets {
            consider(-facet.normal, &mut kept);
        }
        // Refine around the best few: overhang is piecewise constant in the direction,
        // so this is a pattern search on shrinking circles, not a gradient descent.
        let mut seeds = kept.clone();
        seeds.sort_by(rank);
        seeds.truncate(REFINE_SEEDS);
        let spacing = (4.0 * std::f64::consts::PI / SPHERE_DIRECTIONS as f64).sqrt();
        for seed in seeds {
            let mut centre = seed;
            let mut radius = spacing;
            for round in 0..REFINE_ROUNDS {
                let (u, v) = centre.up.any_orthonormal_pair();
                let start = kept.len();
                for s in 0..REFINE_SPOKES {
                    let phi = (s as f64 + 0.5 * (round % 2) as f64) * std::f64::consts::TAU
                        / REFINE_SPOKES as f64;
                    let dir =
                        centre.up * radius.cos() + (u * phi.cos() + v * phi.sin()) * radius.sin();
                    consider(dir.normalize(), &mut kept);
                }
                let better = kept[start..]
                    .iter()
                    .copied()
                    .filter(|c| rank(c, &centre) == Ordering::Less)
                    .min_by(rank);
                match better {
                    Some(c) => centre = c,
                    None => radius *= 0.5,
                }
            }
        }
        let Some(first) = choose(&kept, self.tie) else {
            return self.pose(self.candidate(DVec3::Z, 0.0), false);
        };
        // Directions form a continuum, so many may tie with `first` (a whole region
        // without overhang, say). Among those with the same contact, take the one
        // farthest from any face's critical angle rather than one on the region's rim,
        // where rounding decides.
        let least = kept
            .iter()
            .map(|c| c.result.overhang_mm2)
            .fold(f64::INFINITY, f64::min);
        let mut peers: Vec<Candidate> = kept
            .iter()
            .filter(|c| {
                c.result.overhang_mm2 <= least + self.tie
                    && c.result.bed_mm2
                        >= first.result.bed_mm2 - 1e-9 * (1.0 + first.result.bed_mm2)
            })
            .copied()
            .collect();
        peers.sort_by(rank);
        peers.truncate(CLEARANCE_PEERS);
        let c = peers
            .into_iter()
            .map(|c| (self.eval.clearance(c.up), c))
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map_or(first, |(_, c)| c);
        let stable = self.balanced(c.up);
        self.pose(c, stable)
    }

    /// Evaluates `up` from scratch.
    fn candidate(&self, up: DVec3, polygon_mm2: f64) -> Candidate {
        let floor = lowest(&self.hull.vertices, up);
        Candidate {
            up,
            result: self.eval.evaluate_with_floor(up, floor),
            polygon_mm2,
            fit: None,
        }
    }

    /// Is the centre of mass strictly over the hull of the vertices resting on the bed?
    fn balanced(&self, up: DVec3) -> bool {
        let floor = lowest(&self.hull.vertices, up);
        let (u, v) = up.any_orthonormal_pair();
        let mut feet: Vec<DVec2> = self
            .hull
            .vertices
            .iter()
            .filter(|p| p.dot(up) <= floor + self.bed_tolerance)
            .map(|p| DVec2::new(p.dot(u), p.dot(v)))
            .collect();
        let c = DVec2::new(self.com.dot(u), self.com.dot(v));
        planar_hull_contains(&mut feet, c, STABILITY_MARGIN_REL * self.hull.diagonal)
    }

    /// How the piece fits the build volume with `up` as the build direction; `None`
    /// when there is no limit or the piece is smaller than the volume's smallest side
    /// (then it fits every way up, unturned).
    fn fit(&self, up: DVec3) -> Option<Fit> {
        let build = self
            .build
            .filter(|b| self.hull.diagonal > b.min_element())?;
        let r = rotation_to_z(up);
        let turned: Vec<DVec3> = self.hull.vertices.iter().map(|&p| r * p).collect();
        Some(fit(&turned, build))
    }

    fn pose(&self, c: Candidate, stable: bool) -> Pose {
        let fit = c.fit.or_else(|| self.fit(c.up));
        let yaw = fit.map_or(0.0, |f| f.yaw);
        Pose {
            up: c.up,
            rotation: yaw_rotation(yaw) * rotation_to_z(c.up),
            overhang_mm2: c.result.overhang_mm2,
            contact_area_mm2: c.result.bed_mm2,
            stable,
            oversize: fit.map_or(0.0, |f| f.excess.max(0.0)),
        }
    }
}

/// Least overhang first, then larger contact: the order the refinement climbs.
fn rank(a: &Candidate, b: &Candidate) -> Ordering {
    a.result
        .overhang_mm2
        .total_cmp(&b.result.overhang_mm2)
        .then(b.result.bed_mm2.total_cmp(&a.result.bed_mm2))
}

/// The least overhang; among candidates within `tie` of it, the largest bed contact,
/// then the largest contact polygon, then the first.
fn choose(cands: &[Candidate], tie: f64) -> Option<Candidate> {
    let least = cands
        .iter()
        .map(|c| c.result.overhang_mm2)
        .fold(f64::INFINITY, f64::min);
    cands
        .iter()
        .filter(|c| c.result.overhang_mm2 <= least + tie)
        .copied()
        .reduce(|best, c| {
            let key = |c: &Candidate| (c.result.bed_mm2, c.polygon_mm2);
            let (kb, kc) = (key(&best), key(&c));
            if kc.0 > kb.0 || (kc.0 == kb.0 && kc.1 > kb.1) {
                c
            } else {
                best
            }
        })
}

/// Point `k` of `n` on the Fibonacci sphere (near-uniform directions).
fn fibonacci(k: usize, n: usize) -> DVec3 {
    let z = 1.0 - (2.0 * k as f64 + 1.0) / n as f64;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = k as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
    DVec3::new(r * phi.cos(), r * phi.sin(), z)
}

#[cfg(test)]
#[path = "pose_tests.rs"]
mod tests;
