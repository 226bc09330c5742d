//! Running a search: the chosen optimiser, and the NSGA-II run (initial population,
//! generations evaluated in parallel, the Pareto archive, progress reports, polish).

use rayon::prelude::*;

use super::cmaes_run::{Schedule, Start, cmaes};
use super::config::{Method, SearchConfig};
use super::fitness::Fitness;
use super::front::{Archive, Outcome, Progress};
use super::genome::CutGenome;
use super::nsga2::{CutVariation, Individual, Nsga2, Nsga2Config, random_genome};
use super::objective::{Objective, evaluate_all};
use super::polish::{POLISH_EVALUATIONS, PolishConfig, polished};
use super::rng::{self, tag};

/// Runs the configured search on `objective`.
pub fn search(
    objective: &Objective,
    config: &SearchConfig,
    progress: &mut dyn FnMut(Progress),
) -> Outcome {
    if config.max_cuts == 0 {
        // No cut allowed: the uncut model is the whole front, whatever the method.
        return uncut_only(objective.evaluate(&[]));
    }
    let outcome = match config.method {
        Method::Moga => moga(objective, config, progress),
        Method::Cmaes => {
            let schedule = if config.cmaes_seeded {
                Schedule::Fixed
            } else {
                Schedule::Paper
            };
            cmaes(objective, config, schedule, Start::default(), progress)
        }
        Method::Hybrid => hybrid(objective, config, progress),
    };
    if let Some(memo) = objective.memo_stats() {
        tracing::debug!(?memo, "search done");
    }
    outcome
}

/// The outcome of a search that evaluated the uncut model and nothing else.
fn uncut_only(uncut: Fitness) -> Outcome {
    let mut archive = Archive::default();
    archive.offer(&Vec::new(), uncut);
    Outcome {
        front: archive.front(),
        evaluations: 1,
        run_bests: Vec::new(),
    }
}

/// Hybrid: the global phase's NSGA-II population and generations.
const GLOBAL_POPULATION: usize = 40;
const GLOBAL_GENERATIONS: usize = 12;

/// A short NSGA-II for the global picture of every cut count, then CMA-ES per cut
/// count started, among others, from the best it found with that many cuts.
fn hybrid(
    objective: &Objective,
    config: &SearchConfig,
    progress: &mut dyn FnMut(Progress),
) -> Outcome {
    let uncut = objective.evaluate(&[]);
    if uncut.is_feasible() && uncut.overhang_mm2 <= 0.0 {
        // Nothing to remove: a cut can only add pieces.
        return uncut_only(uncut);
    }
    let (archive, evaluations) = nsga2(
        objective,
        config,
        GLOBAL_POPULATION,
        GLOBAL_GENERATIONS,
        &mut |_| {},
    );
    tracing::debug!(evaluations, "global phase ended");
    // Inert cuts shape the tree but split nothing: without them a genome cuts the same
    // pieces, and its length is its cut count, as CMA-ES's run for that count needs.
    let seeds = archive
        .front()
        .into_iter()
        .filter(|s| !s.genome.is_empty())
        .filter_map(|s| {
            let effective = objective.score(&s.genome).ok()?.effective;
            Some(
                s.genome
                    .iter()
                    .zip(effective)
                    .filter_map(|(c, e)| e.then_some(*c))
                    .collect(),
            )
        })
        .collect::<Vec<CutGenome>>();
    let start = Start {
        archive,
        // Finding a seed's effective cuts took one evaluation.
        evaluations: evaluations + seeds.len() as u64,
        seeds,
    };
    cmaes(objective, config, Schedule::Adaptive, start, progress)
}

fn moga(
    objective: &Objective,
    config: &SearchConfig,
    progress: &mut dyn FnMut(Progress),
) -> Outcome {
    let (mut archive, evaluations) = nsga2(
        objective,
        config,
        config.population,
        config.generations,
        progress,
    );
    let polished = polish_front(
        objective,
        config.seed,
        &PolishConfig::default(),
        &mut archive,
    );
    Outcome {
        front: archive.front(),
        evaluations: evaluations + polished,
        run_bests: Vec::new(),
    }
}

