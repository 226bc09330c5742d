//! The paper's variation operators for cleave's genome, a variable-length list of cuts.
//!
//! A cut is 5 genes in [0, 1]: the point (x, y, z as fractions of the bounding box),
//! then the angles `a`, `b` of the normal. Macro crossover trades whole cuts, micro
//! crossover trades a point or the angles of one cut, order mutation reorders cuts
//! (order shapes the BSP tree), Gaussian mutation nudges one cut's point or angles.
//! Every child leaves with 1..=max_cuts cuts and every gene in [0, 1].

use rand_chacha::ChaCha8Rng;

use super::Variation;
use crate::search::rng;

pub use crate::search::genome::{Cut, CutGenome};

/// Gene indices of a cut's point.
const POINT: std::ops::Range<usize> = 0..3;
/// Gene indices of a cut's angles.
const ANGLES: std::ops::Range<usize> = 3..5;

/// The paper's crossover and mutation for [`CutGenome`]s.
///
/// Per pair: with `crossover_prob` a crossover, macro with `macro_prob` and micro
/// otherwise. Then per child, independently: Gaussian mutation with `mutation_prob`,
/// order mutation with `order_prob`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CutVariation {
    /// Most cuts a genome may have (at least 1 is always used).
    pub max_cuts: usize,
    /// Probability that a pair is crossed over at all.
    pub crossover_prob: f64,
    /// Share of crossovers that are macro (whole cuts) rather than micro (one cut's genes).
    pub macro_prob: f64,
    /// Probability that a child gets Gaussian noise on one cut's point or angles.
    pub mutation_prob: f64,
    /// Probability that a child's cut order is mutated (two cuts swapped).
    pub order_prob: f64,
    /// Standard deviation of the Gaussian mutation, in gene units.
    pub sigma: f64,
}

impl Default for CutVariation {
    fn default() -> Self {
        CutVariation {
            max_cuts: 6,
            crossover_prob: 0.9,
            macro_prob: 0.5,
            mutation_prob: 0.3,
            order_prob: 0.1,
            sigma: 0.1,
        }
    }
}

impl Variation<CutGenome> for CutVariation {
    fn vary(&self, a: &CutGenome, b: &CutGenome, rng: &mut ChaCha8Rng) -> (CutGenome, CutGenome) {
        let max_cuts = self.max_cuts.max(1);
        let (mut c1, mut c2) = if rng::uniform(rng) < self.crossover_prob {
            if rng::uniform(rng) < self.macro_prob {
                macro_crossover(a, b, max_cuts, rng)
            } else {
                micro_crossover(a, b, rng)
            }
        } else {
            (a.clone(), b.clone())
        };
        for child in [&mut c1, &mut c2] {
            if rng::uniform(rng) < self.mutation_prob {
                gaussian_mutation(child, self.sigma, rng);
            }
            if rng::uniform(rng) < self.order_prob {
                order_mutation(child, rng);
            }
            repair(child, max_cuts, rng);
        }
        (c1, c2)
    }
}

/// A random genome for the initial population: 1..=max_cuts cuts (uniform), uniform genes.
pub fn random_genome(rng: &mut ChaCha8Rng, max_cuts: usize) -> CutGenome {
    let len = 1 + rng::below(rng, max_cuts.max(1));
    (0..len).map(|_| random_cut(rng)).collect()
}

/// Macro crossover: every cut of both parents goes to one child or the other (a fair
/// coin, `a`'s cuts leaning to the first child, `b`'s to the second), children keep
/// the parents' depth order (cut i of `a`, then cut i of `b`, for i = 0, 1, …).
/// Lengths are then fixed up to 1..=max_cuts by moving cuts between the children
/// (or, for an overfull pair, dropping them), so children hold only parents' cuts.
pub fn macro_crossover(
    a: &CutGenome,
    b: &CutGenome,
    max_cuts: usize,
    rng: &mut ChaCha8Rng,
) -> (CutGenome, CutGenome) {
    let max_cuts = max_cuts.max(1);
    let (mut c1, mut c2) = (Vec::new(), Vec::new());
    for i in 0..a.len().max(b.len()) {
        if let Some(cut) = a.get(i) {
            if rng::uniform(rng) < 0.5 {
                &mut c1
            } else {
                &mut c2
            }
            .push(*cut);
        }
        if let Some(cut) = b.get(i) {
            if rng::uniform(rng) < 0.5 {
                &mut c2
            } else {
                &mut c1
            }
            .push(*cut);
        }
    }
    balance(&mut c1, &mut c2, max_cuts, rng);
    balance(&mut c2, &mut c1, max_cuts, rng);
    (c1, c2)
}

