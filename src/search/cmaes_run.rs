//! The CMA-ES search: one fixed-length run per number of cuts, k = 1, 2, …

use super::cmaes::{CmaConfig, CmaEs};
use super::config::SearchConfig;
use super::front::{Archive, Outcome, Progress};
use super::genome::{Cut, CutGenome, across_seam, genome_from_genes};
use super::objective::{Objective, evaluate_all};
use super::rng::{self, tag};

/// Generations one CMA-ES run may take at most.
const MAX_ITERATIONS: usize = 150;
/// A generation whose values span less than this (mm²) has converged.
const TOL_FUN_MM2: f64 = 1e-2;
/// Initial step size for a run started at random (genes are in [0, 1]).
const SIGMA_RANDOM: f64 = 0.3;
/// Initial step size for a run started from a good genome: smaller, so the cuts
/// already found are refined rather than thrown away.
const SIGMA_SEEDED: f64 = 0.15;
/// Step size for a restart continuing a basin across an angle seam.
const SIGMA_ACROSS_SEAM: f64 = 0.03;
/// Evaluations one cut count may use, restarts included (improved mode only).
const BUDGET_PER_K: u64 = 1200;
/// The single cut gets a larger budget: its evaluations are the cheapest (two
/// pieces) and every later k starts from it.
const BUDGET_ONE_CUT: u64 = 4000;
/// Random genomes tried before the first run of each cut count (improved mode), as a
/// multiple of λ: the best of them, or the best of k − 1 cuts plus one, is the start.
const SCOUTS_PER_LAMBDA: usize = 3;
/// For one cut the landscape is 5-dimensional and many-basined: scout it wider.
const SCOUTS_PER_LAMBDA_ONE_CUT: usize = 20;

/// Runs CMA-ES for k = 1, 2, … cuts up to `max_cuts`.
///
/// The paper (`cmaes_seeded = false`) starts each k once, at a random point, and stops
/// when k cuts are no better than k − 1; one k landing in a poor basin then ends the
/// whole search. The default instead starts from the better of the best so far plus a
/// random cut and the best of a few random genomes, restarts with a doubled population
/// (IPOP) while the budget of that k lasts, and tries every k.
pub(crate) fn cmaes(
    objective: &Objective,
    config: &SearchConfig,
    progress: &mut dyn FnMut(Progress),
) -> Outcome {
    let max_cuts = config.max_cuts.max(1);
    let improved = config.cmaes_seeded;
    let mut archive = Archive::default();
    let uncut = objective.evaluate(&[]);
    archive.offer(&Vec::new(), uncut);
    let mut state = State {
        objective,
        archive,
        evaluations: 1,
        iterations: 0,
        planned: max_cuts * MAX_ITERATIONS,
    };
    let mut previous: (CutGenome, f64) = (Vec::new(), uncut.penalised());
    for k in 1..=max_cuts {
        let run_seed = rng::sub_seed(config.seed, tag::CMAES * 1000 + k as u64);
        let mut start_rng = rng::stream(run_seed, u64::MAX, 0);
        let random_genome = |r: &mut rand_chacha::ChaCha8Rng| -> CutGenome {
            (0..k)
                .map(|_| std::array::from_fn(|_| rng::uniform(r)))
                .collect()
        };
        let spent_before = state.evaluations;
        let mut best: Option<(CutGenome, f64)> = None;
        let (mut mean, mut sigma) = (random_genome(&mut start_rng), SIGMA_RANDOM);
        if improved {
            let lambda = CmaEs::new(mean.concat(), sigma, CmaConfig::default()).lambda();
            let per_lambda = if k == 1 {
                SCOUTS_PER_LAMBDA_ONE_CUT
            } else {
                SCOUTS_PER_LAMBDA
            };
            let mut scouts: Vec<CutGenome> = (0..per_lambda * lambda)
                .map(|_| random_genome(&mut start_rng))
                .collect();
            let mut with_previous = |cut: Cut| {
                let mut g = previous.0.clone();
                g.push(cut);
                g
            };
            let mut planned: Vec<CutGenome> =
                axis_cuts().into_iter().map(&mut with_previous).collect();
            if !previous.0.is_empty() {
                planned.insert(0, with_previous(random_genome(&mut start_rng)[0]));
            }
            scouts.splice(0..0, planned);
            best = state
                .evaluate_batch(&scouts)
                .into_iter()
                .fold(None, keep_best);
            if let Some((g, _)) = &best {
                mean = g.clone();
                sigma = SIGMA_SEEDED;
            }
        }
        let mut lambda = None;
        for restart in 0u64.. {
            let mut es = CmaEs::new(
                mean.concat(),
                sigma,
                CmaConfig {
                    lambda,
                    max_iterations: MAX_ITERATIONS,
                    tol_fun: TOL_FUN_MM2,
                    ..CmaConfig::default()
                },
            );
            let seed = rng::sub_seed(run_seed, restart);
            loop {
                let candidates = es.ask(seed);
                let genomes: Vec<CutGenome> =
                    candidates.iter().map(|x| genome_from_genes(x)).collect();
                let scored = state.evaluate_batch(&genomes);
                let values: Vec<f64> = scored.iter().map(|s| s.1).collect();
                best = scored.into_iter().fold(best, keep_best);
                state.iterations += 1;
                progress(state.progress());
                if es.tell(&candidates, &values).is_some() {
                    break;
                }
            }
            let spent = state.evaluations - spent_before;
            let budget = if k == 1 { BUDGET_ONE_CUT } else { BUDGET_PER_K };
            if !improved || spent + 2 * es.lambda() as u64 * 10 > budget {
                break;
            }
            // IPOP: restart from the best so far with twice the population; every
            // other restart from its mirror across an angle seam when it lies on one.
            lambda = Some(2 * es.lambda());
            sigma = SIGMA_SEEDED;
            if let Some((g, _)) = &best {
                mean = g.clone();
                if restart % 2 == 0 {
                    let mut mirrored = false;
                    for cut in &mut mean {
                        if let Some(m) = across_seam(cut) {
                            *cut = m;
                            mirrored = true;
                        }
                    }
                    // Continue the basin on the other side, do not explore anew.
                    if mirrored {
                        sigma = SIGMA_ACROSS_SEAM;
                    }
                }
            }
        }
        let Some(best) = best else { break };
        // The paper's rule: stop once k cuts are no better than k − 1. Seeded runs go
        // on: one k that found nothing better does not mean k + 1 will not, and the
        // next start still holds the best cuts found so far.
        if best.1 < previous.1 {
            previous = best;
        } else if !improved {
            break;
        }
        // Nothing is left to remove: more cuts cannot do better.
        if previous.1 <= 0.0 {
            break;
        }
    }
    Outcome {
        front: state.archive.front(),
        evaluations: state.evaluations,
    }
}

