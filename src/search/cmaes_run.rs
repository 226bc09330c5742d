//! The CMA-ES searches: one fixed-length run per number of cuts, k = 1, 2, …, as the
//! paper has it, with fixed budgets (`--method cmaes`), or with budgets that follow
//! the search's progress (`--method hybrid`, the default).

use super::cmaes::{CmaConfig, CmaEs, default_lambda};
use super::config::SearchConfig;
use super::front::{Archive, Outcome, Progress};
use super::genome::{Cut, CutGenome, across_seam, genome_from_genes};
use super::objective::{Objective, evaluate_all};
use super::rng::{self, tag};
use super::scout_cuts::{axis_cuts, model_grid_cuts, piece_grid_cuts};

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
/// Fixed schedule: evaluations each cut count after the first may use, restarts
/// included.
const BUDGET_PER_K: u64 = 1200;
/// Hybrid, two cuts and more: evaluations one cut count may use, scouts, extension
/// runs and restarts included ...
const BUDGET_MORE_CUTS: u64 = 2150;
/// ... of which the scouts and extension runs (the new cut alone) may use this many.
const BUDGET_EXTEND: u64 = 1650;
/// Hybrid: extension runs start from up to this many distinct new cuts of the scouts ...
const EXTEND_BASINS: usize = 20;
/// ... and each takes at most this many generations.
const EXTEND_GENERATIONS: usize = 12;
/// Step size of a local run: an extension, or all cuts settled together after them.
const SIGMA_LOCAL: f64 = 0.05;
/// The single cut gets a larger budget: its evaluations are the cheapest (two
/// pieces) and every later k starts from it.
const BUDGET_ONE_CUT: u64 = 4000;
/// Hybrid: the same, less what stalled restarts no longer waste (below). Measured
/// over seeds 1–3 of the twelve models: 7–12 % fewer evaluations, every result
/// within its bound.
const BUDGET_ONE_CUT_HYBRID: u64 = 3000;
/// Hybrid, one cut: a restart that has gained nothing for this many generations ends.
/// Traced over the decimated models' seeds 1–3, restarts ran up to 150 generations
/// with their last gain as early as the fourth, and the longest wait before a gain
/// that decided a result was 41 generations.
const STALL_GENERATIONS_ONE_CUT: usize = 45;
/// Random genomes tried before the first run of each cut count (improved mode), as a
/// multiple of λ: the best of them, or the best of k − 1 cuts plus one, is the start.
const SCOUTS_PER_LAMBDA: usize = 3;
/// For one cut the landscape is 5-dimensional and many-basined: scout it wider.
const SCOUTS_PER_LAMBDA_ONE_CUT: usize = 20;
/// Hybrid: cut counts always tried (unless nothing is left to remove); past them a
/// cut count that gains nothing ends the search.
const MIN_CUT_COUNTS: usize = 3;
/// Hybrid: a gain below this share of the value it improves on is no gain ...
const GAIN_SHARE: f64 = 0.01;
/// ... nor one below this (mm²).
const GAIN_MM2: f64 = 0.5;

/// How a CMA-ES search spends its evaluations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Schedule {
    /// The paper: each k once from a random start, stopping when k is no better than
    /// k − 1.
    Paper,
    /// Seeded starts and IPOP restarts within a fixed budget per k; every k is tried.
    Fixed,
    /// As `Fixed`, but restarts stop once they gain nothing (two in a row for one cut),
    /// a one-cut restart ends once it stalls, the one-cut budget is smaller, and no k
    /// is tried after a k past the third that gained nothing.
    Adaptive,
}

/// What a CMA-ES search starts from: by default nothing but the uncut model.
#[derive(Debug, Default)]
pub(crate) struct Start {
    /// Solutions found before (a global phase's), kept on the front.
    pub archive: Archive,
    /// Evaluations spent before.
    pub evaluations: u64,
    /// Genomes to scout first, each with as many cuts as the run it seeds.
    pub seeds: Vec<CutGenome>,
}

