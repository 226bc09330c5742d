//! NSGA-II (Deb et al. 2002) as an ask/tell engine, generic over the genome and the score.
//!
//! One generation is: [`Nsga2::ask`] breeds offspring by binary tournament and a
//! [`Variation`] operator; the caller evaluates them (in parallel, in any order);
//! [`Nsga2::tell`] keeps the best of parents ∪ offspring by non-dominated sorting and
//! crowding distance. [`Nsga2::step`] does all three with rayon.
//!
//! Reproducibility: offspring pair `p` of generation `g` draws only from
//! `rng::stream(seed, g, p)`, and every tie (tournament, front truncation) is broken
//! by index, so one seed gives the same population bit for bit on any thread count.

pub mod ops;
pub mod sort;

use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::search::fitness::{Fitness, Score};
use crate::search::rng;

pub use ops::{CutVariation, random_genome};
pub use sort::{crowding_distance, non_dominated_sort};

/// A genome with its score.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Individual<G, F = Fitness> {
    /// The genome.
    pub genome: G,
    /// Its score.
    pub fitness: F,
}

/// Settings of an NSGA-II run (the paper's: population 50, 50 generations).
///
/// Crossover and mutation rates belong to the [`Variation`] operator, not here.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Nsga2Config {
    /// Individuals kept per generation, and offspring bred per generation.
    pub population: usize,
    /// Generations [`Nsga2::run`] performs after the initial population.
    pub generations: usize,
}

impl Default for Nsga2Config {
    fn default() -> Self {
        Nsga2Config {
            population: 50,
            generations: 50,
        }
    }
}

/// Breeds two children from two parents (crossover and mutation), drawing only from `rng`.
pub trait Variation<G> {
    /// Two children of `a` and `b`.
    fn vary(&self, a: &G, b: &G, rng: &mut ChaCha8Rng) -> (G, G);
}

/// The NSGA-II state: the current population with its ranks and crowding distances.
#[derive(Clone, Debug)]
pub struct Nsga2<G, F = Fitness> {
    config: Nsga2Config,
    population: Vec<Individual<G, F>>,
    /// Front number of each individual (0 = non-dominated).
    rank: Vec<usize>,
    /// Crowding distance of each individual within its front.
    crowding: Vec<f64>,
    generation: u64,
    evaluations: u64,
}

