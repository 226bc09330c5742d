//! The objective: how much overhang a decomposition leaves, with how many cuts, and
//! whether its pieces are printable at all (big enough, fitting the printer).

use std::collections::HashMap;
use std::sync::Arc;

use rayon::prelude::*;

use crate::connectors::joint_shortfall;
use crate::mesh::{Aabb, Mesh, SplitError, snap_tolerance};
use crate::printability::{Pose, PoseOptions, best_pose};

use super::bsp::{Applied, apply_cuts_to};
use super::fitness::Fitness;
use super::genome::{Cut, CutGenome, cut_plane};
use super::memo::{Job, Leaves, Memo, MemoStats, PieceScore, default_cell_bytes};

/// Violation charged for a genome whose cuts could not be applied (a cap that would not
/// close): far worse than any piece-size or build-volume shortfall.
const BROKEN_CUT_VIOLATION: f64 = 1e3;
/// Violation charged per piece that has no pose at all (flat or degenerate).
const NO_POSE_VIOLATION: f64 = 1.0;

/// Settings of the objective.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ObjectiveConfig {
    /// How a piece is posed: overhang rule, tie tolerance, build volume.
    pub pose: PoseOptions,
    /// Smallest piece allowed, as a fraction of the model's volume (no crumbs).
    pub min_piece_fraction: f64,
    /// With connectors: every joint (island of a cut face) must hold a disc of this
    /// radius (mm), the least connector's footprint; `None` when pieces are glued.
    pub joint_radius_mm: Option<f64>,
}

impl Default for ObjectiveConfig {
    fn default() -> Self {
        ObjectiveConfig {
            pose: PoseOptions::default(),
            min_piece_fraction: 0.02,
            joint_radius_mm: None,
        }
    }
}

/// One piece of an evaluated decomposition.
#[derive(Clone, Debug)]
pub struct ScoredPiece {
    /// The piece, in the model's frame.
    pub mesh: Mesh,
    /// Its volume (mm³).
    pub volume_mm3: f64,
    /// Its chosen pose, or `None` if it has none (a flat sliver).
    pub pose: Option<Pose>,
    /// How far its joints fall short of holding a connector (0 when they all can, or
    /// when connectors are off).
    pub joint_shortfall: f64,
}

impl ScoredPiece {
    /// `mesh` with what it adds to the score.
    fn new(mesh: Mesh, score: PieceScore) -> Self {
        let PieceScore {
            volume_mm3,
            pose,
            joint_shortfall,
        } = score;
        ScoredPiece {
            mesh,
            volume_mm3,
            pose,
            joint_shortfall,
        }
    }
}

/// A decomposition with everything the score was made of.
#[derive(Clone, Debug)]
pub struct Scored {
    /// The score.
    pub fitness: Fitness,
    /// Which genome cuts split material.
    pub effective: Vec<bool>,
    /// The pieces, leaves of the BSP tree left to right.
    pub pieces: Vec<ScoredPiece>,
}

/// Scores genomes against one mesh.
///
/// Genes are decoded against `frame`, the full model's bounding box, so the same genome
/// means the same planes on the simplified mesh the search sees and on the full mesh
/// the pieces are cut from.
///
/// By default it memoises the cells of the BSP trees it evaluates (see
/// [`with_memo`](Self::with_memo)); clones share the memo.
#[derive(Clone, Debug)]
pub struct Objective {
    mesh: Mesh,
    frame: Aabb,
    snap: f64,
    diagonal: f64,
    /// Whether the mesh is one connected piece, which lets a split whose section is one
    /// region skip telling its halves' pieces apart.
    connected: bool,
    min_piece_mm3: f64,
    config: ObjectiveConfig,
    memo: Option<Arc<Memo>>,
}