/// Cuts square to the model's axes at a few heights: models are mostly designed
/// axis-aligned, so these are cheap, often good starts that random genes rarely hit.
fn axis_cuts() -> Vec<Cut> {
    const OFFSETS: [f64; 5] = [1.0 / 6.0, 2.0 / 6.0, 0.5, 4.0 / 6.0, 5.0 / 6.0];
    // (a, b) of +X, −Y and +Z (see `cut_normal`), and the gene the offset moves.
    const AXES: [(f64, f64, usize); 3] = [(0.0, 0.5, 0), (0.5, 0.0, 1), (0.0, 0.0, 2)];
    AXES.iter()
        .flat_map(|&(a, b, axis)| {
            OFFSETS.iter().map(move |&t| {
                let mut cut = [0.5, 0.5, 0.5, a, b];
                cut[axis] = t;
                cut
            })
        })
        .collect()
}

struct State<'a> {
    objective: &'a Objective,
    archive: Archive,
    evaluations: u64,
    iterations: usize,
    planned: usize,
}

impl State<'_> {
    /// Evaluates in parallel, records every result, returns (genome, penalised value).
    fn evaluate_batch(&mut self, genomes: &[CutGenome]) -> Vec<(CutGenome, f64)> {
        let scores = evaluate_all(self.objective, genomes);
        self.evaluations += scores.len() as u64;
        genomes
            .iter()
            .zip(scores)
            .map(|(g, f)| {
                self.archive.offer(g, f);
                (g.clone(), f.penalised())
            })
            .collect()
    }

    fn progress(&self) -> Progress {
        Progress {
            generation: self.iterations,
            planned: self.planned,
            evaluations: self.evaluations,
            best_overhang_mm2: self.archive.best_overhang(),
        }
    }
}

/// The better of two (genome, value) pairs; the earlier wins ties.
fn keep_best(best: Option<(CutGenome, f64)>, next: (CutGenome, f64)) -> Option<(CutGenome, f64)> {
    match best {
        Some(b) if b.1 <= next.1 => Some(b),
        _ => Some(next),
    }
}
