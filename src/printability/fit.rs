//! Does a piece fit the printer's build volume in a given pose, and turned how?

use glam::{DMat3, DVec2, DVec3};

/// The outcome of fitting a piece into the build volume for one build direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Fit {
    /// Rotation about +Z (radians) that best fits the footprint onto the bed.
    pub yaw: f64,
    /// How far the piece overshoots at that yaw: `max(w/X, d/Y, h/Z) − 1`, so ≤ 0
    /// means it fits.
    pub excess: f64,
}

/// Evenly spaced yaws over half a turn (a footprint's extents repeat after π).
const SAMPLED_YAWS: usize = 36;
/// Golden-section steps refining the best sampled yaw.
const REFINE_STEPS: usize = 24;

/// Fits the points (already rotated so the build direction is +Z) into `build`.
///
/// The footprint is the planar convex hull of the points. Yaws that put a hull edge
/// along the bed's x axis (where a fit in a rectangle usually is) and evenly spaced
/// ones are tried, then the best is refined by golden-section search: a long bar fits
/// a bed only diagonally, within a few degrees.
pub(crate) fn fit(points: &[DVec3], build: DVec3) -> Fit {
    let (zmin, zmax) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.z), hi.max(p.z))
        });
    let height = (zmax - zmin).max(0.0) / build.z;
    let footprint = convex_hull_2d(points.iter().map(|p| p.truncate()).collect());
    let excess_at = |yaw: f64| {
        let (s, c) = yaw.sin_cos();
        let (mut lo, mut hi) = (DVec2::INFINITY, DVec2::NEG_INFINITY);
        for p in &footprint {
            let q = DVec2::new(c * p.x - s * p.y, s * p.x + c * p.y);
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let size = (hi - lo).max(DVec2::ZERO);
        (size.x / build.x).max(size.y / build.y).max(height) - 1.0
    };
    let step = std::f64::consts::PI / SAMPLED_YAWS as f64;
    let edge_yaws = (0..footprint.len()).flat_map(|i| {
        let e = footprint[(i + 1) % footprint.len()] - footprint[i];
        let a = -e.y.atan2(e.x);
        [a, a + std::f64::consts::FRAC_PI_2]
    });
    let mut best = (0..SAMPLED_YAWS)
        .map(|k| step * k as f64)
        .chain(edge_yaws)
        .map(|yaw| Fit {
            yaw,
            excess: excess_at(yaw),
        })
        .min_by(|a, b| a.excess.total_cmp(&b.excess))
        .unwrap_or(Fit {
            yaw: 0.0,
            excess: height - 1.0,
        });
    if best.excess > 0.0 {
        let (mut lo, mut hi) = (best.yaw - step, best.yaw + step);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..REFINE_STEPS {
            let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
            if excess_at(a) < excess_at(b) {
                hi = b
            } else {
                lo = a
            }
        }
        let yaw = 0.5 * (lo + hi);
        let excess = excess_at(yaw);
        if excess < best.excess {
            best = Fit { yaw, excess };
        }
    }
    best
}

/// Rotation by `yaw` about +Z.
pub(crate) fn yaw_rotation(yaw: f64) -> DMat3 {
    DMat3::from_rotation_z(yaw)
}

/// Andrew's monotone chain; collinear points dropped. Counter-clockwise.
fn convex_hull_2d(mut pts: Vec<DVec2>) -> Vec<DVec2> {
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<DVec2> = Vec::with_capacity(pts.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &DVec2>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(w: f64, d: f64, h: f64) -> Vec<DVec3> {
        let mut v = Vec::new();
        for x in [0.0, w] {
            for y in [0.0, d] {
                for z in [0.0, h] {
                    v.push(DVec3::new(x, y, z));
                }
            }
        }
        v
    }

    #[test]
    fn a_box_that_fits_fits_unturned() {
        let f = fit(&rect(100.0, 50.0, 20.0), DVec3::new(250.0, 210.0, 210.0));
        assert!(f.excess <= 0.0);
    }

    #[test]
    fn a_long_bar_fits_diagonally_only_if_turned() {
        // 300 × 10: too long for either side of 250 × 210, but the diagonal is 326.
        let bar: Vec<DVec3> = rect(300.0, 10.0, 10.0);
        let f = fit(&bar, DVec3::new(250.0, 210.0, 210.0));
        assert!(f.excess <= 0.0, "{f:?}");
        let (s, c) = f.yaw.sin_cos();
        let turned: Vec<DVec2> = bar
            .iter()
            .map(|p| DVec2::new(c * p.x - s * p.y, s * p.x + c * p.y))
            .collect();
        let w = turned.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max)
            - turned.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
        assert!(w <= 250.0 + 1e-9);
    }

    #[test]
    fn too_tall_is_excess_in_height() {
        let f = fit(&rect(10.0, 10.0, 420.0), DVec3::new(250.0, 210.0, 210.0));
        assert!((f.excess - 1.0).abs() < 1e-9);
    }
}