impl Objective {
    /// An objective on `mesh` (closed, outward), decoding genes in `frame`; the minimum
    /// piece volume is a fraction of `model_volume_mm3`. It memoises cells within
    /// [`default_cell_bytes`].
    pub fn new(mesh: Mesh, frame: Aabb, model_volume_mm3: f64, config: ObjectiveConfig) -> Self {
        // Every evaluation cuts it and builds the hulls of the pieces: marked once, the
        // vertices its neighbours enclose are left out of every one of them.
        let mesh = mesh.with_enclosed_vertices();
        let snap = snap_tolerance(&mesh);
        let diagonal = mesh.aabb().map_or(0.0, |b| b.diagonal());
        let connected = crate::mesh::is_connected(&mesh);
        let memo = Some(Arc::new(Memo::new(default_cell_bytes(&mesh))));
        Objective {
            mesh,
            frame,
            snap,
            diagonal,
            connected,
            min_piece_mm3: config.min_piece_fraction.max(0.0) * model_volume_mm3,
            config,
            memo,
        }
    }

    /// This objective with a fresh memo holding at most `cell_bytes` of cell meshes, or
    /// with none (every evaluation from scratch). Results are the same bit for bit
    /// either way; only the time differs.
    pub fn with_memo(mut self, cell_bytes: Option<u64>) -> Self {
        self.memo = cell_bytes.map(|b| Arc::new(Memo::new(b)));
        self
    }

    /// How much work the memo saved so far, if there is one.
    pub fn memo_stats(&self) -> Option<MemoStats> {
        self.memo.as_ref().map(|m| m.stats())
    }

    /// The mesh scored.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// The box genes are decoded in.
    pub fn frame(&self) -> &Aabb {
        &self.frame
    }

    /// The settings.
    pub fn config(&self) -> &ObjectiveConfig {
        &self.config
    }

    /// The distance under which a vertex counts as on a cutting plane.
    pub(super) fn snap(&self) -> f64 {
        self.snap
    }

    /// The score of `genome` (hot path: used thousands of times per search); a genome
    /// whose cuts cannot be applied scores as broken, worse than any other shortfall.
    pub fn evaluate(&self, genome: &[Cut]) -> Fitness {
        match self.fitness_of(genome) {
            Ok(fitness) => fitness,
            Err(_) => Fitness {
                overhang_mm2: f64::INFINITY,
                cuts: genome.len() as u32,
                violation: BROKEN_CUT_VIOLATION,
            },
        }
    }

    /// The score of `genome` with its pieces and their poses, or why its cuts could not
    /// be applied to the mesh.
    pub fn score(&self, genome: &[Cut]) -> Result<Scored, SplitError> {
        let planes: Vec<_> = genome.iter().map(|c| cut_plane(c, &self.frame)).collect();
        let (pieces, effective): (Vec<ScoredPiece>, Vec<bool>) = match &self.memo {
            None => {
                let Applied { pieces, effective } =
                    apply_cuts_to(&self.mesh, self.connected, &planes, self.snap)?;
                // In parallel: without a memo this scores a few large meshes (the
                // full model's pieces), the slowest part of choosing and realising.
                let pieces = pieces
                    .into_par_iter()
                    .map(|mesh| {
                        let score = self.piece_score(&mesh);
                        ScoredPiece::new(mesh, score)
                    })
                    .collect();
                (pieces, effective)
            }
            Some(memo) => {
                let Leaves {
                    leaves,
                    effective,
                    meshes,
                } = memo.leaves(&self.job(&planes), true)?;
                let pieces = leaves
                    .iter()
                    .zip(meshes.unwrap_or_default())
                    .flat_map(|(leaf, meshes)| leaf.pieces.iter().cloned().zip(meshes))
                    .map(|(score, mesh)| ScoredPiece::new(mesh, score))
                    .collect();
                (pieces, effective)
            }
        };
        let fitness = self.fitness(
            pieces
                .iter()
                .map(|p| (p.volume_mm3, p.pose.as_ref(), p.joint_shortfall)),
            &effective,
        );
        Ok(Scored {
            fitness,
            effective,
            pieces,
        })
    }

