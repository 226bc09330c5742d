//! What one evaluation of a decomposition scores, and how two scores compare.
//!
//! NSGA-II only needs two minimised objectives and a constraint violation, so it is
//! generic over [`Score`]; cleave's [`Fitness`] is one implementation, and tests use
//! others (ZDT's real-valued second objective). NaN anywhere reads as the worst value,
//! so a broken evaluation can never win.

/// What NSGA-II needs of a score: two minimised objectives and a constraint violation.
pub trait Score {
    /// The two objectives, both minimised.
    fn objectives(&self) -> [f64; 2];
    /// How far from feasible: 0 (or less) is feasible, larger is worse.
    fn violation(&self) -> f64;
}

/// Offset that puts every infeasible [`Fitness::penalised`] value above every feasible one.
///
/// 10¹² mm² is a square kilometre of overhang; feasible overhangs are capped just below.
pub const INFEASIBLE_OFFSET: f64 = 1e12;

/// The score of one decomposition: total overhang, number of effective cuts, and how
/// badly it breaks the constraints (piece volume, build volume).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Fitness {
    /// Sum over pieces of the overhang area in each piece's chosen pose (mm²).
    pub overhang_mm2: f64,
    /// Cuts that split material (inert cuts are not counted).
    pub cuts: u32,
    /// Constraint violation: 0 is feasible, larger is worse.
    pub violation: f64,
}

impl Fitness {
    /// Whether every constraint holds (violation 0; NaN is infeasible).
    pub fn is_feasible(&self) -> bool {
        self.violation <= 0.0
    }

    /// `[overhang, cuts]`, both minimised; NaN overhang reads as +∞.
    pub fn objectives(&self) -> [f64; 2] {
        [worst_if_nan(self.overhang_mm2), f64::from(self.cuts)]
    }

    /// Deb's constrained domination; see [`constrained_dominates`].
    pub fn constrained_dominates(&self, other: &Fitness) -> bool {
        constrained_dominates(self, other)
    }

    /// One number for single-objective search (CMA-ES), lower is better, ignoring cuts.
    ///
    /// Feasible: the overhang, capped below [`INFEASIBLE_OFFSET`]. Infeasible:
    /// `INFEASIBLE_OFFSET + violation`, so any feasible value is below any infeasible one
    /// and infeasible ones are ordered by violation. A NaN overhang gets the largest
    /// feasible value, a NaN violation +∞.
    pub fn penalised(&self) -> f64 {
        if self.is_feasible() {
            worst_if_nan(self.overhang_mm2).min(INFEASIBLE_OFFSET * (1.0 - f64::EPSILON))
        } else {
            INFEASIBLE_OFFSET + worst_if_nan(self.violation)
        }
    }
}

impl Score for Fitness {
    fn objectives(&self) -> [f64; 2] {
        Fitness::objectives(self)
    }

    fn violation(&self) -> f64 {
        self.violation
    }
}

/// A borrowed score scores the same (lets the sort run on `&[&F]` without copying).
impl<S: Score + ?Sized> Score for &S {
    fn objectives(&self) -> [f64; 2] {
        (**self).objectives()
    }

    fn violation(&self) -> f64 {
        (**self).violation()
    }
}

/// Deb's rule: a feasible score dominates an infeasible one; of two infeasible ones the
/// smaller violation dominates; of two feasible ones, Pareto dominance (no objective
/// worse, one better). NaN reads as +∞, negative violation as 0.
///
/// This is a strict partial order (irreflexive, transitive), which the fast
/// non-dominated sort relies on.
pub fn constrained_dominates<S: Score + ?Sized>(a: &S, b: &S) -> bool {
    let (va, vb) = (
        clean_violation(a.violation()),
        clean_violation(b.violation()),
    );
    match (va == 0.0, vb == 0.0) {
        (true, false) => true,
        (false, true) => false,
        (false, false) => va < vb,
        (true, true) => pareto_dominates(&clean(a.objectives()), &clean(b.objectives())),
    }
}

