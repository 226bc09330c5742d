//! Cut genes → cutting planes in the model's frame.

use glam::DVec3;

use crate::mesh::{Aabb, Plane};

/// Genes of one cut, all in [0, 1]: the point as fractions of the model's bounding box
/// (x, y, z), then the two angles `a`, `b` of the normal.
pub type Cut = [f64; 5];

/// A decomposition's genome: its cuts in insertion order (order shapes the BSP tree).
pub type CutGenome = Vec<Cut>;

/// Groups a flat list of genes (as CMA-ES and the command line hold them) into cuts of
/// five; a trailing incomplete cut is ignored.
pub fn genome_from_genes(genes: &[f64]) -> CutGenome {
    genes
        .chunks_exact(5)
        .map(|c| std::array::from_fn(|i| c[i]))
        .collect()
}

/// The plane a cut's genes describe: the point scaled into `bbox`, the normal
/// `R_y(b·π) R_x(a·π) ẑ`, which reaches every direction up to sign.
pub fn cut_plane(cut: &Cut, bbox: &Aabb) -> Plane {
    let g = cut.map(|x| {
        if x.is_finite() {
            x.clamp(0.0, 1.0)
        } else {
            0.5
        }
    });
    let point = bbox.min + bbox.size() * DVec3::new(g[0], g[1], g[2]);
    Plane {
        point,
        normal: cut_normal(g[3], g[4]),
    }
}

/// `R_y(b·π) R_x(a·π) ẑ`: a unit vector for any genes.
pub fn cut_normal(a: f64, b: f64) -> DVec3 {
    let (sa, ca) = (a * std::f64::consts::PI).sin_cos();
    let (sb, cb) = (b * std::f64::consts::PI).sin_cos();
    DVec3::new(sb * ca, -sa, cb * ca)
}

/// The genes that put a cut through `point` with (up to sign) the direction `normal`:
/// the inverse of [`cut_plane`], used to seed searches and to store given planes.
pub fn cut_genes(point: DVec3, normal: DVec3, bbox: &Aabb) -> Cut {
    let n = normal.normalize_or(DVec3::Z);
    // −sin(a·π) ≤ 0 for genes in [0, 1], so only normals with y ≤ 0 are reachable;
    // the sign does not matter to a cut.
    let n = if n.y > 0.0 { -n } else { n };
    let pi = std::f64::consts::PI;
    let mut a = (-n.y).clamp(-1.0, 1.0).asin() / pi;
    let mut b = n.x.atan2(n.z);
    if b < 0.0 {
        // b·π must lie in [0, π]: turn by π and flip cos(a·π) to compensate.
        b += pi;
        a = 1.0 - a;
    }
    let b = (b / pi).clamp(0.0, 1.0);
    let size = bbox.size().max(DVec3::splat(f64::MIN_POSITIVE));
    let f = ((point - bbox.min) / size).clamp(DVec3::ZERO, DVec3::ONE);
    [f.x, f.y, f.z, a, b]
}

/// How close (in genes) to an angle bound a cut counts as lying on a seam.
const SEAM_BAND: f64 = 0.05;

/// The same cut written on the other side of an angle seam, if it lies near one.
///
/// The angle chart has seams a bounded search cannot cross: `a = 0` and `a = 1` give
/// opposite normals (the same plane), and `b = 0` meets `b = 1` with `a ↦ 1 − a`. A
/// basin that straddles a seam is cut in two by the bounds; restarting from the mirror
/// lets the search walk into the other half. The mirror flips one small component of
/// the normal (by at most `2·SEAM_BAND·π`), so it is near, not equal to, the cut.
pub fn across_seam(cut: &Cut) -> Option<Cut> {
    let [x, y, z, a, b] = *cut;
    let near = |g: f64| !(SEAM_BAND..=1.0 - SEAM_BAND).contains(&g);
    if near(b) {
        Some([x, y, z, 1.0 - a, 1.0 - b])
    } else if near(a) {
        Some([x, y, z, 1.0 - a, b])
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn zero_angles_give_plus_z() {
        assert!((cut_normal(0.0, 0.0) - DVec3::Z).length() < 1e-15);
        assert!((cut_normal(0.0, 0.5) - DVec3::X).length() < 1e-15);
        assert!((cut_normal(0.5, 0.0) + DVec3::Y).length() < 1e-15);
    }

    #[test]
    fn the_mirror_across_a_seam_is_nearly_the_same_plane() {
        for cut in [
            [0.5, 0.5, 0.5, 0.537, 0.013],
            [0.5, 0.5, 0.5, 0.3, 0.99],
            [0.5, 0.5, 0.5, 0.01, 0.4],
            [0.5, 0.5, 0.5, 0.98, 0.6],
        ] {
            let mirror = across_seam(&cut).unwrap();
            let (n, m) = (cut_normal(cut[3], cut[4]), cut_normal(mirror[3], mirror[4]));
            // Same plane up to sign, within the band's angle.
            let angle = n.dot(m).abs().min(1.0).acos();
            assert!(
                angle <= 2.0 * SEAM_BAND * std::f64::consts::PI + 1e-12,
                "{cut:?}: {angle}"
            );
            assert!(mirror[3..].iter().all(|g| (0.0..=1.0).contains(g)));
        }
        assert!(across_seam(&[0.5, 0.5, 0.5, 0.5, 0.5]).is_none());
        // Exactly on the seam the mirror is the very same plane.
        let (n, m) = (cut_normal(0.3, 0.0), cut_normal(0.7, 1.0));
        assert!(n.cross(m).length() < 1e-12);
    }

    proptest! {
        #[test]
        fn genes_round_trip_to_the_same_plane(
            x in 0.0..1.0f64, y in 0.0..1.0f64, z in 0.0..1.0f64,
            nx in -1.0..1.0f64, ny in -1.0..1.0f64, nz in -1.0..1.0f64,
        ) {
            let n = DVec3::new(nx, ny, nz);
            prop_assume!(n.length() > 1e-3);
            let bbox = Aabb { min: DVec3::new(-5.0, 2.0, 0.0), max: DVec3::new(5.0, 4.0, 9.0) };
            let p = bbox.min + bbox.size() * DVec3::new(x, y, z);
            let genes = cut_genes(p, n, &bbox);
            prop_assert!(genes.iter().all(|g| (0.0..=1.0).contains(g)));
            let plane = cut_plane(&genes, &bbox);
            prop_assert!((plane.point - p).length() < 1e-9);
            prop_assert!(plane.normal.cross(n.normalize()).length() < 1e-9);
        }

        #[test]
        fn any_genes_give_a_unit_normal_inside_the_box(g in proptest::array::uniform5(-0.5..1.5f64)) {
            let bbox = Aabb { min: DVec3::ZERO, max: DVec3::ONE };
            let plane = cut_plane(&g, &bbox);
            prop_assert!((plane.normal.length() - 1.0).abs() < 1e-12);
            prop_assert!(plane.point.cmpge(DVec3::ZERO).all() && plane.point.cmple(DVec3::ONE).all());
        }
    }
}
