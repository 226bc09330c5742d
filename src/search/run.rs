//! Running a search: the chosen optimiser, and the NSGA-II run (initial population,
//! generations evaluated in parallel, the Pareto archive, progress reports, polish).

use super::config::{Method, SearchConfig};
use super::front::{Archive, Outcome, Progress};
use super::genome::{CutGenome, genome_from_genes};
use super::nsga2::{CutVariation, Individual, Nsga2, Nsga2Config, random_genome};
use super::objective::{Objective, evaluate_all};
use super::rng::{self, tag};

/// Runs the configured search on `objective`.
pub fn search(
    objective: &Objective,
    config: &SearchConfig,
    progress: &mut dyn FnMut(Progress),
) -> Outcome {
    if config.max_cuts == 0 {
        // No cut allowed: the uncut model is the whole front, whatever the method.
        let mut archive = Archive::default();
        archive.offer(&Vec::new(), objective.evaluate(&[]));
        return Outcome {
            front: archive.front(),
            evaluations: 1,
        };
    }
    let outcome = match config.method {
        Method::Moga => moga(objective, config, progress),
        Method::Cmaes => super::cmaes_run::cmaes(objective, config, progress),
    };
    if let Some(memo) = objective.memo_stats() {
        tracing::debug!(?memo, "search done");
    }
    outcome
}

fn moga(
    objective: &Objective,
    config: &SearchConfig,
    progress: &mut dyn FnMut(Progress),
) -> Outcome {
    let max_cuts = config.max_cuts.max(1);
    let population = config.population.max(2);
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
        generations: config.generations,
    };
    let mut engine = Nsga2::new(nsga_config, individuals);
    let variation = CutVariation {
        max_cuts,
        ..CutVariation::default()
    };
    let breed_seed = rng::sub_seed(config.seed, tag::BREED);
    progress(Progress {
        generation: 0,
        planned: config.generations,
        evaluations: evaluations(&engine),
        best_overhang_mm2: archive.best_overhang(),
    });
    for generation in 1..=config.generations {
        let offspring = engine.ask(breed_seed, &variation);
        let evaluated = score(offspring, &mut archive);
        engine.tell(evaluated);
        progress(Progress {
            generation,
            planned: config.generations,
            evaluations: evaluations(&engine),
            best_overhang_mm2: archive.best_overhang(),
        });
    }
    let polished = polish(objective, config.seed, &mut archive);
    Outcome {
        front: archive.front(),
        evaluations: evaluations(&engine) + polished,
    }
}

/// Generations of the short CMA-ES that fine-tunes each front solution after NSGA-II.
const POLISH_ITERATIONS: usize = 15;
/// Its step size (genes are in [0, 1]): a local search around the solution.
const POLISH_SIGMA: f64 = 0.02;

/// Fine-tunes every front solution with a short, local CMA-ES and returns the
/// evaluations it spent.
///
/// NSGA-II's Gaussian mutation explores well but rarely settles a cut exactly onto
/// the plane that removes the last overhang; a few generations of CMA-ES around each
/// front point do that for a small part of the budget.
fn polish(objective: &Objective, seed: u64, archive: &mut Archive) -> u64 {
    use super::cmaes::{CmaConfig, CmaEs};
    let mut spent = 0;
    for (i, start) in archive.front().into_iter().enumerate() {
        if start.genome.is_empty() || !start.fitness.is_feasible() {
            continue;
        }
        let mut es = CmaEs::new(
            start.genome.concat(),
            POLISH_SIGMA,
            CmaConfig {
                max_iterations: POLISH_ITERATIONS,
                tol_fun: 1e-2,
                ..CmaConfig::default()
            },
        );
        let run_seed = rng::sub_seed(seed, tag::POLISH * 1000 + i as u64);
        loop {
            let candidates = es.ask(run_seed);
            let genomes: Vec<CutGenome> = candidates.iter().map(|x| genome_from_genes(x)).collect();
            let scores = evaluate_all(objective, &genomes);
            spent += scores.len() as u64;
            for (g, f) in genomes.iter().zip(&scores) {
                archive.offer(g, *f);
            }
            let values: Vec<f64> = scores.iter().map(|f| f.penalised()).collect();
            if es.tell(&candidates, &values).is_some() {
                break;
            }
        }
    }
    spent
}
