//! Memoised BSP cells: what the objective already knows about a cell of a tree.
//!
//! The meshes in a cell depend only on the path of planes (and sides) that leads to it
//! from the root, not on the rest of the genome. NSGA-II copies cuts bit for bit from
//! parents to children, so the same paths recur across a generation and across
//! generations. Three bounded caches, each keyed by an exact path (plane bits and
//! side, in order, compared in full, so a hit is the very result a fresh evaluation
//! gives):
//!
//! - cells: the meshes of a node, so a later cut below it need not re-split its
//!   ancestors (heavy: bounded by bytes);
//! - leaves: the score (volume, pose) of each piece of a leaf cell, and which splits
//!   on its path cut material, so a genome whose leaves are all known needs no mesh;
//! - pieces: the score of one piece, keyed by the piece's own path (the splits that
//!   cut it: plane bits, side, which component; those that left it whole skipped). A
//!   third of the splits a search makes cut no material in their cell, and a cut
//!   through one component of a cell leaves the others as they were: such a piece is
//!   known under a new cell path.
//!
//! CMA-ES samples every gene anew, so its candidates share no path and gain nothing
//! (it pays ~1 % for the bookkeeping).
//!
//! Cap faces inside the caches are tagged by depth along the path ([`depth_tag`]),
//! since the genome index of a plane differs between genomes that share the path;
//! [`Memo::leaves`], asked for meshes, retags them with the genome's indices. A
//! piece's score depends on its geometry alone, never on face origins, so scores need
//! no retagging.

use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

use quick_cache::Weighter;
use quick_cache::sync::Cache;
use rayon::prelude::*;

use crate::mesh::{FaceOrigin, Mesh, Plane, SplitError};
use crate::printability::Pose;

use super::bsp::{leaf_paths, split_cell};

/// Default byte budget of the cell meshes: 256 copies of the model's mesh, within
/// [`MIN_CELL_BYTES`] and [`MAX_CELL_BYTES`].
pub fn default_cell_bytes(mesh: &Mesh) -> u64 {
    (CELLS_PER_MODEL * mesh_bytes(mesh)).clamp(MIN_CELL_BYTES, MAX_CELL_BYTES)
}

/// Model-sized meshes the cells may hold. NSGA-II's working set is the current
/// population's trees, ~100 genomes of up to 13 cells each, together a few hundred
/// models' worth; on the paper's run (bunny_10pct, 50 × 50) 256 copies (57 MB) make
/// 3 % more splits than an unbounded memo, 150 copies (32 MiB) 3.3 %.
const CELLS_PER_MODEL: u64 = 256;
/// Below this the tables' own overhead dominates; small models get this much.
pub const MIN_CELL_BYTES: u64 = 32 << 20;
/// The cap for large models (a 1M-triangle model searched unsimplified holds a few of
/// its trees): what a shared 2-core machine running a few jobs can afford per job.
pub const MAX_CELL_BYTES: u64 = 256 << 20;
/// Byte budget of the leaf scores: ~0.5 kB a leaf, so some 60 000 leaves, far more
/// than a search revisits; small beside the cells.
const LEAF_BYTES: u64 = 32 << 20;
/// Byte budget of the piece scores: ~0.3 kB a piece.
const PIECE_BYTES: u64 = 16 << 20;
/// Rough per-entry overhead of a cache entry beyond its contents (Arc, key, slot).
const ENTRY_OVERHEAD: u64 = 96;

/// One step from a cell to its child: the cutting plane's exact bits and the side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct Step {
    plane: [u64; 6],
    positive: bool,
}

impl Step {
    fn new(plane: &Plane, positive: bool) -> Step {
        let (p, n) = (plane.point, plane.normal);
        Step {
            plane: [p.x, p.y, p.z, n.x, n.y, n.z].map(f64::to_bits),
            positive,
        }
    }
}

/// The path from the root to a cell.
type Path = Vec<Step>;

/// The tag cap faces of the split at `depth` along a path carry inside the caches.
///
/// Counted down from `u32::MAX` so that no genome index (and no tag a fresh evaluation
/// writes) is ever one of them, and a missed retag shows as nonsense, not a wrong cut.
pub(crate) fn depth_tag(depth: usize) -> u32 {
    u32::MAX - depth as u32
}

