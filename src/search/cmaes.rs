//! The standard (μ/μ_w, λ)-CMA-ES (Hansen, "The CMA Evolution Strategy: A Tutorial",
//! 2016) as an ask/tell engine on a box, minimising.
//!
//! **Parameters** are the tutorial's defaults: λ = 4 + ⌊3 ln n⌋, μ = ⌊λ/2⌋ positive
//! log-weights, cumulative step-size adaptation (c_σ, d_σ), rank-one (c_c, c_1) and
//! rank-μ (c_μ) covariance updates, h_σ stalling of p_c. C = B D² Bᵀ is
//! re-decomposed every generation by a cyclic Jacobi solver: for n ≤ 30 that costs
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

use std::collections::VecDeque;

use rayon::prelude::*;

use crate::search::rng;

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
        let lambda = config
            .lambda
            .unwrap_or(4 + (3.0 * nf.ln()).floor() as usize)
            .max(2);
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
        self.decompose();
        self.check(&ranked, &order)
    }

    /// Refreshes B and D from C; a broken C (non-finite) restarts the shape at identity.
    fn decompose(&mut self) {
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

/// Hansen et al.'s adaptive quadratic boundary penalty (see the module doc).
#[derive(Clone, Debug)]
struct BoundPenalty {
    /// Per-coordinate weights γᵢ, in f units per squared gene unit.
    gamma: Vec<f64>,
    initialised: bool,
    /// Recent interquartile ranges of f divided by the mean sampling variance, newest first.
    history: VecDeque<f64>,
}

impl BoundPenalty {
    fn new(n: usize) -> Self {
        BoundPenalty {
            gamma: vec![1.0; n],
            initialised: false,
            history: VecDeque::new(),
        }
    }

    /// `Σᵢ γᵢ (xᵢ − projectedᵢ)² / n`.
    fn penalty(&self, x: &[f64], projected: &[f64]) -> f64 {
        let n = x.len().max(1) as f64;
        x.iter()
            .zip(projected)
            .zip(&self.gamma)
            .map(|((a, b), g)| g * (a - b).powi(2))
            .sum::<f64>()
            / n
    }

    /// Records this generation's spread of f and adapts γ from how far outside the box
    /// the mean is (`mean_outside`, per coordinate, in standard deviations).
    fn update(
        &mut self,
        f: &[f64],
        variances: &[f64],
        mean_outside: &[f64],
        mueff: f64,
        lambda: usize,
        iteration: u64,
    ) {
        let n = variances.len().max(1) as f64;
        let mut sorted = f.to_vec();
        sorted.sort_by(f64::total_cmp);
        let l = sorted.len() + 1;
        let iqr = sorted[(3 * l / 4).min(sorted.len() - 1)] - sorted[l / 4];
        let mean_var = variances.iter().sum::<f64>() / n;
        let value = iqr / mean_var;
        if value.is_finite() && value > 0.0 {
            self.history.push_front(value);
        } else if value == f64::INFINITY && self.history.len() > 1 {
            let max = self.history.iter().copied().fold(0.0, f64::max);
            self.history.push_front(max);
        }
        let cap = 20 + (3.0 * n / lambda.max(1) as f64) as usize;
        self.history.truncate(cap);
        // With no spread ever seen (flat f), one f unit per squared gene unit is as
        // good a guess as any: it only has to pull the mean back eventually.
        let dfit = median(&self.history).unwrap_or(1.0);
        let damp = (mueff / 10.0 / n).min(1.0);
        let outside = mean_outside.iter().any(|&d| d != 0.0);
        if outside && (!self.initialised || iteration == 1) {
            self.gamma = vec![2.0 * dfit; variances.len()];
            self.initialised = true;
        }
        if self.initialised {
            let threshold = 3.0 * (n.sqrt() / mueff).max(1.0);
            for (g, d) in self.gamma.iter_mut().zip(mean_outside) {
                let excess = d.abs() - threshold;
                if excess > 0.0 {
                    *g *= ((excess / 3.0).tanh() / 2.0).exp().powf(damp);
                }
                if *g > 5.0 * dfit {
                    *g *= (-1.0f64 / 3.0).exp().powf(damp);
                }
            }
        }
    }
}

fn median(values: &VecDeque<f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().collect();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => None,
        len if len % 2 == 1 => Some(v[len / 2]),
        len => Some(0.5 * (v[len / 2 - 1] + v[len / 2])),
    }
}