/// Plain Pareto dominance of minimised objective vectors (no NaN expected).
pub(crate) fn pareto_dominates(a: &[f64; 2], b: &[f64; 2]) -> bool {
    a.iter().zip(b).all(|(x, y)| x <= y) && a.iter().zip(b).any(|(x, y)| x < y)
}

/// Objectives with NaN replaced by +∞.
pub(crate) fn clean(objectives: [f64; 2]) -> [f64; 2] {
    objectives.map(worst_if_nan)
}

/// Violation with NaN as +∞ and anything not above 0 as exactly 0 (feasible).
pub(crate) fn clean_violation(v: f64) -> f64 {
    if v.is_nan() {
        f64::INFINITY
    } else if v > 0.0 {
        v
    } else {
        0.0
    }
}

fn worst_if_nan(x: f64) -> f64 {
    if x.is_nan() { f64::INFINITY } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(overhang_mm2: f64, cuts: u32, violation: f64) -> Fitness {
        Fitness {
            overhang_mm2,
            cuts,
            violation,
        }
    }

    #[test]
    fn feasible_beats_infeasible_whatever_the_objectives() {
        let good = f(1e9, 6, 0.0);
        let bad = f(0.0, 0, 1e-9);
        assert!(good.constrained_dominates(&bad));
        assert!(!bad.constrained_dominates(&good));
    }

    #[test]
    fn smaller_violation_wins_among_infeasible() {
        assert!(f(9.0, 3, 1.0).constrained_dominates(&f(1.0, 1, 2.0)));
        assert!(!f(1.0, 1, 2.0).constrained_dominates(&f(9.0, 3, 1.0)));
        assert!(!f(1.0, 1, 2.0).constrained_dominates(&f(9.0, 3, 2.0)));
    }

    #[test]
    fn pareto_among_feasible() {
        assert!(f(1.0, 1, 0.0).constrained_dominates(&f(1.0, 2, 0.0)));
        assert!(f(1.0, 1, 0.0).constrained_dominates(&f(2.0, 1, 0.0)));
        assert!(!f(1.0, 2, 0.0).constrained_dominates(&f(2.0, 1, 0.0)));
        assert!(!f(1.0, 1, 0.0).constrained_dominates(&f(1.0, 1, 0.0)));
    }

    #[test]
    fn nan_is_worst() {
        let nan_overhang = f(f64::NAN, 1, 0.0);
        let nan_violation = f(0.0, 0, f64::NAN);
        assert!(!nan_violation.is_feasible());
        assert!(f(1e300, 1, 0.0).constrained_dominates(&nan_overhang));
        assert!(f(0.0, 0, 1e300).constrained_dominates(&nan_violation));
        assert!(!nan_violation.constrained_dominates(&nan_violation));
        assert_eq!(
            nan_overhang.penalised(),
            INFEASIBLE_OFFSET * (1.0 - f64::EPSILON)
        );
        assert_eq!(nan_violation.penalised(), f64::INFINITY);
    }

    #[test]
    fn negative_violation_is_feasible() {
        assert!(f(1.0, 1, -3.0).constrained_dominates(&f(1.0, 2, 0.0)));
        assert!(!f(1.0, 2, 0.0).constrained_dominates(&f(1.0, 1, -3.0)));
    }

    #[test]
    fn penalised_orders_feasible_below_infeasible() {
        let feasible = [f(0.0, 1, 0.0), f(5e3, 2, 0.0), f(1e20, 1, 0.0)];
        let infeasible = [f(0.0, 1, 1e-12), f(0.0, 1, 3.0)];
        for a in &feasible {
            for b in &infeasible {
                assert!(a.penalised() < b.penalised(), "{a:?} vs {b:?}");
            }
        }
        assert!(infeasible[0].penalised() < infeasible[1].penalised());
        assert_eq!(feasible[1].penalised(), 5e3);
    }
}
