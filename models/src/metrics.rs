//! Metrics of the paper's tables: the coefficient of variation of a representation within
//! expression classes (Table I), MSE/MAE, and an exact t-SNE for the pictures.
//!
//! **CV, exactly.** For a representation `x ∈ R^D` of samples in classes `c`, with class means
//! `μ_c`, the grand mean `μ` (of the class means) and per-dimension within-class standard
//! deviations `σ_{c,d}`:
//!
//! `CV_c = 100 · sqrt(mean_d σ²_{c,d}) / sqrt(mean_c mean_d (μ_{c,d} − μ_d)²)`
//!
//! i.e. the RMS spread of class `c` across morphologies, in percent of the RMS spread between the
//! class means. It is scale-free (landmarks in pixels and action units compare), does not blow up
//! for a class whose mean is near zero (neutral), and is lower when a representation keeps one
//! expression together across faces while keeping different expressions apart.

/// Per-class CV (see the module docs); classes with fewer than 2 samples get `NaN`.
pub fn class_cv(x: &[Vec<f64>], class: &[usize], n_classes: usize) -> Vec<f64> {
    let d = x.first().map_or(0, Vec::len);
    let mut mean = vec![vec![0.0; d]; n_classes];
    let mut count = vec![0usize; n_classes];
    for (v, &c) in x.iter().zip(class) {
        count[c] += 1;
        for (m, xi) in mean[c].iter_mut().zip(v) {
            *m += xi;
        }
    }
    for (m, &n) in mean.iter_mut().zip(&count) {
        m.iter_mut().for_each(|v| *v /= n.max(1) as f64);
    }
    let present: Vec<usize> = (0..n_classes).filter(|&c| count[c] > 0).collect();
    let grand: Vec<f64> = (0..d)
        .map(|k| present.iter().map(|&c| mean[c][k]).sum::<f64>() / present.len().max(1) as f64)
        .collect();
    let between = (present
        .iter()
        .map(|&c| (0..d).map(|k| (mean[c][k] - grand[k]).powi(2)).sum::<f64>() / d as f64)
        .sum::<f64>()
        / present.len().max(1) as f64)
        .sqrt();
    let mut var = vec![vec![0.0; d]; n_classes];
    for (v, &c) in x.iter().zip(class) {
        for k in 0..d {
            var[c][k] += (v[k] - mean[c][k]).powi(2);
        }
    }
    (0..n_classes)
        .map(|c| {
            if count[c] < 2 || between <= 0.0 {
                return f64::NAN;
            }
            let within = (var[c]
                .iter()
                .map(|v| v / (count[c] - 1) as f64)
                .sum::<f64>()
                / d as f64)
                .sqrt();
            100.0 * within / between
        })
        .collect()
}

/// Mean squared and mean absolute error over all entries.
pub fn mse_mae(pred: &[Vec<f64>], truth: &[Vec<f64>]) -> (f64, f64) {
    let (mut se, mut ae, mut n) = (0.0, 0.0, 0usize);
    for (p, t) in pred.iter().zip(truth) {
        for (a, b) in p.iter().zip(t) {
            se += (a - b).powi(2);
            ae += (a - b).abs();
            n += 1;
        }
    }
    (se / n.max(1) as f64, ae / n.max(1) as f64)
}

/// [`mse_mae`] on `f32` rows (model outputs), accumulated in `f64`.
pub fn mse_mae_f32(pred: &[Vec<f32>], truth: &[Vec<f32>]) -> (f64, f64) {
    let (mut se, mut ae, mut n) = (0.0, 0.0, 0usize);
    for (a, b) in pred.iter().zip(truth) {
        for (x, y) in a.iter().zip(b) {
            let d = f64::from(*x) - f64::from(*y);
            se += d * d;
            ae += d.abs();
            n += 1;
        }
    }
    (se / n.max(1) as f64, ae / n.max(1) as f64)
}

