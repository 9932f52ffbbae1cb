//! The expression transfer module (the paper's Section III-C): ETM-INV (`a → e`, MLP) and ETM
//! (`[e, m_robot] → a`, MLP with a sigmoid so commands stay in `[0, 1]`).
//!
//! Training, as the paper: ETM-INV by `L_dec = ‖e − ẽ‖²`; ETM by `L_enc = L_com + λ·L_rec` with
//! `L_com = ‖a − ã‖²`, `L_rec = ‖e − ETM-INV(ã)‖²` through the frozen ETM-INV, `λ = 1`. Adam,
//! learning rate 1e-3, batch 32. [`train_inv_val`] and [`train_etm_val`] take the validation pairs
//! (the CLI passes the project's split, [`crate::split`]); without them 10 % of the training
//! pairs validate each epoch for early stopping. Losses are means over components.
//!
//! The Adam step is [`crate::adam`]'s fused one on the CPU backend (the same maths as burn's Adam
//! with its defaults, one pass per parameter, and subnormal moments flushed to zero: over twice
//! as fast as burn's per-op Adam here, see that module), burn's own Adam on GPU backends.
//!
//! Saved folder: `model.safetensors` (tensor names `layers.<k>.weight` `[in, out]` and
//! `layers.<k>.bias`, burn's Linear layout: transpose the weights for `torch.nn.Linear`) and
//! `config.json`.

use std::path::Path;

use burn::module::Module;
use burn::nn::{Linear, LinearConfig, Relu};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};

use crate::adam::TrainOptimizer;
use crate::error::{ModelsError, Result};
pub use crate::tensors::permutation;
use crate::tensors::{compute_device, scalar, tensor, with_device_rng};

/// Learning rate for fine-tuning a twin-pretrained ETM-INV on a few real samples (against 1e-3
/// from scratch); `experiment sim2real` documents how it was measured.
pub const FINETUNE_LR: f64 = 3e-5;

/// A multilayer perceptron with ReLU between layers; `sigmoid_out` squashes the output to (0, 1).
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    relu: Relu,
}

impl Mlp {
    /// An MLP of layer sizes `dims` with burn's default initialisation, drawn from the device's
    /// generator wherever it stands (under its lock, so a seeded draw elsewhere is not disturbed).
    pub fn new(dims: &[usize], device: &Device) -> Self {
        with_device_rng(device, None, || Self::init_lazily(dims, device))
    }

    /// An MLP whose initial weights depend only on `seed` (the device's generator is seeded and
    /// drawn from under one lock, so other threads cannot interleave).
    pub fn seeded(dims: &[usize], seed: u64, device: &Device) -> Self {
        with_device_rng(device, Some(seed), || Self::init_lazily(dims, device))
    }

    /// The MLP with its parameters still undrawn (burn draws each at its first use).
    fn init_lazily(dims: &[usize], device: &Device) -> Self {
        Self {
            layers: dims
                .windows(2)
                .map(|w| LinearConfig::new(w[0], w[1]).init(device))
                .collect(),
            relu: Relu::new(),
        }
    }
    pub fn forward(&self, x: Tensor<2>, sigmoid_out: bool) -> Tensor<2> {
        let mut x = x;
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            x = l.forward(x);
            if i + 1 < n {
                x = self.relu.forward(x);
            }
        }
        if sigmoid_out {
            burn::tensor::activation::sigmoid(x)
        } else {
            x
        }
    }
}

impl Mlp {
    /// Each layer's weights `[in, out]` (row-major) and bias, for code that runs the network
    /// outside burn ([`crate::refine`]).
    pub fn dense_layers(&self) -> Result<Vec<DenseLayer>> {
        let numbers = |what: &'static str, data: burn::tensor::TensorData| {
            data.try_to_vec::<f32>()
                .map_err(|e| ModelsError::BadParams {
                    what,
                    expected: "f32 values".into(),
                    got: format!("{e:?}"),
                })
        };
        self.layers
            .iter()
            .map(|l| {
                let [n_in, n_out] = l.weight.val().dims();
                let weight = numbers("layer weight", l.weight.val().into_data())?;
                let bias = match &l.bias {
                    Some(b) => numbers("layer bias", b.val().into_data())?,
                    None => vec![0.0; n_out],
                };
                Ok(DenseLayer {
                    n_in,
                    n_out,
                    weight,
                    bias,
                })
            })
            .collect()
    }
}