    /// [`evaluate`](Self::evaluate) without the pieces: from the memo's leaf scores
    /// where it has them, so a genome whose leaves are all known touches no mesh.
    fn fitness_of(&self, genome: &[Cut]) -> Result<Fitness, SplitError> {
        let Some(memo) = &self.memo else {
            return self.score(genome).map(|s| s.fitness);
        };
        let planes: Vec<_> = genome.iter().map(|c| cut_plane(c, &self.frame)).collect();
        let Leaves {
            leaves, effective, ..
        } = memo.leaves(&self.job(&planes), false)?;
        let pieces = leaves
            .iter()
            .flat_map(|leaf| &leaf.pieces)
            .map(|p| (p.volume_mm3, p.pose.as_ref(), p.joint_shortfall));
        Ok(self.fitness(pieces, &effective))
    }

    fn job<'a>(
        &'a self,
        planes: &'a [crate::mesh::Plane],
    ) -> Job<'a, impl Fn(&Mesh) -> PieceScore> {
        Job {
            mesh: &self.mesh,
            planes,
            snap: self.snap,
            diagonal: self.diagonal,
            connected: self.connected,
            score: |m: &Mesh| self.piece_score(m),
        }
    }

    /// What one piece adds to the score: its volume and best pose.
    fn piece_score(&self, mesh: &Mesh) -> PieceScore {
        PieceScore {
            volume_mm3: mesh.signed_volume(),
            pose: best_pose(mesh, &self.config.pose).ok(),
            joint_shortfall: self
                .config
                .joint_radius_mm
                .map_or(0.0, |r| joint_shortfall(mesh, r)),
        }
    }

    /// The score of pieces (volume, pose), summed in their order: both ways of
    /// evaluating add the same numbers in the same order, so they agree bit for bit.
    pub(super) fn fitness<'a>(
        &self,
        pieces: impl Iterator<Item = (f64, Option<&'a Pose>, f64)>,
        effective: &[bool],
    ) -> Fitness {
        let mut overhang = 0.0;
        let mut violation = 0.0;
        for (volume_mm3, pose, joint_shortfall) in pieces {
            // A joint with no room for a connector is like a crumb: allowed only when
            // nothing better exists.
            violation += joint_shortfall;
            if volume_mm3 < self.min_piece_mm3 {
                // In (0, 1] per piece: how much of the minimum is missing.
                violation += (self.min_piece_mm3 - volume_mm3.max(0.0)) / self.min_piece_mm3;
            }
            match pose {
                Some(p) => {
                    overhang += p.overhang_mm2;
                    violation += p.oversize;
                }
                None => violation += NO_POSE_VIOLATION,
            }
        }
        Fitness {
            overhang_mm2: overhang,
            cuts: effective.iter().filter(|&&e| e).count() as u32,
            violation,
        }
    }
}

