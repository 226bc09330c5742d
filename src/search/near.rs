//! Scoring a batch of one-cut genomes whose planes lie close together, as a polish
//! asks every generation: the faces that no plane of the batch comes near are the same
//! on every candidate's pieces, so they are prepared once for the batch (their overhang
//! evaluator, their hull's corners, their volume, their connectivity) and each
//! candidate cuts and scores only the band of faces between the planes.
//!
//! On the full bunny, a polish's candidates split 69,664 faces, of which the band
//! holds 3–16 %; scored whole, the chosen solution's polish took 1.4 s of a 5 s run,
//! through the band 0.65 s, and with each side's hull grown by the candidates' points
//! (`HullSeed`) rather than built again from its corners for each, about 0.5 s.
//!
//! The figures agree with [`Objective::evaluate`] up to rounding, not bit for bit (the
//! areas are added part by part, the hull is built from other points). A candidate
//! whose pieces this cannot tell from its parts (a side in several components, a cut
//! that misses or cannot be capped) is scored from scratch.
//!
//! Only the polishes use it. The search's one-cut CMA-ES runs would gain as much, but
//! their course hangs on near ties (a restart's stall count, the budget left for the
//! next): with them scored through bands, the full horse's seed 2 ran out of budget
//! before the restart that finds its narrow 26.8 mm² cut, and chose 49.5 mm².

use glam::DVec3;
use rayon::prelude::*;

use crate::connectors::joint_shortfall;
use crate::mesh::{FaceOrigin, Mesh, Plane, Sets, TrackedHalf, split_tracked};
use crate::printability::{HullSeed, OverhangEvaluator, Parts, best_pose_on};

use super::fitness::Fitness;
use super::front::{Archive, Solution};
use super::genome::{CutGenome, cut_plane};
use super::memo::PieceScore;
use super::objective::{Objective, evaluate_all};

/// A batch whose band holds more than this share of the faces is scored from scratch:
/// preparing the rest would save little.
const MAX_BAND_SHARE: f64 = 0.5;

/// Scores `genomes` as [`evaluate_all`] does (in input order, the same on any number
/// of threads), through a shared band when they are all one cut and close together.
pub(crate) fn evaluate_near(objective: &Objective, genomes: &[CutGenome]) -> Vec<Fitness> {
    match Band::new(objective, genomes) {
        Some(band) => genomes
            .par_iter()
            .map(|g| band.evaluate(objective, g))
            .collect(),
        None => evaluate_all(objective, genomes),
    }
}

/// `front` scored afresh: what a search that scored through bands found, with the
/// figures a fresh evaluation gives (the same genomes, kept as an archive keeps them).
pub(crate) fn rescored(objective: &Objective, front: Vec<Solution>) -> Vec<Solution> {
    let genomes: Vec<CutGenome> = front.into_iter().map(|s| s.genome).collect();
    let mut archive = Archive::default();
    for (g, f) in genomes.iter().zip(evaluate_all(objective, &genomes)) {
        archive.offer(g, f);
    }
    archive.front()
}

const NEG: u8 = 0;
const POS: u8 = 1;
const BAND: u8 = 2;
const NONE: u32 = u32::MAX;

/// A batch's faces: the band between its planes, and what lies wholly on each side.
struct Band {
    /// The faces some plane of the batch comes within the snap distance of, or splits.
    mesh: Mesh,
    /// For each vertex of `mesh`, its index in the objective's mesh.
    sources: Vec<u32>,
    /// What lies beyond every plane on the negative and the positive side.
    sides: [Side; 2],
    /// Where volumes and moments are taken from.
    origin: DVec3,
    /// A piece of less volume than this is no solid (see `centre_of_mass` in the pose).
    least_volume: f64,
}

/// The faces of one side that every plane of the batch leaves wholly on that side.
struct Side {
    overhang: OverhangEvaluator,
    /// Their hull, grown by each candidate's part of the band.
    hull: HullSeed,
    /// Six times their signed volume, and its first moment, about the band's origin.
    six_volume: f64,
    moment: DVec3,
    /// Per vertex of the objective's mesh: its component among these faces, or `NONE`
    /// for a vertex that none of them holds.
    component: Vec<u32>,
    components: u32,
}

