//! The shape of a connector hole, chosen for the print pose of the piece it is drilled
//! into, so that the hole prints without support.
//!
//! Two surfaces of a blind hole can face down: its walls, when the axis lies far from
//! vertical (the top of a horizontal hole is a ceiling), and its end, when the hole
//! opens downward (the cut face is the bed face, or near it). Walls get a teardrop
//! profile: the circle's top arc is replaced by the two tangents that are just steep
//! enough. An end that faces down gets a pointed roof: a fan to an apex straight above
//! the end's centre, high enough that every roof triangle is steep enough.

use glam::DVec3;

use crate::mesh::Recess;

/// Facets around a full circle of the hole's profile.
const PROFILE_FACETS: usize = 32;

/// How much steeper than the critical angle every hole surface is made (degrees): the
/// overhang rule is strict, and a surface exactly at the critical angle would be
/// decided by rounding.
const STEEPNESS_MARGIN_DEG: f64 = 3.0;

/// A hole to drill: its shape, and the points that must have material around them.
#[derive(Clone, Debug, PartialEq)]
pub struct Hole {
    /// The recess that makes it.
    pub recess: Recess,
    /// How far the hole reaches along its axis from the face (mm): walls plus roof.
    pub reach_mm: f64,
    /// Points on the hole's surface, deep and shallow, that the wall is measured from.
    pub samples: Vec<DVec3>,
    /// Largest distance of the hole's surface from its axis (mm).
    pub max_radius_mm: f64,
}

/// The hole opening at `centre` on a cut face, going `depth_mm` along unit `dir` into the
/// piece, round with at least `radius_mm` clear of the axis everywhere, for a piece
/// printed with unit build direction `up` under the critical angle `critical_deg`.
pub fn hole(
    centre: DVec3,
    dir: DVec3,
    radius_mm: f64,
    depth_mm: f64,
    up: DVec3,
    critical_deg: f64,
) -> Hole {
    let steep = (critical_deg + STEEPNESS_MARGIN_DEG).to_radians().cos();
    // The face's outward normal; the opening is counter-clockwise seen from it.
    let n = -dir;
    let up_across = up - up.dot(dir) * dir;
    let lean = up_across.length();
    // The profile is the polygon of the circle's tangents at `angles` (measured from
    // e1); where the walls would face down, the tangents at ±θ0 meet in a point.
    let (e1, gap_from) = if lean > steep {
        (up_across / lean, (steep / lean).acos())
    } else {
        (n.any_orthonormal_vector(), 0.0)
    };
    let e2 = n.cross(e1);
    let angles: Vec<f64> = if gap_from > 0.0 {
        let span = std::f64::consts::TAU - 2.0 * gap_from;
        let steps = ((span / std::f64::consts::TAU * PROFILE_FACETS as f64).ceil() as usize).max(3);
        (0..=steps)
            .map(|k| gap_from + span * k as f64 / steps as f64)
            .collect()
    } else {
        (0..PROFILE_FACETS)
            .map(|k| std::f64::consts::TAU * k as f64 / PROFILE_FACETS as f64)
            .collect()
    };
    let m = angles.len();
    let corner = |k: usize| {
        let (a, b) = (angles[k], angles[(k + 1) % m]);
        let b = if b < a { b + std::f64::consts::TAU } else { b };
        let mid = 0.5 * (a + b);
        let r = radius_mm / (0.5 * (b - a)).cos();
        (e1 * mid.cos() + e2 * mid.sin()) * r
    };
    let offsets: Vec<DVec3> = (0..m).map(corner).collect();
    let max_radius_mm = offsets.iter().map(|o| o.length()).fold(0.0, f64::max);
    let outline: Vec<DVec3> = offsets.iter().map(|&o| centre + o).collect();
    let end = centre + dir * depth_mm;
    // The end faces back out of the hole (along n): it overhangs when n is near down.
    let apex = (n.dot(-up) > steep).then(|| roof_apex(&offsets, end, up, steep));
    let reach_mm = apex.map_or(depth_mm, |a| (a - centre).dot(dir).max(depth_mm));
    let mut samples = Vec::with_capacity(3 * m + 2);
    for t in [0.05, 0.5, 1.0] {
        samples.extend(outline.iter().map(|&p| p + dir * (depth_mm * t)));
    }
    samples.push(end);
    samples.extend(apex);
    Hole {
        recess: Recess {
            outline,
            depth: depth_mm,
            apex,
        },
        reach_mm,
        samples,
        max_radius_mm,
    }
}