/// One linear layer as plain numbers: `y = x · weight + bias`, `weight` `[n_in, n_out]`.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseLayer {
    pub n_in: usize,
    pub n_out: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// Sizes and weights (saved in `config.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EtmConfig {
    pub a_dims: usize,
    pub e_dims: usize,
    /// Dimensions of the robot's morphology the ETM is conditioned on (0 = none).
    pub m_dims: usize,
    pub hidden: Vec<usize>,
    pub lambda_rec: f64,
}

impl EtmConfig {
    pub fn inv_dims(&self) -> Vec<usize> {
        let mut d = vec![self.a_dims];
        d.extend(&self.hidden);
        d.push(self.e_dims);
        d
    }
    pub fn etm_dims(&self) -> Vec<usize> {
        let mut d = vec![self.e_dims + self.m_dims];
        d.extend(&self.hidden);
        d.push(self.a_dims);
        d
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    /// Maximum epochs (one epoch = one pass over the training split = one "cycle").
    pub epochs: usize,
    pub batch: usize,
    pub learning_rate: f64,
    pub seed: u64,
    /// Stop when validation loss has not improved for this many epochs (0 = never).
    pub patience: usize,
}

/// Inputs and their targets, row by row.
#[derive(Clone, Copy, Debug)]
pub struct Pairs<'a> {
    pub x: &'a [Vec<f32>],
    pub y: &'a [Vec<f32>],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Epoch {
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
}

/// Which loss a training run minimises.
enum Objective<'a> {
    /// ETM-INV: inputs `a`, targets `e`.
    Dec,
    /// ETM: inputs `[e, m]`, targets `a`, plus `λ·L_rec` through the frozen ETM-INV (on the
    /// autodiff device, its parameters not updated).
    Enc {
        inv: &'a Mlp,
        e_dims: usize,
        lambda: f64,
        /// Inputs `[e, m]` without a command (e.g. human faces read by the EDM): they add
        /// `λ·L_rec` only, one batch of them beside every batch of pairs ([`train_etm_val_unpaired`]).
        unpaired: &'a [Vec<f32>],
    },
}

/// `L_rec = ‖e − ETM-INV(ã)‖²` of the commands `pred` made for the expressions `e`.
fn rec_loss(inv: &Mlp, pred: Tensor<2>, e: Tensor<2>) -> Tensor<1> {
    (inv.forward(pred, false) - e)
        .powi_scalar(2)
        .mean()
        .reshape([1])
}

