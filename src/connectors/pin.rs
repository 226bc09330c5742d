//! The dowel pin: a hexagonal prism that prints lying on one of its flat sides, so its
//! layers run along it and it does not shear at the joint, with steep chamfers at
//! both ends so it starts into a hole.

use glam::DVec3;

use crate::mesh::Mesh;

/// The pin of `diameter_mm` (across its corners: the hole's nominal diameter) and
/// `length_mm`, lying along x on a flat side on z = 0, centred in x and y.
pub fn pin_mesh(diameter_mm: f64, length_mm: f64) -> Mesh {
    let r = 0.5 * diameter_mm;
    // Radial inset of the chamfer, and its length along the pin: steeper than 45° (the
    // axial run is the shorter), so the chamfer above the bed is no overhang.
    let inset = (0.15 * diameter_mm).min(0.6);
    let run = 0.6 * inset;
    // Corners at 0°, 60°, …: the two at 240° and 300° span the flat bottom.
    let ring = |x: f64, radius: f64| -> Vec<DVec3> {
        (0..6)
            .map(|k| {
                let a = std::f64::consts::FRAC_PI_3 * k as f64;
                DVec3::new(x, radius * a.cos(), radius * a.sin())
            })
            .collect()
    };
    let half = 0.5 * length_mm;
    let mut vertices = Vec::with_capacity(24);
    for (x, radius) in [
        (-half, r - inset),
        (-half + run, r),
        (half - run, r),
        (half, r - inset),
    ] {
        vertices.extend(ring(x, radius));
    }
    let mut faces = Vec::with_capacity(44);
    // Bands between consecutive rings, wound outward.
    for band in 0..3u32 {
        let (a, b) = (band * 6, band * 6 + 6);
        for k in 0..6u32 {
            let j = (k + 1) % 6;
            faces.push([a + k, b + j, b + k]);
            faces.push([a + k, a + j, b + j]);
        }
    }
    // End caps: the −x end faces −x, the +x end faces +x.
    for k in 1..5u32 {
        faces.push([0, k + 1, k]);
        faces.push([18, 18 + k, 18 + k + 1]);
    }
    let lift = r * (std::f64::consts::FRAC_PI_3).sin();
    for v in &mut vertices {
        v.z += lift;
    }
    Mesh::new(vertices, faces).expect("a pin's indices are in range")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::check_closed;
    use crate::printability::{OverhangOptions, overhang_area};

    #[test]
    fn a_pin_is_closed_lies_flat_and_prints_without_support() {
        let pin = pin_mesh(5.0, 15.0);
        check_closed(&pin).unwrap();
        let b = pin.aabb().unwrap();
        assert!(b.min.z.abs() < 1e-12 && (b.size().x - 15.0).abs() < 1e-12);
        // Within the hole's circle of 2.5 mm.
        assert!(
            pin.vertices()
                .iter()
                .all(|v| v.y.hypot(v.z - 2.5 * 0.75f64.sqrt()) <= 2.5 + 1e-12)
        );
        assert!(pin.signed_volume() > 0.0);
        assert_eq!(
            overhang_area(&pin, DVec3::Z, &OverhangOptions::default()),
            0.0
        );
    }
}