/// NSGA-II from a random population: every evaluation offered to the archive it
/// returns, with the evaluations spent.
fn nsga2(
    objective: &Objective,
    config: &SearchConfig,
    population: usize,
    generations: usize,
    progress: &mut dyn FnMut(Progress),
) -> (Archive, u64) {
    let max_cuts = config.max_cuts.max(1);
    let population = population.max(2);
    let mut archive = Archive::default();
    archive.offer(&Vec::new(), objective.evaluate(&[]));
    // The uncut model, then what the engine counts.
    let evaluations = |engine: &Nsga2<CutGenome>| 1 + engine.evaluations();

    let init_seed = rng::sub_seed(config.seed, tag::INITIAL);
    let initial: Vec<CutGenome> = (0..population)
        .map(|i| random_genome(&mut rng::stream(init_seed, 0, i as u64), max_cuts))
        .collect();
    let score = |genomes: Vec<CutGenome>, archive: &mut Archive| -> Vec<Individual<CutGenome>> {
        let scores = evaluate_all(objective, &genomes);
        genomes
            .into_iter()
            .zip(scores)
            .map(|(genome, fitness)| {
                archive.offer(&genome, fitness);
                Individual { genome, fitness }
            })
            .collect()
    };
    let individuals = score(initial, &mut archive);
    let nsga_config = Nsga2Config {
        population,
        generations,
    };
    let mut engine = Nsga2::new(nsga_config, individuals);
    let variation = CutVariation {
        max_cuts,
        ..CutVariation::default()
    };
    let breed_seed = rng::sub_seed(config.seed, tag::BREED);
    progress(Progress {
        generation: 0,
        planned: generations,
        evaluations: evaluations(&engine),
        best_overhang_mm2: archive.best_overhang(),
    });
    for generation in 1..=generations {
        let offspring = engine.ask(breed_seed, &variation);
        let evaluated = score(offspring, &mut archive);
        engine.tell(evaluated);
        progress(Progress {
            generation,
            planned: generations,
            evaluations: evaluations(&engine),
            best_overhang_mm2: archive.best_overhang(),
        });
    }
    let spent = evaluations(&engine);
    (archive, spent)
}

/// The polish of a refined front: wider and longer than MOGA's, since a coarse mesh's
/// optimum may lie a few small basins away from the finer mesh's (on bunny_10pct, 15
/// generations at σ 0.02 left one cut at 84.5 mm² where 30 at σ 0.05 reach 81.7).
const REFINE_POLISH: PolishConfig = PolishConfig {
    iterations: 30,
    evaluations: POLISH_EVALUATIONS,
    sigma: 0.05,
    tol_fun_mm2: 1e-2,
};

/// Moves what a search found on a coarser mesh (`scouted`) onto `objective`'s mesh:
/// its front and the best of each of its local runs scored there, then every feasible
/// solution of the new front polished there, as MOGA's front is.
///
/// The coarse mesh finds the basins at a fraction of the cost; which basin is best,
/// and the planes that leave the least overhang in it, are settled on the mesh whose
/// figures are trusted.
pub fn refine(objective: &Objective, scouted: &Outcome, seed: u64) -> Outcome {
    let mut genomes: Vec<CutGenome> = Vec::new();
    let candidates = scouted.front.iter().map(|s| &s.genome);
    for g in candidates.chain(&scouted.run_bests) {
        if !genomes.contains(g) {
            genomes.push(g.clone());
        }
    }
    let mut archive = Archive::default();
    for (g, f) in genomes.iter().zip(evaluate_all(objective, &genomes)) {
        archive.offer(g, f);
    }
    let seed = rng::sub_seed(seed, tag::REFINE);
    let polished = polish_front(objective, seed, &REFINE_POLISH, &mut archive);
    Outcome {
        front: archive.front(),
        evaluations: genomes.len() as u64 + polished,
        run_bests: Vec::new(),
    }
}