/// One split that cut a piece's ancestor: the plane's bits, the side, and which of
/// the resulting components on that side it was.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct PieceStep {
    plane: [u64; 6],
    positive: bool,
    component: u32,
}

/// The splits a piece came from, in order; its geometry depends on nothing else (the
/// depth tags of its caps aside, which scores ignore).
type PieceKey = Vec<PieceStep>;

/// A cell's meshes (caps tagged by depth) with their piece keys and, for each step of
/// its path, whether that split cut material.
struct Cell {
    meshes: Vec<Mesh>,
    keys: Vec<PieceKey>,
    cuts: Vec<bool>,
    /// Whether each mesh is one connected piece (see `split_cell`).
    connected: bool,
}

/// A leaf of one evaluation: known to the memo, or to be scored from its cell.
enum Slot {
    Known(Arc<Leaf>),
    Fresh(Path, Arc<Cell>),
}

/// The score of one piece: what the objective adds up.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PieceScore {
    /// Its volume (mm³).
    pub volume_mm3: f64,
    /// Its best pose, or `None` if it has none.
    pub pose: Option<Pose>,
    /// How far its joints fall short of holding a connector.
    pub joint_shortfall: f64,
}

/// What a leaf cell contributes to a score.
#[derive(Debug, PartialEq)]
pub(crate) struct Leaf {
    /// For each step of its path, whether that split cut material.
    pub cuts: Vec<bool>,
    /// Its pieces, in order.
    pub pieces: Vec<PieceScore>,
}

fn mesh_bytes(m: &Mesh) -> u64 {
    use std::mem::size_of_val;
    (size_of_val(m.vertices()) + size_of_val(m.faces()) + size_of_val(m.origins())) as u64
}

fn path_bytes(path: &Path) -> u64 {
    (std::mem::size_of_val(path.as_slice())) as u64
}

#[derive(Clone)]
struct CellWeight;

impl Weighter<Path, Arc<Cell>> for CellWeight {
    fn weight(&self, path: &Path, cell: &Arc<Cell>) -> u64 {
        ENTRY_OVERHEAD
            + path_bytes(path)
            + cell.cuts.len() as u64
            + cell.meshes.iter().map(mesh_bytes).sum::<u64>()
            + cell
                .keys
                .iter()
                .map(|k| std::mem::size_of_val(k.as_slice()) as u64)
                .sum::<u64>()
    }
}

#[derive(Clone)]
struct PieceWeight;

impl Weighter<PieceKey, PieceScore> for PieceWeight {
    fn weight(&self, key: &PieceKey, _: &PieceScore) -> u64 {
        ENTRY_OVERHEAD
            + (std::mem::size_of_val(key.as_slice()) + std::mem::size_of::<PieceScore>()) as u64
    }
}

#[derive(Clone)]
struct LeafWeight;

impl Weighter<Path, Arc<Leaf>> for LeafWeight {
    fn weight(&self, path: &Path, leaf: &Arc<Leaf>) -> u64 {
        ENTRY_OVERHEAD
            + path_bytes(path)
            + leaf.cuts.len() as u64
            + (leaf.pieces.len() * std::mem::size_of::<PieceScore>()) as u64
    }
}

/// How much work the memo saved: counts since the objective was made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct MemoStats {
    /// Genomes asked for in batches.
    pub genomes: u64,
    /// Of them, repeats of an earlier genome of the same batch, evaluated once.
    pub duplicates: u64,
    /// Cell splits a fresh evaluation of the evaluated genomes makes (one per cut).
    pub splits_needed: u64,
    /// Cell splits made.
    pub splits_done: u64,
    /// Leaf cells whose pieces a fresh evaluation scores.
    pub leaves_needed: u64,
    /// Leaf cells scored (not found in the memo).
    pub leaves_scored: u64,
    /// Pieces of those leaves.
    pub pieces_needed: u64,
    /// Of them, pieces scored (their geometry not met before): best-pose searches run.
    pub pieces_scored: u64,
    /// Cells whose meshes the memo holds now.
    pub cells: u64,
    /// Bytes they weigh (as the budget counts them).
    pub cell_bytes: u64,
}

