//! The Pareto front over (overhang, cuts), choosing one answer from it, and what a
//! search reports while it runs and when it ends.

use super::fitness::Fitness;
use super::genome::CutGenome;

/// A genome and its score.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Solution {
    /// The cuts, in insertion order (inert ones included: they shape the tree).
    pub genome: CutGenome,
    /// Its score.
    pub fitness: Fitness,
}

/// The best feasible solution for each number of effective cuts seen so far.
///
/// Cuts are few (0..=max_cuts), so keeping the best per count over every evaluation is
/// cheap and never loses a front point that a later generation happened to drop.
#[derive(Clone, Debug, Default)]
pub struct Archive {
    best: Vec<Option<Solution>>,
    infeasible: Option<Solution>,
}

impl Archive {
    /// Records an evaluated genome; the first of equal scores stays, so the archive
    /// depends only on the order of offers.
    pub fn offer(&mut self, genome: &CutGenome, fitness: Fitness) {
        if !fitness.is_feasible() {
            let better = self
                .infeasible
                .as_ref()
                .is_none_or(|s| fitness.violation < s.fitness.violation);
            if better {
                self.infeasible = Some(Solution {
                    genome: genome.clone(),
                    fitness,
                });
            }
            return;
        }
        let k = fitness.cuts as usize;
        if self.best.len() <= k {
            self.best.resize(k + 1, None);
        }
        let slot = &mut self.best[k];
        if slot
            .as_ref()
            .is_none_or(|s| fitness.overhang_mm2 < s.fitness.overhang_mm2)
        {
            *slot = Some(Solution {
                genome: genome.clone(),
                fitness,
            });
        }
    }

    /// The least overhang of any feasible solution.
    pub fn best_overhang(&self) -> Option<f64> {
        self.best
            .iter()
            .flatten()
            .map(|s| s.fitness.overhang_mm2)
            .reduce(f64::min)
    }

    /// The Pareto front, fewest cuts first: a solution stays only if it has less
    /// overhang than every solution with fewer cuts. If nothing was feasible, the least
    /// infeasible solution alone.
    pub fn front(&self) -> Vec<Solution> {
        let mut front: Vec<Solution> = Vec::new();
        for s in self.best.iter().flatten() {
            if front
                .iter()
                .all(|f| s.fitness.overhang_mm2 < f.fitness.overhang_mm2)
            {
                front.push(s.clone());
            }
        }
        if front.is_empty() {
            front.extend(self.infeasible.clone());
        }
        front
    }
}

/// The solution a user gets without choosing: the fewest cuts whose overhang is within
/// `tolerance_mm2` of the least on the front.
pub fn choose(front: &[Solution], tolerance_mm2: f64) -> Option<&Solution> {
    let least = front
        .iter()
        .map(|s| s.fitness.overhang_mm2)
        .fold(f64::INFINITY, f64::min);
    front
        .iter()
        .filter(|s| s.fitness.overhang_mm2 <= least + tolerance_mm2.max(0.0))
        .min_by_key(|s| s.fitness.cuts)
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
    /// The best genome of each local run (CMA-ES start), off the front or on it: the
    /// basins a refinement on a finer mesh looks at, since a basin the search mesh
    /// ranks second may be first there. Empty for the methods without local runs.
    pub run_bests: Vec<CutGenome>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fit(overhang: f64, cuts: u32, violation: f64) -> Fitness {
        Fitness {
            overhang_mm2: overhang,
            cuts,
            violation,
        }
    }

    #[test]
    fn front_keeps_only_improvements_with_more_cuts() {
        let mut a = Archive::default();
        a.offer(&vec![], fit(100.0, 0, 0.0));
        a.offer(&vec![[0.5; 5]], fit(20.0, 1, 0.0));
        a.offer(&vec![[0.4; 5]], fit(30.0, 1, 0.0));
        a.offer(&vec![[0.1; 5]; 2], fit(25.0, 2, 0.0));
        a.offer(&vec![[0.2; 5]; 3], fit(5.0, 3, 0.0));
        a.offer(&vec![[0.3; 5]; 3], fit(1.0, 3, 2.0));
        let front = a.front();
        let summary: Vec<(u32, f64)> = front
            .iter()
            .map(|s| (s.fitness.cuts, s.fitness.overhang_mm2))
            .collect();
        assert_eq!(summary, vec![(0, 100.0), (1, 20.0), (3, 5.0)]);
        assert_eq!(a.best_overhang(), Some(5.0));
    }

    #[test]
    fn choose_prefers_fewer_cuts_within_tolerance() {
        let front = vec![
            Solution {
                genome: vec![],
                fitness: fit(100.0, 0, 0.0),
            },
            Solution {
                genome: vec![[0.5; 5]],
                fitness: fit(6.0, 1, 0.0),
            },
            Solution {
                genome: vec![[0.5; 5]; 3],
                fitness: fit(5.0, 3, 0.0),
            },
        ];
        assert_eq!(choose(&front, 2.0).unwrap().fitness.cuts, 1);
        assert_eq!(choose(&front, 0.5).unwrap().fitness.cuts, 3);
        assert_eq!(choose(&front, 1000.0).unwrap().fitness.cuts, 0);
    }

    #[test]
    fn only_infeasible_gives_the_least_violation() {
        let mut a = Archive::default();
        a.offer(&vec![], fit(0.0, 0, 3.0));
        a.offer(&vec![[0.5; 5]], fit(0.0, 1, 1.0));
        let front = a.front();
        assert_eq!(front.len(), 1);
        assert_eq!(front[0].fitness.violation, 1.0);
    }
}
