//! The whole job on one model: simplify, search, choose, cut the full mesh, pose and
//! place every piece. Files are written by [`crate::report`].

use std::time::Instant;

use glam::{DMat3, DMat4, DVec3};

use crate::label::{Label, LabelOptions, engrave_label};
use crate::mesh::{FaceOrigin, Mesh, Plane, simplify};
use crate::printability::{Pose, best_pose, place_on_bed};
use crate::search::{
    CutGenome, Objective, ObjectiveConfig, Outcome, Progress, SearchConfig, Solution, choose,
    cut_plane, search,
};

/// Share of the build volume the search on a simplified mesh keeps in reserve.
const SIMPLIFIED_FIT_MARGIN: f64 = 0.02;

/// Settings of a decomposition.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct DecomposeConfig {
    /// The search.
    pub search: SearchConfig,
    /// The objective (pose rule, build volume, minimum piece).
    pub objective: ObjectiveConfig,
    /// Fraction of the vertices the search's mesh keeps (1 = search the input as given).
    pub simplify: f64,
    /// A solution with fewer cuts is chosen when its overhang is within this fraction of
    /// the uncut model's best-pose overhang of the least on the front.
    pub overhang_tolerance: f64,
    /// Engrave each piece's number into one of its cut faces.
    pub label_pieces: bool,
    /// How numbers are engraved.
    pub label: LabelOptions,
}