/// Exact t-SNE to 2D (perplexity, iterations; deterministic for a seed). O(n²) per iteration:
/// for the few hundred points of an evaluation set.
pub fn tsne(x: &[Vec<f64>], perplexity: f64, iterations: usize, seed: u64) -> Vec<[f64; 2]> {
    let n = x.len();
    if n < 3 {
        return vec![[0.0; 2]; n];
    }
    let mut d2 = vec![0.0; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let v: f64 = x[i].iter().zip(&x[j]).map(|(a, b)| (a - b).powi(2)).sum();
            d2[i * n + j] = v;
            d2[j * n + i] = v;
        }
    }
    // Conditional probabilities with per-point bandwidth found by bisection on the entropy.
    let target = perplexity.min((n - 1) as f64 / 3.0).ln();
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        let (mut lo, mut hi, mut beta) = (0.0f64, f64::INFINITY, 1.0f64);
        let scale = d2[i * n..(i + 1) * n]
            .iter()
            .copied()
            .filter(|v| *v > 0.0)
            .fold(f64::INFINITY, f64::min)
            .max(1e-12);
        for _ in 0..64 {
            let mut sum = 0.0;
            let mut hsum = 0.0;
            for j in 0..n {
                if j != i {
                    let w = (-beta * d2[i * n + j] / scale).exp();
                    p[i * n + j] = w;
                    sum += w;
                    hsum += w * beta * d2[i * n + j] / scale;
                }
            }
            let sum = sum.max(1e-300);
            let h = sum.ln() + hsum / sum;
            for j in 0..n {
                p[i * n + j] /= sum;
            }
            if (h - target).abs() < 1e-5 {
                break;
            }
            if h > target {
                lo = beta;
                beta = if hi.is_finite() {
                    0.5 * (beta + hi)
                } else {
                    beta * 2.0
                };
            } else {
                hi = beta;
                beta = 0.5 * (beta + lo);
            }
        }
    }
    let mut pj = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            pj[i * n + j] = ((p[i * n + j] + p[j * n + i]) / (2.0 * n as f64)).max(1e-12);
        }
    }
    // Init: small deterministic noise.
    let mut state = seed ^ 0x9E37_79B9_7F4A_7C15;
    let mut rnd = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let mut y: Vec<[f64; 2]> = (0..n).map(|_| [1e-2 * rnd(), 1e-2 * rnd()]).collect();
    let mut vel = vec![[0.0; 2]; n];
    let mut gains = vec![[1.0; 2]; n];
    for it in 0..iterations {
        let exaggeration = if it < 100 { 12.0 } else { 1.0 };
        let momentum = if it < 250 { 0.5 } else { 0.8 };
        let mut num = vec![0.0; n * n];
        let mut z = 0.0;
        for i in 0..n {
            for j in i + 1..n {
                let dy = [y[i][0] - y[j][0], y[i][1] - y[j][1]];
                let q = 1.0 / (1.0 + dy[0] * dy[0] + dy[1] * dy[1]);
                num[i * n + j] = q;
                num[j * n + i] = q;
                z += 2.0 * q;
            }
        }
        for i in 0..n {
            let mut g = [0.0; 2];
            for j in 0..n {
                if i != j {
                    let q = num[i * n + j];
                    let f = (exaggeration * pj[i * n + j] - q / z) * q;
                    g[0] += 4.0 * f * (y[i][0] - y[j][0]);
                    g[1] += 4.0 * f * (y[i][1] - y[j][1]);
                }
            }
            for k in 0..2 {
                gains[i][k] = if (g[k] > 0.0) != (vel[i][k] > 0.0) {
                    gains[i][k] + 0.2
                } else {
                    (gains[i][k] * 0.8f64).max(0.01)
                };
                vel[i][k] = momentum * vel[i][k] - 200.0 * gains[i][k] * g[k];
            }
        }
        for i in 0..n {
            y[i][0] += vel[i][0];
            y[i][1] += vel[i][1];
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cv_is_low_for_tight_classes_and_high_for_mixed_ones() {
        let x: Vec<Vec<f64>> = (0..20)
            .map(|i| {
                vec![
                    if i % 2 == 0 { 0.0 } else { 10.0 } + 0.1 * (i as f64 % 3.0),
                    1.0,
                ]
            })
            .collect();
        let c: Vec<usize> = (0..20).map(|i| i % 2).collect();
        let tight = class_cv(&x, &c, 2);
        assert!(tight.iter().all(|v| *v < 5.0), "{tight:?}");
        let mixed: Vec<usize> = (0..20).map(|i| (i / 2) % 2).collect();
        let loose = class_cv(&x, &mixed, 2);
        assert!(loose.iter().all(|v| *v > 100.0), "{loose:?}");
    }

    #[test]
    fn tsne_separates_two_blobs() {
        let x: Vec<Vec<f64>> = (0..40)
            .map(|i| {
                vec![
                    if i < 20 { 0.0 } else { 50.0 } + (i % 5) as f64,
                    (i % 7) as f64,
                ]
            })
            .collect();
        let y = tsne(&x, 8.0, 300, 1);
        let centre = |r: std::ops::Range<usize>| {
            let k = r.len() as f64;
            let s = r.fold([0.0, 0.0], |a, i| [a[0] + y[i][0], a[1] + y[i][1]]);
            [s[0] / k, s[1] / k]
        };
        let (a, b) = (centre(0..20), centre(20..40));
        let between = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        let within = (0..20)
            .map(|i| ((y[i][0] - a[0]).powi(2) + (y[i][1] - a[1]).powi(2)).sqrt())
            .sum::<f64>()
            / 20.0;
        assert!(between > 2.0 * within, "between {between}, within {within}");
        assert_eq!(y, tsne(&x, 8.0, 300, 1), "deterministic");
    }
}