/// Fine-tunes every feasible front solution with a short, local CMA-ES and returns
/// the evaluations it spent.
///
/// NSGA-II's Gaussian mutation explores well but rarely settles a cut exactly onto
/// the plane that removes the last overhang; a few generations of CMA-ES around each
/// front point do that for a small part of the budget.
fn polish_front(
    objective: &Objective,
    seed: u64,
    config: &PolishConfig,
    archive: &mut Archive,
) -> u64 {
    // All at once: each polish starts from the front as it was before any of them, and
    // what each found is offered in the front's order, as one after the other would.
    // A polish's generation is a few evaluations, too few to keep two threads busy.
    let starts: Vec<(u64, CutGenome)> = archive
        .front()
        .into_iter()
        .enumerate()
        .filter(|(_, start)| start.fitness.is_feasible())
        .map(|(i, start)| {
            (
                rng::sub_seed(seed, tag::POLISH * 1000 + i as u64),
                start.genome,
            )
        })
        .collect();
    let found: Vec<_> = starts
        .par_iter()
        .map(|(run_seed, genome)| polished(objective, genome, *run_seed, config))
        .collect();
    let mut spent = 0;
    for (solutions, evaluations) in found {
        for s in solutions {
            archive.offer(&s.genome, s.fitness);
        }
        spent += evaluations;
    }
    spent
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::simplify;
    use crate::search::ObjectiveConfig;
    use crate::test_meshes::synthetic_solid;

    /// The mushroom and a coarser copy of it, as objectives: (coarse, fine).
    fn coarse_and_fine() -> Option<(Objective, Objective)> {
        let mesh = synthetic_solid("mushroom")?;
        let (frame, volume) = (mesh.aabb()?, mesh.signed_volume());
        let coarse = simplify(&mesh, 0.4).mesh;
        assert!(coarse.face_count() < mesh.face_count());
        let config = ObjectiveConfig::default();
        Some((
            Objective::new(coarse, frame, volume, config),
            Objective::new(mesh, frame, volume, config),
        ))
    }

    #[test]
    fn a_refined_front_is_scored_on_the_finer_mesh_and_weighs_every_runs_best() {
        let Some((coarse, fine)) = coarse_and_fine() else {
            return;
        };
        // The fixed schedule runs CMA-ES even where the scouts found a clean print
        // (the hybrid would stop there), so there are runs to weigh.
        let search_config = SearchConfig {
            method: Method::Cmaes,
            max_cuts: 1,
            seed: 3,
            ..SearchConfig::default()
        };
        let scouted = search(&coarse, &search_config, &mut |_| {});
        assert!(!scouted.run_bests.is_empty());
        // Only the runs' bests, not the front, hold the cut: a refinement that looked
        // at the front alone would find nothing but the uncut model.
        let only_runs = Outcome {
            front: vec![scouted.front[0].clone()],
            evaluations: 0,
            run_bests: scouted.run_bests.clone(),
        };
        assert!(only_runs.front[0].genome.is_empty());
        let refined = refine(&fine, &only_runs, 3);
        let best_run = scouted
            .run_bests
            .iter()
            .map(|g| fine.evaluate(g).penalised())
            .fold(f64::INFINITY, f64::min);
        let one_cut = refined
            .front
            .iter()
            .find(|s| s.genome.len() == 1)
            .expect("a one-cut solution");
        assert!(one_cut.fitness.penalised() <= best_run);
        for s in &refined.front {
            assert_eq!(s.fitness, fine.evaluate(&s.genome), "{:?}", s.genome);
        }
        assert!(refined.evaluations > scouted.run_bests.len() as u64);
    }

    #[test]
    fn a_refined_front_is_the_same_on_one_and_two_threads() {
        let Some((coarse, fine)) = coarse_and_fine() else {
            return;
        };
        let config = SearchConfig {
            max_cuts: 2,
            seed: 9,
            ..SearchConfig::default()
        };
        let on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool");
            pool.install(|| {
                let scouted = search(&coarse, &config, &mut |_| {});
                let refined = refine(&fine, &scouted, config.seed);
                let front: Vec<_> = refined
                    .front
                    .iter()
                    .map(|s| (s.genome.clone(), s.fitness))
                    .collect();
                (front, refined.evaluations)
            })
        };
        assert_eq!(on(1), on(2));
    }
}