impl Band {
    fn new(objective: &Objective, genomes: &[CutGenome]) -> Option<Band> {
        if genomes.len() < 2 || genomes.iter().any(|g| g.len() != 1) {
            return None;
        }
        let planes: Vec<Plane> = genomes
            .iter()
            .map(|g| cut_plane(&g[0], objective.frame()))
            .collect();
        let mesh = objective.mesh();
        let snap = objective.snap();
        // The classes `split` gives, for every plane at once: a vertex beyond the snap
        // distance of every plane, on the same side of each, is on that side for all.
        let class: Vec<u8> = mesh
            .vertices()
            .iter()
            .map(|&v| {
                let (mut neg, mut pos) = (true, true);
                for p in &planes {
                    let d = p.signed_distance(v);
                    neg &= d < -snap;
                    pos &= d > snap;
                }
                match (neg, pos) {
                    (true, _) => NEG,
                    (_, true) => POS,
                    _ => BAND,
                }
            })
            .collect();
        let mut faces: [Vec<usize>; 3] = Default::default();
        for (f, tri) in mesh.faces().iter().enumerate() {
            let c = tri.map(|v| class[v as usize]);
            let k = if c[0] != BAND && c[0] == c[1] && c[1] == c[2] {
                c[0]
            } else {
                BAND
            };
            faces[k as usize].push(f);
        }
        let [neg, pos, band] = faces;
        if band.len() as f64 > MAX_BAND_SHARE * mesh.face_count() as f64 {
            return None;
        }
        // A vertex of the band's faces may be enclosed in the whole mesh and yet be a
        // corner of a side's hull once the band's faces are cut: only the band's own
        // split can tell, so the sides keep no mark on the vertices they share with it.
        let mut shared = vec![false; mesh.vertices().len()];
        for &f in &band {
            for v in mesh.faces()[f] {
                shared[v as usize] = true;
            }
        }
        let origin = objective.frame().center();
        let opts = &objective.config().pose.overhang;
        // Each side's hull is grown by points between it and the planes.
        let toward = planes[0].normal;
        let side = |faces: &[usize], toward| Side::new(mesh, faces, &shared, origin, opts, toward);
        let (neg, pos) = rayon::join(|| side(&neg, toward), || side(&pos, -toward));
        let (band_mesh, sources) = submesh(mesh, &band, &[]);
        Some(Band {
            mesh: band_mesh,
            sources,
            sides: [neg, pos],
            origin,
            least_volume: 1e-12 * objective.frame().diagonal().powi(3),
        })
    }

    /// The score of one-cut `genome`, from the band where its pieces allow.
    fn evaluate(&self, objective: &Objective, genome: &CutGenome) -> Fitness {
        match self.pieces(objective, genome) {
            Some(pieces) => objective.fitness(
                pieces
                    .iter()
                    .map(|s| (s.volume_mm3, s.pose.as_ref(), s.joint_shortfall)),
                &[true],
            ),
            None => objective.evaluate(genome),
        }
    }

    /// The scores of the negative and the positive piece, when each side is one solid.
    fn pieces(&self, objective: &Objective, genome: &CutGenome) -> Option<[PieceScore; 2]> {
        let plane = cut_plane(&genome[0], objective.frame());
        let [neg, pos] = split_tracked(&self.mesh, &plane, 0, objective.snap()).ok()??;
        // Both at once: a polish's generation is eight candidates on two threads, and
        // the thread that finishes its last candidate first would otherwise wait idle.
        let (neg, pos) = rayon::join(
            || self.piece(objective, &self.sides[0], neg),
            || self.piece(objective, &self.sides[1], pos),
        );
        Some([neg?, pos?])
    }

    /// The score of `side`'s faces joined by `half` (its part of the band, cut and
    /// capped, with its vertices' sources in the band), when they make one solid.
    fn piece(
        &self,
        objective: &Objective,
        side: &Side,
        (half, sources): TrackedHalf,
    ) -> Option<PieceScore> {
        // The vertex of the objective's mesh each of the half's vertices is, if any.
        let original = |j: usize| match sources[j] {
            NONE => NONE,
            b => self.sources[b as usize],
        };
        // Connectivity: the side's components, then the half's vertices that the side
        // does not hold.
        let c = side.components;
        let node = |j: usize| match original(j) {
            NONE => c + j as u32,
            v => match side.component[v as usize] {
                NONE => c + j as u32,
                l => l,
            },
        };
        let mut sets = Sets::new(c as usize + half.vertices().len());
        for f in half.faces() {
            let [a, b, d] = f.map(|v| node(v as usize));
            sets.join(a, b);
            sets.join(a, d);
        }
        let first = sets.root(0);
        let one = (0..c).all(|l| sets.root(l) == first)
            && (0..half.vertices().len()).all(|j| sets.root(node(j)) == first);
        if !one {
            return None;
        }

        let (mut six_volume, mut moment) = (side.six_volume, side.moment);
        add_mass(&half, self.origin, &mut six_volume, &mut moment);
        let volume_mm3 = six_volume / 6.0;
        if volume_mm3.abs() <= self.least_volume {
            return None;
        }
        let centre = self.origin + moment / (4.0 * six_volume);

        let enclosed = half.enclosed_vertices();
        let points: Vec<DVec3> = half
            .vertices()
            .iter()
            .enumerate()
            .filter(|&(j, _)| !enclosed.is_some_and(|e| e[j]))
            .filter(|&(j, _)| {
                let v = original(j);
                v == NONE || side.component[v as usize] == NONE
            })
            .map(|(_, &p)| p)
            .collect();
        let opts = &objective.config().pose;
        let own = OverhangEvaluator::new(&half, &opts.overhang);
        let pose = side.hull.grown_facets(&points).ok().and_then(|hull| {
            best_pose_on(&Parts(&[&side.overhang, &own]), &hull, centre, opts).ok()
        });
        Some(PieceScore {
            volume_mm3,
            pose,
            joint_shortfall: objective
                .config()
                .joint_radius_mm
                .map_or(0.0, |r| joint_shortfall(&half, r)),
        })
    }
}