/// The lowest apex straight above `end` (along `up`) from which every fan triangle to
/// the end ring (`end + offsets`) faces at least `acos(steep)` away from straight down.
fn roof_apex(offsets: &[DVec3], end: DVec3, up: DVec3, steep: f64) -> DVec3 {
    let scale = offsets.iter().map(|o| o.length()).fold(0.0, f64::max);
    let steep_enough = |apex: DVec3| {
        (0..offsets.len()).all(|i| {
            let (b, c) = (end + offsets[i], end + offsets[(i + 1) % offsets.len()]);
            // Wound as `sink` winds the end: apex, ring i, ring i + 1.
            let normal = (b - apex).cross(c - apex).normalize_or_zero();
            normal.dot(up) >= -steep
        })
    };
    let mut h = 0.25 * scale;
    while h < 8.0 * scale {
        let apex = end + up * h;
        if steep_enough(apex) {
            return apex;
        }
        h *= 1.1;
    }
    end + up * h
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{FaceOrigin, FlatRegion, check_closed, sink};
    use crate::printability::{OverhangOptions, overhang_area};

    /// A 40 mm cube with a hole drilled into its face whose outward normal is `n`.
    fn drilled(n: DVec3, up: DVec3) -> (crate::mesh::Mesh, crate::mesh::Mesh, Hole) {
        let cube = crate::mesh::cuboid(DVec3::splat(-20.0), DVec3::splat(20.0));
        let plane = crate::mesh::Plane::new(n * 10.0, n).unwrap();
        let half = match crate::mesh::split(&cube, &plane, 0, 1e-9).unwrap() {
            crate::mesh::Split::Both { negative, .. } => negative,
            other => panic!("{other:?}"),
        };
        let region = FlatRegion::of_cut(&half, 0).unwrap();
        let h = hole(n * 10.0, -n, 2.65, 7.5, up, 45.0);
        let out = sink(
            &half,
            &region,
            std::slice::from_ref(&h.recess),
            FaceOrigin::Hole(0),
        )
        .unwrap();
        (half, out, h)
    }

    #[test]
    fn holes_add_no_overhang_in_any_pose() {
        let opts = OverhangOptions::default();
        for n in [
            DVec3::Z,
            -DVec3::Z,
            DVec3::X,
            DVec3::new(1.0, 0.0, -0.7).normalize(),
        ] {
            for up in [
                DVec3::Z,
                -DVec3::Z,
                DVec3::Y,
                DVec3::new(0.3, 0.2, 0.9).normalize(),
                DVec3::new(-0.7, 0.1, -0.7).normalize(),
            ] {
                let (half, out, _) = drilled(n, up);
                check_closed(&out).unwrap();
                let added = overhang_area(&out, up, &opts) - overhang_area(&half, up, &opts);
                // A hole in a face that overhangs removes some of it: never more.
                assert!(added < 1e-6, "face {n}, up {up}: {added} mm² added");
            }
        }
    }

    #[test]
    fn a_hole_keeps_a_round_pin_clear_and_removes_its_own_volume() {
        let (half, out, h) = drilled(DVec3::Z, DVec3::Y);
        // Every face of the profile is a tangent of the circle or outside it.
        let centre = DVec3::new(0.0, 0.0, 10.0);
        for (i, p) in h.recess.outline.iter().enumerate() {
            let q = h.recess.outline[(i + 1) % h.recess.outline.len()];
            let along = (q - *p).normalize();
            let foot = *p + along * (centre - *p).dot(along);
            assert!(foot.distance(centre) >= 2.65 - 1e-9);
        }
        // A prism with a flat end: the removed volume is the profile's area × depth.
        let ring = &h.recess.outline;
        let area: f64 = (1..ring.len() - 1)
            .map(|i| 0.5 * (ring[i] - ring[0]).cross(ring[i + 1] - ring[0]).length())
            .sum();
        let removed = half.signed_volume() - out.signed_volume();
        assert!(
            (removed - area * 7.5).abs() < 1e-9 * removed,
            "{removed} vs {}",
            area * 7.5
        );
        assert!(h.recess.apex.is_none());
    }

    #[test]
    fn a_hole_that_opens_downward_ends_in_a_point() {
        let h = hole(DVec3::ZERO, DVec3::Z, 2.5, 7.5, DVec3::Z, 45.0);
        let apex = h.recess.apex.expect("a roof");
        assert!(apex.z > 7.5 + 2.5 && apex.x.abs() < 1e-12);
        assert!(h.reach_mm > 10.0);
    }
}
