//! The whole job on one model: simplify, search, re-score the front on the full mesh,
//! choose, polish, cut the full mesh, pose and place every piece. Files are written by
//! [`crate::report`].

use std::time::Instant;

use glam::{DMat4, DVec3};
use rayon::prelude::*;

use crate::connectors::{ConnectorOptions, Connectors, DrillError};
use crate::label::{Label, LabelOptions};
use crate::mesh::{Mesh, Plane};
use crate::search::{
    Archive, CutGenome, Fitness, ObjectiveConfig, Outcome, Progress, SearchConfig, choose,
};

mod fidelity;
mod prepared;
mod realise;

pub use fidelity::{DEFAULT_SEARCH_TRIANGLES, Fidelity};
use prepared::{Prepared, prepare};
use realise::{number_pieces, realise};

/// Settings of a decomposition.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct DecomposeConfig {
    /// The search.
    pub search: SearchConfig,
    /// The objective (pose rule, build volume, minimum piece).
    pub objective: ObjectiveConfig,
    /// How finely the search sees the model.
    pub fidelity: Fidelity,
    /// A solution with fewer cuts is chosen when its overhang is within this fraction of
    /// the uncut model's best-pose overhang of the least on the front.
    pub overhang_tolerance: f64,
    /// Engrave each piece's number into one of its cut faces.
    pub label_pieces: bool,
    /// How numbers are engraved.
    pub label: LabelOptions,
    /// The connectors drilled into every joint.
    pub connectors: ConnectorOptions,
}

impl Default for DecomposeConfig {
    fn default() -> Self {
        DecomposeConfig {
            search: SearchConfig::default(),
            objective: ObjectiveConfig::default(),
            fidelity: Fidelity::default(),
            overhang_tolerance: 0.05,
            label_pieces: true,
            label: LabelOptions::default(),
            connectors: ConnectorOptions::default(),
        }
    }
}

/// One solution of the front, scored on the full mesh (what its pieces will be) and on
/// the mesh the search saw.
#[derive(Clone, Debug, PartialEq)]
pub struct FrontPoint {
    /// The cuts, in insertion order (inert ones included: they shape the tree).
    pub genome: CutGenome,
    /// Its score on the full mesh.
    pub fitness: Fitness,
    /// Its score on the search mesh.
    pub search_fitness: Fitness,
}

/// One piece ready to print.
#[derive(Clone, Debug)]
pub struct Piece {
    /// The piece in its print pose: resting on z = 0, centred in x/y.
    pub placed: Mesh,
    /// Maps the placed piece's coordinates back into the model's frame.
    pub to_model: DMat4,
    /// Volume (mm³).
    pub volume_mm3: f64,
    /// Overhang left in the print pose (mm²).
    pub overhang_mm2: f64,
    /// Build direction in the model's frame.
    pub up: DVec3,
    /// Which other pieces (indices) it mates with, across which cut (index into `cuts`).
    pub mates: Vec<(usize, usize)>,
    /// The cut (index into `cuts`) whose face it rests on, if it rests on a cut face.
    pub rests_on: Option<usize>,
    /// The number engraved into it (its `cut` is an index into `cuts`).
    pub label: Option<Label>,
    /// Why it has no engraved number, when numbers were asked for.
    pub label_note: Option<String>,
}

/// Facts about the input model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SourceFacts {
    /// Triangles of the full mesh.
    pub triangles: usize,
    /// Triangles of the mesh the search evaluated.
    pub search_triangles: usize,
    /// Triangles of the coarser copy the search scouted on before refining its
    /// finds on the search mesh, when it did.
    pub scout_triangles: Option<usize>,
    /// Vertex fraction asked of the simplification (1 when the model was searched as
    /// given).
    pub search_fraction: f64,
    /// Whether simplification kept the mesh closed (or was not needed).
    pub simplified_closed: bool,
    /// Volume (mm³).
    pub volume_mm3: f64,
    /// What repair did before the cut, when the file needed it (set by whoever read
    /// the file: the decomposition only sees the mesh).
    pub repair: Option<crate::mesh::RepairReport>,
    /// Overhang as given, +Z up (mm²).
    pub overhang_as_given_mm2: f64,
    /// Overhang in its best stable pose (mm²).
    pub overhang_best_pose_mm2: f64,
}

/// What a decomposition produced.
#[derive(Clone, Debug)]
pub struct Decomposition {
    /// The input.
    pub source: SourceFacts,
    /// The chosen solution's effective cuts, in the model's frame.
    pub cuts: Vec<Plane>,
    /// The chosen solution.
    pub chosen: FrontPoint,
    /// Its index in `front`.
    pub chosen_index: usize,
    /// The pieces, cut from the full mesh.
    pub pieces: Vec<Piece>,
    /// The connectors drilled into them, their pins and every joint.
    pub connectors: Connectors,
    /// Total overhang of the pieces (full mesh, mm²).
    pub overhang_mm2: f64,
    /// Whether the pieces cut from the full mesh keep every constraint (size, fit).
    pub feasible: bool,
    /// The Pareto front over (full-mesh overhang, cuts), fewest cuts first.
    pub front: Vec<FrontPoint>,
    /// Fitness evaluations.
    pub evaluations: u64,
    /// Wall-clock time of the whole job (s).
    pub wall_s: f64,
}