fn loss(
    model: &Mlp,
    x: Tensor<2>,
    y: Tensor<2>,
    unpaired_x: Option<Tensor<2>>,
    obj: &Objective,
    sigmoid: bool,
) -> Tensor<1> {
    let pred = model.forward(x.clone(), sigmoid);
    let com: Tensor<1> = (pred.clone() - y).powi_scalar(2).mean().reshape([1]);
    match obj {
        Objective::Dec => com,
        Objective::Enc {
            inv,
            e_dims,
            lambda,
            ..
        } => {
            let l = com + rec_loss(inv, pred, x.narrow(1, 0, *e_dims)) * *lambda;
            match unpaired_x {
                Some(ux) => {
                    let u_pred = model.forward(ux.clone(), sigmoid);
                    l + rec_loss(inv, u_pred, ux.narrow(1, 0, *e_dims)) * *lambda
                }
                None => l,
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn fit_mlp(
    model: Mlp,
    x: &[Vec<f32>],
    y: &[Vec<f32>],
    val: Option<Pairs>,
    obj: &Objective,
    sigmoid: bool,
    opts: &FitOptions,
    device: &Device,
    on_epoch: impl FnMut(&Epoch),
) -> Result<(Mlp, Vec<Epoch>)> {
    fit_mlp_with(
        TrainOptimizer::for_device(device),
        model,
        x,
        y,
        val,
        obj,
        sigmoid,
        opts,
        device,
        on_epoch,
    )
}

/// [`fit_mlp`] with a given optimiser (the tests compare the fused Adam with burn's).
#[allow(clippy::too_many_arguments)]
fn fit_mlp_with(
    mut optim: TrainOptimizer,
    mut model: Mlp,
    x: &[Vec<f32>],
    y: &[Vec<f32>],
    val: Option<Pairs>,
    obj: &Objective,
    sigmoid: bool,
    opts: &FitOptions,
    device: &Device,
    mut on_epoch: impl FnMut(&Epoch),
) -> Result<(Mlp, Vec<Epoch>)> {
    if x.len() != y.len() || x.len() < 2 {
        return Err(ModelsError::BadParams {
            what: "training pairs",
            expected: "at least 2 inputs with one target each".into(),
            got: format!("{} inputs, {} targets", x.len(), y.len()),
        });
    }
    // Without a validation set, 10 % of the training pairs (a seeded draw) stop the training.
    let (tr, val_x, val_y) = match val {
        Some(v) => {
            if v.x.len() != v.y.len() || v.x.is_empty() {
                return Err(ModelsError::BadParams {
                    what: "validation pairs",
                    expected: "at least 1 input with one target each".into(),
                    got: format!("{} inputs, {} targets", v.x.len(), v.y.len()),
                });
            }
            // Built once: tensors are shared buffers, so each epoch's clone costs nothing.
            let vx = tensor(v.x.iter().map(Vec::as_slice), device);
            let vy = tensor(v.y.iter().map(Vec::as_slice), device);
            ((0..x.len()).collect::<Vec<usize>>(), vx, vy)
        }
        None => {
            let idx = permutation(x.len(), opts.seed);
            let n_val = (x.len() / 10).max(1);
            let (val, tr) = idx.split_at(n_val);
            let vx = tensor(val.iter().map(|&i| x[i].as_slice()), device);
            let vy = tensor(val.iter().map(|&i| y[i].as_slice()), device);
            (tr.to_vec(), vx, vy)
        }
    };
    let unpaired: &[Vec<f32>] = match obj {
        Objective::Enc { unpaired, .. } => unpaired,
        Objective::Dec => &[],
    };
    let mut best: Option<(f64, Mlp)> = None;
    let mut since_best = 0;
    let mut history = Vec::new();
    for epoch in 0..opts.epochs {
        let ep = permutation(tr.len(), opts.seed.wrapping_add(epoch as u64 + 1));
        // The unpaired rows in their own seeded order, a batch's worth beside every batch.
        let u_order = permutation(
            unpaired.len(),
            opts.seed ^ 0x005E_ED0F_u64.wrapping_add(epoch as u64),
        );
        let mut u_next = 0;
        let (mut sum, mut k) = (0.0, 0);
        for chunk in ep.chunks(opts.batch.max(1)) {
            let bx = tensor(chunk.iter().map(|&j| x[tr[j]].as_slice()), device);
            let by = tensor(chunk.iter().map(|&j| y[tr[j]].as_slice()), device);
            let ux = (!unpaired.is_empty()).then(|| {
                let rows: Vec<&[f32]> = (0..chunk.len())
                    .map(|q| unpaired[u_order[(u_next + q) % unpaired.len()]].as_slice())
                    .collect();
                u_next = (u_next + chunk.len()) % unpaired.len();
                tensor(rows.into_iter(), device)
            });
            let l = loss(&model, bx, by, ux, obj, sigmoid);
            let g = GradientsParams::from_grads(l.backward(), &model);
            model = optim.step(opts.learning_rate, model, g)?;
            sum += scalar(l.detach());
            k += 1;
        }
        let val_loss =
            scalar(loss(&model, val_x.clone(), val_y.clone(), None, obj, sigmoid).detach());
        let e = Epoch {
            epoch,
            train_loss: sum / k.max(1) as f64,
            val_loss,
        };
        on_epoch(&e);
        history.push(e);
        if best.as_ref().is_none_or(|(b, _)| val_loss < *b) {
            best = Some((val_loss, model.clone()));
            since_best = 0;
        } else {
            since_best += 1;
            if opts.patience > 0 && since_best >= opts.patience {
                break;
            }
        }
    }
    Ok((best.map_or(model, |(_, m)| m), history))
}

/// Trains ETM-INV (`a → e`), from `init` (fine-tuning) or from scratch, early-stopped on 10 %
/// of the given pairs. [`train_inv_val`] takes the validation pairs explicitly.
pub fn train_inv(
    cfg: &EtmConfig,
    a: &[Vec<f32>],
    e: &[Vec<f32>],
    init: Option<&Mlp>,
    opts: &FitOptions,
    on_epoch: impl FnMut(&Epoch),
) -> Result<(Mlp, Vec<Epoch>)> {
    train_inv_impl(cfg, a, e, None, init, opts, on_epoch)
}

/// Trains ETM-INV on all of `train` (`x` = commands, `y` = expressions), keeping the epoch with
/// the lowest loss on `val` (the project's validation split, [`crate::split`]).
pub fn train_inv_val(
    cfg: &EtmConfig,
    train: Pairs,
    val: Pairs,
    init: Option<&Mlp>,
    opts: &FitOptions,
    on_epoch: impl FnMut(&Epoch),
) -> Result<(Mlp, Vec<Epoch>)> {
    train_inv_impl(cfg, train.x, train.y, Some(val), init, opts, on_epoch)
}

fn train_inv_impl(
    cfg: &EtmConfig,
    a: &[Vec<f32>],
    e: &[Vec<f32>],
    val: Option<Pairs>,
    init: Option<&Mlp>,
    opts: &FitOptions,
    on_epoch: impl FnMut(&Epoch),
) -> Result<(Mlp, Vec<Epoch>)> {
    let ad = compute_device().autodiff();
    let model = match init {
        Some(m) => m.clone().to_device(&ad).train(),
        None => Mlp::seeded(&cfg.inv_dims(), opts.seed, &ad),
    };
    let (m, h) = fit_mlp(
        model,
        a,
        e,
        val,
        &Objective::Dec,
        false,
        opts,
        &ad,
        on_epoch,
    )?;
    Ok((m.valid(), h))
}

/// Trains the ETM (`[e, m_robot] → a`) through the frozen ETM-INV. `epochs = 0` gives the
/// randomly initialised baseline (RI).
pub fn train_etm(
    cfg: &EtmConfig,
    em: &[Vec<f32>],
    a: &[Vec<f32>],
    inv: &Mlp,
    opts: &FitOptions,
    on_epoch: impl FnMut(&Epoch),
) -> Result<(Mlp, Vec<Epoch>)> {
    train_etm_impl(cfg, em, a, None, &[], inv, opts, on_epoch)
}

/// [`train_etm`] on all of `train` (`x` = `[e, m]`, `y` = commands), keeping the epoch with the
/// lowest loss on `val`. The loss includes `λ·L_rec`, so validation losses of different λ are
/// not comparable: compare λ on a common measure (the command error) instead.
pub fn train_etm_val(
    cfg: &EtmConfig,
    train: Pairs,
    val: Pairs,
    inv: &Mlp,
    opts: &FitOptions,
    on_epoch: impl FnMut(&Epoch),
) -> Result<(Mlp, Vec<Epoch>)> {
    train_etm_impl(cfg, train.x, train.y, Some(val), &[], inv, opts, on_epoch)
}

/// [`train_etm_val`] with inputs `[e, m]` that have no command, e.g. the EDM's readings of human
/// faces: each batch of pairs is joined by as many of them, which add `λ·L_rec` (the robot's
/// predicted reading of the ETM's command against the human's reading) and no `L_com`. So the
/// ETM learns what to do with the human side's readings, not only the robot's own; the
/// validation loss stays on the pairs.
pub fn train_etm_val_unpaired(
    cfg: &EtmConfig,
    train: Pairs,
    val: Pairs,
    unpaired: &[Vec<f32>],
    inv: &Mlp,
    opts: &FitOptions,
    on_epoch: impl FnMut(&Epoch),
) -> Result<(Mlp, Vec<Epoch>)> {
    if let Some(r) = unpaired.iter().find(|r| r.len() != cfg.e_dims + cfg.m_dims) {
        return Err(ModelsError::BadParams {
            what: "unpaired ETM inputs",
            expected: format!("[e, m] rows of {} values", cfg.e_dims + cfg.m_dims),
            got: format!("a row of {}", r.len()),
        });
    }
    train_etm_impl(
        cfg,
        train.x,
        train.y,
        Some(val),
        unpaired,
        inv,
        opts,
        on_epoch,
    )
}

#[allow(clippy::too_many_arguments)]
fn train_etm_impl(
    cfg: &EtmConfig,
    em: &[Vec<f32>],
    a: &[Vec<f32>],
    val: Option<Pairs>,
    unpaired: &[Vec<f32>],
    inv: &Mlp,
    opts: &FitOptions,
    on_epoch: impl FnMut(&Epoch),
) -> Result<(Mlp, Vec<Epoch>)> {
    let ad = compute_device().autodiff();
    // Frozen: on the autodiff device so gradients flow through it to the ETM, never stepped.
    let inv_ad = inv.clone().to_device(&ad).no_grad();
    let model = Mlp::seeded(&cfg.etm_dims(), opts.seed, &ad);
    let obj = Objective::Enc {
        inv: &inv_ad,
        e_dims: cfg.e_dims,
        lambda: cfg.lambda_rec,
        unpaired,
    };
    let (m, h) = fit_mlp(model, em, a, val, &obj, true, opts, &ad, on_epoch)?;
    Ok((m.valid(), h))
}

/// Runs an MLP on rows (CPU, no gradients).
pub fn predict(model: &Mlp, x: &[Vec<f32>], sigmoid: bool) -> Vec<Vec<f32>> {
    if x.is_empty() {
        return Vec::new();
    }
    let device = compute_device();
    let out = model.forward(tensor(x.iter().map(Vec::as_slice), &device), sigmoid);
    let [n, d] = out.dims();
    let v: Vec<f32> = out.into_data().try_to_vec().unwrap_or_default();
    (0..n).map(|i| v[i * d..(i + 1) * d].to_vec()).collect()
}

/// Saves `model` and its JSON `config` into `dir`, replacing a model already there (the
/// pipeline's ETM and ETM-INV folders go through [`crate::artefacts`], which builds `config`). Both are
/// written beside their final names and renamed into place (weights first), so a run killed
/// while saving leaves the previous pair readable.
pub fn save(model: &Mlp, config: &serde_json::Value, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| ModelsError::io(dir, e))?;
    let (w, w_tmp) = (
        dir.join("model.safetensors"),
        dir.join("model.safetensors.tmp"),
    );
    let _ = std::fs::remove_file(&w_tmp);
    model
        .save_into(&mut SafetensorsStore::from_file(&w_tmp))
        .map_err(|e| ModelsError::storage(&w_tmp, format!("cannot save: {e}")))?;
    crate::weights_file::canonicalise(&w_tmp)?;
    let (c, c_tmp) = (dir.join("config.json"), dir.join("config.json.tmp"));
    let text = serde_json::to_string_pretty(config)
        .map_err(|e| ModelsError::storage(&c, e.to_string()))?;
    std::fs::write(&c_tmp, text).map_err(|e| ModelsError::io(&c_tmp, e))?;
    std::fs::rename(&w_tmp, &w).map_err(|e| ModelsError::io(&w, e))?;
    std::fs::rename(&c_tmp, &c).map_err(|e| ModelsError::io(&c, e))
}

/// Loads an MLP of layer sizes `dims` from a folder written by [`save`].
pub fn load(dir: &Path, dims: &[usize]) -> Result<Mlp> {
    let mut m = Mlp::new(dims, &compute_device());
    let w = dir.join("model.safetensors");
    m.load_from(&mut SafetensorsStore::from_file(&w))
        .map_err(|e| ModelsError::storage(&w, format!("cannot load: {e}")))?;
    Ok(m)
}

/// The NN baseline: the command of the training sample nearest in `e`.
pub fn nearest_neighbour(
    train_e: &[Vec<f32>],
    train_a: &[Vec<f32>],
    query_e: &[Vec<f32>],
) -> Vec<Vec<f32>> {
    query_e
        .iter()
        .map(|q| {
            let best = train_e
                .iter()
                .enumerate()
                .map(|(i, t)| {
                    (
                        i,
                        t.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum::<f32>(),
                    )
                })
                .fold(
                    (0, f32::INFINITY),
                    |acc, x| if x.1 < acc.1 { x } else { acc },
                );
            train_a.get(best.0).cloned().unwrap_or_default()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::AdamConfig;

    fn data(n: usize) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let mut s = 99u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let a: Vec<Vec<f32>> = (0..n).map(|_| (0..5).map(|_| rnd()).collect()).collect();
        let e = a
            .iter()
            .map(|a| vec![a[0] - 0.5 * a[1], a[2] * a[3], a[4] * a[4]])
            .collect();
        (a, e)
    }

    fn opts(epochs: usize) -> FitOptions {
        FitOptions {
            epochs,
            batch: 16,
            learning_rate: 1e-3,
            seed: 4,
            patience: 0,
        }
    }

    /// Same seed, same weights, bit for bit (the fused optimiser has no threads or reductions
    /// whose order could change).
    #[test]
    fn training_is_deterministic() {
        let (a, e) = data(300);
        let cfg = EtmConfig {
            a_dims: 5,
            e_dims: 3,
            m_dims: 0,
            hidden: vec![32, 32],
            lambda_rec: 1.0,
        };
        let (m1, h1) = train_inv(&cfg, &a, &e, None, &opts(4), |_| {}).unwrap();
        let (m2, h2) = train_inv(&cfg, &a, &e, None, &opts(4), |_| {}).unwrap();
        assert_eq!(predict(&m1, &a, false), predict(&m2, &a, false));
        assert_eq!(
            h1.iter().map(|h| h.val_loss.to_bits()).collect::<Vec<_>>(),
            h2.iter().map(|h| h.val_loss.to_bits()).collect::<Vec<_>>()
        );
        let (t1, _) = train_etm(&cfg, &e, &a, &m1, &opts(2), |_| {}).unwrap();
        let (t2, _) = train_etm(&cfg, &e, &a, &m1, &opts(2), |_| {}).unwrap();
        assert_eq!(predict(&t1, &e, true), predict(&t2, &e, true));
        // The same weights are the same bytes on disk: burn's header map once listed its
        // metadata keys in a per-process order (crate::weights_file).
        let dir = std::env::temp_dir().join(format!("facetwin-etm-det-{}", std::process::id()));
        let config = serde_json::json!({"kind": "test"});
        let files: Vec<Vec<u8>> = (0..4)
            .map(|i| {
                let d = dir.join(i.to_string());
                save(&m1, &config, &d).unwrap();
                std::fs::read(d.join("model.safetensors")).unwrap()
            })
            .collect();
        assert!(files.iter().all(|f| f == &files[0]));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The eager draws of [`Mlp::seeded`] and [`Edm::seeded`](crate::edm::Edm::seeded) give the
    /// weights burn's lazy draws at the first forward pass gave, so models trained before the
    /// eager draws existed are reproduced by the same seed.
    #[test]
    fn eager_initialisation_draws_what_the_lazy_first_forward_drew() {
        let ad = compute_device().autodiff();
        let (a, _) = data(20);
        let dims = [5, 32, 32, 3];
        let mut lazy = Vec::new();
        let _ = crate::tensors::with_device_rng(&ad, Some(4), || {
            let m = Mlp::init_lazily(&dims, &ad);
            lazy = predict(&m.clone().valid(), &a, false);
            m
        });
        assert_eq!(
            predict(&Mlp::seeded(&dims, 4, &ad).valid(), &a, false),
            lazy
        );

        let cfg = crate::edm::EdmConfig {
            depth: 18,
            width: 8,
            image_size: 32,
            expr_dims: 5,
            shape_dims: 5,
            lambda_expression: 1e-3,
            lambda_shape: 1e-3,
            lambda_jaw: 1e-3,
        };
        let image = || {
            let v: Vec<f32> = (0..3 * 32 * 32).map(|i| (i % 7) as f32 / 7.0).collect();
            Tensor::<4>::from_data(TensorData::new(v, [1, 3, 32, 32]), &ad)
        };
        let expression = |m: &crate::edm::Edm| {
            m.forward(image(), &cfg)
                .expression
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        let mut lazy = Vec::new();
        let _ = crate::tensors::with_device_rng(&ad, Some(9), || {
            let m = crate::edm::Edm::init_lazily(&cfg, &ad);
            lazy = expression(&m);
            m
        });
        assert_eq!(expression(&crate::edm::Edm::seeded(&cfg, 9, &ad)), lazy);
    }

    /// Regression: burn's generator is global, and a model built on another thread between a
    /// seeding and the draws after it used to change the seeded weights (`training_is_deterministic`
    /// failed in CI beside `the_plain_network_computes_what_burn_computes`).
    #[test]
    fn seeded_models_and_training_ignore_models_built_on_other_threads() {
        let (a, e) = data(200);
        let cfg = EtmConfig {
            a_dims: 5,
            e_dims: 3,
            m_dims: 0,
            hidden: vec![16],
            lambda_rec: 1.0,
        };
        let dims = [5, 64, 64, 3];
        let device = compute_device();
        let alone = predict(&Mlp::seeded(&dims, 7, &device), &a, false);
        let trained_alone = train_inv(&cfg, &a, &e, None, &opts(1), |_| {}).unwrap().0;
        use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
        let (stop, built) = (AtomicBool::new(false), AtomicUsize::new(0));
        // Stops the other thread however this one leaves the scope (a failed assertion too).
        struct StopOnDrop<'a>(&'a AtomicBool);
        impl Drop for StopOnDrop<'_> {
            fn drop(&mut self) {
                self.0.store(true, Ordering::Relaxed);
            }
        }
        std::thread::scope(|s| {
            let _stop_on_drop = StopOnDrop(&stop);
            s.spawn(|| {
                while !stop.load(Ordering::Relaxed) {
                    let _ = Mlp::new(&dims, &compute_device());
                    built.fetch_add(1, Ordering::Relaxed);
                    // The lock is not fair: let the seeded builds in between.
                    std::thread::yield_now();
                }
            });
            while built.load(Ordering::Relaxed) == 0 {
                std::thread::yield_now();
            }
            for round in 0..20 {
                let m = Mlp::seeded(&dims, 7, &device);
                assert_eq!(predict(&m, &a, false), alone, "round {round}");
            }
            let trained = train_inv(&cfg, &a, &e, None, &opts(1), |_| {}).unwrap().0;
            assert_eq!(
                predict(&trained, &a, false),
                predict(&trained_alone, &a, false)
            );
        });
    }

    /// Whole training runs (both objectives) with the fused Adam and with burn's Adam end at the
    /// same weights (1e-5).
    #[test]
    fn fused_training_matches_burn_adam() {
        let (a, e) = data(300);
        let device = compute_device();
        let ad = device.clone().autodiff();
        let fresh = |dims: &[usize]| Mlp::seeded(dims, 11, &ad);
        let close = |p: &[Vec<f32>], q: &[Vec<f32>]| {
            for (x, y) in p.iter().flatten().zip(q.iter().flatten()) {
                assert!((x - y).abs() <= 1e-5, "fused {x} vs burn {y}");
            }
        };
        let dims = [5, 32, 32, 3];
        let run = |optim| {
            fit_mlp_with(
                optim,
                fresh(&dims),
                &a,
                &e,
                None,
                &Objective::Dec,
                false,
                &opts(3),
                &ad,
                |_| {},
            )
            .unwrap()
            .0
            .valid()
        };
        let fused = run(TrainOptimizer::Fused(crate::adam::FusedAdam::new()));
        let burn = run(TrainOptimizer::Burn(AdamConfig::new().init()));
        close(&predict(&fused, &a, false), &predict(&burn, &a, false));
        let inv = fused.to_device(&ad).no_grad();
        let obj = Objective::Enc {
            inv: &inv,
            e_dims: 3,
            lambda: 1.0,
            unpaired: &[],
        };
        let run = |optim| {
            fit_mlp_with(
                optim,
                fresh(&[3, 32, 32, 5]),
                &e,
                &a,
                None,
                &obj,
                true,
                &opts(2),
                &ad,
                |_| {},
            )
            .unwrap()
            .0
            .valid()
        };
        let fused = run(TrainOptimizer::Fused(crate::adam::FusedAdam::new()));
        let burn = run(TrainOptimizer::Burn(AdamConfig::new().init()));
        close(&predict(&fused, &e, true), &predict(&burn, &e, true));
    }

    #[test]
    fn the_cpu_device_gets_the_fused_optimiser() {
        assert!(matches!(
            TrainOptimizer::for_device(&Device::flex().autodiff()),
            TrainOptimizer::Fused(_)
        ));
    }
}
