//! The training arms of `experiment sim2real` and how each picks its hyperparameters.
//!
//! Every arm trains ETM-INV on the *training* part of its k variant samples and picks its
//! learning rate on the *validation* part of the same k samples (the project's split,
//! [`split_of`]: the k samples' `Validation` indices; at least [`MIN_VALIDATION`], topped up from
//! the end of the k when the split gives fewer). Epochs are chosen by early stopping on a further
//! 10 % of the training part (inside `etm::train_inv`). The variant's test samples (its `Test`
//! indices) are scored only once, with the chosen model: they never train or select anything.

use std::collections::BTreeMap;

use super::cell::Cell;
use crate::error::Result;
use facetwin_models::etm::{self, EtmConfig, FitOptions, Mlp};
use facetwin_models::split::{Split, split_of};

/// Learning rates tried when fine-tuning a pretrained model, and when training from scratch.
pub const FINETUNE_GRID: [f64; 3] = [1e-3, 1e-4, 3e-5];
pub const SCRATCH_GRID: [f64; 2] = [1e-3, 3e-4];
/// Fewest validation samples an arm selects on.
pub const MIN_VALIDATION: usize = 3;

/// Training pairs with their sample indices.
#[derive(Clone, Debug, Default)]
pub struct Pairs {
    pub index: Vec<u64>,
    pub a: Vec<Vec<f32>>,
    pub e: Vec<Vec<f32>>,
}

impl Pairs {
    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.a.len()
    }

    /// No pairs at all.
    pub fn is_empty(&self) -> bool {
        self.a.is_empty()
    }

    pub fn select(&self, pos: &[usize]) -> Pairs {
        Pairs {
            index: pos.iter().map(|&p| self.index[p]).collect(),
            a: pos.iter().map(|&p| self.a[p].clone()).collect(),
            e: pos.iter().map(|&p| self.e[p].clone()).collect(),
        }
    }

    /// The pairs of these sample indices that `self` has, in the order of `index` (an index it
    /// lacks is left out).
    pub fn at_indices(&self, index: &[u64]) -> Pairs {
        let at: BTreeMap<u64, usize> = self
            .index
            .iter()
            .enumerate()
            .map(|(p, &i)| (i, p))
            .collect();
        let pos: Vec<usize> = index.iter().filter_map(|i| at.get(i).copied()).collect();
        self.select(&pos)
    }

    /// Positions of one split.
    pub fn positions(&self, split: Split) -> Vec<usize> {
        facetwin_models::split::positions(&self.index, split)
    }

    /// Positions of the samples that may train (train and validation splits), in index order.
    pub fn pool(&self) -> Vec<usize> {
        (0..self.len())
            .filter(|&p| split_of(self.index[p]) != Split::Test)
            .collect()
    }
}

/// The k samples split into their training and validation parts (positions into `k`).
pub fn carve_validation(k: &Pairs) -> (Vec<usize>, Vec<usize>) {
    let mut val: Vec<usize> = (0..k.len())
        .filter(|&p| split_of(k.index[p]) == Split::Validation)
        .collect();
    let mut train: Vec<usize> = (0..k.len()).filter(|p| !val.contains(p)).collect();
    while val.len() < MIN_VALIDATION && train.len() > MIN_VALIDATION {
        if let Some(p) = train.pop() {
            val.push(p);
        }
    }
    val.sort_unstable();
    (train, val)
}

pub fn mse(model: &Mlp, p: &Pairs) -> f64 {
    facetwin_models::metrics::mse_mae_f32(&etm::predict(model, &p.a, false), &p.e).0
}

/// Each sample's squared error, the mean over `e`'s dimensions (for samples of one size, their
/// mean is the MSE).
pub fn per_sample_se(pred: &[Vec<f32>], truth: &[Vec<f32>]) -> Vec<f64> {
    pred.iter()
        .zip(truth)
        .map(|(p, t)| {
            let se: f64 = p
                .iter()
                .zip(t)
                .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
                .sum();
            se / p.len().min(t.len()).max(1) as f64
        })
        .collect()
}

/// The part of the MSE between `pred` and `truth` that is one offset shared by every sample:
/// the mean over `e`'s dimensions of the squared mean difference (the rest is what varies from
/// sample to sample).
pub fn shared_offset_se(pred: &[Vec<f32>], truth: &[Vec<f32>]) -> f64 {
    let d = truth.first().map_or(0, Vec::len);
    let mut sum = vec![0.0f64; d];
    for (p, t) in pred.iter().zip(truth) {
        for (s, (x, y)) in sum.iter_mut().zip(p.iter().zip(t)) {
            *s += f64::from(*x) - f64::from(*y);
        }
    }
    let n = pred.len().min(truth.len()).max(1) as f64;
    sum.iter().map(|s| (s / n).powi(2)).sum::<f64>() / d.max(1) as f64
}

/// Scores one predictor (a model of one seed, or a baseline) into `cell`: its MSE and each
/// sample's error on the test targets and, where given, on the exact-landmark targets of the
/// same samples.
pub fn score<F>(cell: &mut Cell, predict: F, test: &Pairs, exact: Option<&Pairs>) -> Result<()>
where
    F: Fn(&[Vec<f32>]) -> Result<Vec<Vec<f32>>>,
{
    let p = predict(&test.a)?;
    cell.test_mse
        .push(facetwin_models::metrics::mse_mae_f32(&p, &test.e).0);
    cell.test_se.push(per_sample_se(&p, &test.e));
    if let Some(x) = exact {
        let p = predict(&x.a)?;
        cell.test_mse_exact
            .push(facetwin_models::metrics::mse_mae_f32(&p, &x.e).0);
        cell.exact_se.push(per_sample_se(&p, &x.e));
    }
    Ok(())
}

