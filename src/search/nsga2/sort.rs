//! Fast non-dominated sorting and crowding distance (Deb et al. 2002), under
//! constrained domination.

use crate::search::fitness::{Score, clean, clean_violation, pareto_dominates};

/// A score read once: NaN already mapped to +∞, violation clamped at 0.
#[derive(Clone, Copy)]
struct Key {
    objectives: [f64; 2],
    violation: f64,
}

impl Key {
    fn of<S: Score>(s: &S) -> Self {
        Key {
            objectives: clean(s.objectives()),
            violation: clean_violation(s.violation()),
        }
    }

    /// Same rule as [`crate::search::fitness::constrained_dominates`], on cleaned values.
    fn dominates(&self, other: &Key) -> bool {
        match (self.violation == 0.0, other.violation == 0.0) {
            (true, false) => true,
            (false, true) => false,
            (false, false) => self.violation < other.violation,
            (true, true) => pareto_dominates(&self.objectives, &other.objectives),
        }
    }
}

/// Fast non-dominated sort: the indices of `scores` grouped into fronts, best first,
/// each front in ascending index order. Front 0 is dominated by nobody; front k by
/// someone in front k − 1. Every index appears exactly once. O(n²) comparisons.
pub fn non_dominated_sort<S: Score>(scores: &[S]) -> Vec<Vec<usize>> {
    let keys: Vec<Key> = scores.iter().map(Key::of).collect();
    let n = keys.len();
    // dominated[p]: whom p dominates; count[q]: how many dominate q.
    let mut dominated: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut count = vec![0usize; n];
    for p in 0..n {
        for q in p + 1..n {
            if keys[p].dominates(&keys[q]) {
                dominated[p].push(q);
                count[q] += 1;
            } else if keys[q].dominates(&keys[p]) {
                dominated[q].push(p);
                count[p] += 1;
            }
        }
    }
    let mut fronts = Vec::new();
    let mut current: Vec<usize> = (0..n).filter(|&p| count[p] == 0).collect();
    while !current.is_empty() {
        let mut next = Vec::new();
        for &p in &current {
            for &q in &dominated[p] {
                count[q] -= 1;
                if count[q] == 0 {
                    next.push(q);
                }
            }
        }
        next.sort_unstable();
        fronts.push(current);
        current = next;
    }
    fronts
}

/// Rank (front number) of every index, from the fronts of [`non_dominated_sort`].
pub fn ranks(fronts: &[Vec<usize>], n: usize) -> Vec<usize> {
    let mut rank = vec![usize::MAX; n];
    for (r, front) in fronts.iter().enumerate() {
        for &i in front {
            if let Some(slot) = rank.get_mut(i) {
                *slot = r;
            }
        }
    }
    rank
}

/// Crowding distance of each member of `front` (same order as `front`): per objective,
/// the gap between its two neighbours divided by the front's range, summed. The
/// extreme points of every objective get +∞ so the front keeps its ends. An objective
/// whose range is zero or not finite adds nothing (there is no spread to measure).
/// Ties in an objective are ordered by index, so the result is deterministic.
pub fn crowding_distance<S: Score>(scores: &[S], front: &[usize]) -> Vec<f64> {
    let m = front.len();
    let mut distance = vec![0.0; m];
    if m <= 2 {
        return vec![f64::INFINITY; m];
    }
    let objectives: Vec<[f64; 2]> = front
        .iter()
        .map(|&i| {
            scores
                .get(i)
                .map_or([f64::INFINITY; 2], |s| Key::of(s).objectives)
        })
        .collect();
    for k in [0, 1] {
        // Positions in `front`, sorted by objective k then by index.
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&a, &b| {
            objectives[a][k]
                .total_cmp(&objectives[b][k])
                .then(front[a].cmp(&front[b]))
        });
        let lo = objectives[order[0]][k];
        let hi = objectives[order[m - 1]][k];
        distance[order[0]] = f64::INFINITY;
        distance[order[m - 1]] = f64::INFINITY;
        let range = hi - lo;
        if !(range > 0.0 && range.is_finite()) {
            continue;
        }
        for w in order.windows(3) {
            let gap = objectives[w[2]][k] - objectives[w[0]][k];
            distance[w[1]] += gap / range;
        }
    }
    distance
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::fitness::constrained_dominates;
    use proptest::prelude::*;

    #[derive(Clone, Copy, Debug)]
    struct P {
        f: [f64; 2],
        v: f64,
    }

    impl Score for P {
        fn objectives(&self) -> [f64; 2] {
            self.f
        }
        fn violation(&self) -> f64 {
            self.v
        }
    }

    /// The O(n²)-per-point reference: peel off the points nobody left dominates.
    fn naive_fronts(scores: &[P]) -> Vec<Vec<usize>> {
        let mut left: Vec<usize> = (0..scores.len()).collect();
        let mut fronts = Vec::new();
        while !left.is_empty() {
            let front: Vec<usize> = left
                .iter()
                .copied()
                .filter(|&p| {
                    !left
                        .iter()
                        .any(|&q| constrained_dominates(&scores[q], &scores[p]))
                })
                .collect();
            left.retain(|p| !front.contains(p));
            fronts.push(front);
        }
        fronts
    }

    /// Small integer grids make duplicates and ties common; NaN and infeasible mixed in.
    fn point() -> impl Strategy<Value = P> {
        let obj = prop_oneof![
            8 => (0..6i32).prop_map(f64::from),
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
        ];
        let viol = prop_oneof![
            6 => Just(0.0),
            3 => (1..4i32).prop_map(f64::from),
            1 => Just(f64::NAN),
            1 => Just(-1.0),
        ];
        (obj.clone(), obj, viol).prop_map(|(a, b, v)| P { f: [a, b], v })
    }

    proptest! {
        #[test]
        fn fast_sort_matches_naive(points in prop::collection::vec(point(), 0..60)) {
            prop_assert_eq!(non_dominated_sort(&points), naive_fronts(&points));
        }

        #[test]
        fn crowding_is_nonnegative_with_infinite_ends(
            points in prop::collection::vec(point(), 1..40)
        ) {
            for front in non_dominated_sort(&points) {
                let d = crowding_distance(&points, &front);
                prop_assert_eq!(d.len(), front.len());
                prop_assert!(d.iter().all(|&x| x >= 0.0));
                prop_assert!(d.iter().filter(|x| x.is_infinite()).count() >= front.len().min(2));
            }
        }
    }

    #[test]
    fn crowding_matches_hand_computation() {
        // A front on f2 = 4 − f1: interior gaps are 2/4 in each objective.
        let pts: Vec<P> = [0.0, 1.0, 3.0, 4.0]
            .iter()
            .map(|&a| P {
                f: [a, 4.0 - a],
                v: 0.0,
            })
            .collect();
        let d = crowding_distance(&pts, &[0, 1, 2, 3]);
        assert_eq!(d, vec![f64::INFINITY, 1.5, 1.5, f64::INFINITY]);
        let d = crowding_distance(&pts, &[1, 2]);
        assert_eq!(d, vec![f64::INFINITY; 2]);
    }

    #[test]
    fn ranks_from_fronts() {
        let pts = [
            P {
                f: [1.0, 1.0],
                v: 0.0,
            },
            P {
                f: [2.0, 2.0],
                v: 0.0,
            },
            P {
                f: [0.0, 0.0],
                v: 1.0,
            },
        ];
        let fronts = non_dominated_sort(&pts);
        assert_eq!(fronts, vec![vec![0], vec![1], vec![2]]);
        assert_eq!(ranks(&fronts, 3), vec![0, 1, 2]);
    }
}
