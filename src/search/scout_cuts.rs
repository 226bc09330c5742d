//! Single cuts the CMA-ES searches scout with before their first run: square to the
//! axes, on a grid through the whole model, and on a grid through one piece.
//!
//! Random scouts cluster and leave holes; a narrow basin (a cut that must be level
//! with one feature) is found more often by a grid.

use glam::DVec3;

use super::genome::{Cut, CutGenome, cut_genes};
use super::objective::Objective;
use crate::mesh::Aabb;

/// Cuts square to the model's axes at a few heights: models are mostly designed
/// axis-aligned, so these are cheap, often good starts that random genes rarely hit.
pub(super) fn axis_cuts() -> Vec<Cut> {
    const OFFSETS: [f64; 5] = [1.0 / 6.0, 2.0 / 6.0, 0.5, 4.0 / 6.0, 5.0 / 6.0];
    // (a, b) of +X, −Y and +Z (see `cut_normal`), and the gene the offset moves.
    const AXES: [(f64, f64, usize); 3] = [(0.0, 0.5, 0), (0.5, 0.0, 1), (0.0, 0.0, 2)];
    AXES.iter()
        .flat_map(|&(a, b, axis)| {
            OFFSETS.iter().map(move |&t| {
                let mut cut = [0.5, 0.5, 0.5, a, b];
                cut[axis] = t;
                cut
            })
        })
        .collect()
}

/// Single cuts on a grid through the model's box: directions spread over the half
/// sphere, each at offsets through the box. The `fine` grid (96 × 9, for the first
/// cut, whose evaluations are the cheapest) found the horse's 24 mm² cut on every seed
/// where 48 × 7 missed it on one in three; later cuts add 48 × 7 to the best so far.
pub(super) fn model_grid_cuts(fine: bool) -> Vec<Cut> {
    let (directions, offsets) = if fine { (96, 9) } else { (48, 7) };
    let unit = Aabb {
        min: DVec3::ZERO,
        max: DVec3::ONE,
    };
    let mut cuts = Vec::with_capacity(directions * offsets);
    for n in spread_directions(directions) {
        for j in 1..=offsets {
            // Along the direction through the box's centre, in box fractions.
            let along = j as f64 / (offsets + 1) as f64 - 0.5;
            let point = DVec3::splat(0.5) + n * along;
            cuts.push(cut_genes(point, n, &unit));
        }
    }
    cuts
}

/// Directions of the piece grid, and levels through the piece along each.
const PIECE_GRID: (usize, usize) = (48, 9);

/// Single cuts on a grid through the piece of `genome` that leaves the most overhang:
/// directions spread over the half sphere, each at levels through that piece's own
/// extent, each placed in the piece's cell (so that, added to `genome`, it splits that
/// piece).
///
/// A further cut mostly pays where the overhang is, and the model grid is coarse
/// there: on fertility_10pct the second cut that takes the one-cut 217.5 mm² to
/// 157 mm² lies in a basin about 0.05 wide in every gene, which the model grid never
/// hit on three seeds and this grid (with the extension runs it seeds) hit on all three.
pub(super) fn piece_grid_cuts(objective: &Objective, genome: &CutGenome) -> Vec<Cut> {
    let Ok(scored) = objective.score(genome) else {
        return Vec::new();
    };
    let worst = scored
        .pieces
        .iter()
        .filter_map(|p| Some((p.pose.as_ref()?.overhang_mm2, p)))
        .filter(|(overhang, _)| *overhang > 0.0)
        .max_by(|a, b| a.0.total_cmp(&b.0));
    let Some((_, piece)) = worst else {
        return Vec::new();
    };
    let vertices = piece.mesh.vertices();
    let centre = vertices.iter().copied().sum::<DVec3>() / vertices.len().max(1) as f64;
    let (directions, levels) = PIECE_GRID;
    let mut cuts = Vec::with_capacity(directions * levels);
    for n in spread_directions(directions) {
        let (lo, hi) = vertices
            .iter()
            .map(|v| v.dot(n))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                (lo.min(d), hi.max(d))
            });
        for j in 1..=levels {
            let level = lo + (hi - lo) * j as f64 / (levels + 1) as f64;
            // The point on the plane nearest the piece's centre: inside its cell
            // unless the level lies beyond the cell's walls, where the cut then
            // splits a neighbour instead.
            let point = centre + (level - n.dot(centre)) * n;
            cuts.push(cut_genes(point, n, objective.frame()));
        }
    }
    cuts
}

