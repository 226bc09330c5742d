//! What a decomposition works with: the model simplified for the search (and for
//! scouting, on a coarser copy), the objectives on each mesh, and the facts about the
//! model.

use glam::DVec3;

use super::fidelity::{self, Fidelity};
use super::{DecomposeConfig, DecomposeError, FrontPoint, SourceFacts};
use crate::mesh::Mesh;
use crate::printability::best_pose;
use crate::search::rng::{self, tag};
use crate::search::{
    Archive, CutGenome, Method, Objective, Outcome, PolishConfig, Progress, SearchConfig, polish,
    refine, search,
};

/// Share of the build volume the search on a simplified mesh keeps in reserve.
const SIMPLIFIED_FIT_MARGIN: f64 = 0.02;

/// The polish of the chosen solution: twice as long as MOGA's polish of every front
/// point (it runs once), still local. On the full bunny, over three seeds, 20
/// generations left its one cut at 103.3–104.3 mm², 30 at 102.6–103.9.
const CHOSEN_POLISH: PolishConfig = PolishConfig {
    iterations: 30,
    evaluations: crate::search::POLISH_EVALUATIONS,
    sigma: 0.02,
    tol_fun_mm2: 1e-2,
};

/// What a decomposition works with: the objectives on the search, polish and full
/// meshes, and the facts about the model.
pub(super) struct Prepared {
    pub(super) search: Objective,
    /// On the coarse mesh the search scouts on, when it does.
    pub(super) scout: Option<Objective>,
    /// On the polish mesh, when it is not the full mesh.
    pub(super) polish: Option<Objective>,
    pub(super) full: Objective,
    pub(super) source: SourceFacts,
}

impl Prepared {
    /// The search's front on the search mesh: found there, or scouted on the coarse
    /// mesh and refined there.
    pub(super) fn search(
        &self,
        config: &SearchConfig,
        progress: &mut dyn FnMut(Progress),
    ) -> Outcome {
        let Some(scout) = &self.scout else {
            return search(&self.search, config, progress);
        };
        let scouted = search(scout, config, progress);
        let refined = refine(&self.search, &scouted, config.seed);
        tracing::debug!(
            scouted = scouted.evaluations,
            refined = refined.evaluations,
            "search refined"
        );
        Outcome {
            front: refined.front,
            evaluations: scouted.evaluations + refined.evaluations,
            run_bests: Vec::new(),
        }
    }

    /// Whether the search ran on the full mesh itself.
    pub(super) fn search_is_full(&self) -> bool {
        self.source.search_fraction >= 1.0
    }

    /// `genome` scored on the full and on the search mesh.
    pub(super) fn point(&self, genome: CutGenome) -> FrontPoint {
        FrontPoint {
            fitness: self.full.evaluate(&genome),
            search_fitness: self.search.evaluate(&genome),
            genome,
        }
    }

    /// A short local search around `start` on the polish mesh: the best it found with
    /// no more cuts, scored on the full mesh, if that beats `start` there; and the
    /// evaluations spent.
    pub(super) fn polish(&self, start: &FrontPoint, seed: u64) -> (Option<FrontPoint>, u64) {
        let f = start.fitness;
        if start.genome.is_empty() || !f.is_feasible() || f.overhang_mm2 <= 0.0 {
            return (None, 0);
        }
        let objective = self.polish.as_ref().unwrap_or(&self.full);
        let mut archive = Archive::default();
        let seed = rng::sub_seed(seed, tag::CHOSEN_POLISH);
        let mut spent = polish(objective, &start.genome, seed, &CHOSEN_POLISH, &mut archive);
        let best = archive
            .front()
            .into_iter()
            .filter(|s| s.fitness.is_feasible() && s.fitness.cuts <= f.cuts)
            .min_by(|a, b| a.fitness.overhang_mm2.total_cmp(&b.fitness.overhang_mm2));
        let Some(best) = best else {
            return (None, spent);
        };
        let point = if self.polish.is_some() {
            spent += 2;
            self.point(best.genome)
        } else {
            spent += 1;
            FrontPoint {
                search_fitness: self.search.evaluate(&best.genome),
                genome: best.genome,
                fitness: best.fitness,
            }
        };
        let better = point.fitness.is_feasible()
            && point.fitness.cuts <= f.cuts
            && point.fitness.overhang_mm2 < f.overhang_mm2;
        (better.then_some(point), spent)
    }
}

