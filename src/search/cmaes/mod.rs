//! The standard (μ/μ_w, λ)-CMA-ES (Hansen, "The CMA Evolution Strategy: A Tutorial",
//! 2016) as an ask/tell engine on a box, minimising.
//!
//! **Parameters** are the tutorial's defaults: λ = 4 + ⌊3 ln n⌋, μ = ⌊λ/2⌋ positive
//! log-weights, cumulative step-size adaptation (c_σ, d_σ), rank-one (c_c, c_1) and
//! rank-μ (c_μ) covariance updates, h_σ stalling of p_c. C = B D² Bᵀ is
//! refreshed every generation by a cyclic Jacobi eigensolver: for n ≤ 30 that costs
//! microseconds, and it saves the lag of the tutorial's lazy update.
//!
//! **Bounds** (`lower`..`upper` on every gene, [0, 1] by default) follow Hansen et
//! al. 2009 ("A Method for Handling Uncertainty…", IEEE TEC; pycma's `BoundPenalty`):
//! the distribution lives in unbounded space, [`CmaEs::ask`] returns every sample
//! projected into the box (that is what gets evaluated), and [`CmaEs::tell`] ranks
//! `f(projected) + Σᵢ γᵢ (xᵢ − projectedᵢ)² / n` while updating with the raw samples.
//! The weights γᵢ start at twice the median recent interquartile range of f per unit
//! of sampling variance (so the penalty speaks f's units) and grow while the mean
//! stays outside the box in coordinate i. Evaluated points never leave the box, an
//! optimum on the boundary is reached exactly (out-of-box samples evaluate *on* it),
//! and the mean is pulled back instead of wandering off.
//!
//! **Reproducibility.** Candidate k of iteration t is drawn from `rng::stream(seed, t, k)`;
//! everything else is sequential arithmetic, so one seed gives one trajectory, bit for
//! bit, however the candidates are evaluated.

use rayon::prelude::*;

use crate::search::rng;

use bounds::BoundPenalty;
use eigen::{identity, norm, symmetric_eigen};

mod bounds;
mod config;
mod eigen;

pub use config::{CmaConfig, Termination};

/// State of one CMA-ES run.
#[derive(Clone, Debug)]
pub struct CmaEs {
    config: CmaConfig,
    n: usize,
    lambda: usize,
    /// Recombination weights w_1 ≥ … ≥ w_μ > 0, summing to 1.
    weights: Vec<f64>,
    mueff: f64,
    cs: f64,
    ds: f64,
    cc: f64,
    c1: f64,
    cmu: f64,
    /// E‖N(0, I)‖.
    chi_n: f64,
    mean: Vec<f64>,
    sigma: f64,
    /// Covariance, row-major n × n.
    c: Vec<f64>,
    /// Eigenvectors of C (columns), row-major n × n.
    b: Vec<f64>,
    /// Square roots of C's eigenvalues.
    d: Vec<f64>,
    pc: Vec<f64>,
    ps: Vec<f64>,
    iteration: u64,
    evaluations: u64,
    /// Raw samples of the last ask, and their in-box projections (what was handed out).
    raw: Vec<Vec<f64>>,
    asked: Vec<Vec<f64>>,
    best: Option<(Vec<f64>, f64)>,
    record_best: f64,
    record_median: f64,
    stale: usize,
    penalty: BoundPenalty,
}

/// The default population size for `n` genes: 4 + ⌊3 ln n⌋ (n counted as at least 1).
pub fn default_lambda(n: usize) -> usize {
    4 + (3.0 * (n.max(1) as f64).ln()).floor() as usize
}