/// Why a decomposition failed.
#[derive(Debug, thiserror::Error)]
pub enum DecomposeError {
    /// The model has no pose at all.
    #[error("the model cannot be posed: {0}")]
    Pose(#[from] crate::printability::PoseError),
    /// Cutting the full-resolution mesh failed.
    #[error("cutting the full mesh failed: {0}")]
    Split(#[from] crate::mesh::SplitError),
    /// A piece of the full mesh has no pose.
    #[error("piece {piece} cannot be posed: {source}")]
    PiecePose {
        /// The piece.
        piece: usize,
        /// Why.
        source: crate::printability::PoseError,
    },
    /// The connector holes could not be drilled.
    #[error("{0}")]
    Drill(#[from] DrillError),
}

/// The constraint the closest decomposition breaks, when none keeps them all.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum Infeasible {
    /// A piece does not fit the build volume in its print pose.
    #[error(
        "the pieces do not fit the printer: piece {piece} is {} mm in its print pose, \
         the build volume {} mm; allow more cuts (max_cuts) or give the printer's real \
         build volume (build_volume_mm)",
        dims(*size_mm),
        dims(*build_volume_mm)
    )]
    TooBig {
        /// The largest piece (from 1).
        piece: usize,
        /// Its size in its print pose (mm).
        size_mm: [f64; 3],
        /// The printer's (mm).
        build_volume_mm: [f64; 3],
    },
    /// A piece is smaller than the smallest piece allowed.
    #[error(
        "piece {piece} is {:.1} % of the model, less than the smallest piece allowed \
         ({:.1} %, min_piece_fraction)",
        100.0 * share,
        100.0 * min_share
    )]
    TooSmall {
        /// The smallest piece (from 1).
        piece: usize,
        /// Its share of the model's volume.
        share: f64,
        /// The least share allowed.
        min_share: f64,
    },
    /// Neither of the above, yet a piece broke a constraint (it has no stable pose).
    #[error("no decomposition keeps every constraint (a piece has no stable print pose)")]
    Other,
}

fn dims(v: [f64; 3]) -> String {
    v.map(|x| format!("{x:.1}")).join(" × ")
}

