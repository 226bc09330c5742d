//! The small dense linear algebra CMA-ES needs: the symmetric eigenproblem of its
//! covariance.

/// The n × n identity, row-major.
pub(super) fn identity(n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = 1.0;
    }
    m
}

/// Euclidean length.
pub(super) fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Eigenvalues and eigenvectors of a symmetric n × n matrix (row-major) by cyclic
/// Jacobi rotations: returns the eigenvalues and the eigenvectors as the columns of a
/// row-major matrix, so `a = V diag(λ) Vᵀ`. Sweeps stop when the off-diagonal mass is
/// negligible against the diagonal (quadratic convergence makes that ~6–10 sweeps).
pub(super) fn symmetric_eigen(matrix: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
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