impl Side {
    fn new(
        mesh: &Mesh,
        faces: &[usize],
        shared: &[bool],
        origin: DVec3,
        opts: &crate::printability::OverhangOptions,
        toward: DVec3,
    ) -> Side {
        let (part, sources) = submesh(mesh, faces, shared);
        let overhang = OverhangEvaluator::new(&part, opts);
        let hull = HullSeed::new(overhang.hull_points(), toward);
        let (mut six_volume, mut moment) = (0.0, DVec3::ZERO);
        add_mass(&part, origin, &mut six_volume, &mut moment);
        let mut sets = Sets::new(part.vertices().len());
        for f in part.faces() {
            sets.join(f[0], f[1]);
            sets.join(f[0], f[2]);
        }
        // Components numbered by first appearance among the vertices.
        let mut label = vec![NONE; part.vertices().len()];
        let mut component = vec![NONE; mesh.vertices().len()];
        let mut components = 0;
        for (j, &v) in sources.iter().enumerate() {
            let root = sets.root(j as u32) as usize;
            if label[root] == NONE {
                label[root] = components;
                components += 1;
            }
            component[v as usize] = label[root];
        }
        Side {
            overhang,
            hull,
            six_volume,
            moment,
            component,
            components,
        }
    }
}

/// `mesh`'s faces `faces` (in that order) as a mesh of the vertices they use, with
/// each vertex's index in `mesh`; enclosed marks carried over except where `unmarked`.
fn submesh(mesh: &Mesh, faces: &[usize], unmarked: &[bool]) -> (Mesh, Vec<u32>) {
    let mut local = vec![NONE; mesh.vertices().len()];
    let mut sources = Vec::new();
    let mut vertices = Vec::new();
    let mut tris = Vec::with_capacity(faces.len());
    let mut origins: Vec<FaceOrigin> = Vec::with_capacity(faces.len());
    for &f in faces {
        let mut t = mesh.faces()[f];
        for v in &mut t {
            let slot = &mut local[*v as usize];
            if *slot == NONE {
                *slot = vertices.len() as u32;
                vertices.push(mesh.vertices()[*v as usize]);
                sources.push(*v);
            }
            *v = *slot;
        }
        tris.push(t);
        origins.push(mesh.origins()[f]);
    }
    let enclosed = mesh.enclosed_vertices().map(|marks| {
        sources
            .iter()
            .map(|&v| marks[v as usize] && !unmarked.get(v as usize).copied().unwrap_or(false))
            .collect()
    });
    let part = Mesh::from_parts_unchecked(vertices, tris, origins).with_enclosed(enclosed);
    (part, sources)
}