#[derive(Default)]
struct Counters {
    genomes: AtomicU64,
    duplicates: AtomicU64,
    splits_needed: AtomicU64,
    splits_done: AtomicU64,
    leaves_needed: AtomicU64,
    leaves_scored: AtomicU64,
    pieces_needed: AtomicU64,
    pieces_scored: AtomicU64,
}

/// The two caches and their counters; shared by every thread evaluating one objective.
pub(crate) struct Memo {
    cells: Cache<Path, Arc<Cell>, CellWeight>,
    leaves: Cache<Path, Arc<Leaf>, LeafWeight>,
    pieces: Cache<PieceKey, PieceScore, PieceWeight>,
    counters: Counters,
}

impl std::fmt::Debug for Memo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Memo")
            .field("cells", &self.cells.len())
            .field("cell_bytes", &self.cells.weight())
            .field("leaves", &self.leaves.len())
            .field("stats", &self.stats())
            .finish()
    }
}

/// What one evaluation looks up: the model and how to split and score.
pub(crate) struct Job<'a, S> {
    /// The model at the root.
    pub mesh: &'a Mesh,
    /// The genome's planes, in insertion order.
    pub planes: &'a [Plane],
    /// Snapping distance of the split.
    pub snap: f64,
    /// The model's bounding-box diagonal (specks are relative to it).
    pub diagonal: f64,
    /// Whether the model is one connected piece.
    pub connected: bool,
    /// Scores one piece.
    pub score: S,
}

/// A genome's leaves as the memo returns them.
pub(crate) struct Leaves {
    /// Each leaf, left to right.
    pub leaves: Vec<Arc<Leaf>>,
    /// For each cut of the genome, whether it cut material.
    pub effective: Vec<bool>,
    /// Each leaf's pieces, caps tagged by genome index (only when asked for).
    pub meshes: Option<Vec<Vec<Mesh>>>,
}

impl Memo {
    /// Empty caches holding at most `cell_bytes` of meshes.
    pub fn new(cell_bytes: u64) -> Memo {
        // The estimate only sizes the tables up front; they grow as needed.
        Memo {
            cells: Cache::with_weighter(1024, cell_bytes, CellWeight),
            leaves: Cache::with_weighter(4096, LEAF_BYTES, LeafWeight),
            pieces: Cache::with_weighter(4096, PIECE_BYTES, PieceWeight),
            counters: Counters::default(),
        }
    }

    /// The counts so far.
    pub fn stats(&self) -> MemoStats {
        let c = &self.counters;
        MemoStats {
            genomes: c.genomes.load(Relaxed),
            duplicates: c.duplicates.load(Relaxed),
            splits_needed: c.splits_needed.load(Relaxed),
            splits_done: c.splits_done.load(Relaxed),
            leaves_needed: c.leaves_needed.load(Relaxed),
            leaves_scored: c.leaves_scored.load(Relaxed),
            pieces_needed: c.pieces_needed.load(Relaxed),
            pieces_scored: c.pieces_scored.load(Relaxed),
            cells: self.cells.len() as u64,
            cell_bytes: self.cells.weight(),
        }
    }

    /// Counts a batch of `genomes` of which `duplicates` repeat an earlier one.
    pub fn count_batch(&self, genomes: usize, duplicates: usize) {
        self.counters.genomes.fetch_add(genomes as u64, Relaxed);
        self.counters
            .duplicates
            .fetch_add(duplicates as u64, Relaxed);
    }

