//! Running a search: the initial population, generations evaluated in parallel, the
//! Pareto archive, progress reports.

use rayon::prelude::*;

use super::fitness::Fitness;
use super::front::{Archive, Solution};
use super::genome::{CutGenome, genome_from_genes};
use super::nsga2::{CutVariation, Individual, Nsga2, Nsga2Config, random_genome};
use super::objective::Objective;
use super::rng;

/// Which optimiser searches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// NSGA-II over variable-length genomes: the whole front in one run.
    #[default]
    Moga,
    /// CMA-ES, one fixed-length run per number of cuts.
    Cmaes,
}

/// Settings of a search.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SearchConfig {
    /// The optimiser.
    pub method: Method,
    /// Seed of every random draw: the same seed gives the same result on any machine
    /// and thread count.
    pub seed: u64,
    /// Most cuts a solution may have.
    pub max_cuts: usize,
    /// Individuals per generation (NSGA-II).
    pub population: usize,
    /// Generations after the initial population (NSGA-II).
    pub generations: usize,
    /// CMA-ES: start run k from the best of k − 1 cuts plus a random one (default)
    /// rather than from a random point (the paper).
    pub cmaes_seeded: bool,
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig {
            method: Method::Moga,
            seed: 1,
            max_cuts: 6,
            population: 50,
            generations: 50,
            cmaes_seeded: true,
        }
    }
}

/// Where a running search is, for progress displays and logs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Generations (or CMA-ES iterations) done.
    pub generation: usize,
    /// Of how many planned (an upper bound for CMA-ES).
    pub planned: usize,
    /// Fitness evaluations done.
    pub evaluations: u64,
    /// Least feasible overhang found so far (mm²).
    pub best_overhang_mm2: Option<f64>,
}

/// What a search found.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The Pareto front over (overhang, cuts), fewest cuts first; the uncut model is
    /// always a candidate, so it is the first entry when it is feasible.
    pub front: Vec<Solution>,
    /// Fitness evaluations spent.
    pub evaluations: u64,
}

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
    match config.method {
        Method::Moga => moga(objective, config, progress),
        Method::Cmaes => super::cmaes_run::cmaes(objective, config, progress),
    }
}

/// Evaluates genomes in parallel, results in input order (so the archive and the
/// selection see them in the same order however rayon schedules the work).
pub(crate) fn evaluate_all(objective: &Objective, genomes: &[CutGenome]) -> Vec<Fitness> {
    genomes.par_iter().map(|g| objective.evaluate(g)).collect()
}

/// Tags that separate the random streams of the parts of one run.
pub(crate) mod tag {
    pub const INITIAL: u64 = 1;
    pub const BREED: u64 = 2;
    pub const CMAES: u64 = 3;
    pub const POLISH: u64 = 4;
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