/// Adds `mesh`'s signed tetrahedra against `origin` (six times their volume) and their
/// first moment, as `Mesh::volume_and_centroid` sums them.
fn add_mass(mesh: &Mesh, origin: DVec3, six_volume: &mut f64, moment: &mut DVec3) {
    for f in 0..mesh.face_count() {
        let [a, b, c] = mesh.triangle(f).map(|p| p - origin);
        let v = a.dot(b.cross(c));
        *six_volume += v;
        *moment += (a + b + c) * v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::into_solid;
    use crate::search::ObjectiveConfig;
    use crate::search::genome::cut_genes;
    use crate::search::rng;
    use crate::test_meshes::{load, synthetic_solid};

    fn objective(mesh: Mesh, joint_radius_mm: Option<f64>) -> Objective {
        let frame = mesh.aabb().unwrap();
        let volume = mesh.signed_volume();
        let config = ObjectiveConfig {
            joint_radius_mm,
            ..ObjectiveConfig::default()
        };
        Objective::new(mesh, frame, volume, config).with_memo(None)
    }

    /// Eight one-cut genomes a polish's step (`sigma`, in gene units) around the plane
    /// through `point` with `normal`.
    fn batch(objective: &Objective, point: DVec3, normal: DVec3, sigma: f64) -> Vec<CutGenome> {
        let centre = cut_genes(point, normal, objective.frame());
        let mut stream = rng::stream(11, 0, 0);
        (0..8)
            .map(|_| vec![centre.map(|g| (g + sigma * rng::normal(&mut stream)).clamp(0.0, 1.0))])
            .collect()
    }

    fn assert_close(near: Fitness, fresh: Fitness) {
        assert_eq!(near.cuts, fresh.cuts);
        let tol = 1e-9 * (1.0 + fresh.overhang_mm2.abs());
        assert!(
            (near.overhang_mm2 - fresh.overhang_mm2).abs() <= tol,
            "{near:?} {fresh:?}"
        );
        assert!(
            (near.violation - fresh.violation).abs() <= 1e-9,
            "{near:?} {fresh:?}"
        );
    }

    #[test]
    fn a_batch_near_one_plane_scores_as_fresh_evaluations_do() {
        let Some(bunny) = load("decimated/bunny_10pct.stl") else {
            return;
        };
        let bunny = into_solid(bunny).unwrap();
        let centre = bunny.aabb().unwrap().center();
        for joint in [None, Some(3.25)] {
            let obj = objective(bunny.clone(), joint);
            for (normal, sigma) in [
                (DVec3::Z, 0.01),
                (DVec3::new(0.4, 0.2, 1.0), 0.003),
                (DVec3::Y, 0.01),
                (DVec3::new(0.0, 1.0, 1.0), 0.005),
            ] {
                let genomes = batch(&obj, centre, normal, sigma);
                let band = Band::new(&obj, &genomes).expect("a narrow band");
                assert!(band.mesh.face_count() < obj.mesh().face_count() / 2);
                // A candidate is cut through the band exactly when each side is one
                // piece; the rest are scored from scratch.
                let mut through_band = 0;
                for g in &genomes {
                    let fresh = obj.score(g).unwrap().pieces;
                    let pieces = band.pieces(&obj, g);
                    assert_eq!(pieces.is_some(), fresh.len() == 2, "{g:?}");
                    let Some(pieces) = pieces else { continue };
                    through_band += 1;
                    for (p, q) in pieces.iter().zip(&fresh) {
                        assert!((p.volume_mm3 - q.volume_mm3).abs() <= 1e-9 * q.volume_mm3);
                        let (a, b) = (p.pose.unwrap(), q.pose.unwrap());
                        assert!((a.up - b.up).length() < 1e-9, "{a:?} {b:?}");
                        assert!(
                            (a.overhang_mm2 - b.overhang_mm2).abs()
                                <= 1e-9 * (1.0 + b.overhang_mm2)
                        );
                        assert_eq!(p.joint_shortfall, q.joint_shortfall);
                    }
                }
                assert!(through_band >= 4, "{through_band}");
                let near = evaluate_near(&obj, &genomes);
                for (g, f) in genomes.iter().zip(near) {
                    assert_close(f, obj.evaluate(g));
                }
            }
        }
    }

    #[test]
    fn a_side_in_two_pieces_is_scored_from_scratch() {
        let Some(arch) = synthetic_solid("arch") else {
            return;
        };
        let b = arch.aabb().unwrap();
        let obj = objective(arch, None);
        // Under the top of the arch its legs stand apart.
        let below_top = DVec3::new(b.center().x, b.center().y, b.min.z + 0.3 * b.size().z);
        let genomes = batch(&obj, below_top, DVec3::Z, 0.002);
        let band = Band::new(&obj, &genomes).expect("a narrow band");
        for g in &genomes {
            assert!(band.pieces(&obj, g).is_none());
        }
        let fresh: Vec<Fitness> = genomes.iter().map(|g| obj.evaluate(g)).collect();
        assert_eq!(evaluate_near(&obj, &genomes), fresh);
    }

    #[test]
    fn a_batch_scores_the_same_on_one_and_two_threads() {
        let Some(torus) = synthetic_solid("torus") else {
            return;
        };
        let centre = torus.aabb().unwrap().center();
        let obj = objective(torus, None);
        let genomes = batch(&obj, centre, DVec3::new(0.2, 0.1, 1.0), 0.01);
        let on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| evaluate_near(&obj, &genomes))
        };
        assert_eq!(on(1), on(2));
    }
}
