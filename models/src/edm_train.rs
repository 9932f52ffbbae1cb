//! Training, saving, loading and inference of the [`crate::edm`] network (burn, `flex` CPU
//! backend by default). Data arrive as plain arrays (decoded by the caller), so this crate needs
//! no image or dataset code.
//!
//! Saved model folder: `edm.safetensors` (burn's safetensors store; tensor names are the module
//! paths, e.g. `basic.0.conv1.weight`, `head.weight`, loadable from PyTorch with
//! `safetensors.torch.load_file`) and `config.json` (architecture, loss weights, seed, data hash,
//! epochs, final losses).
//!
//! # Supervision from the twin
//! The paper's EDM learns from landmarks alone (`L_ldk`), because real photographs have no
//! labels. Faces rendered from the head model (`facetwin faces generate`) come with their true
//! expression, morphology and jaw angle; [`TrainOptions::supervised`] > 0 adds
//! `w · (‖e − e*‖² + ‖m − m*‖² + (jaw − jaw*)²)` (means over components; the truth covers every
//! image or none), so a twin-pretrained EDM can start from labels and be fine-tuned on real images
//! with landmarks only.

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};

use crate::edm::{DiffLandmarks, EDM_LANDMARKS, Edm, EdmConfig, EdmOutput, landmark_loss};
use crate::error::{ModelsError, Result};
use crate::head::HeadModel;
pub use crate::tensors::compute_device;
use crate::tensors::scalar;

/// Images and landmarks for training: `images` is `N × 3 × H × W` in `[0, 1]`, `landmarks`
/// `N × 68 × 2` in image units (pixels / size), `visible` `N × 68` (0 or 1).
pub struct TrainData {
    pub n: usize,
    pub size: usize,
    pub images: Vec<f32>,
    pub landmarks: Vec<f32>,
    pub visible: Vec<f32>,
    /// The true parameters of synthetic faces (`None` for real images).
    pub truth: Option<Truth>,
    /// Each image's sample index in the dataset it came from (`faces from-dataset`), `None` for
    /// an image of a face set of its own (`faces generate`, `faces import`); an empty vector means
    /// `None` for every image. Images with an index follow the project's split
    /// ([`crate::split`]): train-split frames train, validation-split frames validate, and
    /// test-split frames are never read, so an EDM trained on a dataset's frames has not seen the
    /// frames that ETM-INV and Table III test on. Of the others, a seeded `val_fraction`
    /// validates (their test data is another set, e.g. the prototypes).
    pub sample_index: Vec<Option<u64>>,
}

impl TrainData {
    /// One training set from several (e.g. synthetic humans and the robot's own frames, so that
    /// the EDM reads both faces in one representation). Every part has the same image size, and
    /// either every part carries its true parameters or none does (the supervised loss needs
    /// truth for every image). Sample indices stay with their images.
    pub fn concat(parts: Vec<TrainData>) -> Result<TrainData> {
        let Some(first) = parts.first() else {
            return Err(ModelsError::BadParams {
                what: "training sets",
                expected: "at least one".into(),
                got: "none".into(),
            });
        };
        let (size, with_truth) = (first.size, first.truth.is_some());
        let mut out = TrainData {
            n: 0,
            size,
            images: Vec::new(),
            landmarks: Vec::new(),
            visible: Vec::new(),
            truth: with_truth.then(|| Truth {
                expression: Vec::new(),
                shape: Vec::new(),
                jaw_rad: Vec::new(),
            }),
            sample_index: Vec::new(),
        };
        for (k, part) in parts.into_iter().enumerate() {
            if part.size != size {
                return Err(ModelsError::BadParams {
                    what: "image size of a training set",
                    expected: size.to_string(),
                    got: format!("{} (set {k})", part.size),
                });
            }
            if part.truth.is_some() != with_truth {
                return Err(ModelsError::BadParams {
                    what: "true parameters of a training set",
                    expected: format!(
                        "{} (as set 0), since the supervised loss needs every image's truth",
                        if with_truth { "present" } else { "absent" }
                    ),
                    got: format!(
                        "{} in set {k}",
                        if with_truth { "absent" } else { "present" }
                    ),
                });
            }
            let indices: Vec<Option<u64>> = if part.sample_index.is_empty() {
                vec![None; part.n]
            } else {
                part.sample_index
            };
            out.sample_index.extend(indices);
            out.n += part.n;
            out.images.extend(part.images);
            out.landmarks.extend(part.landmarks);
            out.visible.extend(part.visible);
            if let (Some(t), Some(p)) = (&mut out.truth, part.truth) {
                t.expression.extend(p.expression);
                t.shape.extend(p.shape);
                t.jaw_rad.extend(p.jaw_rad);
            }
        }
        if out.sample_index.iter().all(Option::is_none) {
            out.sample_index.clear();
        }
        Ok(out)
    }
}