/// Decomposes a closed, outward mesh (see [`crate::mesh::into_solid`]).
///
/// The search runs on the search mesh; every solution of its front is then scored on
/// the full mesh, the choice is made on those figures, and the chosen solution is
/// polished on the full mesh (or a mid-resolution copy of a very large one).
pub fn decompose(
    model: &Mesh,
    config: &DecomposeConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<Decomposition, DecomposeError> {
    let start = Instant::now();
    let prepared = prepare(model, config)?;
    tracing::debug!(s = start.elapsed().as_secs_f64(), "prepared");
    let tolerance = config.overhang_tolerance * prepared.source.overhang_best_pose_mm2;
    let search_config = SearchConfig {
        settled_mm2: tolerance,
        ..config.search
    };
    let Outcome {
        front,
        mut evaluations,
        ..
    } = prepared.search(&search_config, progress);
    // A model searched as given needs no second opinion.
    let as_given = prepared.search_is_full();
    let mut points: Vec<FrontPoint> = front
        .par_iter()
        .map(|s| FrontPoint {
            genome: s.genome.clone(),
            fitness: if as_given {
                s.fitness
            } else {
                prepared.full.evaluate(&s.genome)
            },
            search_fitness: s.fitness,
        })
        .collect();
    if points.is_empty() {
        // The uncut model is always a candidate, so the front always has a solution.
        points.push(prepared.point(Vec::new()));
    }
    if !as_given {
        evaluations += points.len() as u64;
    }
    tracing::debug!(
        s = start.elapsed().as_secs_f64(),
        "front scored on the full mesh"
    );
    let (mut front, mut chosen_index) = choose_on_full(points, tolerance);
    let before = front[chosen_index].fitness.overhang_mm2;
    let (polished, spent) = prepared.polish(&front[chosen_index], config.search.seed);
    evaluations += spent;
    if let Some(better) = polished {
        front.push(better);
        (front, chosen_index) = choose_on_full(front, tolerance);
    }
    tracing::debug!(
        s = start.elapsed().as_secs_f64(),
        spent,
        before,
        after = front[chosen_index].fitness.overhang_mm2,
        "polished"
    );
    let chosen = front[chosen_index].clone();
    let Prepared {
        search,
        scout,
        polish,
        full,
        source,
    } = prepared;
    // What only the search needed is freed beside the realising, not in its way: the
    // search's memo is many thousands of small allocations, 20 ms of one thread on the
    // full bunny.
    rayon::spawn(move || drop((search, scout, polish)));
    let mut cut = realise(&full, &chosen.genome, config)?;
    tracing::debug!(s = start.elapsed().as_secs_f64(), "realised");
    if config.label_pieces {
        number_pieces(&mut cut.pieces, config);
    }
    Ok(Decomposition {
        source,
        cuts: cut.cuts,
        chosen,
        chosen_index,
        overhang_mm2: cut.pieces.iter().map(|p| p.overhang_mm2).sum(),
        pieces: cut.pieces,
        connectors: cut.connectors,
        feasible: cut.feasible,
        front,
        evaluations,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Applies a given genome (no search) and produces the pieces exactly as [`decompose`].
pub fn apply_genome(
    model: &Mesh,
    genome: &CutGenome,
    config: &DecomposeConfig,
) -> Result<Decomposition, DecomposeError> {
    let start = Instant::now();
    let prepared = prepare(model, config)?;
    let chosen = prepared.point(genome.clone());
    let mut cut = realise(&prepared.full, genome, config)?;
    if config.label_pieces {
        number_pieces(&mut cut.pieces, config);
    }
    Ok(Decomposition {
        source: prepared.source,
        cuts: cut.cuts,
        front: vec![chosen.clone()],
        chosen,
        chosen_index: 0,
        overhang_mm2: cut.pieces.iter().map(|p| p.overhang_mm2).sum(),
        pieces: cut.pieces,
        connectors: cut.connectors,
        feasible: cut.feasible,
        evaluations: 2,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// The Pareto front of `points` on their full-mesh figures (fewest cuts first; the
/// least infeasible alone when none is feasible) and the index of the one a user gets.
fn choose_on_full(points: Vec<FrontPoint>, tolerance_mm2: f64) -> (Vec<FrontPoint>, usize) {
    let mut archive = Archive::default();
    for p in &points {
        archive.offer(&p.genome, p.fitness);
    }
    let kept = archive.front();
    let chosen = choose(&kept, tolerance_mm2)
        .and_then(|c| kept.iter().position(|s| s == c))
        .unwrap_or(0);
    let front = kept
        .iter()
        .filter_map(|s| {
            points
                .iter()
                .find(|p| p.genome == s.genome && p.fitness == s.fitness)
                .cloned()
        })
        .collect();
    (front, chosen)
}

impl DecomposeConfig {
    /// The objective the search scores with: the configured one, asking every joint to
    /// hold a connector when connectors are on.
    pub fn objective_config(&self) -> ObjectiveConfig {
        ObjectiveConfig {
            joint_radius_mm: self
                .connectors
                .enabled()
                .then(|| self.connectors.least_footprint_radius()),
            ..self.objective
        }
    }
}

impl Decomposition {
    /// The constraint it breaks, when it is not feasible: the largest piece against the
    /// build volume, else the smallest against the least piece allowed.
    pub fn infeasible(&self, config: &DecomposeConfig) -> Option<Infeasible> {
        if self.feasible {
            return None;
        }
        let size = |p: &Piece| p.placed.aabb().map_or(DVec3::ZERO, |b| b.size());
        if let Some(build) = config.objective.pose.build_volume {
            // In its pose a piece may still turn about the vertical to fit the bed.
            let fits = |s: DVec3| {
                let (lo, hi) = (s.x.min(s.y), s.x.max(s.y));
                let (blo, bhi) = (build.x.min(build.y), build.x.max(build.y));
                s.z <= build.z && (lo <= blo && hi <= bhi || (lo * lo + hi * hi).sqrt() <= bhi)
            };
            let largest = (0..self.pieces.len())
                .filter(|&i| !fits(size(&self.pieces[i])))
                .max_by(|&a, &b| {
                    let v = |i: usize| size(&self.pieces[i]).element_product();
                    v(a).total_cmp(&v(b))
                });
            if let Some(i) = largest {
                return Some(Infeasible::TooBig {
                    piece: i + 1,
                    size_mm: size(&self.pieces[i]).to_array(),
                    build_volume_mm: build.to_array(),
                });
            }
        }
        let min_share = config.objective.min_piece_fraction;
        let total = self.source.volume_mm3;
        let smallest = (0..self.pieces.len()).min_by(|&a, &b| {
            self.pieces[a]
                .volume_mm3
                .total_cmp(&self.pieces[b].volume_mm3)
        });
        if let Some(i) = smallest {
            let share = self.pieces[i].volume_mm3 / total;
            if total > 0.0 && share < min_share {
                return Some(Infeasible::TooSmall {
                    piece: i + 1,
                    share,
                    min_share,
                });
            }
        }
        Some(Infeasible::Other)
    }
}