/// Evaluates genomes in parallel, results in input order (so the archive and the
/// selection see them in the same order however rayon schedules the work).
///
/// With a memo, a genome repeated in the batch (same genes, bit for bit) is evaluated
/// once: NSGA-II breeds copies of its parents whenever neither crossover nor mutation
/// fires.
pub(crate) fn evaluate_all(objective: &Objective, genomes: &[CutGenome]) -> Vec<Fitness> {
    let Some(memo) = &objective.memo else {
        return genomes.par_iter().map(|g| objective.evaluate(g)).collect();
    };
    let mut first: HashMap<Vec<[u64; 5]>, usize> = HashMap::new();
    let mut unique = Vec::new();
    let slots: Vec<usize> = genomes
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let bits = g.iter().map(|c| c.map(f64::to_bits)).collect();
            *first.entry(bits).or_insert_with(|| {
                unique.push(i);
                unique.len() - 1
            })
        })
        .collect();
    memo.count_batch(genomes.len(), genomes.len() - unique.len());
    let scores: Vec<Fitness> = unique
        .par_iter()
        .map(|&i| objective.evaluate(&genomes[i]))
        .collect();
    slots.into_iter().map(|s| scores[s]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::genome::cut_genes;
    use crate::test_meshes::synthetic_solid as synthetic;
    use glam::DVec3;

    fn objective(mesh: &Mesh, config: ObjectiveConfig) -> Objective {
        let frame = mesh.aabb().unwrap();
        Objective::new(mesh.clone(), frame, mesh.signed_volume(), config)
    }

    #[test]
    fn mushroom_cut_under_the_cap_scores_zero() {
        let Some(m) = synthetic("mushroom") else {
            return;
        };
        let obj = objective(&m, ObjectiveConfig::default());
        let frame = m.aabb().unwrap();
        let cut = cut_genes(DVec3::new(0.0, 0.0, 35.0), DVec3::Z, &frame);
        let f = obj.evaluate(&[cut]);
        assert_eq!(f.cuts, 1);
        assert!(f.is_feasible());
        assert!(f.overhang_mm2 < 1e-9, "{f:?}");
        let uncut = obj.evaluate(&[]);
        assert_eq!(uncut.cuts, 0);
        assert!(uncut.overhang_mm2 > 300.0);
    }

    #[test]
    fn a_crumb_is_infeasible() {
        let Some(m) = synthetic("mushroom") else {
            return;
        };
        let obj = objective(&m, ObjectiveConfig::default());
        let frame = m.aabb().unwrap();
        // Shaving 0.2 mm off the top of the dome leaves a crumb far below 2 %.
        let cut = cut_genes(DVec3::new(0.0, 0.0, 49.8), DVec3::Z, &frame);
        let f = obj.evaluate(&[cut]);
        assert!(!f.is_feasible());
        assert!(f.violation > 0.9 && f.violation <= 1.0, "{f:?}");
    }

    #[test]
    fn a_cut_that_misses_is_not_counted() {
        let Some(m) = synthetic("t_shape") else {
            return;
        };
        let obj = objective(&m, ObjectiveConfig::default());
        // Genes are clamped into the box, so a miss needs a plane that only grazes it:
        // through a corner of the box, tilted away from the solid.
        let frame = m.aabb().unwrap();
        let cut = cut_genes(frame.min, DVec3::new(1.0, 1.0, 1.0), &frame);
        let f = obj.evaluate(&[cut]);
        assert_eq!(f.cuts, 0);
        assert_eq!(f.overhang_mm2, obj.evaluate(&[]).overhang_mm2);
    }

    #[test]
    fn pieces_too_big_for_the_printer_are_infeasible() {
        let Some(m) = synthetic("t_shape") else {
            return;
        };
        // A 60 mm wide part on a 30 × 30 × 30 printer.
        let mut config = ObjectiveConfig::default();
        config.pose.build_volume = Some(DVec3::splat(30.0));
        let obj = objective(&m, config);
        assert!(!obj.evaluate(&[]).is_feasible());
    }

    #[test]
    fn a_cut_that_cannot_be_capped_keeps_its_error() {
        // A box without its top: a plane through it leaves a section that never closes.
        let cube = crate::mesh::cuboid(DVec3::ZERO, DVec3::splat(10.0));
        let faces: Vec<[u32; 3]> = (0..cube.face_count())
            .filter(|&f| cube.triangle(f).iter().any(|p| p.z < 10.0))
            .map(|f| cube.faces()[f])
            .collect();
        assert_eq!(faces.len(), cube.face_count() - 2);
        let open = Mesh::new(cube.vertices().to_vec(), faces).unwrap();
        let obj = objective(&open, ObjectiveConfig::default());
        let cut = cut_genes(DVec3::splat(5.0), DVec3::X, &open.aabb().unwrap());
        let err = obj.score(&[cut]).unwrap_err();
        assert!(
            matches!(
                err,
                SplitError::Cap(crate::mesh::CapError::OpenChain { .. })
            ),
            "{err:?}"
        );
        let f = obj.evaluate(&[cut]);
        assert_eq!(f.violation, BROKEN_CUT_VIOLATION);
        assert_eq!((f.cuts, f.overhang_mm2), (1, f64::INFINITY));
        // Uncut, the same mesh scores without error.
        assert!(obj.score(&[]).is_ok());
    }
}
