//! Owns genome ↔ BSP tree, the objective, NSGA-II, CMA-ES and the Pareto front.
//!
//! Knows nothing of files or daemons.
//!
//! The optimisers are generic ask/tell engines: [`nsga2::Nsga2`] over any genome and
//! any [`fitness::Score`], [`cmaes::CmaEs`] over real vectors in a box. Between ask
//! and tell the caller evaluates a generation in parallel; every random draw comes
//! from [`rng::stream`]`(seed, generation, index)`, so a seed gives the same result
//! on any number of threads.

pub mod cmaes;
pub mod fitness;
pub mod nsga2;
pub mod rng;

pub use cmaes::{CmaConfig, CmaEs, Termination};
pub use fitness::{Fitness, Score};
pub use nsga2::{Individual, Nsga2, Nsga2Config, Variation};

pub mod bsp;
mod cmaes_run;
mod config;
pub mod front;
pub mod genome;
mod memo;
mod near;
pub mod objective;
mod polish;
mod run;
mod scout_cuts;

pub use bsp::{Applied, apply_cuts};
pub use config::{Method, SearchConfig};
pub use front::{Archive, Outcome, Progress, Solution, choose};
pub use genome::{Cut, CutGenome, cut_genes, cut_plane, genome_from_genes};
pub use memo::{MAX_CELL_BYTES, MIN_CELL_BYTES, MemoStats, default_cell_bytes};
pub use objective::{Objective, ObjectiveConfig, Scored, ScoredPiece};
pub use polish::{POLISH_EVALUATIONS, PolishConfig, polish};
pub use run::{refine, search};