    /// The leaves of `job`'s tree, from the memo where known, computed (and
    /// remembered) where not; with their meshes when `with_meshes`.
    pub fn leaves<S>(&self, job: &Job<'_, S>, with_meshes: bool) -> Result<Leaves, SplitError>
    where
        S: Fn(&Mesh) -> PieceScore + Sync,
    {
        let paths = leaf_paths(job.planes);
        self.counters
            .splits_needed
            .fetch_add(job.planes.len() as u64, Relaxed);
        self.counters
            .leaves_needed
            .fetch_add(paths.len() as u64, Relaxed);
        // Cells made or fetched in this evaluation: a cell shared by two leaves is split
        // once, however small the cache.
        let mut local: HashMap<Path, Arc<Cell>> = HashMap::new();
        let mut meshes = with_meshes.then(Vec::new);
        // First the cells, in order (a cell's split needs its parent's); the leaves met
        // before are taken as they are.
        let mut slots = Vec::with_capacity(paths.len());
        for indexed in &paths {
            let path: Path = indexed
                .iter()
                .map(|&(i, positive)| Step::new(&job.planes[i], positive))
                .collect();
            let known = self.leaves.get(&path);
            let slot = match (known, with_meshes) {
                (Some(leaf), false) => Slot::Known(leaf),
                (known, _) => {
                    let cell = self.cell(job, indexed, &path, &mut local)?;
                    if let Some(out) = &mut meshes {
                        out.push(retagged(&cell.meshes, indexed));
                    }
                    match known {
                        Some(leaf) => Slot::Known(leaf),
                        None => Slot::Fresh(path, cell),
                    }
                }
            };
            slots.push(slot);
        }
        // Then every new piece's score at once: scored leaf by leaf, the two halves of
        // a one-cut genome ran one after the other, and a generation of a few genomes
        // left a thread idle while the other finished its last.
        let scores: Vec<Vec<PieceScore>> = slots
            .par_iter()
            .map(|slot| match slot {
                Slot::Known(_) => Vec::new(),
                Slot::Fresh(_, cell) => cell
                    .meshes
                    .par_iter()
                    .zip(&cell.keys)
                    .map(|(m, key)| self.piece(key, m, &job.score))
                    .collect(),
            })
            .collect();
        let mut effective = vec![false; job.planes.len()];
        let mut leaves = Vec::with_capacity(paths.len());
        for ((slot, pieces), indexed) in slots.into_iter().zip(scores).zip(&paths) {
            let leaf = match slot {
                Slot::Known(leaf) => leaf,
                Slot::Fresh(path, cell) => {
                    self.counters.leaves_scored.fetch_add(1, Relaxed);
                    let leaf = Arc::new(Leaf {
                        cuts: cell.cuts.clone(),
                        pieces,
                    });
                    self.leaves.insert(path, leaf.clone());
                    leaf
                }
            };
            for (&(i, _), &cut) in indexed.iter().zip(&leaf.cuts) {
                effective[i] = cut;
            }
            leaves.push(leaf);
        }
        Ok(Leaves {
            leaves,
            effective,
            meshes,
        })
    }

    /// The score of `mesh`, from the memo if the piece with its key was scored.
    fn piece(
        &self,
        key: &PieceKey,
        mesh: &Mesh,
        score: impl Fn(&Mesh) -> PieceScore,
    ) -> PieceScore {
        self.counters.pieces_needed.fetch_add(1, Relaxed);
        if let Some(known) = self.pieces.get(key) {
            return known;
        }
        self.counters.pieces_scored.fetch_add(1, Relaxed);
        let fresh = score(mesh);
        self.pieces.insert(key.clone(), fresh.clone());
        fresh
    }

    /// The cell at `path` (`indexed`: the same path as genome plane indices).
    fn cell<S>(
        &self,
        job: &Job<'_, S>,
        indexed: &[(usize, bool)],
        path: &[Step],
        local: &mut HashMap<Path, Arc<Cell>>,
    ) -> Result<Arc<Cell>, SplitError> {
        let Some((&(plane, positive), parent_indexed)) = indexed.split_last() else {
            // The root is the model itself; it is never stored.
            return Ok(Arc::new(Cell {
                meshes: vec![job.mesh.clone()],
                keys: vec![Vec::new()],
                cuts: Vec::new(),
                connected: job.connected,
            }));
        };
        if let Some(cell) = local.get(path) {
            return Ok(cell.clone());
        }
        if let Some(cell) = self.cells.get(path) {
            local.insert(path.to_vec(), cell.clone());
            return Ok(cell);
        }
        let parent_path = &path[..path.len() - 1];
        let root_key = [Vec::new()];
        let (parent_meshes, parent_keys, parent_cuts): (&[Mesh], &[PieceKey], &[bool]);
        let parent_connected;
        let parent;
        if parent_path.is_empty() {
            // Split the model in place rather than copying it into a root cell.
            (parent_meshes, parent_keys, parent_cuts) =
                (std::slice::from_ref(job.mesh), &root_key, &[]);
            parent_connected = job.connected;
        } else {
            parent = self.cell(job, parent_indexed, parent_path, local)?;
            (parent_meshes, parent_keys, parent_cuts) =
                (&parent.meshes, &parent.keys, &parent.cuts);
            parent_connected = parent.connected;
        }
        let depth = parent_path.len();
        let bits = path[depth].plane;
        let mut sides: [(Vec<Mesh>, Vec<PieceKey>); 2] = Default::default();
        let mut cut_material = false;
        let mut connected = [true; 2];
        // Mesh by mesh, in order, as `split_cell` goes through a cell: the same pieces
        // in the same order, each with the key of the splits it came from.
        for (mesh, key) in parent_meshes.iter().zip(parent_keys) {
            let split = split_cell(
                [Cow::Borrowed(mesh)],
                parent_connected,
                &job.planes[plane],
                depth_tag(depth),
                job.snap,
                job.diagonal,
            )?;
            let cut = split.cut;
            cut_material |= cut;
            connected[0] &= split.connected[0];
            connected[1] &= split.connected[1];
            for (side, meshes) in split.sides.into_iter().enumerate() {
                let (out, keys) = &mut sides[side];
                for (component, m) in meshes.into_iter().enumerate() {
                    let mut k = key.clone();
                    if cut {
                        k.push(PieceStep {
                            plane: bits,
                            positive: side == 1,
                            component: component as u32,
                        });
                    }
                    out.push(m);
                    keys.push(k);
                }
            }
        }
        self.counters.splits_done.fetch_add(1, Relaxed);
        let mut cuts = parent_cuts.to_vec();
        cuts.push(cut_material);
        let mut child = |(meshes, keys): (Vec<Mesh>, Vec<PieceKey>), positive: bool| {
            let mut path = parent_path.to_vec();
            path.push(Step {
                positive,
                plane: bits,
            });
            let cell = Arc::new(Cell {
                meshes,
                keys,
                cuts: cuts.clone(),
                connected: connected[usize::from(positive)],
            });
            self.cells.insert(path.clone(), cell.clone());
            local.insert(path, cell.clone());
            cell
        };
        let [neg, pos] = sides;
        let (neg, pos) = (child(neg, false), child(pos, true));
        Ok(if positive { pos } else { neg })
    }
}

/// Copies of `meshes` with the depth tags of their caps replaced by the genome indices
/// of the planes along `indexed`.
fn retagged(meshes: &[Mesh], indexed: &[(usize, bool)]) -> Vec<Mesh> {
    meshes
        .iter()
        .map(|m| {
            let mut m = m.clone();
            m.map_origins(|o| match o {
                FaceOrigin::Cap(t) => {
                    let depth = (u32::MAX - t) as usize;
                    FaceOrigin::Cap(indexed.get(depth).map_or(t, |&(i, _)| i as u32))
                }
                FaceOrigin::Surface | FaceOrigin::Hole(_) => o,
            });
            m
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    use crate::mesh::Aabb;
    use crate::search::genome::cut_genes;
    use crate::search::{
        Method, Objective, ObjectiveConfig, Outcome, Scored, SearchConfig, search,
    };
    use crate::test_meshes::load;

    fn objective(mesh: &Mesh) -> Objective {
        let frame = mesh.aabb().unwrap();
        Objective::new(
            mesh.clone(),
            frame,
            mesh.signed_volume(),
            ObjectiveConfig::default(),
        )
    }

    fn run(objective: &Objective, config: &SearchConfig, threads: usize) -> Outcome {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| search(objective, config, &mut |_| {}))
    }

    /// Debug text shows every bit of a float that matters (and tells -0 from 0), so
    /// equal text is equal results.
    fn same_outcome(a: &Outcome, b: &Outcome) {
        assert_eq!(a.evaluations, b.evaluations);
        assert_eq!(format!("{:?}", a.front), format!("{:?}", b.front));
    }

    fn same_scored(a: &Scored, b: &Scored) {
        assert_eq!(format!("{:?}", a.fitness), format!("{:?}", b.fitness));
        assert_eq!(a.effective, b.effective);
        assert_eq!(a.pieces.len(), b.pieces.len());
        for (p, q) in a.pieces.iter().zip(&b.pieces) {
            assert!(p.mesh == q.mesh, "meshes differ (origins included)");
            assert_eq!(p.volume_mm3.to_bits(), q.volume_mm3.to_bits());
            assert_eq!(format!("{:?}", p.pose), format!("{:?}", q.pose));
        }
    }

    #[test]
    fn moga_fronts_are_the_same_with_and_without_the_memo_on_any_thread_count() {
        let Some(mesh) = load("decimated/bunny_10pct.stl") else {
            return;
        };
        let config = SearchConfig {
            method: Method::Moga,
            seed: 3,
            max_cuts: 4,
            population: 12,
            generations: 20,
            ..SearchConfig::default()
        };
        let fresh = run(&objective(&mesh).with_memo(None), &config, 1);
        let memoised = objective(&mesh);
        same_outcome(&fresh, &run(&memoised, &config, 1));
        same_outcome(&fresh, &run(&objective(&mesh), &config, 2));
        // And it did reuse: copied parents, shared cells and known leaves.
        let stats = memoised.memo_stats().unwrap();
        assert!(stats.duplicates > 0, "{stats:?}");
        assert!(
            stats.splits_done * 20 < stats.splits_needed * 17,
            "{stats:?}"
        );
        assert!(
            stats.leaves_scored * 20 < stats.leaves_needed * 17,
            "{stats:?}"
        );
        assert!(stats.pieces_scored < stats.pieces_needed, "{stats:?}");
    }

    #[test]
    fn cmaes_fronts_are_the_same_with_and_without_the_memo_on_any_thread_count() {
        // Searched simplified, as `cleave decompose` does by default.
        let Some(mesh) = load("decimated/bunny_10pct.stl") else {
            return;
        };
        let mesh = crate::mesh::simplify(&mesh, 0.1).mesh;
        let config = SearchConfig {
            method: Method::Cmaes,
            seed: 5,
            max_cuts: 2,
            ..SearchConfig::default()
        };
        let fresh = run(&objective(&mesh).with_memo(None), &config, 1);
        let memoised = objective(&mesh);
        same_outcome(&fresh, &run(&memoised, &config, 2));
        same_outcome(&fresh, &run(&objective(&mesh), &config, 1));
        let stats = memoised.memo_stats().unwrap();
        assert!(stats.splits_done < stats.splits_needed, "{stats:?}");
    }

    #[test]
    fn a_hit_returns_exactly_what_a_fresh_evaluation_returns() {
        let Some(mesh) = load("decimated/bunny_10pct.stl") else {
            return;
        };
        let frame: Aabb = mesh.aabb().unwrap();
        let at = |f: [f64; 3]| frame.min + frame.size() * DVec3::from(f);
        let mid_x = cut_genes(at([0.5, 0.5, 0.5]), DVec3::X, &frame);
        let right = cut_genes(at([0.75, 0.5, 0.5]), DVec3::new(0.2, 0.3, 1.0), &frame);
        let left = cut_genes(at([0.25, 0.5, 0.6]), DVec3::Y, &frame);
        let below = cut_genes(at([0.8, 0.4, 0.3]), DVec3::Z, &frame);
        // The second genome reaches the first one's right-hand cells with the cut at
        // another index, so its caps are tagged anew; the third repeats the first.
        let genomes = [
            vec![mid_x, right],
            vec![mid_x, left, right],
            vec![mid_x, right],
            vec![mid_x, right, below],
            vec![],
        ];
        let fresh = objective(&mesh).with_memo(None);
        let memoised = objective(&mesh);
        for (round, mode) in ["cold", "warm"].iter().enumerate() {
            for g in &genomes {
                let want = fresh.score(g).unwrap();
                same_scored(&want, &memoised.score(g).unwrap());
                let f = memoised.evaluate(g);
                assert_eq!(format!("{f:?}"), format!("{:?}", want.fitness), "{mode}");
                assert!(want.pieces.len() > g.len() || round > 0 || g.is_empty());
            }
        }
        let stats = memoised.memo_stats().unwrap();
        assert!(stats.splits_done * 2 < stats.splits_needed, "{stats:?}");
    }

    #[test]
    fn a_model_in_two_pieces_keeps_them_apart_in_the_memo_too() {
        // Two bars 10 mm apart: a cut across one leaves the other beside its half.
        let bar = |x: f64| crate::mesh::cuboid(DVec3::new(x, 0., 0.), DVec3::new(x + 5., 5., 40.));
        let mesh = crate::mesh::merged(bar(0.0), bar(15.0));
        let frame: Aabb = mesh.aabb().unwrap();
        let at = |p: [f64; 3]| frame.min + frame.size() * DVec3::from(p);
        let across_both = cut_genes(at([0.5, 0.5, 0.5]), DVec3::Z, &frame);
        let across_one = cut_genes(at([0.1, 0.5, 0.5]), DVec3::X, &frame);
        // Level with the top: it touches the bars and splits nothing.
        let beyond = cut_genes(at([0.5, 0.5, 1.0]), DVec3::Z, &frame);
        let fresh = objective(&mesh).with_memo(None);
        let memoised = objective(&mesh);
        for (g, pieces) in [
            (vec![across_one], 3),
            (vec![beyond, across_one], 3),
            (vec![across_both, across_one], 5),
        ] {
            let want = fresh.score(&g).unwrap();
            assert_eq!(want.pieces.len(), pieces, "{g:?}");
            same_scored(&want, &memoised.score(&g).unwrap());
        }
    }

    #[test]
    fn the_cells_stay_within_their_budget_and_eviction_changes_nothing() {
        let Some(mesh) = load("decimated/bunny_10pct.stl") else {
            return;
        };
        let config = SearchConfig {
            method: Method::Moga,
            seed: 4,
            max_cuts: 5,
            population: 16,
            generations: 4,
            ..SearchConfig::default()
        };
        let budget = 2 << 20;
        let small = objective(&mesh).with_memo(Some(budget));
        let fresh = run(&objective(&mesh).with_memo(None), &config, 1);
        same_outcome(&fresh, &run(&small, &config, 2));
        let stats = small.memo_stats().unwrap();
        assert!(stats.cell_bytes <= budget, "{stats:?}");
        // The budget was the limit: far more was split than it holds.
        assert!(stats.splits_done * 100_000 > budget, "{stats:?}");
    }

    /// The figures of the report: `cargo test --release --lib memo_figures -- --ignored
    /// --nocapture` (the paper's MOGA run on bunny_10pct, searched as given; the
    /// variables below choose others).
    #[test]
    #[ignore = "measurement, not a check"]
    fn memo_figures() {
        let var = |name: &str, default: &str| std::env::var(name).unwrap_or(default.into());
        let Some(mesh) = load(&var("MEMO_MODEL", "decimated/bunny_10pct.stl")) else {
            return;
        };
        let simplify: f64 = var("MEMO_SIMPLIFY", "1").parse().unwrap();
        let mesh = if simplify < 1.0 {
            crate::mesh::simplify(&mesh, simplify).mesh
        } else {
            mesh
        };
        // MEMO_FIGURES="moga" or "moga cmaes", MEMO_BYTES="0 268435456" (0: no memo).
        let methods = var("MEMO_FIGURES", "moga");
        let budgets = var("MEMO_BYTES", "0 1");
        for method in methods.split_whitespace() {
            let method = if method == "cmaes" {
                Method::Cmaes
            } else {
                Method::Moga
            };
            let config = SearchConfig {
                method,
                ..SearchConfig::default()
            };
            for bytes in budgets.split_whitespace() {
                // 0: no memo; 1: the default budget.
                let o = match bytes.parse::<u64>().unwrap() {
                    0 => objective(&mesh).with_memo(None),
                    1 => objective(&mesh),
                    b => objective(&mesh).with_memo(Some(b)),
                };
                let start = std::time::Instant::now();
                let outcome = run(&o, &config, 2);
                let s = start.elapsed().as_secs_f64();
                eprintln!(
                    "{method:?} memo {bytes}: {} evaluations in {s:.2} s, {:?}",
                    outcome.evaluations,
                    o.memo_stats()
                );
            }
        }
    }
}
