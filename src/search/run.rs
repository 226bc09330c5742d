//! Running a search: the chosen optimiser, and the NSGA-II run (initial population,
//! generations evaluated in parallel, the Pareto archive, progress reports, polish).

use super::cmaes_run::{Schedule, Start, cmaes};
use super::config::{Method, SearchConfig};
use super::fitness::Fitness;
use super::front::{Archive, Outcome, Progress};
use super::genome::CutGenome;
use super::nsga2::{CutVariation, Individual, Nsga2, Nsga2Config, random_genome};
use super::objective::{Objective, evaluate_all};
use super::polish::{PolishConfig, polish};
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
    let polished = polish_front(objective, config.seed, &mut archive);
    Outcome {
        front: archive.front(),
        evaluations: evaluations + polished,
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

/// Fine-tunes every feasible front solution with a short, local CMA-ES and returns
/// the evaluations it spent.
///
/// NSGA-II's Gaussian mutation explores well but rarely settles a cut exactly onto
/// the plane that removes the last overhang; a few generations of CMA-ES around each
/// front point do that for a small part of the budget.
fn polish_front(objective: &Objective, seed: u64, archive: &mut Archive) -> u64 {
    let mut spent = 0;
    for (i, start) in archive.front().into_iter().enumerate() {
        if !start.fitness.is_feasible() {
            continue;
        }
        let run_seed = rng::sub_seed(seed, tag::POLISH * 1000 + i as u64);
        spent += polish(
            objective,
            &start.genome,
            run_seed,
            &PolishConfig::default(),
            archive,
        );
    }
    spent
}
