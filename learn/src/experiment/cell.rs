//! One arm's per-seed results at one k, their mean ± sd, and the bootstrap interval over the test
//! samples: what `mod.rs` fills and `report.rs` prints (a module of its own so that neither
//! imports the other).
//!
//! Two spreads, for two questions. The sd over seeds says how far a result moves when only the
//! training seed changes (initialisation and batch order). The bootstrap interval says how far it
//! would move on another draw of test samples: [`RESAMPLES`] resamples of the test samples with
//! replacement (ChaCha8 from [`BOOTSTRAP_SEED`], so the same errors give the same bytes), each
//! scoring the mean over the resampled samples of each sample's error averaged over the seeds
//! ([`seed_mean`]), and the 2.5th and 97.5th percentiles of those means. Every cell resamples with
//! the same indices, so the interval of a difference of two cells is paired.

use rand::{Rng, SeedableRng};

/// Bootstrap resamples of the test samples.
pub const RESAMPLES: usize = 1000;
/// The bootstrap's seed (fixed: it is no training seed, and the bytes must not move).
pub const BOOTSTRAP_SEED: u64 = 32;

/// Mean and sample standard deviation.
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// Each sample's error averaged over the seeds (`per_seed[seed][sample]`). Empty when there is
/// no seed or the seeds scored different numbers of samples.
pub fn seed_mean(per_seed: &[Vec<f64>]) -> Vec<f64> {
    let Some(first) = per_seed.first() else {
        return Vec::new();
    };
    if per_seed.iter().any(|s| s.len() != first.len()) {
        return Vec::new();
    }
    let n = per_seed.len() as f64;
    (0..first.len())
        .map(|i| per_seed.iter().map(|s| s[i]).sum::<f64>() / n)
        .collect()
}

/// 95 % percentile-bootstrap interval of the mean of `x`: `resamples` draws of `x.len()` entries
/// with replacement, from `seed`. `None` for an empty `x` or no resamples.
pub fn bootstrap_95(x: &[f64], resamples: usize, seed: u64) -> Option<[f64; 2]> {
    if x.is_empty() || resamples == 0 {
        return None;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = x.len();
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| (0..n).map(|_| x[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (resamples - 1) as f64).round() as usize).min(resamples - 1)];
    Some([at(0.025), at(0.975)])
}

/// [`bootstrap_95`] with the report's resamples and seed.
pub fn interval(x: &[f64]) -> Option<[f64; 2]> {
    bootstrap_95(x, RESAMPLES, BOOTSTRAP_SEED)
}

/// One arm's per-seed results at one k (a baseline's: one entry, no learning rate).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Cell {
    pub test_mse: Vec<f64>,
    pub chosen_lr: Vec<f64>,
    pub val_mse: Vec<f64>,
    /// The same models scored against the exact-landmark targets of the same test samples (only
    /// when the variant is labelled by the detector; empty otherwise).
    pub test_mse_exact: Vec<f64>,
    /// Per seed, each test sample's squared error (mean over `e`'s dimensions); the JSON gives
    /// its interval, not the errors.
    #[serde(skip)]
    pub test_se: Vec<Vec<f64>>,
    /// The same against the exact-landmark targets.
    #[serde(skip)]
    pub exact_se: Vec<Vec<f64>>,
}

impl Cell {
    /// Whether anything was scored here (the variant-alone arm has no model at k = 0).
    pub fn is_empty(&self) -> bool {
        self.test_mse.is_empty()
    }

    /// Mean and sd over seeds of the test MSE.
    pub fn mean_sd(&self) -> (f64, f64) {
        mean_sd(&self.test_mse)
    }

    /// 95 % bootstrap interval over the test samples of the seed-mean MSE.
    pub fn ci95(&self) -> Option<[f64; 2]> {
        interval(&seed_mean(&self.test_se))
    }

    /// The same against the exact-landmark targets.
    pub fn ci95_exact(&self) -> Option<[f64; 2]> {
        interval(&seed_mean(&self.exact_se))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-errors in [0, 1).
    fn errors(n: usize, seed: u64) -> Vec<f64> {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| r.random::<f64>()).collect()
    }

    #[test]
    fn the_interval_holds_the_mean_and_narrows_with_more_samples() {
        let mut widths = Vec::new();
        for n in [30usize, 300, 3000] {
            let x = errors(n, 7);
            let m = x.iter().sum::<f64>() / n as f64;
            let [lo, hi] = interval(&x).unwrap();
            assert!(lo < m && m < hi, "n = {n}: {m} outside [{lo}, {hi}]");
            widths.push(hi - lo);
        }
        assert!(
            widths[0] > 2.0 * widths[1] && widths[1] > 2.0 * widths[2],
            "widths {widths:?} (about 1/sqrt(n))"
        );
        // Uniform errors: sd 1/sqrt(12); a 95 % interval is about ±1.96 sd/sqrt(n).
        let expect = 2.0 * 1.96 / 12f64.sqrt() / 300f64.sqrt();
        assert!(
            (widths[1] / expect - 1.0).abs() < 0.2,
            "{widths:?} {expect}"
        );
    }

    #[test]
    fn the_interval_is_deterministic_and_depends_on_its_seed() {
        let x = errors(200, 3);
        assert_eq!(interval(&x), interval(&x));
        assert_ne!(bootstrap_95(&x, 1000, 1), bootstrap_95(&x, 1000, 2));
        // A constant has a point interval; nothing has none.
        assert_eq!(interval(&[0.25; 10]), Some([0.25, 0.25]));
        assert_eq!(interval(&[]), None);
    }

    #[test]
    fn seed_mean_averages_each_sample_over_seeds() {
        let m = seed_mean(&[vec![1.0, 2.0], vec![3.0, 6.0]]);
        assert_eq!(m, vec![2.0, 4.0]);
        assert!(seed_mean(&[vec![1.0], vec![1.0, 2.0]]).is_empty());
        assert!(seed_mean(&[]).is_empty());
        // The mean of the seed-mean errors is the mean over seeds of the MSE.
        let c = Cell {
            test_mse: vec![1.5, 4.5],
            test_se: vec![vec![1.0, 2.0], vec![3.0, 6.0]],
            ..Cell::default()
        };
        let s = seed_mean(&c.test_se);
        assert_eq!(s.iter().sum::<f64>() / 2.0, c.mean_sd().0);
        let [lo, hi] = c.ci95().unwrap();
        assert!((2.0..=4.0).contains(&lo) && (2.0..=4.0).contains(&hi) && lo <= hi);
    }
}