/// The positions of `data`'s training and validation images (see [`TrainData::sample_index`]):
/// first the images without an index (a seeded permutation, its first `val_fraction` validating),
/// then the dataset frames of the train / validation split in order.
pub fn train_val_positions(data: &TrainData, opts: &TrainOptions) -> (Vec<usize>, Vec<usize>) {
    let index = |p: usize| data.sample_index.get(p).copied().flatten();
    let own: Vec<usize> = (0..data.n).filter(|&p| index(p).is_none()).collect();
    let order = crate::tensors::permutation(own.len(), opts.seed);
    let n_val =
        ((own.len() as f64 * opts.val_fraction).round() as usize).min(own.len().saturating_sub(1));
    let (val, tr) = order.split_at(n_val);
    let (mut train, mut validation): (Vec<usize>, Vec<usize>) = (
        tr.iter().map(|&i| own[i]).collect(),
        val.iter().map(|&i| own[i]).collect(),
    );
    for p in 0..data.n {
        match index(p).map(crate::split::split_of) {
            Some(crate::split::Split::Train) => train.push(p),
            Some(crate::split::Split::Validation) => validation.push(p),
            Some(crate::split::Split::Test) | None => {}
        }
    }
    (train, validation)
}

/// True parameters per image: `expression` `N × E`, `shape` `N × S` (the head model's units),
/// `jaw_rad` `N`.
pub struct Truth {
    pub expression: Vec<f32>,
    pub shape: Vec<f32>,
    pub jaw_rad: Vec<f32>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainOptions {
    pub epochs: usize,
    pub batch: usize,
    pub learning_rate: f64,
    pub seed: u64,
    /// Fraction held out for validation (every epoch) of a face set without sample indices
    /// ([`TrainData::sample_index`]); a dataset's frames follow the project's split instead.
    pub val_fraction: f64,
    /// Weight of the supervised loss on the true parameters (module docs); 0 = the paper's
    /// landmark-only training.
    #[serde(default)]
    pub supervised: f64,
}

/// One epoch's figures.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpochReport {
    pub epoch: usize,
    pub train_loss: f64,
    pub train_ldk: f64,
    /// `None` without a validation split.
    pub val_ldk: Option<f64>,
    /// Validation MSE of `e` against the true AUs (faces with truth only; `None` otherwise).
    #[serde(default)]
    pub val_expression_mse: Option<f64>,
    pub images_per_sec: f64,
}

/// What is written beside the weights.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SavedConfig {
    pub edm: EdmConfig,
    pub train: TrainOptions,
    pub data_sha256: String,
    /// The face sets trained on, in order (absent in models saved before sets could be joined).
    #[serde(default)]
    pub data_sets: Vec<DataSetRecord>,
    pub head_model: String,
    pub history: Vec<EpochReport>,
}

/// One face set of a training run: where it was, its file's SHA-256, how many images it gave to
/// training and to validation.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DataSetRecord {
    pub path: String,
    pub sha256: String,
    pub images: usize,
    pub train_images: usize,
    pub validation_images: usize,
}

fn batch(data: &TrainData, idx: &[usize], device: &Device) -> (Tensor<4>, Tensor<3>, Tensor<2>) {
    let px = 3 * data.size * data.size;
    let mut img = Vec::with_capacity(idx.len() * px);
    let mut lm = Vec::with_capacity(idx.len() * EDM_LANDMARKS * 2);
    let mut vis = Vec::with_capacity(idx.len() * EDM_LANDMARKS);
    for &i in idx {
        img.extend_from_slice(&data.images[i * px..(i + 1) * px]);
        lm.extend_from_slice(&data.landmarks[i * EDM_LANDMARKS * 2..(i + 1) * EDM_LANDMARKS * 2]);
        vis.extend_from_slice(&data.visible[i * EDM_LANDMARKS..(i + 1) * EDM_LANDMARKS]);
    }
    let b = idx.len();
    (
        Tensor::from_data(TensorData::new(img, [b, 3, data.size, data.size]), device),
        Tensor::from_data(TensorData::new(lm, [b, EDM_LANDMARKS, 2]), device),
        Tensor::from_data(TensorData::new(vis, [b, EDM_LANDMARKS]), device),
    )
}