/// The objectives of the search, the polish and the full mesh, and the facts about
/// the model.
pub(super) fn prepare(model: &Mesh, config: &DecomposeConfig) -> Result<Prepared, DecomposeError> {
    let objective = config.objective_config();
    let frame = frame_of(model);
    let volume = model.signed_volume();
    let fraction = config.fidelity.vertex_fraction(model);
    // The paper's methods, and a fidelity the user set, search as they are told; with
    // no cut allowed there is nothing to scout.
    let scouts = config.search.method == Method::Hybrid
        && config.search.max_cuts > 0
        && matches!(config.fidelity, Fidelity::Triangles(_));
    // The two copies are simplified at once (each took a third of the preparation on
    // the full bunny): the scout copy whenever the search mesh may be large enough to
    // want one, kept once it is known to be; the model's own pose and overhang as
    // given are worked out beside them.
    let overhang = &config.objective.pose.overhang;
    let ((searched, scouted), (pose, as_given)) = rayon::join(
        || {
            rayon::join(
                || fidelity::resample(model, fraction),
                || {
                    (scouts && fidelity::scouts_on_copy(model.face_count()))
                        .then(|| fidelity::resample(model, fidelity::scout_fraction(model)))
                },
            )
        },
        || {
            (
                best_pose(model, &config.objective.pose),
                crate::printability::overhang_area(model, DVec3::Z, overhang),
            )
        },
    );
    let pose = pose?;
    let scouted = scouted.filter(|_| fidelity::scouts_on_copy(searched.mesh.face_count()));
    let source = SourceFacts {
        triangles: model.face_count(),
        search_triangles: searched.mesh.face_count(),
        scout_triangles: scouted.as_ref().map(|s| s.mesh.face_count()),
        search_fraction: fraction.min(1.0),
        simplified_closed: searched.closed,
        volume_mm3: volume,
        repair: None,
        overhang_as_given_mm2: as_given,
        overhang_best_pose_mm2: pose.overhang_mm2,
    };
    // A simplified mesh is a little smaller than the original here and there, so a
    // piece that just fits in the search may not fit when cut from the full mesh:
    // the search plans with a slightly smaller printer.
    let shrunk = |simplified: bool| {
        let mut objective = objective;
        if simplified {
            objective.pose.build_volume = objective
                .pose
                .build_volume
                .map(|b| b * (1.0 - SIMPLIFIED_FIT_MARGIN));
        }
        objective
    };
    let scout = scouted.map(|s| Objective::new(s.mesh, frame, volume, shrunk(s.simplified)));
    let polish_fraction = fidelity::polish_fraction(model, searched.mesh.face_count());
    let polish = (polish_fraction < 1.0).then(|| {
        let mid = fidelity::resample(model, polish_fraction);
        Objective::new(mid.mesh, frame, volume, shrunk(mid.simplified)).with_memo(None)
    });
    let mut search = Objective::new(searched.mesh, frame, volume, shrunk(searched.simplified));
    if scout.is_some() {
        // It only refines the scout's finds, every gene moving: no memo hits.
        search = search.with_memo(None);
    }
    Ok(Prepared {
        search,
        scout,
        polish,
        // A few hundred evaluations at most, each moving every gene: a memo of
        // full-resolution cells would hold memory for no hits.
        full: Objective::new(model.clone(), frame, volume, objective).with_memo(None),
        source,
    })
}

/// The box genes are decoded in: the full model's (a point at the origin for an empty
/// mesh, which then has nothing to cut).
fn frame_of(model: &Mesh) -> crate::mesh::Aabb {
    model.aabb().unwrap_or(crate::mesh::Aabb {
        min: DVec3::ZERO,
        max: DVec3::ZERO,
    })
}
