//! The order in which the pieces go back together.

/// One assembly step: add `piece`, glued to pieces already joined.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Step {
    /// The piece added (0-based).
    pub piece: usize,
    /// The pieces already in place it is joined to, with the cut between (0-based);
    /// empty for the first piece (and for the first piece of a model that came in
    /// several separate parts).
    pub joins: Vec<(usize, usize)>,
}

/// Steps that add every piece exactly once, each joined to pieces already in place
/// across the cut faces they share.
///
/// Starts from the largest piece and then always adds the largest piece that touches
/// what is already built: the big parts give the assembly a base to hold on to.
/// `mates[i]` lists `(other piece, cut)` for piece `i`; `volumes[i]` its volume.
pub fn assembly_steps(mates: &[Vec<(usize, usize)>], volumes: &[f64]) -> Vec<Step> {
    let n = mates.len();
    let mut placed = vec![false; n];
    let mut steps = Vec::with_capacity(n);
    let volume = |i: usize| volumes.get(i).copied().unwrap_or(0.0);
    // Larger first; the lower number wins a tie so the order is stable.
    let better = |a: usize, b: usize| volume(a) > volume(b) || (volume(a) == volume(b) && a < b);
    while steps.len() < n {
        let touching = (0..n)
            .filter(|&i| !placed[i] && mates[i].iter().any(|&(j, _)| j < n && placed[j]))
            .reduce(|a, b| if better(b, a) { b } else { a });
        // Nothing touches what is built (a model of separate parts): start anew.
        let next = touching.unwrap_or_else(|| {
            (0..n)
                .filter(|&i| !placed[i])
                .reduce(|a, b| if better(b, a) { b } else { a })
                .expect("a piece is left while steps < n")
        });
        let mut joins: Vec<(usize, usize)> = mates[next]
            .iter()
            .copied()
            .filter(|&(j, _)| j < n && placed[j])
            .collect();
        joins.sort_unstable();
        joins.dedup();
        placed[next] = true;
        steps.push(Step { piece: next, joins });
    }
    steps
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Symmetric mates from an edge list.
    fn mates_of(n: usize, edges: &[(usize, usize, usize)]) -> Vec<Vec<(usize, usize)>> {
        let mut m = vec![Vec::new(); n];
        for &(a, b, cut) in edges {
            m[a].push((b, cut));
            m[b].push((a, cut));
        }
        m
    }

    #[test]
    fn a_chain_is_built_from_its_largest_piece_outward() {
        // 0 - 1 - 2 - 3 across cuts 0, 1, 2; piece 2 is the largest.
        let mates = mates_of(4, &[(0, 1, 0), (1, 2, 1), (2, 3, 2)]);
        let steps = assembly_steps(&mates, &[1.0, 2.0, 5.0, 3.0]);
        let order: Vec<usize> = steps.iter().map(|s| s.piece).collect();
        assert_eq!(order, [2, 3, 1, 0]);
        assert_eq!(steps[0].joins, []);
        assert_eq!(steps[1].joins, [(2, 2)]);
        assert_eq!(steps[3].joins, [(1, 0)]);
    }

    #[test]
    fn a_piece_closing_a_ring_joins_both_neighbours() {
        let mates = mates_of(3, &[(0, 1, 0), (1, 2, 1), (2, 0, 2)]);
        let steps = assembly_steps(&mates, &[3.0, 2.0, 1.0]);
        assert_eq!(
            steps[2],
            Step {
                piece: 2,
                joins: vec![(0, 2), (1, 1)]
            }
        );
    }

    proptest! {
        #[test]
        fn every_piece_comes_once_and_joins_only_placed_mates(
            n in 1usize..9,
            raw in proptest::collection::vec((0usize..9, 0usize..9, 0usize..6), 0..16),
            volumes in proptest::collection::vec(0.0..10.0f64, 9),
        ) {
            let edges: Vec<_> = raw.into_iter().filter(|&(a, b, _)| a < n && b < n && a != b).collect();
            let mates = mates_of(n, &edges);
            let steps = assembly_steps(&mates, &volumes[..n]);
            let mut seen = vec![false; n];
            for s in &steps {
                prop_assert!(!seen[s.piece]);
                for &(j, cut) in &s.joins {
                    prop_assert!(seen[j], "joined to a piece not yet placed");
                    prop_assert!(mates[s.piece].contains(&(j, cut)), "joined across a cut they do not share");
                }
                // A piece with a placed mate is always joined to it.
                let has_placed_mate = mates[s.piece].iter().any(|&(j, _)| seen[j]);
                prop_assert_eq!(has_placed_mate, !s.joins.is_empty());
                seen[s.piece] = true;
            }
            prop_assert!(seen.iter().all(|&x| x));
        }
    }
}
