//! Keeping the search in its box: the adaptive boundary penalty.

use std::collections::VecDeque;

/// Hansen et al.'s adaptive quadratic boundary penalty (see the module doc).
#[derive(Clone, Debug)]
pub(super) struct BoundPenalty {
    /// Per-coordinate weights γᵢ, in f units per squared gene unit.
    gamma: Vec<f64>,
    initialised: bool,
    /// Recent interquartile ranges of f divided by the mean sampling variance, newest first.
    history: VecDeque<f64>,
}

impl BoundPenalty {
    pub(super) fn new(n: usize) -> Self {
        BoundPenalty {
            gamma: vec![1.0; n],
            initialised: false,
            history: VecDeque::new(),
        }
    }

    /// `Σᵢ γᵢ (xᵢ − projectedᵢ)² / n`.
    pub(super) fn penalty(&self, x: &[f64], projected: &[f64]) -> f64 {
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
    pub(super) fn update(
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