/// The supervised loss of the batch `idx` (module docs).
fn supervised_loss(
    out: &EdmOutput,
    truth: &Truth,
    idx: &[usize],
    cfg: &EdmConfig,
    device: &Device,
) -> Tensor<1> {
    let rows = |v: &[f32], d: usize| {
        crate::tensors::tensor(idx.iter().map(|&i| &v[i * d..(i + 1) * d]), device)
    };
    let e = (out.expression.clone() - rows(&truth.expression, cfg.expr_dims))
        .powi_scalar(2)
        .mean();
    let m = (out.shape.clone() - rows(&truth.shape, cfg.shape_dims))
        .powi_scalar(2)
        .mean();
    let jaw = (out.pose.clone().narrow(1, 3, 1) - rows(&truth.jaw_rad, 1))
        .powi_scalar(2)
        .mean();
    (e + m + jaw).reshape([1])
}

fn check(data: &TrainData, cfg: &EdmConfig) -> Result<()> {
    let px = 3 * data.size * data.size;
    if data.n == 0
        || data.images.len() != data.n * px
        || data.landmarks.len() != data.n * EDM_LANDMARKS * 2
        || data.visible.len() != data.n * EDM_LANDMARKS
    {
        return Err(ModelsError::BadParams {
            what: "training data",
            expected: format!(
                "N × (3·{0}·{0}) image values, N × 68 × 2 landmarks, N × 68 flags",
                data.size
            ),
            got: format!(
                "N = {}, {} / {} / {}",
                data.n,
                data.images.len(),
                data.landmarks.len(),
                data.visible.len()
            ),
        });
    }
    if !data.sample_index.is_empty() && data.sample_index.len() != data.n {
        return Err(ModelsError::BadParams {
            what: "sample indices",
            expected: format!("none or one per image ({})", data.n),
            got: data.sample_index.len().to_string(),
        });
    }
    if data.size != cfg.image_size {
        return Err(ModelsError::BadParams {
            what: "image size",
            expected: cfg.image_size.to_string(),
            got: data.size.to_string(),
        });
    }
    if let Some(t) = &data.truth
        && (t.expression.len() != data.n * cfg.expr_dims
            || t.shape.len() != data.n * cfg.shape_dims
            || t.jaw_rad.len() != data.n)
    {
        return Err(ModelsError::BadParams {
            what: "true parameters",
            expected: format!(
                "N × {} expression, N × {} shape, N jaw values (N = {})",
                cfg.expr_dims, cfg.shape_dims, data.n
            ),
            got: format!(
                "{} / {} / {}",
                t.expression.len(),
                t.shape.len(),
                t.jaw_rad.len()
            ),
        });
    }
    check_depth(cfg)
}

/// `Edm::new` builds ResNet-18 for any depth it does not know: training and loading refuse them.
fn check_depth(cfg: &EdmConfig) -> Result<()> {
    if ![18, 34, 50].contains(&cfg.depth) {
        return Err(ModelsError::BadParams {
            what: "ResNet depth",
            expected: "18, 34 or 50".into(),
            got: cfg.depth.to_string(),
        });
    }
    Ok(())
}

/// Trains an EDM; calls `on_epoch` after every epoch (and `on_batch` with the images done so far).
pub fn train(
    cfg: &EdmConfig,
    head: &HeadModel,
    data: &TrainData,
    opts: &TrainOptions,
    on_batch: impl FnMut(usize),
    mut on_epoch: impl FnMut(&EpochReport),
) -> Result<(Edm, Vec<EpochReport>)> {
    train_from(cfg, head, data, opts, None, on_batch, |history, _| {
        if let Some(r) = history.last() {
            on_epoch(r);
        }
        Ok(())
    })
}

/// Where a resumed training starts: the weights after `history.len()` epochs (e.g. from
/// [`load`] of a checkpoint) and those epochs' reports.
pub struct Checkpoint {
    pub model: Edm,
    pub history: Vec<EpochReport>,
}