/// `count` unit vectors spread evenly over the upper half sphere (a Fibonacci
/// lattice); up to sign, every direction is near one.
fn spread_directions(count: usize) -> impl Iterator<Item = DVec3> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..count).map(move |i| {
        let z = 1.0 - (i as f64 + 0.5) / count as f64;
        let r = (1.0 - z * z).sqrt();
        let t = golden * i as f64;
        DVec3::new(r * t.cos(), r * t.sin(), z)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Mesh, into_solid};
    use crate::search::{Objective, ObjectiveConfig};
    use crate::test_meshes::{load, synthetic_solid};

    #[test]
    fn spread_directions_are_unit_and_in_the_upper_half() {
        let dirs: Vec<DVec3> = spread_directions(48).collect();
        assert_eq!(dirs.len(), 48);
        for d in &dirs {
            assert!((d.length() - 1.0).abs() < 1e-12 && d.z > 0.0, "{d}");
        }
    }

    fn objective(mesh: Mesh) -> Option<Objective> {
        let (frame, volume) = (mesh.aabb()?, mesh.signed_volume());
        Some(Objective::new(
            mesh,
            frame,
            volume,
            ObjectiveConfig::default(),
        ))
    }

    #[test]
    fn the_piece_grid_splits_the_piece_that_leaves_the_most_overhang() {
        let Some(mesh) = load("decimated/dolphin_10pct.stl") else {
            return;
        };
        let objective = objective(into_solid(mesh).expect("a solid")).expect("a box");
        // Level through the middle: both halves overhang (14 and 1291 mm²).
        let base: CutGenome = vec![[0.5, 0.5, 0.5, 0.0, 0.0]];
        let scored = objective.score(&base).expect("cuts");
        assert_eq!(scored.pieces.len(), 2);
        let overhang = |i: usize| scored.pieces[i].pose.map_or(0.0, |p| p.overhang_mm2);
        let worst = usize::from(overhang(1) > overhang(0));
        assert!(overhang(worst) > overhang(1 - worst) && overhang(1 - worst) > 0.0);
        let other = scored.pieces[1 - worst].volume_mm3;
        let cuts = piece_grid_cuts(&objective, &base);
        assert_eq!(cuts.len(), PIECE_GRID.0 * PIECE_GRID.1);
        // Added to the base, a grid cut splits the worst piece and leaves the other
        // whole; only a level beyond the worst piece's cell walls may miss.
        let (mut splitting, mut elsewhere) = (0, 0);
        for cut in &cuts {
            let s = objective.score(&[base[0], *cut]).expect("cuts");
            if !s.effective[1] {
                continue;
            }
            let whole = s
                .pieces
                .iter()
                .any(|p| (p.volume_mm3 - other).abs() <= 1e-9 * other);
            if whole {
                splitting += 1;
            } else {
                elsewhere += 1;
            }
        }
        assert!(
            splitting > 9 * elsewhere && splitting > cuts.len() / 2,
            "{splitting} split the worst piece, {elsewhere} another"
        );
    }

    #[test]
    fn a_clean_decomposition_has_no_piece_to_grid() {
        let Some(objective) = synthetic_solid("t_shape").and_then(objective) else {
            return;
        };
        assert!(piece_grid_cuts(&objective, &Vec::new()).is_empty());
    }
}