/// Whether going from `before` to `after` is worth the evaluations it took.
fn gains(before: f64, after: f64) -> bool {
    if before >= crate::search::fitness::INFEASIBLE_OFFSET {
        // Still breaking a constraint: any step towards keeping it counts.
        return after < before;
    }
    before - after >= (GAIN_SHARE * before.abs()).max(GAIN_MM2)
}

/// Hybrid: whether the search ends after `k` cuts, given whether they `gained` and the
/// `best` value so far. Past the minimum cut counts it ends once a cut count gains
/// nothing, or once the best is within `settled_mm2` of a clean print: the chosen
/// solution then has at most the cuts of one already found, whatever more cuts find.
fn is_last_cut_count(k: usize, gained: bool, best: f64, settled_mm2: f64) -> bool {
    k >= MIN_CUT_COUNTS && (!gained || best <= settled_mm2)
}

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
    schedule: Schedule,
    start: Start,
    progress: &mut dyn FnMut(Progress),
) -> Outcome {
    let max_cuts = config.max_cuts.max(1);
    let improved = schedule != Schedule::Paper;
    let adaptive = schedule == Schedule::Adaptive;
    let Start {
        mut archive,
        evaluations,
        seeds,
    } = start;
    let uncut = objective.evaluate(&[]);
    archive.offer(&Vec::new(), uncut);
    let mut state = State {
        objective,
        archive,
        evaluations: evaluations + 1,
        iterations: 0,
        planned: max_cuts * MAX_ITERATIONS,
    };
    let mut previous: (CutGenome, f64) = (Vec::new(), uncut.penalised());
    let mut run_bests = Vec::new();
    // The best genome of the last cut count whose cuts all split material: the base of
    // the next one's scouts when that count gained nothing over fewer cuts.
    let mut last_cutting: Option<CutGenome> = None;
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
        // Hybrid, one cut: the starts of the first restarts, best basin first.
        let mut basins: Vec<CutGenome> = Vec::new();
        let mut k_cutting: Option<(CutGenome, f64)> = None;
        // Whether extension runs came before the restarts.
        let mut extended = false;
        let (mut mean, mut sigma) = (random_genome(&mut start_rng), SIGMA_RANDOM);
        if improved {
            let lambda = default_lambda(5 * k);
            let per_lambda = if k == 1 {
                SCOUTS_PER_LAMBDA_ONE_CUT
            } else {
                SCOUTS_PER_LAMBDA
            };
            let mut scouts: Vec<CutGenome> = (0..per_lambda * lambda)
                .map(|_| random_genome(&mut start_rng))
                .collect();
            let base = if adaptive {
                scout_base(&previous.0, last_cutting.as_ref(), k)
            } else {
                previous.0.clone()
            };
            let mut with_previous = |cut: Cut| {
                let mut g = base.clone();
                g.push(cut);
                g
            };
            let mut planned: Vec<CutGenome> =
                axis_cuts().into_iter().map(&mut with_previous).collect();
            if !previous.0.is_empty() {
                planned.insert(0, with_previous(random_genome(&mut start_rng)[0]));
            }
            planned.extend(seeds.iter().filter(|g| g.len() == k).cloned());
            scouts.splice(0..0, planned);
            if adaptive {
                // The grid's cuts: alone for the first cut, added to the best so far
                // after it. A few random additions rarely land in the narrow basin of
                // a second cut that must meet one feature (fertility's arms).
                scouts.extend(model_grid_cuts(k == 1).into_iter().map(&mut with_previous));
                if k > 1 {
                    let piece = piece_grid_cuts(objective, &base);
                    scouts.extend(piece.into_iter().map(with_previous));
                }
            }
            let counted = state.evaluate_counted(&scouts);
            // Hybrid: start from the best scout whose every cut splits material. One
            // with an inert new cut often ties for best (a cut that misses adds no
            // piece), but CMA-ES cannot move a cut that changes nothing.
            let cutting = best_cutting(None, &counted, k);
            k_cutting = cutting.clone();
            let extensions = if adaptive && k > 1 {
                extension_starts(&counted, &base)
            } else {
                Vec::new()
            };
            let scored: Vec<(CutGenome, f64)> =
                counted.into_iter().map(|(g, v, _)| (g, v)).collect();
            if adaptive && k == 1 {
                basins = distinct_basins(&scored, ONE_CUT_BASINS);
            }
            best = scored.into_iter().fold(None, keep_best);
            let start = if adaptive {
                cutting.or(best.clone())
            } else {
                best.clone()
            };
            tracing::debug!(
                k,
                scouts = scouts.len(),
                best = best.as_ref().map_or(f64::NAN, |b| b.1),
                "cma-es scouts"
            );
            if let Some((g, _)) = start {
                mean = g;
                sigma = SIGMA_SEEDED;
            }
            // Hybrid, a further cut: first the new cut alone, from each of the scouts'
            // basins in turn, the cuts before it held (their cells and poses come from
            // the memo, so these runs are cheap); then all cuts together, close by.
            // One run of all cuts from the best scout found fertility_10pct's second
            // cut (a basin about 0.05 wide in each gene) on one seed in three.
            for (i, cut) in extensions.iter().enumerate() {
                if is_clean(&best) {
                    break;
                }
                let mut es = CmaEs::new(
                    cut.to_vec(),
                    SIGMA_LOCAL,
                    CmaConfig {
                        max_iterations: EXTEND_GENERATIONS,
                        tol_fun: TOL_FUN_MM2,
                        ..CmaConfig::default()
                    },
                );
                let cap = spent_before + BUDGET_EXTEND;
                if state.evaluations + (es.lambda() * EXTEND_GENERATIONS) as u64 > cap {
                    break;
                }
                let seed = rng::sub_seed(run_seed, EXTENSION_SEEDS + i as u64);
                let until = Until {
                    cap: Some(cap),
                    stall: None,
                };
                let run = state.run(&mut es, seed, &base, k, until, progress);
                k_cutting = run.cutting.into_iter().fold(k_cutting, keep_best);
                best = run.best.clone().into_iter().fold(best, keep_best);
                run_bests.extend(run.best.map(|(g, _)| g));
            }
            extended = !extensions.is_empty();
            if extended {
                tracing::debug!(
                    k,
                    spent = state.evaluations - spent_before,
                    best = best.as_ref().map_or(f64::NAN, |b| b.1),
                    "cma-es extensions ended"
                );
                if let Some((g, _)) = k_cutting.clone().or(best.clone()) {
                    mean = g;
                    sigma = SIGMA_LOCAL;
                }
            }
        }
        let budget = match k {
            1 if adaptive => BUDGET_ONE_CUT_HYBRID,
            1 => BUDGET_ONE_CUT,
            _ if adaptive => BUDGET_MORE_CUTS,
            _ => BUDGET_PER_K,
        };
        let mut lambda = None;
        let mut before_restart = best.as_ref().map_or(f64::INFINITY, |b| b.1);
        let mut misses = 0;
        for restart in 0u64.. {
            // Nothing left to remove (the scouts found a clean print): a run would
            // only wander among zeros until its budget ran out.
            if adaptive && is_clean(&best) {
                break;
            }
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
            // The budget of a k is a cap, not a hope: an IPOP restart's doubled
            // population may take 150 generations, and once ran the full bunny's five
            // cuts 3.4 times over their budget for nothing.
            let until = Until {
                cap: improved.then_some(spent_before + budget),
                stall: (adaptive && k == 1).then_some(STALL_GENERATIONS_ONE_CUT),
            };
            let run = state.run(&mut es, seed, &[], k, until, progress);
            k_cutting = run.cutting.into_iter().fold(k_cutting, keep_best);
            best = run.best.clone().into_iter().fold(best, keep_best);
            run_bests.extend(run.best.map(|(g, _)| g));
            let spent = state.evaluations - spent_before;
            tracing::debug!(
                k,
                restart,
                lambda = es.lambda(),
                spent,
                best = best.as_ref().map_or(f64::NAN, |b| b.1),
                "cma-es restart ended"
            );

            if !improved || spent + 2 * es.lambda() as u64 * 10 > budget {
                break;
            }
            // The first run from a seeded start often stalls where it began, and the
            // wider second one finds the better basin: the first does not count,
            // unless it set out from where the extension runs ended, close by.
            // After that, a restart that gained nothing means the basin is done; the
            // one-cut landscape is many-basined, so there it takes two in a row.
            let now = best.as_ref().map_or(f64::INFINITY, |b| b.1);
            let uncounted = if extended { 0 } else { basins.len().max(1) };
            if restart as usize >= uncounted {
                misses = if gains(before_restart, now) {
                    0
                } else {
                    misses + 1
                };
            }
            before_restart = now;
            let patience = if k == 1 { 2 } else { 1 };
            if adaptive && (misses >= patience || now <= 0.0) {
                break;
            }
            if let Some(next) = basins.get(restart as usize + 1) {
                // The next basin the scouts found, at the default population.
                mean = next.clone();
                sigma = SIGMA_SEEDED;
                continue;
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
        last_cutting = k_cutting.map(|(g, _)| g);
        let Some(best) = best else { break };
        // The paper's rule: stop once k cuts are no better than k − 1. Seeded runs go
        // on: one k that found nothing better does not mean k + 1 will not, and the
        // next start still holds the best cuts found so far; the adaptive schedule
        // stops at the first k past the third that gains nothing, or that ends with
        // the choice settled.
        let gained = gains(previous.1, best.1);
        if best.1 < previous.1 {
            previous = best;
        } else if !improved {
            break;
        }
        if adaptive && is_last_cut_count(k, gained, previous.1, config.settled_mm2) {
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
        run_bests,
    }
}

/// Hybrid: basins the one-cut search starts in before its IPOP restarts.
const ONE_CUT_BASINS: usize = 3;
/// Genes farther apart than this (largest difference) are in different basins.
const BASIN_SEPARATION: f64 = 0.2;

/// Extension runs seed their streams from here on, clear of the restarts' numbers.
const EXTENSION_SEEDS: u64 = 1 << 32;

/// Hybrid: the new cuts of the scouts that add one cut to `base`, every cut splitting
/// material, from distinct basins, best first (at most [`EXTEND_BASINS`]).
fn extension_starts(counted: &[(CutGenome, f64, u32)], base: &CutGenome) -> Vec<Cut> {
    let k = base.len() + 1;
    let extending: Vec<(CutGenome, f64)> = counted
        .iter()
        .filter(|(g, _, cuts)| g.len() == k && *cuts as usize == k && g[..k - 1] == base[..])
        .map(|(g, v, _)| (vec![g[k - 1]], *v))
        .collect();
    distinct_basins(&extending, EXTEND_BASINS)
        .into_iter()
        .map(|g| g[0])
        .collect()
}

/// Up to `count` of the best scored genomes, no two within [`BASIN_SEPARATION`] of
/// each other in every gene, best first (feasible ones only).
fn distinct_basins(scored: &[(CutGenome, f64)], count: usize) -> Vec<CutGenome> {
    let mut order: Vec<usize> = (0..scored.len()).collect();
    order.sort_by(|&a, &b| scored[a].1.total_cmp(&scored[b].1));
    let mut picked: Vec<CutGenome> = Vec::new();
    for i in order {
        let (g, v) = &scored[i];
        if picked.len() == count || *v >= crate::search::fitness::INFEASIBLE_OFFSET {
            break;
        }
        let apart = |p: &CutGenome| {
            p.len() != g.len()
                || p.concat()
                    .iter()
                    .zip(g.concat())
                    .any(|(x, y)| (x - y).abs() > BASIN_SEPARATION)
        };
        if picked.iter().all(apart) {
            picked.push(g.clone());
        }
    }
    picked
}

struct State<'a> {
    objective: &'a Objective,
    archive: Archive,
    evaluations: u64,
    iterations: usize,
    planned: usize,
}

/// When a run ends, besides converging or reaching its generations.
#[derive(Clone, Copy, Debug)]
struct Until {
    /// Before its next generation would take the evaluations past this count.
    cap: Option<u64>,
    /// After this many generations without a gain (see [`gains`]).
    stall: Option<usize>,
}

/// What one CMA-ES run found.
#[derive(Default)]
struct Run {
    /// Its best genome and value.
    best: Option<(CutGenome, f64)>,
    /// Its best genome whose every cut splits material.
    cutting: Option<(CutGenome, f64)>,
}

impl State<'_> {
    /// Runs `es` until it stops, or as `until` says. Each candidate's cuts follow
    /// `prefix`, cuts the run holds fixed; `k` is the length of the genomes.
    fn run(
        &mut self,
        es: &mut CmaEs,
        seed: u64,
        prefix: &[Cut],
        k: usize,
        until: Until,
        progress: &mut dyn FnMut(Progress),
    ) -> Run {
        let mut run = Run::default();
        let (mut generation, mut last_gain, mut gained_to) = (0, 0, f64::INFINITY);
        loop {
            generation += 1;
            let candidates = es.ask(seed);
            let genomes: Vec<CutGenome> = candidates
                .iter()
                .map(|x| [prefix, &genome_from_genes(x)].concat())
                .collect();
            let counted = self.evaluate_counted(&genomes);
            run.cutting = best_cutting(run.cutting, &counted, k);
            let values: Vec<f64> = counted.iter().map(|c| c.1).collect();
            run.best = counted
                .into_iter()
                .map(|(g, v, _)| (g, v))
                .fold(run.best, keep_best);
            self.iterations += 1;
            progress(self.progress());
            if es.tell(&candidates, &values).is_some() {
                return run;
            }
            if until
                .cap
                .is_some_and(|cap| self.evaluations + es.lambda() as u64 > cap)
            {
                return run;
            }
            let now = run.best.as_ref().map_or(f64::INFINITY, |b| b.1);
            if gains(gained_to, now) {
                (last_gain, gained_to) = (generation, now);
            }
            if until.stall.is_some_and(|w| generation - last_gain >= w) {
                return run;
            }
        }
    }

    /// Evaluates in parallel and records every result: (genome, penalised value,
    /// effective cuts) for each.
    fn evaluate_counted(&mut self, genomes: &[CutGenome]) -> Vec<(CutGenome, f64, u32)> {
        let scores = evaluate_all(self.objective, genomes);
        self.evaluations += scores.len() as u64;
        genomes
            .iter()
            .zip(scores)
            .map(|(g, f)| {
                self.archive.offer(g, f);
                (g.clone(), f.penalised(), f.cuts)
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

/// Hybrid: the genome the scouts of `k` cuts add a cut to. That is the best so far,
/// unless the last cut count gained nothing, so that the best has fewer than k − 1
/// cuts: cuts added to it would search that count again (fertility_10pct's third cuts
/// did), so they go on the last count's best genome whose cuts all split material.
fn scout_base(best: &CutGenome, last_cutting: Option<&CutGenome>, k: usize) -> CutGenome {
    match last_cutting {
        Some(g) if best.len() + 1 < k && g.len() + 1 == k => g.clone(),
        _ => best.clone(),
    }
}

/// The better of `best` and the best of `counted` with `k` cuts that all split material.
fn best_cutting(
    best: Option<(CutGenome, f64)>,
    counted: &[(CutGenome, f64, u32)],
    k: usize,
) -> Option<(CutGenome, f64)> {
    counted
        .iter()
        .filter(|(g, _, cuts)| g.len() == k && *cuts as usize == k)
        .map(|(g, v, _)| (g.clone(), *v))
        .fold(best, keep_best)
}

/// Whether `best` leaves nothing to remove.
fn is_clean(best: &Option<(CutGenome, f64)>) -> bool {
    best.as_ref().is_some_and(|b| b.1 <= 0.0)
}

/// The better of two (genome, value) pairs; the earlier wins ties.
fn keep_best(best: Option<(CutGenome, f64)>, next: (CutGenome, f64)) -> Option<(CutGenome, f64)> {
    match best {
        Some(b) if b.1 <= next.1 => Some(b),
        _ => Some(next),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::{Method, ObjectiveConfig, search};
    use crate::test_meshes::synthetic_solid;

    fn objective(name: &str) -> Option<Objective> {
        let m = synthetic_solid(name)?;
        let frame = m.aabb()?;
        let volume = m.signed_volume();
        Some(Objective::new(m, frame, volume, ObjectiveConfig::default()))
    }

    fn run(objective: &Objective, method: Method, max_cuts: usize, threads: usize) -> Outcome {
        let config = SearchConfig {
            method,
            max_cuts,
            seed: 5,
            ..SearchConfig::default()
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| search(objective, &config, &mut |_| {}))
    }

    #[test]
    fn cuts_are_added_to_a_genome_one_cut_short() {
        let cut = |x: f64| [x, 0.5, 0.5, 0.0, 0.0];
        let one = vec![cut(0.3)];
        let two = vec![cut(0.4), cut(0.6)];
        // The second cut count gained nothing: its best cutting pair is the base.
        assert_eq!(scout_base(&one, Some(&two), 3), two);
        // It gained: the best so far is the pair itself.
        assert_eq!(scout_base(&two, Some(&two), 3), two);
        // Nothing of the last count split material, or it is not one cut short.
        assert_eq!(scout_base(&one, None, 3), one);
        assert_eq!(scout_base(&one, Some(&one), 3), one);
        assert_eq!(scout_base(&one, Some(&two), 2), one);
    }

    #[test]
    fn extensions_start_from_distinct_cutting_additions_to_the_base_best_first() {
        let cut = |x: f64| [x, 0.5, 0.5, 0.0, 0.0];
        let base = vec![cut(0.3)];
        let with = |x: f64| vec![cut(0.3), cut(x)];
        let counted = vec![
            (with(0.6), 40.0, 2),
            // Inert: its new cut splits nothing, so an extension could not move it.
            (with(0.9), 10.0, 1),
            // Not an addition to the base.
            (vec![cut(0.4), cut(0.7)], 5.0, 2),
            // The same basin as the 40.0 (within the separation), worse.
            (with(0.65), 45.0, 2),
            (with(0.1), 30.0, 2),
            (with(0.2), f64::INFINITY, 2),
        ];
        // Best first; the infeasible one is no start.
        assert_eq!(extension_starts(&counted, &base), vec![cut(0.1), cut(0.6)]);
    }

    /// A search state on `objective` that has evaluated nothing yet.
    fn fresh_state(objective: &Objective) -> State<'_> {
        State {
            objective,
            archive: Archive::default(),
            evaluations: 0,
            iterations: 0,
            planned: 1,
        }
    }

    #[test]
    fn a_run_holds_its_prefix_fixed_and_stops_at_its_cap() {
        let Some(obj) = objective("mushroom") else {
            return;
        };
        let prefix = vec![[0.5, 0.5, 0.9, 0.0, 0.0]];
        let mut state = fresh_state(&obj);
        let mut es = CmaEs::new(
            vec![0.5, 0.5, 0.4, 0.0, 0.0],
            SIGMA_LOCAL,
            CmaConfig::default(),
        );
        let until = Until {
            cap: Some(40),
            stall: None,
        };
        let run = state.run(&mut es, 3, &prefix, 2, until, &mut |_| {});
        let (genome, _) = run.best.expect("a best");
        assert_eq!(genome.len(), 2);
        assert_eq!(genome[0], prefix[0]);
        assert!(state.evaluations <= 40, "{}", state.evaluations);
        assert!(state.evaluations > 40 - es.lambda() as u64);
    }

    #[test]
    fn a_run_that_gains_nothing_ends_after_its_stall_generations() {
        let Some(obj) = objective("mushroom") else {
            return;
        };
        let mut state = fresh_state(&obj);
        // A plane through a corner of the box, tilted away from the model: every
        // candidate near it cuts nothing, so only the first generation gains. A span
        // of values that never converges leaves the stall to end the run.
        let mut es = CmaEs::new(
            vec![0.0, 0.0, 0.0, 0.7, 0.25],
            1e-3,
            CmaConfig {
                tol_fun: -1.0,
                ..CmaConfig::default()
            },
        );
        let until = Until {
            cap: None,
            stall: Some(3),
        };
        state.run(&mut es, 3, &[], 1, until, &mut |_| {});
        assert_eq!(state.iterations, 4);
    }

    #[test]
    fn a_gain_needs_both_a_share_and_an_amount() {
        assert!(gains(100.0, 98.0));
        assert!(!gains(100.0, 99.5), "0.5 % of the value is no gain");
        assert!(!gains(10.0, 9.7), "0.3 mm² is no gain");
        assert!(gains(10.0, 9.0));
        assert!(!gains(5.0, 5.0) && !gains(5.0, 6.0));
        assert!(
            gains(f64::INFINITY, 3.0),
            "a first feasible value is a gain"
        );
    }

    #[test]
    fn more_cuts_are_tried_until_they_gain_nothing_or_the_choice_is_settled() {
        // Below the minimum cut counts, always on.
        assert!(!is_last_cut_count(2, false, 50.0, 100.0));
        // Gaining and not yet within the tolerance of a clean print: on.
        assert!(!is_last_cut_count(3, true, 150.0, 100.0));
        // Within it (the bunny: 1 cut, 82 mm², tolerance 139 mm²): done.
        assert!(is_last_cut_count(3, true, 50.0, 100.0));
        // Gaining nothing: done.
        assert!(is_last_cut_count(4, false, 150.0, 100.0));
        // No tolerance (a library caller's default): only a clean print settles it.
        assert!(!is_last_cut_count(3, true, 1e-6, 0.0));
        assert!(is_last_cut_count(3, true, 0.0, 0.0));
    }

    #[test]
    fn the_hybrid_leaves_a_model_that_prints_clean_uncut() {
        let Some(obj) = objective("t_shape") else {
            return;
        };
        let o = run(&obj, Method::Hybrid, 3, 2);
        assert_eq!(o.evaluations, 1);
        assert_eq!(o.front.len(), 1);
        assert_eq!(o.front[0].fitness.cuts, 0);
    }

    #[test]
    fn the_hybrid_gives_the_same_front_on_one_and_two_threads() {
        let Some(obj) = objective("mushroom") else {
            return;
        };
        let one = run(&obj, Method::Hybrid, 3, 1);
        let two = run(&obj, Method::Hybrid, 3, 2);
        assert!(one.evaluations > 100, "{}", one.evaluations);
        assert_eq!(one.front, two.front);
        assert_eq!(one.evaluations, two.evaluations);
    }

    #[test]
    fn a_cut_count_spends_no_more_than_its_budget() {
        // The mushroom is clean with one cut, so the fixed schedule stops after k = 1,
        // having restarted with doubled populations until the budget ran out.
        let Some(obj) = objective("mushroom") else {
            return;
        };
        let fixed = run(&obj, Method::Cmaes, 6, 2);
        assert!(
            fixed.evaluations > BUDGET_ONE_CUT / 2 && fixed.evaluations <= 1 + BUDGET_ONE_CUT,
            "{}",
            fixed.evaluations
        );
    }

    #[test]
    fn the_hybrid_spends_less_than_fixed_budgets_for_the_same_answer() {
        // The mushroom needs one cut. Once it has reached 0 the hybrid stops, where
        // the fixed schedule restarts until the one-cut budget is spent.
        let Some(obj) = objective("mushroom") else {
            return;
        };
        let hybrid = run(&obj, Method::Hybrid, 6, 2);
        let fixed = run(&obj, Method::Cmaes, 6, 2);
        let best = |o: &Outcome| {
            o.front
                .iter()
                .filter(|s| s.fitness.cuts <= 1)
                .map(|s| s.fitness.overhang_mm2)
                .fold(f64::INFINITY, f64::min)
        };
        assert!(best(&hybrid) < 1e-9, "{:?}", hybrid.front);
        assert!(best(&fixed) < 1e-9, "{:?}", fixed.front);
        assert!(
            hybrid.evaluations < fixed.evaluations,
            "{} ≥ {}",
            hybrid.evaluations,
            fixed.evaluations
        );
    }
}