impl Default for DecomposeConfig {
    fn default() -> Self {
        DecomposeConfig {
            search: SearchConfig::default(),
            objective: ObjectiveConfig::default(),
            simplify: 0.1,
            overhang_tolerance: 0.05,
            label_pieces: true,
            label: LabelOptions::default(),
        }
    }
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
    /// Whether simplification kept the mesh closed (or was not needed).
    pub simplified_closed: bool,
    /// Volume (mm³).
    pub volume_mm3: f64,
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
    /// The chosen solution as scored by the search (on the search mesh).
    pub chosen: Solution,
    /// Its index in `front`.
    pub chosen_index: usize,
    /// The pieces, cut from the full mesh.
    pub pieces: Vec<Piece>,
    /// Total overhang of the pieces (full mesh, mm²).
    pub overhang_mm2: f64,
    /// Whether the pieces cut from the full mesh keep every constraint (size, fit).
    pub feasible: bool,
    /// The Pareto front found by the search.
    pub front: Vec<Solution>,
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
pub fn decompose(
    model: &Mesh,
    config: &DecomposeConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<Decomposition, DecomposeError> {
    let start = Instant::now();
    let (objective, source) = prepare(model, config)?;
    let Outcome {
        mut front,
        evaluations,
    } = search(&objective, &config.search, progress);
    if front.is_empty() {
        // The uncut model is always a candidate, so the front always has a solution.
        front.push(Solution {
            genome: Vec::new(),
            fitness: objective.evaluate(&[]),
        });
    }
    let tolerance = config.overhang_tolerance * source.overhang_best_pose_mm2;
    let chosen_index = choose(&front, tolerance)
        .and_then(|c| front.iter().position(|s| s == c))
        .unwrap_or(0);
    let mut picked = (
        chosen_index,
        realise(model, &front[chosen_index].genome, config, source)?,
    );
    if !picked.1.feasible {
        // Cut from the full mesh the choice breaks a constraint the search mesh kept
        // (a piece a hair too big): take the least overhang that holds on the full mesh.
        let mut others: Vec<usize> = (0..front.len()).filter(|&i| i != chosen_index).collect();
        others.sort_by(|&a, &b| {
            front[a]
                .fitness
                .overhang_mm2
                .total_cmp(&front[b].fitness.overhang_mm2)
        });
        for index in others {
            let alt = realise(model, &front[index].genome, config, source)?;
            if alt.feasible {
                picked = (index, alt);
                break;
            }
        }
    }
    let (chosen_index, mut cut) = picked;
    if config.label_pieces {
        number_pieces(&mut cut.pieces, config);
    }
    Ok(Decomposition {
        source,
        cuts: cut.cuts,
        chosen: front[chosen_index].clone(),
        chosen_index,
        overhang_mm2: cut.pieces.iter().map(|p| p.overhang_mm2).sum(),
        pieces: cut.pieces,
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
    let (objective, source) = prepare(model, config)?;
    let chosen = Solution {
        genome: genome.clone(),
        fitness: objective.evaluate(genome),
    };
    let mut cut = realise(model, genome, config, source)?;
    if config.label_pieces {
        number_pieces(&mut cut.pieces, config);
    }
    Ok(Decomposition {
        source,
        cuts: cut.cuts,
        front: vec![chosen.clone()],
        chosen,
        chosen_index: 0,
        overhang_mm2: cut.pieces.iter().map(|p| p.overhang_mm2).sum(),
        pieces: cut.pieces,
        feasible: cut.feasible,
        evaluations: 1,
        wall_s: start.elapsed().as_secs_f64(),
    })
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

/// The search's objective and the facts about the model.
fn prepare(
    model: &Mesh,
    config: &DecomposeConfig,
) -> Result<(Objective, SourceFacts), DecomposeError> {
    let frame = frame_of(model);
    let volume = model.signed_volume();
    let search_mesh = if config.simplify < 1.0 {
        let s = simplify(model, config.simplify);
        (s.mesh, s.closed)
    } else {
        (model.clone(), true)
    };
    let pose = best_pose(model, &config.objective.pose)?;
    let source = SourceFacts {
        triangles: model.face_count(),
        search_triangles: search_mesh.0.face_count(),
        simplified_closed: search_mesh.1,
        volume_mm3: volume,
        overhang_as_given_mm2: crate::printability::overhang_area(
            model,
            DVec3::Z,
            &config.objective.pose.overhang,
        ),
        overhang_best_pose_mm2: pose.overhang_mm2,
    };
    // The simplified mesh is a little smaller than the original here and there, so a
    // piece that just fits in the search may not fit when cut from the full mesh:
    // the search plans with a slightly smaller printer.
    let mut search_objective = config.objective;
    if config.simplify < 1.0 {
        search_objective.pose.build_volume = config
            .objective
            .pose
            .build_volume
            .map(|b| b * (1.0 - SIMPLIFIED_FIT_MARGIN));
    }
    Ok((
        Objective::new(search_mesh.0, frame, volume, search_objective),
        source,
    ))
}

/// A genome applied to the full mesh: its effective cuts and its pieces, posed and
/// placed.
struct Cut {
    cuts: Vec<Plane>,
    pieces: Vec<Piece>,
    feasible: bool,
}

/// Cuts the full mesh by `genome` and poses and places every piece.
fn realise(
    model: &Mesh,
    genome: &CutGenome,
    config: &DecomposeConfig,
    source: SourceFacts,
) -> Result<Cut, DecomposeError> {
    let frame = frame_of(model);
    let objective = &config.objective;
    let full = Objective::new(model.clone(), frame, source.volume_mm3, *objective);
    let scored = full.score(genome)?;
    // Cap ids are genome positions; number the effective cuts 0, 1, … for people.
    let mut cut_number = vec![usize::MAX; genome.len()];
    let mut cuts = Vec::new();
    for (i, (gene, &effective)) in genome.iter().zip(&scored.effective).enumerate() {
        if effective {
            cut_number[i] = cuts.len();
            cuts.push(cut_plane(gene, &frame));
        }
    }
    let mates = mates(
        &scored.pieces.iter().map(|p| &p.mesh).collect::<Vec<_>>(),
        &cut_number,
    );
    let mut pieces = Vec::with_capacity(scored.pieces.len());
    for (i, mut p) in scored.pieces.into_iter().enumerate() {
        // From here on a cap's id is its cut's index in `cuts`.
        p.mesh.map_origins(|o| match o {
            FaceOrigin::Cap(g) => {
                FaceOrigin::Cap(cut_number.get(g as usize).map_or(u32::MAX, |&c| c as u32))
            }
            surface => surface,
        });
        let pose: Pose = match p.pose {
            Some(pose) => pose,
            None => best_pose(&p.mesh, &objective.pose)
                .map_err(|source| DecomposeError::PiecePose { piece: i, source })?,
        };
        let (rotation, translation) = place_on_bed(&p.mesh, &pose);
        let mut placed = p.mesh;
        placed.transform(rotation, translation);
        pieces.push(Piece {
            rests_on: resting_cut(&placed, objective.pose.overhang.bed_tolerance_mm),
            placed,
            to_model: inverse_rigid(rotation, translation),
            volume_mm3: p.volume_mm3,
            overhang_mm2: pose.overhang_mm2,
            up: pose.up,
            mates: mates[i].clone(),
            label: None,
            label_note: None,
        });
    }
    Ok(Cut {
        cuts,
        pieces,
        feasible: scored.fitness.is_feasible(),
    })
}

/// The cut whose face carries most of a placed piece's bed contact, if a cut face does.
fn resting_cut(placed: &Mesh, bed_tolerance_mm: f64) -> Option<usize> {
    let low = placed.aabb()?.min.z;
    let mut area: Vec<(FaceOrigin, f64)> = Vec::new();
    for f in 0..placed.face_count() {
        let c = placed.face_cross(f);
        let flat_down = c.z < 0.0 && c.z * c.z >= 0.999 * c.length_squared();
        if flat_down
            && placed
                .triangle(f)
                .iter()
                .all(|p| p.z - low <= bed_tolerance_mm)
        {
            let origin = placed.origins()[f];
            match area.iter_mut().find(|(o, _)| *o == origin) {
                Some(entry) => entry.1 += c.length(),
                None => area.push((origin, c.length())),
            }
        }
    }
    let (origin, _) = area.into_iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    match origin {
        FaceOrigin::Cap(c) => Some(c as usize),
        FaceOrigin::Surface => None,
    }
}

/// Engraves every piece's number into one of its cut faces and recounts what the
/// recesses change: volume, and overhang (a recess roof or a bridged bed recess).
fn number_pieces(pieces: &mut [Piece], config: &DecomposeConfig) {
    use rayon::prelude::*;
    let overhang = config.objective.pose.overhang;
    pieces.par_iter_mut().enumerate().for_each(|(i, piece)| {
        match engrave_label(
            &piece.placed,
            &(i + 1).to_string(),
            overhang.bed_tolerance_mm,
            &config.label,
        ) {
            Ok((mesh, label)) => {
                piece.volume_mm3 = mesh.signed_volume();
                piece.overhang_mm2 = crate::printability::overhang_area(&mesh, DVec3::Z, &overhang);
                piece.placed = mesh;
                piece.label = Some(label);
            }
            Err(why) => piece.label_note = Some(why.to_string()),
        }
    });
}

/// The box genes are decoded in: the full model's (a point at the origin for an empty
/// mesh, which then has nothing to cut).
fn frame_of(model: &Mesh) -> crate::mesh::Aabb {
    model.aabb().unwrap_or(crate::mesh::Aabb {
        min: DVec3::ZERO,
        max: DVec3::ZERO,
    })
}

/// `p ↦ Rᵀ (p − t)`, the inverse of `p ↦ R p + t`, as a 4×4 matrix.
fn inverse_rigid(rotation: DMat3, translation: DVec3) -> DMat4 {
    let rt = rotation.transpose();
    DMat4::from_cols(
        rt.x_axis.extend(0.0),
        rt.y_axis.extend(0.0),
        rt.z_axis.extend(0.0),
        (-(rt * translation)).extend(1.0),
    )
}

/// For each piece, the pieces it shares a cut face with and the cut's number.
///
/// Both sides of a cut get the same section vertices, bit for bit, so two pieces mate
/// across cut `c` when their `Cap(c)` faces share a vertex position.
fn mates(pieces: &[&Mesh], cut_number: &[usize]) -> Vec<Vec<(usize, usize)>> {
    use std::collections::HashMap;
    let mut owners: HashMap<(u32, [u64; 3]), Vec<usize>> = HashMap::new();
    for (i, m) in pieces.iter().enumerate() {
        for (f, origin) in m.faces().iter().zip(m.origins()) {
            let FaceOrigin::Cap(c) = *origin else {
                continue;
            };
            for &v in f {
                let p = m.vertices()[v as usize].to_array().map(f64::to_bits);
                let list = owners.entry((c, p)).or_default();
                if list.last() != Some(&i) {
                    list.push(i);
                }
            }
        }
    }
    let mut out: Vec<Vec<(usize, usize)>> = vec![Vec::new(); pieces.len()];
    for ((c, _), list) in owners {
        let Some(&cut) = cut_number.get(c as usize) else {
            continue;
        };
        for &a in &list {
            for &b in &list {
                if a != b && !out[a].contains(&(b, cut)) {
                    out[a].push((b, cut));
                }
            }
        }
    }
    for m in &mut out {
        m.sort_unstable();
    }
    out
}