/// [`train`], from a [`Checkpoint`] when given (its epochs are not run again; the data order
/// of the remaining ones is the same as in an uninterrupted run, Adam's moments start afresh),
/// calling `on_epoch` after each epoch with the reports so far (the checkpoint's included) and
/// the weights, e.g. to save a checkpoint; an error from it stops the training.
pub fn train_from(
    cfg: &EdmConfig,
    head: &HeadModel,
    data: &TrainData,
    opts: &TrainOptions,
    start: Option<Checkpoint>,
    mut on_batch: impl FnMut(usize),
    mut on_epoch: impl FnMut(&[EpochReport], &Edm) -> Result<()>,
) -> Result<(Edm, Vec<EpochReport>)> {
    check(data, cfg)?;
    let w = opts.supervised;
    let truth = if w == 0.0 {
        None
    } else if !(w.is_finite() && w > 0.0) {
        return Err(ModelsError::BadParams {
            what: "supervised weight",
            expected: "finite, >= 0".into(),
            got: w.to_string(),
        });
    } else {
        let t = data.truth.as_ref().ok_or_else(|| ModelsError::BadParams {
            what: "supervised training",
            expected: "faces with their true parameters (`faces generate`)".into(),
            got: "images without them".into(),
        })?;
        Some(t)
    };
    let device = compute_device();
    let ad = device.clone().autodiff();
    let (mut model, mut history) = match start {
        Some(c) => (c.model.to_device(&ad).train(), c.history),
        None => (Edm::seeded(cfg, opts.seed, &ad), Vec::new()),
    };
    let lm = DiffLandmarks::new(head, &ad);
    let lm_valid = DiffLandmarks::new(head, &device);
    // The fused Adam step on the CPU backend, burn's Adam elsewhere (crate::adam).
    let mut optim = crate::adam::TrainOptimizer::for_device(&ad);
    let (tr, val) = train_val_positions(data, opts);
    if tr.is_empty() {
        return Err(ModelsError::BadParams {
            what: "EDM training images",
            expected: "at least one in the train split".into(),
            got: format!("{} images, none in it", data.n),
        });
    }
    let mut done = 0;
    for epoch in history.len()..opts.epochs {
        let t0 = Instant::now();
        let ep_order: Vec<usize> =
            crate::tensors::permutation(tr.len(), opts.seed.wrapping_add(epoch as u64 + 1))
                .into_iter()
                .map(|k| tr[k])
                .collect();
        let (mut sum_loss, mut sum_ldk, mut batches) = (0.0, 0.0, 0usize);
        for chunk in ep_order.chunks(opts.batch.max(1)) {
            let (x, t, v) = batch(data, chunk, &ad);
            let out = model.forward(x, cfg);
            let (loss, ldk) = landmark_loss(&out, &lm, t, v, cfg);
            let loss = match truth {
                Some(truth) => loss + supervised_loss(&out, truth, chunk, cfg, &ad) * w,
                None => loss,
            };
            let grads = loss.backward();
            let grads = GradientsParams::from_grads(grads, &model);
            model = optim.step(opts.learning_rate, model, grads)?;
            sum_loss += scalar(loss.detach());
            sum_ldk += scalar(ldk.detach());
            batches += 1;
            done += chunk.len();
            on_batch(done);
        }
        let secs = t0.elapsed().as_secs_f64();
        let valid = model.valid();
        let (val_ldk, val_expression_mse) = if val.is_empty() {
            (None, None)
        } else {
            let (mut s, mut se) = (0.0, 0.0);
            let mut k = 0;
            for chunk in val.chunks(64) {
                let (x, t, v) = batch(data, chunk, &device);
                let out = valid.forward(x, cfg);
                if let Some(truth) = &data.truth {
                    let e = crate::tensors::tensor(
                        chunk.iter().map(|&i| {
                            &truth.expression[i * cfg.expr_dims..(i + 1) * cfg.expr_dims]
                        }),
                        &device,
                    );
                    se += scalar((out.expression.clone() - e).powi_scalar(2).mean())
                        * chunk.len() as f64;
                }
                s += scalar(landmark_loss(&out, &lm_valid, t, v, cfg).1) * chunk.len() as f64;
                k += chunk.len();
            }
            (
                Some(s / k as f64),
                data.truth.as_ref().map(|_| se / k as f64),
            )
        };
        let r = EpochReport {
            epoch,
            train_loss: sum_loss / batches.max(1) as f64,
            train_ldk: sum_ldk / batches.max(1) as f64,
            val_ldk,
            val_expression_mse,
            images_per_sec: tr.len() as f64 / secs.max(1e-9),
        };
        history.push(r);
        on_epoch(&history, &valid)?;
    }
    Ok((model.valid(), history))
}

