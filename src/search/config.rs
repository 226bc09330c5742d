//! What a search is asked to do: the optimiser and its budget.

/// Which optimiser searches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Random scouts, then CMA-ES from the best basin of each number of cuts, with a
    /// budget that follows progress: the best result for the time.
    #[default]
    Hybrid,
    /// NSGA-II over variable-length genomes (the paper's MOGA): the whole front in one
    /// run.
    Moga,
    /// CMA-ES, one fixed-length run per number of cuts, with fixed budgets (or the
    /// paper's schedule).
    Cmaes,
}

/// Settings of a search.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SearchConfig {
    /// The optimiser.
    pub method: Method,
    /// Seed of every random draw: the same seed gives the same result on any machine
    /// and thread count.
    pub seed: u64,
    /// Most cuts a solution may have.
    pub max_cuts: usize,
    /// Individuals per generation (NSGA-II).
    pub population: usize,
    /// Generations after the initial population (NSGA-II).
    pub generations: usize,
    /// CMA-ES: start run k from the best of k − 1 cuts plus a random one (default)
    /// rather than from a random point (the paper).
    pub cmaes_seeded: bool,
    /// Overhang (mm²) within which of a clean print the chosen solution is settled (the
    /// decomposition's tolerance): once the best found is this low, more cuts cannot
    /// make the choice need fewer, and the hybrid stops after its minimum cut counts.
    pub settled_mm2: f64,
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig {
            method: Method::Hybrid,
            seed: 1,
            max_cuts: 6,
            population: 50,
            generations: 50,
            cmaes_seeded: true,
            settled_mm2: 0.0,
        }
    }
}