impl CmaEs {
    /// Starts at `mean` (non-finite entries become the box centre) with step size
    /// `sigma` (in gene units; a non-positive or non-finite one becomes 0.3 × box width).
    /// Bounds are sanitised: a non-finite lower bound becomes 0, a non-finite upper one
    /// lower + 1, and swapped bounds are swapped back.
    pub fn new(mean: Vec<f64>, sigma: f64, config: CmaConfig) -> Self {
        let mut config = config;
        if !config.lower.is_finite() {
            config.lower = 0.0;
        }
        if !config.upper.is_finite() {
            config.upper = config.lower + 1.0;
        }
        if config.upper < config.lower {
            std::mem::swap(&mut config.upper, &mut config.lower);
        }
        let width = config.upper - config.lower;
        let centre = config.lower + 0.5 * width;
        let mean: Vec<f64> = mean
            .into_iter()
            .map(|m| if m.is_finite() { m } else { centre })
            .collect();
        let sigma = if sigma.is_finite() && sigma > 0.0 {
            sigma
        } else {
            0.3 * width.max(f64::MIN_POSITIVE)
        };
        let n = mean.len();
        let nf = n.max(1) as f64;
        let lambda = config.lambda.unwrap_or(default_lambda(n)).max(2);
        let mu = lambda / 2;
        let raw_w: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let sum: f64 = raw_w.iter().sum();
        let weights: Vec<f64> = raw_w.iter().map(|w| w / sum).collect();
        let mueff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let cs = (mueff + 2.0) / (nf + mueff + 5.0);
        let ds = 1.0 + 2.0 * (((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + cs;
        let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let c1 = 2.0 / ((nf + 1.3).powi(2) + mueff);
        let cmu = (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((nf + 2.0).powi(2) + mueff));
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        CmaEs {
            config,
            n,
            lambda,
            weights,
            mueff,
            cs,
            ds,
            cc,
            c1,
            cmu,
            chi_n,
            mean,
            sigma,
            c: identity(n),
            b: identity(n),
            d: vec![1.0; n],
            pc: vec![0.0; n],
            ps: vec![0.0; n],
            iteration: 0,
            evaluations: 0,
            raw: Vec::new(),
            asked: Vec::new(),
            best: None,
            record_best: f64::INFINITY,
            record_median: f64::INFINITY,
            stale: 0,
            penalty: BoundPenalty::new(n),
        }
    }

    /// λ candidates to evaluate, all inside the box: sample k is
    /// `m + σ B D z` with `z` from `rng::stream(seed, iteration, k)`, projected into the box.
    pub fn ask(&mut self, seed: u64) -> Vec<Vec<f64>> {
        let n = self.n;
        self.raw.clear();
        for k in 0..self.lambda {
            let mut r = rng::stream(seed, self.iteration, k as u64);
            let z: Vec<f64> = (0..n).map(|i| self.d[i] * rng::normal(&mut r)).collect();
            let x: Vec<f64> = (0..n)
                .map(|i| {
                    let y: f64 = (0..n).map(|j| self.b[i * n + j] * z[j]).sum();
                    self.mean[i] + self.sigma * y
                })
                .collect();
            self.raw.push(x);
        }
        self.asked = self.raw.iter().map(|x| self.project(x)).collect();
        self.asked.clone()
    }

    /// Updates the distribution from the values of the candidates of the last
    /// [`ask`](Self::ask) (in its order; NaN is the worst value) and says whether to stop.
    ///
    /// A candidate that is not one the last ask returned is taken as an injected
    /// solution (its own raw sample). Candidates of the wrong length are ignored, a
    /// missing value is NaN. With fewer than μ candidates the weights are truncated.
    pub fn tell(&mut self, candidates: &[Vec<f64>], fitness: &[f64]) -> Option<Termination> {
        let n = self.n;
        let mut raws = Vec::new();
        let mut values = Vec::new();
        for (k, cand) in candidates.iter().enumerate() {
            if cand.len() != n {
                continue;
            }
            let f = fitness.get(k).copied().unwrap_or(f64::NAN);
            let f = if f.is_nan() { f64::INFINITY } else { f };
            let raw = match (self.asked.get(k), self.raw.get(k)) {
                (Some(asked), Some(raw)) if same_bits(asked, cand) => raw.clone(),
                _ => cand.clone(),
            };
            let evaluated = self.project(cand);
            if self.best.as_ref().is_none_or(|(_, b)| f < *b) {
                self.best = Some((evaluated, f));
            }
            raws.push(raw);
            values.push(f);
        }
        self.evaluations += values.len() as u64;
        if n == 0 {
            self.iteration += 1;
            return Some(Termination::Converged);
        }
        if values.len() >= 2 {
            self.update(&raws, &values)
        } else {
            self.iteration += 1;
            self.check_iterations()
        }
    }

    /// Runs ask → evaluate `objective` on every candidate in parallel (rayon, order
    /// kept) → tell, until a [`Termination`].
    pub fn run<F>(&mut self, seed: u64, objective: F) -> Termination
    where
        F: Fn(&[f64]) -> f64 + Sync,
    {
        loop {
            let candidates = self.ask(seed);
            let values: Vec<f64> = candidates.par_iter().map(|x| objective(x)).collect();
            if let Some(stop) = self.tell(&candidates, &values) {
                return stop;
            }
        }
    }

    /// The best evaluated (in-box) solution so far and its value, if any was told.
    pub fn best(&self) -> Option<(&[f64], f64)> {
        self.best.as_ref().map(|(x, f)| (x.as_slice(), *f))
    }

    /// The distribution mean projected into the box (a good guess at the optimum).
    pub fn mean(&self) -> Vec<f64> {
        self.project(&self.mean)
    }

    /// The current step size σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Generations told so far.
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    /// Values told so far.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// Candidates per generation (λ).
    pub fn lambda(&self) -> usize {
        self.lambda
    }

    /// Number of genes (n).
    pub fn dimension(&self) -> usize {
        self.n
    }

    /// The run's settings (bounds sanitised).
    pub fn config(&self) -> &CmaConfig {
        &self.config
    }

    /// cond(C): the ratio of its largest to smallest eigenvalue.
    pub fn condition(&self) -> f64 {
        let max = self.d.iter().copied().fold(0.0, f64::max);
        let min = self.d.iter().copied().fold(f64::INFINITY, f64::min);
        (max / min).powi(2)
    }

    fn project(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .map(|&v| {
                if v.is_nan() {
                    self.config.lower
                } else {
                    v.max(self.config.lower).min(self.config.upper)
                }
            })
            .collect()
    }

    /// One generation of the tutorial's update from raw samples and their f values.
    fn update(&mut self, raws: &[Vec<f64>], f: &[f64]) -> Option<Termination> {
        let n = self.n;
        let variances: Vec<f64> = (0..n)
            .map(|i| self.sigma.powi(2) * self.c[i * n + i])
            .collect();
        let projected_mean = self.project(&self.mean);
        let mean_outside: Vec<f64> = (0..n)
            .map(|i| {
                (self.mean[i] - projected_mean[i]) / variances[i].sqrt().max(f64::MIN_POSITIVE)
            })
            .collect();
        self.penalty.update(
            f,
            &variances,
            &mean_outside,
            self.mueff,
            self.lambda,
            self.iteration,
        );
        let ranked: Vec<f64> = raws
            .iter()
            .zip(f)
            .map(|(x, &fx)| fx + self.penalty.penalty(x, &self.project(x)))
            .collect();
        let mut order: Vec<usize> = (0..ranked.len()).collect();
        order.sort_by(|&a, &b| ranked[a].total_cmp(&ranked[b]));

        // Recombination: y_i = (x_i − m) / σ, y_w = Σ w_i y_{i:λ}.
        let mu = self.weights.len().min(order.len()).max(1);
        let wsum: f64 = self.weights[..mu].iter().sum();
        let w: Vec<f64> = self.weights[..mu].iter().map(|x| x / wsum).collect();
        let ys: Vec<Vec<f64>> = order[..mu]
            .iter()
            .map(|&k| {
                (0..n)
                    .map(|i| (raws[k][i] - self.mean[i]) / self.sigma)
                    .collect()
            })
            .collect();
        let yw: Vec<f64> = (0..n)
            .map(|i| ys.iter().zip(&w).map(|(y, wi)| wi * y[i]).sum())
            .collect();
        for (m, y) in self.mean.iter_mut().zip(&yw) {
            *m += self.sigma * y;
        }

        // Step-size path with C^{-1/2} y_w = B D⁻¹ Bᵀ y_w.
        let bty: Vec<f64> = (0..n)
            .map(|j| (0..n).map(|i| self.b[i * n + j] * yw[i]).sum::<f64>() / self.d[j])
            .collect();
        let csn = (self.cs * (2.0 - self.cs) * self.mueff).sqrt();
        for i in 0..n {
            let v: f64 = (0..n).map(|j| self.b[i * n + j] * bty[j]).sum();
            self.ps[i] = (1.0 - self.cs) * self.ps[i] + csn * v;
        }
        let ps_norm = norm(&self.ps);
        let t = (self.iteration + 1) as f64;
        let hsig = ps_norm / (1.0 - (1.0 - self.cs).powf(2.0 * t)).sqrt() / self.chi_n
            < 1.4 + 2.0 / (n as f64 + 1.0);
        let ccn = (self.cc * (2.0 - self.cc) * self.mueff).sqrt();
        let gain = if hsig { ccn } else { 0.0 };
        for (p, y) in self.pc.iter_mut().zip(&yw) {
            *p = (1.0 - self.cc) * *p + gain * y;
        }

        // Covariance: decay, rank-one, rank-μ (with h_σ's variance loss added back).
        let stall = if hsig {
            0.0
        } else {
            self.c1 * self.cc * (2.0 - self.cc)
        };
        let keep = 1.0 - self.c1 - self.cmu + stall;
        for i in 0..n {
            for j in 0..=i {
                let rank_mu: f64 = ys.iter().zip(&w).map(|(y, wi)| wi * y[i] * y[j]).sum();
                let v = keep * self.c[i * n + j]
                    + self.c1 * self.pc[i] * self.pc[j]
                    + self.cmu * rank_mu;
                self.c[i * n + j] = v;
                self.c[j * n + i] = v;
            }
        }

        // Cumulative step-size adaptation; the factor is capped at e per generation
        // (as pycma does) and σ kept finite, so no input can overflow it.
        let exponent = ((self.cs / self.ds) * (ps_norm / self.chi_n - 1.0)).min(1.0);
        let width = self.config.upper - self.config.lower;
        self.sigma = (self.sigma * exponent.exp()).min(1e6 * width.max(1.0));
        self.iteration += 1;
        self.refresh_eigensystem();
        self.check(&ranked, &order)
    }

    /// Refreshes B and D from C; a broken C (non-finite) restarts the shape at identity.
    fn refresh_eigensystem(&mut self) {
        let n = self.n;
        if !self.c.iter().all(|v| v.is_finite()) || !self.sigma.is_finite() {
            self.c = identity(n);
            self.pc = vec![0.0; n];
            self.ps = vec![0.0; n];
            if !self.sigma.is_finite() {
                self.sigma = 0.3 * (self.config.upper - self.config.lower).max(f64::MIN_POSITIVE);
            }
        }
        let (values, vectors) = symmetric_eigen(&self.c, n);
        let max = values.iter().copied().fold(0.0, f64::max);
        if !(max > 0.0 && max.is_finite()) {
            self.c = identity(n);
            self.b = identity(n);
            self.d = vec![1.0; n];
            return;
        }
        // Rounding can leave tiny or negative eigenvalues; flooring them keeps D
        // invertible and makes cond(C) report the trouble instead of NaN.
        let floor = (max * 1e-20).max(f64::MIN_POSITIVE);
        self.d = values.iter().map(|&v| v.max(floor).sqrt()).collect();
        self.b = vectors;
    }

    fn check(&mut self, ranked: &[f64], order: &[usize]) -> Option<Termination> {
        let best = ranked[order[0]];
        let worst = ranked[order[order.len() - 1]];
        let median = ranked[order[(order.len() - 1) / 2]];
        if best < self.record_best || median < self.record_median {
            self.stale = 0;
        } else {
            self.stale += 1;
        }
        self.record_best = self.record_best.min(best);
        self.record_median = self.record_median.min(median);
        if worst - best < self.config.tol_fun {
            return Some(Termination::Converged);
        }
        if self.stale >= self.config.stagnation {
            return Some(Termination::Stagnated {
                generations: self.stale,
            });
        }
        let n = self.n;
        let tol = self.config.tol_x;
        if (0..n).all(|i| {
            self.sigma * self.c[i * n + i].sqrt() < tol && self.sigma * self.pc[i].abs() < tol
        }) {
            return Some(Termination::SigmaTooSmall);
        }
        if self.condition() > self.config.max_condition {
            return Some(Termination::ConditionTooHigh);
        }
        self.check_iterations()
    }

    fn check_iterations(&self) -> Option<Termination> {
        (self.iteration >= self.config.max_iterations as u64).then_some(Termination::MaxIterations)
    }
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[cfg(test)]
mod tests;