/// Moves random cuts out of `from` until it fits `max_cuts` (into `to` while `to` has
/// room, dropped otherwise), then, if `from` is empty, moves one in from `to` when
/// `to` can spare it, or copies one of `to`'s cuts.
fn balance(from: &mut CutGenome, to: &mut CutGenome, max_cuts: usize, rng: &mut ChaCha8Rng) {
    while from.len() > max_cuts {
        let cut = from.remove(rng::below(rng, from.len()));
        if to.len() < max_cuts {
            to.push(cut);
        }
    }
    if from.is_empty() && !to.is_empty() {
        let k = rng::below(rng, to.len());
        if to.len() > 1 {
            from.push(to.remove(k));
        } else {
            from.push(to[k]);
        }
    }
}

/// Micro crossover: one random cut of each parent swaps its point genes or (a fair
/// coin) its angle genes with the other's. Lengths and the multiset of genes are kept.
/// Copies the parents unchanged if either is empty.
pub fn micro_crossover(
    a: &CutGenome,
    b: &CutGenome,
    rng: &mut ChaCha8Rng,
) -> (CutGenome, CutGenome) {
    let (mut c1, mut c2) = (a.clone(), b.clone());
    if c1.is_empty() || c2.is_empty() {
        return (c1, c2);
    }
    let i = rng::below(rng, c1.len());
    let j = rng::below(rng, c2.len());
    let genes = if rng::uniform(rng) < 0.5 {
        POINT
    } else {
        ANGLES
    };
    for g in genes {
        std::mem::swap(&mut c1[i][g], &mut c2[j][g]);
    }
    (c1, c2)
}

/// Order mutation: two distinct random cuts trade places (a small step in tree space;
/// repeated, it reaches every order). Genomes of fewer than 2 cuts are left alone.
pub fn order_mutation(genome: &mut CutGenome, rng: &mut ChaCha8Rng) {
    let n = genome.len();
    if n < 2 {
        return;
    }
    let i = rng::below(rng, n);
    let j = (i + 1 + rng::below(rng, n - 1)) % n;
    genome.swap(i, j);
}

/// Gaussian mutation: zero-mean noise of standard deviation `sigma` on every point gene
/// or (a fair coin) every angle gene of one random cut, reflected back into [0, 1].
pub fn gaussian_mutation(genome: &mut CutGenome, sigma: f64, rng: &mut ChaCha8Rng) {
    if genome.is_empty() {
        return;
    }
    let k = rng::below(rng, genome.len());
    let genes = if rng::uniform(rng) < 0.5 {
        POINT
    } else {
        ANGLES
    };
    let sigma = if sigma.is_finite() { sigma.abs() } else { 0.0 };
    for g in genes {
        genome[k][g] = reflect(genome[k][g] + sigma * rng::normal(rng));
    }
}

/// Folds `x` into [0, 1] by reflection at the bounds (1.2 → 0.8, −0.3 → 0.3, 2.5 → 0.5),
/// so the mutation stays zero-mean near a bound instead of piling up on it. NaN → 0.5.
pub fn reflect(x: f64) -> f64 {
    if !x.is_finite() {
        return 0.5;
    }
    let y = x.rem_euclid(2.0);
    let y = if y > 1.0 { 2.0 - y } else { y };
    y.clamp(0.0, 1.0)
}

fn random_cut(rng: &mut ChaCha8Rng) -> Cut {
    std::array::from_fn(|_| rng::uniform(rng))
}