impl<G, F> Nsga2<G, F>
where
    G: Clone + Send + Sync,
    F: Score + Clone + Send + Sync,
{
    /// Starts from an evaluated initial population; if it is larger than
    /// `config.population` it is cut down by the same elitist selection as [`tell`](Self::tell).
    pub fn new(config: Nsga2Config, initial: Vec<Individual<G, F>>) -> Self {
        let evaluations = initial.len() as u64;
        let mut engine = Nsga2 {
            config,
            population: Vec::new(),
            rank: Vec::new(),
            crowding: Vec::new(),
            generation: 0,
            evaluations,
        };
        engine.select(initial);
        engine
    }

    /// `config.population` offspring of the current population (none if it is empty).
    ///
    /// Pair `p` picks both parents by binary tournament (lower rank, then larger
    /// crowding distance, then lower index) and varies them, all with
    /// `rng::stream(seed, generation, p)`; an odd population drops the last pair's
    /// second child.
    pub fn ask(&self, seed: u64, variation: &impl Variation<G>) -> Vec<G> {
        let n = self.config.population;
        if self.population.is_empty() {
            return Vec::new();
        }
        let mut offspring = Vec::with_capacity(n + 1);
        for pair in 0..n.div_ceil(2) {
            let mut rng = rng::stream(seed, self.generation, pair as u64);
            let a = self.tournament(&mut rng);
            let b = self.tournament(&mut rng);
            let (c1, c2) = variation.vary(
                &self.population[a].genome,
                &self.population[b].genome,
                &mut rng,
            );
            offspring.push(c1);
            offspring.push(c2);
        }
        offspring.truncate(n);
        offspring
    }

    /// Elitist environmental selection: parents ∪ `offspring` (parents first, each in
    /// order), sorted into fronts, whole fronts kept while they fit, the last one
    /// truncated by descending crowding distance (ties by index). Advances the generation.
    pub fn tell(&mut self, offspring: Vec<Individual<G, F>>) {
        self.evaluations += offspring.len() as u64;
        let mut union = std::mem::take(&mut self.population);
        union.extend(offspring);
        self.select(union);
        self.generation += 1;
    }

    /// One generation: ask, evaluate every offspring with `evaluate` in parallel
    /// (rayon keeps the order, so the result does not depend on the thread count), tell.
    pub fn step<V, E>(&mut self, seed: u64, variation: &V, evaluate: E)
    where
        V: Variation<G>,
        E: Fn(&G) -> F + Sync,
    {
        let genomes = self.ask(seed, variation);
        let scored: Vec<Individual<G, F>> = genomes
            .into_par_iter()
            .map(|genome| {
                let fitness = evaluate(&genome);
                Individual { genome, fitness }
            })
            .collect();
        self.tell(scored);
    }

    /// Runs [`step`](Self::step) until `config.generations` generations are done.
    pub fn run<V, E>(&mut self, seed: u64, variation: &V, evaluate: E)
    where
        V: Variation<G>,
        E: Fn(&G) -> F + Sync,
    {
        while !self.is_done() {
            self.step(seed, variation, &evaluate);
        }
    }

    /// Whether `config.generations` generations have been told.
    pub fn is_done(&self) -> bool {
        self.generation >= self.config.generations as u64
    }

    /// The non-dominated individuals (rank 0), in population order. When any individual
    /// is feasible these are all feasible; otherwise they are the least-violating ones.
    /// Individuals with equal objectives all appear.
    pub fn front(&self) -> Vec<&Individual<G, F>> {
        self.population
            .iter()
            .zip(&self.rank)
            .filter(|(_, r)| **r == 0)
            .map(|(ind, _)| ind)
            .collect()
    }

    /// The current population, fronts in order.
    pub fn population(&self) -> &[Individual<G, F>] {
        &self.population
    }

    /// Front number of each individual of [`population`](Self::population).
    pub fn ranks(&self) -> &[usize] {
        &self.rank
    }

    /// Crowding distance of each individual of [`population`](Self::population).
    pub fn crowding(&self) -> &[f64] {
        &self.crowding
    }

    /// Generations told so far (0 for the initial population).
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Evaluations seen so far: the initial population plus every told offspring.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// The run's settings.
    pub fn config(&self) -> &Nsga2Config {
        &self.config
    }

    /// Binary tournament: two uniform picks, the better by (rank, crowding, index).
    fn tournament(&self, rng: &mut ChaCha8Rng) -> usize {
        let n = self.population.len();
        let (i, j) = (rng::below(rng, n), rng::below(rng, n));
        if self.better(j, i) { j } else { i }
    }

    /// Crowded comparison: lower rank wins, then larger crowding distance, then lower index.
    fn better(&self, a: usize, b: usize) -> bool {
        match self.rank[a].cmp(&self.rank[b]) {
            std::cmp::Ordering::Less => true,
            std::cmp::Ordering::Greater => false,
            std::cmp::Ordering::Equal => match self.crowding[a].total_cmp(&self.crowding[b]) {
                std::cmp::Ordering::Greater => true,
                std::cmp::Ordering::Less => false,
                std::cmp::Ordering::Equal => a < b,
            },
        }
    }

    /// Keeps the best `config.population` of `pool` and recomputes ranks and crowding.
    fn select(&mut self, pool: Vec<Individual<G, F>>) {
        let keep = self.config.population.min(pool.len());
        let fitness: Vec<&F> = pool.iter().map(|ind| &ind.fitness).collect();
        let fronts = non_dominated_sort(&fitness);
        let mut chosen: Vec<usize> = Vec::with_capacity(keep);
        for front in &fronts {
            if chosen.len() + front.len() <= keep {
                chosen.extend(front);
                continue;
            }
            let distance = crowding_distance(&fitness, front);
            let mut order: Vec<usize> = (0..front.len()).collect();
            // Stable: equal distances keep index order.
            order.sort_by(|&a, &b| distance[b].total_cmp(&distance[a]));
            chosen.extend(order.iter().take(keep - chosen.len()).map(|&k| front[k]));
            break;
        }
        let mut slots: Vec<Option<Individual<G, F>>> = pool.into_iter().map(Some).collect();
        self.population = chosen.iter().filter_map(|&i| slots[i].take()).collect();
        self.assign_rank_and_crowding();
    }

    fn assign_rank_and_crowding(&mut self) {
        let fitness: Vec<&F> = self.population.iter().map(|ind| &ind.fitness).collect();
        let fronts = non_dominated_sort(&fitness);
        self.rank = sort::ranks(&fronts, fitness.len());
        self.crowding = vec![0.0; fitness.len()];
        for front in &fronts {
            for (&i, d) in front.iter().zip(crowding_distance(&fitness, front)) {
                self.crowding[i] = d;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ZDT scores: two real objectives, always feasible.
    #[derive(Clone, Copy, Debug, PartialEq)]
    struct Zdt([f64; 2]);

    impl Score for Zdt {
        fn objectives(&self) -> [f64; 2] {
            self.0
        }
        fn violation(&self) -> f64 {
            0.0
        }
    }

    fn zdt_g(x: &[f64]) -> f64 {
        1.0 + 9.0 * x[1..].iter().sum::<f64>() / (x.len() - 1) as f64
    }

    fn zdt1(x: &[f64]) -> Zdt {
        let g = zdt_g(x);
        Zdt([x[0], g * (1.0 - (x[0] / g).sqrt())])
    }

    fn zdt2(x: &[f64]) -> Zdt {
        let g = zdt_g(x);
        Zdt([x[0], g * (1.0 - (x[0] / g).powi(2))])
    }

    /// Test-only real-coded operators: bounded SBX (η = 15) and polynomial mutation
    /// (η = 20, rate 1/n), Deb's usual settings for ZDT.
    struct Sbx {
        crossover_prob: f64,
        eta_c: f64,
        eta_m: f64,
    }

    impl Sbx {
        fn spread(&self, u: f64, beta: f64) -> f64 {
            let alpha = 2.0 - beta.powf(-(self.eta_c + 1.0));
            if u <= 1.0 / alpha {
                (u * alpha).powf(1.0 / (self.eta_c + 1.0))
            } else {
                (1.0 / (2.0 - u * alpha)).powf(1.0 / (self.eta_c + 1.0))
            }
        }

        fn mutate(&self, x: &mut [f64], rng: &mut ChaCha8Rng) {
            let rate = 1.0 / x.len() as f64;
            for xi in x.iter_mut() {
                if rng::uniform(rng) >= rate {
                    continue;
                }
                let u = rng::uniform(rng);
                let p = 1.0 / (self.eta_m + 1.0);
                let dq = if u < 0.5 {
                    let v = 2.0 * u + (1.0 - 2.0 * u) * (1.0 - *xi).powf(self.eta_m + 1.0);
                    v.powf(p) - 1.0
                } else {
                    let v = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * xi.powf(self.eta_m + 1.0);
                    1.0 - v.powf(p)
                };
                *xi = (*xi + dq).clamp(0.0, 1.0);
            }
        }
    }

    impl Variation<Vec<f64>> for Sbx {
        fn vary(&self, a: &Vec<f64>, b: &Vec<f64>, rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>) {
            let (mut c1, mut c2) = (a.clone(), b.clone());
            if rng::uniform(rng) < self.crossover_prob {
                for i in 0..c1.len() {
                    if rng::uniform(rng) >= 0.5 || (c1[i] - c2[i]).abs() < 1e-14 {
                        continue;
                    }
                    let (y1, y2) = (c1[i].min(c2[i]), c1[i].max(c2[i]));
                    let u = rng::uniform(rng);
                    let bq1 = self.spread(u, 1.0 + 2.0 * y1 / (y2 - y1));
                    let bq2 = self.spread(u, 1.0 + 2.0 * (1.0 - y2) / (y2 - y1));
                    let lo = (0.5 * (y1 + y2 - bq1 * (y2 - y1))).clamp(0.0, 1.0);
                    let hi = (0.5 * (y1 + y2 + bq2 * (y2 - y1))).clamp(0.0, 1.0);
                    if rng::uniform(rng) < 0.5 {
                        (c1[i], c2[i]) = (lo, hi);
                    } else {
                        (c1[i], c2[i]) = (hi, lo);
                    }
                }
            }
            self.mutate(&mut c1, rng);
            self.mutate(&mut c2, rng);
            (c1, c2)
        }
    }

    const SBX: Sbx = Sbx {
        crossover_prob: 0.9,
        eta_c: 15.0,
        eta_m: 20.0,
    };

    fn initial(
        seed: u64,
        n: usize,
        dim: usize,
        f: fn(&[f64]) -> Zdt,
    ) -> Vec<Individual<Vec<f64>, Zdt>> {
        (0..n)
            .map(|i| {
                let mut r = rng::stream(seed, u64::MAX, i as u64);
                let genome: Vec<f64> = (0..dim).map(|_| rng::uniform(&mut r)).collect();
                let fitness = f(&genome);
                Individual { genome, fitness }
            })
            .collect()
    }

    /// Generational distance (mean distance to the true front, sampled at 10⁴ + 1
    /// points) and Deb's spread Δ of a ZDT front.
    fn gd_and_spread(front: &[[f64; 2]], true_f2: fn(f64) -> f64) -> (f64, f64) {
        let truth: Vec<[f64; 2]> = (0..=10_000)
            .map(|i| {
                let f1 = i as f64 / 10_000.0;
                [f1, true_f2(f1)]
            })
            .collect();
        let dist =
            |a: &[f64; 2], b: &[f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        let gd = front
            .iter()
            .map(|p| {
                truth
                    .iter()
                    .map(|t| dist(p, t))
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / front.len() as f64;
        let mut sorted = front.to_vec();
        sorted.sort_by(|a, b| a[0].total_cmp(&b[0]));
        sorted.dedup();
        let gaps: Vec<f64> = sorted.windows(2).map(|w| dist(&w[0], &w[1])).collect();
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        let d_first = dist(&sorted[0], &truth[0]);
        let d_last = dist(&sorted[sorted.len() - 1], &truth[truth.len() - 1]);
        let spread = (d_first + d_last + gaps.iter().map(|g| (g - mean).abs()).sum::<f64>())
            / (d_first + d_last + gaps.len() as f64 * mean);
        (gd, spread)
    }

    fn run_zdt(seed: u64, generations: usize, f: fn(&[f64]) -> Zdt) -> Nsga2<Vec<f64>, Zdt> {
        let config = Nsga2Config {
            population: 100,
            generations,
        };
        let mut engine = Nsga2::new(config, initial(seed, 100, 30, f));
        engine.run(seed, &SBX, |g: &Vec<f64>| f(g));
        engine
    }

    /// Runs ZDT with population 100 and checks the front: generational distance below
    /// `max_gd`, Deb's spread Δ below 0.5, f1 covering [0.02, 0.98].
    fn check_zdt(
        name: &str,
        generations: usize,
        max_gd: f64,
        f: fn(&[f64]) -> Zdt,
        true_f2: fn(f64) -> f64,
    ) {
        let engine = run_zdt(7, generations, f);
        assert_eq!(engine.generation(), generations as u64);
        assert_eq!(engine.evaluations(), 100 * (generations as u64 + 1));
        let front: Vec<[f64; 2]> = engine.front().iter().map(|i| i.fitness.0).collect();
        let (gd, spread) = gd_and_spread(&front, true_f2);
        let lo = front.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
        let hi = front.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
        eprintln!(
            "{name} after {generations} generations: {} points on the front, GD {gd:.5}, \
             spread Δ {spread:.3}, f1 in [{lo:.4}, {hi:.4}]",
            front.len()
        );
        assert!(gd < max_gd, "{name}: GD {gd}");
        assert!(spread < 0.5, "{name}: spread {spread}");
        assert!(lo < 0.02 && hi > 0.98, "{name}: f1 range [{lo}, {hi}]");
        assert!(front.len() >= 90, "{name}: {} points", front.len());
    }

    // GD here is the mean distance to the true front (stricter than Deb's
    // √(Σd²)/N). Seed 7 gives 0.019 (ZDT1) and 0.023 (ZDT2) after 100 generations,
    // 0.0022 and 0.0032 after 200: the bounds leave room for other seeds.

    #[test]
    fn zdt1_reaches_the_true_front() {
        check_zdt("ZDT1", 100, 0.05, zdt1, |f1| 1.0 - f1.sqrt());
        check_zdt("ZDT1", 200, 0.01, zdt1, |f1| 1.0 - f1.sqrt());
    }

    #[test]
    fn zdt2_reaches_the_true_front() {
        check_zdt("ZDT2", 100, 0.05, zdt2, |f1| 1.0 - f1 * f1);
        check_zdt("ZDT2", 200, 0.01, zdt2, |f1| 1.0 - f1 * f1);
    }

    fn bits(engine: &Nsga2<Vec<f64>, Zdt>) -> Vec<u64> {
        engine
            .population()
            .iter()
            .flat_map(|i| i.genome.iter().chain(&i.fitness.0).map(|x| x.to_bits()))
            .collect()
    }

    #[test]
    fn same_seed_same_population_on_any_thread_count() {
        let short = |threads: usize, seed: u64| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool");
            pool.install(|| {
                let config = Nsga2Config {
                    population: 30,
                    generations: 15,
                };
                let mut engine = Nsga2::new(config, initial(seed, 30, 10, zdt1));
                engine.run(seed, &SBX, |g: &Vec<f64>| zdt1(g));
                bits(&engine)
            })
        };
        let one = short(1, 3);
        assert_eq!(one, short(2, 3));
        assert_eq!(one, short(4, 3));
        assert_ne!(one, short(1, 4));
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let empty: Nsga2<Vec<f64>, Zdt> = Nsga2::new(Nsga2Config::default(), Vec::new());
        assert!(empty.ask(1, &SBX).is_empty());
        assert!(empty.front().is_empty());

        let zero = Nsga2Config {
            population: 0,
            generations: 3,
        };
        let mut engine = Nsga2::new(zero, initial(1, 5, 3, zdt1));
        assert!(engine.population().is_empty());
        engine.run(1, &SBX, |g: &Vec<f64>| zdt1(g));
        assert_eq!(engine.generation(), 3);

        // NaN scores sort last and never reach the front while real ones exist.
        let config = Nsga2Config {
            population: 4,
            generations: 2,
        };
        let mut pop = initial(2, 4, 3, zdt1);
        pop[1].fitness = Zdt([f64::NAN, f64::NAN]);
        let mut engine = Nsga2::new(config, pop);
        assert!(engine.front().iter().all(|i| !i.fitness.0[0].is_nan()));
        engine.run(2, &SBX, |g| {
            if g[0] > 0.5 {
                Zdt([f64::NAN, 0.0])
            } else {
                zdt1(g)
            }
        });
        assert_eq!(engine.population().len(), 4);
    }

    #[test]
    fn oversized_initial_population_is_selected_down() {
        let config = Nsga2Config {
            population: 10,
            generations: 0,
        };
        let engine = Nsga2::new(config, initial(5, 40, 5, zdt1));
        assert_eq!(engine.population().len(), 10);
        assert_eq!(engine.evaluations(), 40);
        assert!(engine.ranks().windows(2).all(|w| w[0] <= w[1]));
        assert_eq!(engine.ask(5, &SBX).len(), 10);
    }
}