fn identity(n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = 1.0;
    }
    m
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Eigen-decomposition of a symmetric n × n matrix (row-major) by cyclic Jacobi
/// rotations: returns the eigenvalues and the eigenvectors as the columns of a
/// row-major matrix, so `a = V diag(λ) Vᵀ`. Sweeps stop when the off-diagonal mass is
/// negligible against the diagonal (quadratic convergence makes that ~6–10 sweeps).
fn symmetric_eigen(matrix: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut a = matrix.to_vec();
    // Use the symmetric part: rounding in the rank-μ sum must not bias the solver.
    for i in 0..n {
        for j in 0..i {
            let s = 0.5 * (a[i * n + j] + a[j * n + i]);
            a[i * n + j] = s;
            a[j * n + i] = s;
        }
    }
    let mut v = identity(n);
    for _sweep in 0..64 {
        let off: f64 = (0..n)
            .flat_map(|p| (p + 1..n).map(move |q| (p, q)))
            .map(|(p, q)| a[p * n + q].powi(2))
            .sum();
        let diag: f64 = (0..n).map(|i| a[i * n + i].powi(2)).sum();
        if off.is_nan() || off <= 1e-32 * diag {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                // t = tan φ, the smaller root of t² + 2tθ − 1 = 0; for huge θ, 1/(2θ).
                let t = if theta.abs() > 1e150 {
                    0.5 / theta
                } else {
                    theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
                };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                a[p * n + q] = 0.0;
                a[q * n + p] = 0.0;
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i * n + i]).collect(), v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sphere_at(c: f64) -> impl Fn(&[f64]) -> f64 + Sync {
        move |x| x.iter().map(|v| (v - c).powi(2)).sum()
    }

    /// Rosenbrock on 4x − 2, so its optimum (all ones) sits at x = 0.75, inside [0, 1].
    fn rosen_scaled(x: &[f64]) -> f64 {
        let z: Vec<f64> = x.iter().map(|v| 4.0 * v - 2.0).collect();
        z.windows(2)
            .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
            .sum()
    }

    /// Iterations and evaluations until the best value is below `target`, or `None`.
    fn to_target(
        es: &mut CmaEs,
        seed: u64,
        f: impl Fn(&[f64]) -> f64 + Sync,
        target: f64,
    ) -> Option<(u64, u64)> {
        loop {
            let xs = es.ask(seed);
            assert!(
                xs.iter()
                    .flatten()
                    .all(|v| (es.config.lower..=es.config.upper).contains(v))
            );
            let fs: Vec<f64> = xs.par_iter().map(|x| f(x)).collect();
            let stop = es.tell(&xs, &fs);
            if es.best().is_some_and(|(_, b)| b < target) {
                return Some((es.iteration(), es.evaluations()));
            }
            if stop.is_some() {
                return None;
            }
        }
    }

    #[test]
    fn default_parameters_match_the_tutorial() {
        let es = CmaEs::new(vec![0.5; 10], 0.3, CmaConfig::default());
        assert_eq!(es.lambda(), 10); // 4 + ⌊3 ln 10⌋
        assert_eq!(es.weights.len(), 5);
        assert!((es.weights.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert!(es.weights.windows(2).all(|w| w[0] > w[1]));
        assert!((es.mueff - 3.1672).abs() < 1e-3, "{}", es.mueff);
        assert!(es.c1 + es.cmu <= 1.0);
        let es = CmaEs::new(vec![0.5; 30], 0.3, CmaConfig::default());
        assert_eq!(es.lambda(), 14);
    }

    #[test]
    fn sphere_converges_inside_the_box() {
        for n in [5, 10] {
            let mut es = CmaEs::new(vec![0.7; n], 0.2, CmaConfig::default());
            let got = to_target(&mut es, 1, sphere_at(0.4), 1e-8);
            eprintln!("sphere n={n}: (iterations, evaluations) to 1e-8 = {got:?}");
            assert!(got.is_some_and(|(it, _)| it < 400), "n={n}: {got:?}");
            let (x, _) = es.best().expect("best");
            assert!(x.iter().all(|v| (v - 0.4).abs() < 1e-3));
        }
    }

    #[test]
    fn rosenbrock_reaches_1e_6() {
        let config = CmaConfig {
            max_iterations: 5000,
            ..CmaConfig::default()
        };
        let mut hits = 0;
        for seed in 0..5 {
            let mut es = CmaEs::new(vec![0.5; 5], 0.1, config);
            let got = to_target(&mut es, seed, rosen_scaled, 1e-6);
            eprintln!("rosenbrock n=5 seed {seed}: (iterations, evaluations) to 1e-6 = {got:?}");
            if let Some((_, evals)) = got {
                assert!(evals < 20_000, "seed {seed}: {evals} evaluations");
                hits += 1;
            }
        }
        assert!(hits >= 4, "{hits}/5 seeds reached 1e-6");
    }

    #[test]
    fn optimum_on_the_bound_is_reached_exactly() {
        // Sphere centred at (1.2, 0.5, …): the box optimum is (1, 0.5, …) with f = 0.04.
        let f = |x: &[f64]| {
            (x[0] - 1.2).powi(2) + x[1..].iter().map(|v| (v - 0.5).powi(2)).sum::<f64>()
        };
        let mut es = CmaEs::new(vec![0.3; 5], 0.2, CmaConfig::default());
        let stop = es.run(3, f);
        let (x, fx) = es.best().expect("best");
        eprintln!(
            "bounded: {stop:?} after {} iterations, f − 0.04 = {:e}, x = {x:?}",
            es.iteration(),
            fx - 0.04
        );
        assert_eq!(x[0], 1.0);
        assert!(x[1..].iter().all(|v| (v - 0.5).abs() < 1e-4), "{x:?}");
        assert!(fx - 0.04 < 1e-8);
        // The penalty keeps the raw mean near the bound, not drifting outward.
        assert!(es.mean[0] < 1.0 + 1e-2, "raw mean {}", es.mean[0]);
    }

    fn trajectory(seed: u64, threads: usize) -> Vec<u64> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| {
            let mut es = CmaEs::new(
                vec![0.2; 6],
                0.3,
                CmaConfig {
                    max_iterations: 60,
                    ..CmaConfig::default()
                },
            );
            let mut bits = Vec::new();
            loop {
                let xs = es.ask(seed);
                let fs: Vec<f64> = xs.par_iter().map(|x| rosen_scaled(x)).collect();
                let stop = es.tell(&xs, &fs);
                bits.extend(es.mean.iter().map(|v| v.to_bits()));
                bits.push(es.sigma.to_bits());
                if stop.is_some() {
                    return bits;
                }
            }
        })
    }

    #[test]
    fn same_seed_same_trajectory() {
        let one = trajectory(9, 1);
        assert_eq!(one, trajectory(9, 2));
        assert_eq!(one, trajectory(9, 3));
        assert_ne!(one, trajectory(10, 1));
    }

    #[test]
    fn converged_on_a_flat_function_and_at_the_minimum() {
        let mut es = CmaEs::new(vec![0.5; 4], 0.2, CmaConfig::default());
        assert_eq!(es.run(1, |_| 3.0), Termination::Converged);
        assert_eq!(es.iteration(), 1);
        let mut es = CmaEs::new(vec![0.5; 4], 0.2, CmaConfig::default());
        assert_eq!(es.run(1, sphere_at(0.3)), Termination::Converged);
        assert!(es.best().is_some_and(|(_, f)| f < 1e-11));
    }

    #[test]
    fn stagnated_when_nothing_improves() {
        let mut es = CmaEs::new(vec![0.5; 3], 0.2, CmaConfig::default());
        let mut stop = None;
        for t in 0..100 {
            let xs = es.ask(1);
            // Values rise every generation and differ within one, so nothing improves
            // and nothing converges.
            let fs: Vec<f64> = (0..xs.len())
                .map(|k| 100.0 + t as f64 + k as f64 * 1e-3)
                .collect();
            stop = es.tell(&xs, &fs);
            if stop.is_some() {
                break;
            }
        }
        assert_eq!(stop, Some(Termination::Stagnated { generations: 20 }));
        assert_eq!(es.iteration(), 21);
    }

    #[test]
    fn max_iterations_caps_the_run() {
        let config = CmaConfig {
            max_iterations: 5,
            ..CmaConfig::default()
        };
        let mut es = CmaEs::new(vec![0.9; 5], 0.1, config);
        assert_eq!(es.run(1, sphere_at(0.1)), Termination::MaxIterations);
        assert_eq!(es.iteration(), 5);
        assert_eq!(es.evaluations(), 5 * es.lambda() as u64);
    }

    #[test]
    fn sigma_too_small_when_fun_tolerance_is_off() {
        let config = CmaConfig {
            tol_fun: -1.0,
            max_iterations: 10_000,
            ..CmaConfig::default()
        };
        let mut es = CmaEs::new(vec![0.5; 3], 0.2, config);
        assert_eq!(es.run(2, sphere_at(0.25)), Termination::SigmaTooSmall);
        let n = es.dimension();
        assert!((0..n).all(|i| es.sigma() * es.c[i * n + i].sqrt() < 1e-12));
    }

    #[test]
    fn condition_too_high_on_an_ill_conditioned_ellipsoid() {
        let config = CmaConfig {
            tol_fun: -1.0,
            tol_x: 0.0,
            max_iterations: 20_000,
            ..CmaConfig::default()
        };
        let f = |x: &[f64]| (x[0] - 0.5).powi(2) + 1e16 * (x[1] - 0.5).powi(2);
        let mut es = CmaEs::new(vec![0.3, 0.7], 0.1, config);
        let stop = es.run(4, f);
        eprintln!(
            "ellipsoid: {stop:?} after {} iterations, cond {:e}",
            es.iteration(),
            es.condition()
        );
        assert_eq!(stop, Termination::ConditionTooHigh);
    }

    #[test]
    fn nan_values_are_worst() {
        // NaN on the right half: the run still finds the left-half optimum.
        let f = |x: &[f64]| {
            if x[0] > 0.6 {
                f64::NAN
            } else {
                sphere_at(0.3)(x)
            }
        };
        let mut es = CmaEs::new(vec![0.8; 4], 0.2, CmaConfig::default());
        es.run(5, f);
        let (x, fx) = es.best().expect("best");
        assert!(fx < 1e-8 && x[0] <= 0.6, "{fx} {x:?}");
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let mut es = CmaEs::new(Vec::new(), 0.3, CmaConfig::default());
        assert_eq!(es.run(1, |_| 0.0), Termination::Converged);

        let weird = CmaConfig {
            lower: f64::NAN,
            upper: -4.0,
            lambda: Some(0),
            ..CmaConfig::default()
        };
        let mut es = CmaEs::new(vec![f64::NAN, 2.0], f64::NAN, weird);
        assert_eq!(es.config().lower, -4.0);
        assert_eq!(es.config().upper, 0.0);
        assert_eq!(es.lambda(), 2);
        es.run(1, sphere_at(-1.0));

        // Wrong lengths, missing values, injected candidates, tell without ask.
        let mut es = CmaEs::new(vec![0.5; 3], 0.2, CmaConfig::default());
        assert_eq!(es.tell(&[vec![0.1; 2]], &[]), None);
        let mut xs = es.ask(1);
        xs[0] = vec![0.3; 3];
        es.tell(&xs, &[1.0, f64::NAN]);
        assert_eq!(es.evaluations(), xs.len() as u64);
        assert!(es.best().is_some_and(|(x, f)| f == 1.0 && x == [0.3; 3]));
        let mut es = CmaEs::new(vec![0.5; 3], 0.2, CmaConfig::default());
        es.run(2, |x| if x[1] < 0.5 { f64::INFINITY } else { x[0] });
        assert!(es.mean().iter().all(|v| (0.0..=1.0).contains(v)));
    }

    fn symmetric(n: usize, entries: &[f64]) -> Vec<f64> {
        let mut a = vec![0.0; n * n];
        let mut k = 0;
        for i in 0..n {
            for j in 0..=i {
                a[i * n + j] = entries[k % entries.len()];
                a[j * n + i] = a[i * n + j];
                k += 1;
            }
        }
        a
    }

    proptest! {
        #[test]
        fn jacobi_reconstructs_and_is_orthonormal(
            n in 1usize..31,
            entries in prop::collection::vec(-10.0..10.0f64, 1..500),
        ) {
            let a = symmetric(n, &entries);
            let (values, v) = symmetric_eigen(&a, n);
            let scale = a.iter().fold(1.0f64, |m, x| m.max(x.abs()));
            for i in 0..n {
                for j in 0..n {
                    let rebuilt: f64 = (0..n).map(|k| v[i * n + k] * values[k] * v[j * n + k]).sum();
                    prop_assert!((rebuilt - a[i * n + j]).abs() < 1e-10 * scale * n as f64);
                    let dot: f64 = (0..n).map(|k| v[k * n + i] * v[k * n + j]).sum();
                    let want = if i == j { 1.0 } else { 0.0 };
                    prop_assert!((dot - want).abs() < 1e-12 * n as f64);
                }
            }
        }
    }

    #[test]
    fn jacobi_known_eigenvalues() {
        let (mut values, _) = symmetric_eigen(&[2.0, 1.0, 1.0, 2.0], 2);
        values.sort_by(f64::total_cmp);
        assert!((values[0] - 1.0).abs() < 1e-15 && (values[1] - 3.0).abs() < 1e-15);
        let (values, v) = symmetric_eigen(&[], 0);
        assert!(values.is_empty() && v.is_empty());
    }
}