/// Makes any child valid whatever its parents were: genes reflected into [0, 1], an
/// empty genome given one random cut, an overlong one cut to `max_cuts`.
fn repair(genome: &mut CutGenome, max_cuts: usize, rng: &mut ChaCha8Rng) {
    genome.truncate(max_cuts);
    if genome.is_empty() {
        genome.push(random_cut(rng));
    }
    for cut in genome.iter_mut() {
        for g in cut.iter_mut() {
            if !(0.0..=1.0).contains(g) {
                *g = reflect(*g);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn genome(max_cuts: usize) -> impl Strategy<Value = CutGenome> {
        prop::collection::vec(prop::array::uniform5(0.0..=1.0f64), 1..=max_cuts)
    }

    fn valid(g: &CutGenome, max_cuts: usize) -> bool {
        (1..=max_cuts).contains(&g.len()) && g.iter().flatten().all(|x| (0.0..=1.0).contains(x))
    }

    fn gene_bits(gs: &[&CutGenome]) -> Vec<u64> {
        let mut v: Vec<u64> = gs
            .iter()
            .flat_map(|g| g.iter().flatten())
            .map(|x| x.to_bits())
            .collect();
        v.sort_unstable();
        v
    }

    proptest! {
        #[test]
        fn children_are_valid(
            max_cuts in 1usize..8,
            (a, b) in (1usize..8).prop_flat_map(|m| (genome(m), genome(m))),
            seed: u64,
        ) {
            let v = CutVariation { max_cuts, ..CutVariation::default() };
            let mut r = rng::stream(seed, 0, 0);
            let (c1, c2) = v.vary(&a, &b, &mut r);
            prop_assert!(valid(&c1, max_cuts), "{c1:?}");
            prop_assert!(valid(&c2, max_cuts), "{c2:?}");
        }

        #[test]
        fn macro_children_hold_only_parents_cuts(
            max_cuts in 1usize..8,
            (a, b) in (1usize..8).prop_flat_map(|m| (genome(m), genome(m))),
            seed: u64,
        ) {
            let mut r = rng::stream(seed, 1, 0);
            let (c1, c2) = macro_crossover(&a, &b, max_cuts, &mut r);
            prop_assert!((1..=max_cuts).contains(&c1.len()));
            prop_assert!((1..=max_cuts).contains(&c2.len()));
            for cut in c1.iter().chain(&c2) {
                prop_assert!(a.iter().chain(&b).any(|p| p.map(f64::to_bits) == cut.map(f64::to_bits)));
            }
        }

        #[test]
        fn micro_crossover_keeps_gene_multiset(
            (a, b) in (genome(6), genome(6)),
            seed: u64,
        ) {
            let mut r = rng::stream(seed, 2, 0);
            let (c1, c2) = micro_crossover(&a, &b, &mut r);
            prop_assert_eq!(c1.len(), a.len());
            prop_assert_eq!(c2.len(), b.len());
            prop_assert_eq!(gene_bits(&[&c1, &c2]), gene_bits(&[&a, &b]));
        }

        #[test]
        fn order_mutation_is_a_permutation(a in genome(6), seed: u64) {
            let mut r = rng::stream(seed, 3, 0);
            let mut m = a.clone();
            order_mutation(&mut m, &mut r);
            let key = |g: &CutGenome| {
                let mut v: Vec<[u64; 5]> = g.iter().map(|c| c.map(f64::to_bits)).collect();
                v.sort_unstable();
                v
            };
            prop_assert_eq!(key(&m), key(&a));
            let distinct = a.iter().enumerate().all(|(i, x)| a[i + 1..].iter().all(|y| x != y));
            if a.len() >= 2 && distinct {
                prop_assert_ne!(m, a);
            }
        }

        #[test]
        fn gaussian_mutation_changes_one_cut_and_stays_in_bounds(a in genome(6), seed: u64) {
            let mut r = rng::stream(seed, 4, 0);
            let mut m = a.clone();
            gaussian_mutation(&mut m, 0.5, &mut r);
            prop_assert!(valid(&m, 6));
            prop_assert!(a.iter().zip(&m).filter(|(x, y)| x != y).count() <= 1);
        }

        #[test]
        fn reflect_lands_in_unit_interval(x in -1e6..1e6f64) {
            let y = reflect(x);
            prop_assert!((0.0..=1.0).contains(&y));
            if (0.0..=1.0).contains(&x) {
                prop_assert_eq!(y, x);
            }
        }
    }

    #[test]
    fn reflect_examples() {
        assert!((reflect(1.2) - 0.8).abs() < 1e-12);
        assert!((reflect(-0.3) - 0.3).abs() < 1e-12);
        assert!((reflect(2.5) - 0.5).abs() < 1e-12);
        assert_eq!(reflect(f64::NAN), 0.5);
        assert_eq!(reflect(f64::INFINITY), 0.5);
    }

    #[test]
    fn random_genomes_cover_all_lengths() {
        let mut seen = [false; 7];
        for i in 0..200 {
            let mut r = rng::stream(1, 0, i);
            let g = random_genome(&mut r, 6);
            assert!(valid(&g, 6));
            seen[g.len()] = true;
        }
        assert_eq!(seen, [false, true, true, true, true, true, true]);
        let mut r = rng::stream(1, 0, 0);
        assert_eq!(random_genome(&mut r, 0).len(), 1);
    }

    #[test]
    fn broken_parents_still_give_valid_children() {
        let v = CutVariation::default();
        let bad: CutGenome = vec![[f64::NAN, -3.0, 7.5, f64::INFINITY, 0.5]; 9];
        for i in 0..50 {
            let mut r = rng::stream(2, 0, i);
            let (c1, c2) = v.vary(&bad, &Vec::new(), &mut r);
            assert!(valid(&c1, 6) && valid(&c2, 6), "{c1:?} {c2:?}");
        }
    }
}