/// [`score`] for a trained model.
pub fn score_model(
    cell: &mut Cell,
    model: &Mlp,
    test: &Pairs,
    exact: Option<&Pairs>,
) -> Result<()> {
    score(cell, |a| Ok(etm::predict(model, a, false)), test, exact)
}

pub fn config(p: &Pairs) -> EtmConfig {
    EtmConfig {
        a_dims: p.a.first().map_or(0, Vec::len),
        e_dims: p.e.first().map_or(0, Vec::len),
        m_dims: 0,
        hidden: vec![256, 256],
        lambda_rec: 1.0,
    }
}

pub fn options(lr: f64, seed: u64) -> FitOptions {
    FitOptions {
        epochs: 200,
        batch: 32,
        learning_rate: lr,
        seed,
        patience: 15,
    }
}

/// Pretraining on a twin's samples (from scratch at 1e-3, early stopping).
pub fn pretrain(p: &Pairs, seed: u64) -> Result<Mlp> {
    Ok(etm::train_inv(&config(p), &p.a, &p.e, None, &options(1e-3, seed), |_| {})?.0)
}

/// One arm's choice: the learning rate picked on validation, its validation MSE, the model.
pub struct Chosen {
    pub lr: f64,
    pub val_mse: f64,
    pub model: Mlp,
}

/// Trains on the training part of `k` for every learning rate of `grid` (from `init` or from
/// scratch) and keeps the one with the lowest validation MSE.
pub fn train_selected(k: &Pairs, init: Option<&Mlp>, grid: &[f64], seed: u64) -> Result<Chosen> {
    let (tr, val) = carve_validation(k);
    let (tr, val) = (k.select(&tr), k.select(&val));
    let cfg = config(k);
    let mut best: Option<Chosen> = None;
    for &lr in grid {
        let (m, _) = etm::train_inv(&cfg, &tr.a, &tr.e, init, &options(lr, seed), |_| {})?;
        let v = mse(&m, &val);
        if best.as_ref().is_none_or(|b| v < b.val_mse) {
            best = Some(Chosen {
                lr,
                val_mse: v,
                model: m,
            });
        }
    }
    best.ok_or_else(|| crate::error::invalid!("empty learning-rate grid"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_sample_errors_average_to_the_mse_and_score_keeps_both() {
        let truth = vec![vec![0.0f32, 0.0], vec![1.0, 1.0], vec![2.0, 0.0]];
        let pred = vec![vec![1.0f32, 1.0], vec![1.0, 3.0], vec![2.0, 0.0]];
        let se = per_sample_se(&pred, &truth);
        assert_eq!(se, vec![1.0, 2.0, 0.0]);
        let mse = facetwin_models::metrics::mse_mae_f32(&pred, &truth).0;
        assert!((se.iter().sum::<f64>() / 3.0 - mse).abs() < 1e-12);
        let test = Pairs {
            index: vec![4, 5, 6],
            a: vec![vec![0.0]; 3],
            e: truth.clone(),
        };
        let exact = Pairs {
            e: vec![vec![1.0, 1.0], vec![1.0, 3.0], vec![2.0, 2.0]],
            ..test.clone()
        };
        let mut c = Cell::default();
        score(&mut c, |_| Ok(pred.clone()), &test, Some(&exact)).unwrap();
        assert_eq!(c.test_mse, vec![mse]);
        assert_eq!(c.test_se, vec![se]);
        assert_eq!(c.exact_se, vec![vec![0.0, 0.0, 2.0]]);
        assert!((c.test_mse_exact[0] - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_shared_offset_is_told_from_what_varies() {
        let truth = vec![vec![0.0f32, 1.0], vec![1.0, 2.0], vec![2.0, 0.0]];
        // The same shift on every sample: all of the MSE is the offset.
        let shifted: Vec<Vec<f32>> = truth.iter().map(|t| vec![t[0] + 0.5, t[1]]).collect();
        let mse = facetwin_models::metrics::mse_mae_f32(&shifted, &truth).0;
        assert!((shared_offset_se(&shifted, &truth) - mse).abs() < 1e-12);
        assert!((mse - 0.125).abs() < 1e-12);
        // Errors of both signs that cancel: none of it is.
        let noisy = vec![vec![0.5f32, 1.0], vec![0.5, 2.0], vec![2.0, 0.0]];
        assert!(shared_offset_se(&noisy, &truth).abs() < 1e-12);
    }

    #[test]
    fn at_indices_follows_the_order_asked_and_leaves_out_what_is_missing() {
        let p = Pairs {
            index: vec![10, 20, 30],
            a: vec![vec![1.0], vec![2.0], vec![3.0]],
            e: vec![vec![-1.0], vec![-2.0], vec![-3.0]],
        };
        let q = p.at_indices(&[30, 99, 10]);
        assert_eq!(q.index, vec![30, 10]);
        assert_eq!(q.a, vec![vec![3.0], vec![1.0]]);
        assert_eq!(q.e, vec![vec![-3.0], vec![-1.0]]);
    }
}
