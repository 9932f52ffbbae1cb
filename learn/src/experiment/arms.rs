//! The training arms of `experiment sim2real` and how each picks its hyperparameters.
//!
//! Every arm trains ETM-INV on the *training* part of its k variant samples and picks its
//! learning rate on the *validation* part of the same k samples (the project's split,
//! [`split_of`]: the k samples' `Validation` indices; at least [`MIN_VALIDATION`], topped up from
//! the end of the k when the split gives fewer). Epochs are chosen by early stopping on a further
//! 10 % of the training part (inside `etm::train_inv`). The variant's test samples (its `Test`
//! indices) are scored only once, with the chosen model: they never train or select anything.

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