/// Saves weights and config into `dir`. Both are written beside their final names and renamed
/// into place (weights first), so a run killed while saving leaves the previous pair readable.
pub fn save(model: &Edm, saved: &SavedConfig, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| ModelsError::io(dir, e))?;
    let (weights, weights_tmp) = (dir.join("edm.safetensors"), dir.join("edm.safetensors.tmp"));
    let _ = std::fs::remove_file(&weights_tmp);
    let mut store = SafetensorsStore::from_file(&weights_tmp);
    model
        .save_into(&mut store)
        .map_err(|e| ModelsError::storage(&weights_tmp, format!("cannot save weights: {e}")))?;
    crate::weights_file::canonicalise(&weights_tmp)?;
    let (cfg, cfg_tmp) = (dir.join("config.json"), dir.join("config.json.tmp"));
    let text = serde_json::to_string_pretty(saved)
        .map_err(|e| ModelsError::storage(&cfg, format!("cannot write an EDM config: {e}")))?;
    std::fs::write(&cfg_tmp, text).map_err(|e| ModelsError::io(&cfg_tmp, e))?;
    std::fs::rename(&weights_tmp, &weights).map_err(|e| ModelsError::io(&weights, e))?;
    std::fs::rename(&cfg_tmp, &cfg).map_err(|e| ModelsError::io(&cfg, e))?;
    Ok(())
}

/// Loads a model folder written by [`save`] (on the CPU backend).
pub fn load(dir: &Path) -> Result<(Edm, SavedConfig)> {
    let cfg_path = dir.join("config.json");
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| ModelsError::io(&cfg_path, e))?;
    let saved: SavedConfig = serde_json::from_str(&text)
        .map_err(|e| ModelsError::storage(&cfg_path, format!("not an EDM config: {e}")))?;
    check_depth(&saved.edm)?;
    let device = compute_device();
    let mut model = Edm::new(&saved.edm, &device);
    let weights = dir.join("edm.safetensors");
    let mut store = SafetensorsStore::from_file(&weights);
    model
        .load_from(&mut store)
        .map_err(|e| ModelsError::storage(&weights, format!("cannot load weights: {e}")))?;
    Ok((model, saved))
}

/// Predictions for one image: `e`, `p` (axis-angle 3 + jaw), `m`, and the 68 reconstructed
/// landmarks in image units.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Prediction {
    pub expression: Vec<f64>,
    pub pose: Vec<f64>,
    pub shape: Vec<f64>,
    pub landmarks: Vec<[f64; 2]>,
}

fn rows(t: Tensor<2>) -> Vec<Vec<f64>> {
    let [b, d] = t.dims();
    let v: Vec<f32> = t.into_data().try_to_vec().unwrap_or_default();
    (0..b)
        .map(|i| {
            v[i * d..(i + 1) * d]
                .iter()
                .map(|x| f64::from(*x))
                .collect()
        })
        .collect()
}

/// Runs the EDM on `images` (`N × 3 × H × W` in `[0, 1]`).
pub fn infer(
    model: &Edm,
    cfg: &EdmConfig,
    head: &HeadModel,
    images: &[f32],
    n: usize,
) -> Result<Vec<Prediction>> {
    let device = compute_device();
    let px = 3 * cfg.image_size * cfg.image_size;
    if images.len() != n * px {
        return Err(ModelsError::BadParams {
            what: "images",
            expected: format!("{n} × {px} values"),
            got: images.len().to_string(),
        });
    }
    let lm = DiffLandmarks::new(head, &device);
    let mut out = Vec::with_capacity(n);
    for start in (0..n).step_by(32) {
        let b = (n - start).min(32);
        let x = Tensor::<4>::from_data(
            TensorData::new(
                images[start * px..(start + b) * px].to_vec(),
                [b, 3, cfg.image_size, cfg.image_size],
            ),
            &device,
        );
        let o: EdmOutput = model.forward(x, cfg);
        let p = lm.project(o.expression.clone(), o.pose.clone(), o.shape.clone());
        let pts: Vec<f32> = p.into_data().try_to_vec().unwrap_or_default();
        let (e, ps, s, cam) = (
            rows(o.expression),
            rows(o.pose),
            rows(o.shape),
            rows(o.camera),
        );
        for i in 0..b {
            let q: Vec<[f64; 2]> = (0..EDM_LANDMARKS)
                .map(|k| {
                    [
                        f64::from(pts[(i * EDM_LANDMARKS + k) * 2]),
                        f64::from(pts[(i * EDM_LANDMARKS + k) * 2 + 1]),
                    ]
                })
                .collect();
            let c = q.iter().fold([0.0, 0.0], |a, v| {
                [
                    a[0] + v[0] / EDM_LANDMARKS as f64,
                    a[1] + v[1] / EDM_LANDMARKS as f64,
                ]
            });
            let scale = cam[i][0].exp();
            let landmarks = q
                .iter()
                .map(|v| {
                    [
                        scale * (v[0] - c[0]) + cam[i][1],
                        scale * (v[1] - c[1]) + cam[i][2],
                    ]
                })
                .collect();
            out.push(Prediction {
                expression: e[i].clone(),
                pose: ps[i].clone(),
                shape: s[i].clone(),
                landmarks,
            });
        }
    }
    Ok(out)
}
