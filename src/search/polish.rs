//! A short local CMA-ES around one solution: settles cuts exactly onto the planes that
//! remove the last overhang, which global search rarely hits.

use super::cmaes::{CmaConfig, CmaEs, default_lambda};
use super::front::{Archive, Solution};
use super::genome::{CutGenome, genome_from_genes};
use super::near::{evaluate_near, rescored};
use super::objective::Objective;

/// Evaluations of the polishes after a search (the refined front's, the chosen
/// solution's): 30 generations of one cut. At 30 generations of each genome's own
/// population, the full fertility's two cuts took 301 evaluations on its 80 k copy
/// (2 s) and its refined front's four points took 942.
pub const POLISH_EVALUATIONS: usize = 240;

/// How far and how long a polish searches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolishConfig {
    /// Generations at most ...
    pub iterations: usize,
    /// ... and evaluations at most: a genome of more cuts has a larger population, so
    /// this takes fewer generations of it.
    pub evaluations: usize,
    /// Initial step size, in gene units (genes are in [0, 1]).
    pub sigma: f64,
    /// A generation whose values span less than this (mm²) has converged.
    pub tol_fun_mm2: f64,
}

impl Default for PolishConfig {
    fn default() -> Self {
        PolishConfig {
            iterations: 15,
            evaluations: usize::MAX,
            sigma: 0.02,
            tol_fun_mm2: 1e-2,
        }
    }
}

/// Polishes `start` on `objective`, offering what it found to `archive`; returns the
/// evaluations spent. An empty genome has nothing to polish.
pub fn polish(
    objective: &Objective,
    start: &CutGenome,
    seed: u64,
    config: &PolishConfig,
    archive: &mut Archive,
) -> u64 {
    let (found, spent) = polished(objective, start, seed, config);
    for s in found {
        archive.offer(&s.genome, s.fitness);
    }
    spent
}

/// [`polish`] without an archive: what it would offer, in order, and the evaluations
/// spent; polishes of different starts are then independent of each other.
pub(crate) fn polished(
    objective: &Objective,
    start: &CutGenome,
    seed: u64,
    config: &PolishConfig,
) -> (Vec<Solution>, u64) {
    if start.is_empty() {
        return (Vec::new(), 0);
    }
    let lambda = default_lambda(5 * start.len());
    let mut es = CmaEs::new(
        start.concat(),
        config.sigma,
        CmaConfig {
            max_iterations: config.iterations.min(config.evaluations / lambda),
            tol_fun: config.tol_fun_mm2,
            ..CmaConfig::default()
        },
    );
    let mut spent = 0;
    // The generations are scored through their band (`near.rs`), whose figures agree
    // with a fresh evaluation only up to rounding: what the polish found best is
    // scored afresh before `archive` sees it.
    let mut found = Archive::default();
    loop {
        let candidates = es.ask(seed);
        let genomes: Vec<CutGenome> = candidates.iter().map(|x| genome_from_genes(x)).collect();
        let scores = evaluate_near(objective, &genomes);
        spent += scores.len() as u64;
        for (g, f) in genomes.iter().zip(&scores) {
            found.offer(g, *f);
        }
        let values: Vec<f64> = scores.iter().map(|f| f.penalised()).collect();
        tracing::trace!(spent, best = found.best_overhang(), "polish generation");
        if es.tell(&candidates, &values).is_some() {
            break;
        }
    }
    let bests = found.front();
    spent += bests.len() as u64;
    (rescored(objective, bests), spent)
}
