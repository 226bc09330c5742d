//! Settings of a CMA-ES run and the rules that stop it.

/// Settings of one CMA-ES run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CmaConfig {
    /// Population size λ; `None` gives the default 4 + ⌊3 ln n⌋ (at least 2 are used).
    pub lambda: Option<usize>,
    /// [`Termination::MaxIterations`] after this many generations.
    pub max_iterations: usize,
    /// [`Termination::Converged`] when a generation's ranked values span less than this.
    pub tol_fun: f64,
    /// [`Termination::SigmaTooSmall`] when every coordinate's step is below this.
    pub tol_x: f64,
    /// [`Termination::Stagnated`] after this many generations without improvement.
    pub stagnation: usize,
    /// [`Termination::ConditionTooHigh`] when cond(C) exceeds this.
    pub max_condition: f64,
    /// Lower bound of every gene.
    pub lower: f64,
    /// Upper bound of every gene.
    pub upper: f64,
}

impl Default for CmaConfig {
    fn default() -> Self {
        CmaConfig {
            lambda: None,
            max_iterations: 1000,
            tol_fun: 1e-12,
            tol_x: 1e-12,
            stagnation: 20,
            max_condition: 1e14,
            lower: 0.0,
            upper: 1.0,
        }
    }
}

/// Why a run stopped (the design's three rules, then the numerical safety stops).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Termination {
    /// All values of one generation lie within `tol_fun` of each other: the search
    /// sits on a flat spot or a converged minimum.
    Converged,
    /// Neither the generation's best nor its median value beat their best so far for
    /// `generations` (= `stagnation`) generations in a row.
    Stagnated {
        /// Generations without improvement.
        generations: usize,
    },
    /// `max_iterations` generations were told.
    MaxIterations,
    /// σ·√C_ii and σ·|p_c,i| are below `tol_x` in every coordinate: steps no longer
    /// change the solution meaningfully.
    SigmaTooSmall,
    /// The covariance's condition number passed `max_condition`: further adaptation
    /// would be numerically meaningless.
    ConditionTooHigh,
}
