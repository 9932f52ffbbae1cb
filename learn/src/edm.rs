//! The application side of the EDM, behind `facetwin train edm` and `facetwin edm infer`: data
//! loading from the faces format, progress, the saved run, overlays (the network itself is in `facetwin-models`).

use std::path::Path;

use crate::error::{Context, Result, bail};
use facetwin_models::edm::{EDM_LANDMARKS, EdmConfig};
use facetwin_models::edm_train::{self, SavedConfig, TrainData, TrainOptions};
use facetwin_models::embedded;
use facetwin_recordings::export::read_safetensors_header;
use facetwin_sim::RgbImage;

/// Bilinear resize into CHW floats in [0, 1].
pub fn to_chw(img: &RgbImage, size: usize, out: &mut Vec<f32>) {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut planes = vec![0f32; 3 * size * size];
    for y in 0..size {
        for x in 0..size {
            let sx = (x as f64 + 0.5) * w as f64 / size as f64 - 0.5;
            let sy = (y as f64 + 0.5) * h as f64 / size as f64 - 0.5;
            for c in 0..3 {
                let v = crate::image::bilinear(img, sx, sy, c);
                planes[c * size * size + y * size + x] = (v / 255.0) as f32;
            }
        }
    }
    out.extend(planes);
}

/// The bytes of tensor `name` of a safetensors file read whole (`start`: the data offset).
pub fn tensor_bytes<'a>(
    bytes: &'a [u8],
    header: &serde_json::Value,
    start: u64,
    name: &str,
) -> Result<&'a [u8]> {
    let t = header
        .get(name)
        .with_context(|| format!("faces file has no tensor `{name}`"))?;
    let off = t["data_offsets"].as_array().context("offsets")?;
    let (a, b) = (
        start + off[0].as_u64().context("offset")?,
        start + off[1].as_u64().context("offset")?,
    );
    bytes
        .get(a as usize..b as usize)
        .context("tensor outside the file")
}

/// The PNG bytes of every image of a faces file read whole (`image_bytes` cut at
/// `image_offsets`, see `crate::faces`), checked to lie inside the file.
pub fn face_pngs<'a>(
    bytes: &'a [u8],
    header: &serde_json::Value,
    start: u64,
) -> Result<Vec<&'a [u8]>> {
    let off: Vec<usize> = tensor_bytes(bytes, header, start, "image_offsets")?
        .chunks_exact(8)
        .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as usize)
        .collect();
    let blob = tensor_bytes(bytes, header, start, "image_bytes")?;
    off.windows(2)
        .enumerate()
        .map(|(i, w)| {
            blob.get(w[0]..w[1])
                .with_context(|| format!("faces file: image {i} outside the file"))
        })
        .collect()
}

/// Loads a faces folder (`faces generate` / `faces import`) as EDM training data at `size`.
pub fn load_faces(dir: &Path, size: usize) -> Result<(TrainData, String)> {
    let path = dir.join("faces.safetensors");
    let (header, start) = read_safetensors_header(&path)?;
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let hash = facetwin_recordings::fsutil::sha256_hex(&bytes);
    let lm: Vec<f32> = tensor_bytes(&bytes, &header, start, "landmarks_px")?
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let vis = tensor_bytes(&bytes, &header, start, "landmarks_visible")?;
    let pngs = face_pngs(&bytes, &header, start)?;
    let n = pngs.len();
    if n == 0 || lm.len() != n * 140 {
        bail!(
            "{}: inconsistent faces file ({n} images, {} landmark values)",
            path.display(),
            lm.len()
        );
    }
    let mut images = Vec::with_capacity(n * 3 * size * size);
    let mut landmarks = Vec::with_capacity(n * EDM_LANDMARKS * 2);
    let mut visible = Vec::with_capacity(n * EDM_LANDMARKS);
    for i in 0..n {
        let img = crate::image::decode(pngs[i])
            .with_context(|| format!("{}: image {i}", path.display()))?;
        to_chw(&img, size, &mut images);
        for k in 0..EDM_LANDMARKS {
            landmarks.push(lm[i * 140 + 2 * k] / img.width as f32);
            landmarks.push(lm[i * 140 + 2 * k + 1] / img.height as f32);
            visible.push(f32::from(vis[i * 70 + k]));
        }
    }
    // The true parameters, when the faces were rendered from the head model (not `faces import`).
    let f32s = |name: &str| {
        tensor_bytes(&bytes, &header, start, name).ok().map(|b| {
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect::<Vec<f32>>()
        })
    };
    let truth = match (f32s("expression"), f32s("shape"), f32s("pose")) {
        (Some(expression), Some(shape), Some(pose)) if pose.len() == n * 6 => {
            Some(edm_train::Truth {
                expression,
                shape,
                jaw_rad: pose.chunks_exact(6).map(|p| p[0]).collect(),
            })
        }
        _ => None,
    };
    // Frames of a dataset (`faces from-dataset`) carry their sample index: the EDM then trains on
    // the project's train split of them only.
    let sample_index: Vec<Option<u64>> = tensor_bytes(&bytes, &header, start, "sample_index")
        .map(|b| {
            b.chunks_exact(8)
                .map(|c| Some(u64::from_le_bytes(c.try_into().unwrap_or([0; 8]))))
                .collect()
        })
        .unwrap_or_default();
    if !sample_index.is_empty() && sample_index.len() != n {
        bail!(
            "{}: {} sample indices for {n} images",
            path.display(),
            sample_index.len()
        );
    }
    Ok((
        TrainData {
            n,
            size,
            images,
            landmarks,
            visible,
            truth,
            sample_index,
        },
        hash,
    ))
}

pub struct TrainArgs {
    pub depth: usize,
    pub width: usize,
    pub size: usize,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f64,
    pub seed: u64,
    pub supervised: f64,
    /// Continue the training in `out` from its last epoch.
    pub resume: bool,
    /// Start again even if `out` holds a model.
    pub force: bool,
}

/// Trains on one faces folder, or on several joined (e.g. `faces generate`'s humans and `faces
/// from-dataset --fit-truth`'s robot frames, so that the EDM reads both in one representation).
/// The data hash of one folder is its file's SHA-256; of several, the SHA-256 of their hashes
/// joined by commas, in order.
pub fn train(faces: &[std::path::PathBuf], out: &Path, a: &TrainArgs) -> Result<()> {
    let head = embedded();
    if faces.is_empty() {
        bail!("train edm: no faces folder given");
    }
    let mut parts = Vec::new();
    let mut hashes = Vec::new();
    let mut sizes = Vec::new();
    for dir in faces {
        let (d, h) = load_faces(dir, a.size)?;
        sizes.push(d.n);
        parts.push(d);
        hashes.push(h);
    }
    let hash = if let [one] = hashes.as_slice() {
        one.clone()
    } else {
        facetwin_recordings::fsutil::sha256_hex(hashes.join(",").as_bytes())
    };
    let data = TrainData::concat(parts).with_context(|| {
        format!(
            "cannot train on {} together",
            faces
                .iter()
                .map(|f| f.display().to_string())
                .collect::<Vec<_>>()
                .join(" and ")
        )
    })?;
    let cfg = EdmConfig {
        depth: a.depth,
        width: a.width,
        image_size: a.size,
        expr_dims: head.expr_count(),
        shape_dims: head.shape_count(),
        lambda_expression: 1e-3,
        lambda_shape: 1e-3,
        lambda_jaw: 1e-3,
    };
    let opts = TrainOptions {
        epochs: a.epochs,
        batch: a.batch,
        learning_rate: a.lr,
        seed: a.seed,
        val_fraction: 0.1,
        supervised: a.supervised,
    };
    let (train_pos, val_pos) = edm_train::train_val_positions(&data, &opts);
    let n_train = train_pos.len();
    // Per set: how many of its images train and validate (positions are into the joined set).
    let mut data_sets = Vec::new();
    let mut first_pos = 0;
    for ((dir, sha256), n) in faces.iter().zip(&hashes).zip(&sizes) {
        let range = first_pos..first_pos + n;
        let count = |v: &[usize]| v.iter().filter(|p| range.contains(*p)).count();
        data_sets.push(edm_train::DataSetRecord {
            path: dir.display().to_string(),
            sha256: sha256.clone(),
            images: *n,
            train_images: count(&train_pos),
            validation_images: count(&val_pos),
        });
        first_pos += n;
    }
    // A checkpoint after every epoch: a killed run loses at most the epoch it was in.
    let start = match (out.join("config.json").exists(), a.resume, a.force) {
        (true, true, _) => {
            let (model, saved) =
                edm_train::load(out).with_context(|| format!("--resume: {}", out.display()))?;
            let same = |x: &TrainOptions| {
                (
                    x.batch,
                    x.learning_rate,
                    x.seed,
                    x.val_fraction,
                    x.supervised,
                )
            };
            if saved.edm != cfg || same(&saved.train) != same(&opts) || saved.data_sha256 != hash {
                bail!(
                    "--resume: {} was trained with another architecture, options or faces file; train into a new folder or use --force",
                    out.display()
                );
            }
            eprintln!(
                "resuming after epoch {} of {}",
                saved.history.len(),
                a.epochs
            );
            Some(edm_train::Checkpoint {
                model,
                history: saved.history,
            })
        }
        (true, false, false) => bail!(
            "{} already holds an EDM: --resume continues its training, --force starts again",
            out.display()
        ),
        _ => None,
    };
    let first = start.as_ref().map_or(0, |c| c.history.len());
    let bar = indicatif::ProgressBar::new((n_train * a.epochs.saturating_sub(first)) as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} images  {per_sec}  ETA {eta}  {msg}").unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()));
    let saved_with = |history: &[edm_train::EpochReport]| SavedConfig {
        edm: cfg.clone(),
        train: opts.clone(),
        data_sha256: hash.clone(),
        data_sets: data_sets.clone(),
        head_model: head.name.clone(),
        history: history.to_vec(),
    };
    // Every epoch's checkpoint is the model so far: the last one is the result.
    let (model, history) = edm_train::train_from(
        &cfg,
        &head,
        &data,
        &opts,
        start,
        |done| bar.set_position(done as u64),
        |history, model| {
            if let Some(r) = history.last() {
                bar.set_message(format!(
                    "epoch {} loss {:.4} L_ldk {:.4} val {:.4}",
                    r.epoch + 1,
                    r.train_loss,
                    r.train_ldk,
                    r.val_ldk.unwrap_or(f64::NAN)
                ));
                bar.suspend(|| {
                    eprintln!(
                        "epoch {:>3}: loss {:.5}  L_ldk train {:.5}  val {:.5}{}  ({:.1} images/s)",
                        r.epoch + 1,
                        r.train_loss,
                        r.train_ldk,
                        r.val_ldk.unwrap_or(f64::NAN),
                        r.val_expression_mse
                            .map_or(String::new(), |e| format!("  val e MSE {e:.5}")),
                        r.images_per_sec
                    )
                });
            }
            edm_train::save(model, &saved_with(history), out)
        },
    )?;
    bar.finish_and_clear();
    if history.len() == first {
        // No epoch ran (nothing left to resume, or --epochs 0): write what there is.
        edm_train::save(&model, &saved_with(&history), out)?;
    }
    println!("wrote {} (edm.safetensors, config.json)", out.display());
    Ok(())
}

/// `facetwin edm infer IMAGE`: prints e, p, m; writes the reconstruction's landmarks over the image.
pub fn infer(image: &Path, model_dir: &Path, overlay: &Path) -> Result<()> {
    let model = facetwin_models::edm_ensemble::LoadedEdm::load(model_dir)?;
    let saved = model.saved();
    let head = embedded();
    let bytes = std::fs::read(image).with_context(|| format!("cannot read {}", image.display()))?;
    let img = crate::image::decode(&bytes)
        .with_context(|| format!("{}: only PNG images are read here", image.display()))?;
    let mut x = Vec::new();
    to_chw(&img, saved.edm.image_size, &mut x);
    let p = model.infer(&head, &x, 1)?;
    let Some(p) = p.first() else {
        bail!("no prediction")
    };
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.3}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    println!("e ({}): {}", head.expr_names.join(","), fmt(&p.expression));
    println!("p (global axis-angle x y z, jaw; rad): {}", fmt(&p.pose));
    println!("m: {}", fmt(&p.shape));
    let px: Vec<[f64; 2]> = p
        .landmarks
        .iter()
        .map(|q| [q[0] * f64::from(img.width), q[1] * f64::from(img.height)])
        .collect();
    let sheet = crate::plot::landmark_sheet(&[(img, px, vec![true; EDM_LANDMARKS])], 1)?;
    std::fs::write(overlay, facetwin_sim::encode_png(&sheet)?)
        .with_context(|| format!("cannot write {}", overlay.display()))?;
    println!(
        "wrote {} (reconstructed landmarks over the image)",
        overlay.display()
    );
    Ok(())
}

/// `facetwin edm ensemble MEMBERS --out DIR`: writes the ensemble and loads it once, so a member
/// that is missing, itself an ensemble or of another representation is refused now, with its
/// folder named. Returns the number of members.
pub fn ensemble(members: &[std::path::PathBuf], out: &Path) -> Result<usize> {
    if out.join("edm.safetensors").exists() {
        bail!(
            "{}: holds a single EDM; write the ensemble into another folder",
            out.display()
        );
    }
    facetwin_models::edm_ensemble::write_ensemble(out, members)?;
    let loaded = facetwin_models::edm_ensemble::LoadedEdm::load(out).inspect_err(|_| {
        let _ = std::fs::remove_file(out.join(facetwin_models::edm_ensemble::ENSEMBLE_FILE));
    })?;
    // A calibration belongs to the members it was measured with (removed only once the new
    // members are known to load).
    let stale = out.join(crate::human_neutral::FILE);
    if stale.exists() {
        std::fs::remove_file(&stale)
            .with_context(|| format!("cannot remove {}", stale.display()))?;
        eprintln!(
            "removed {} (the previous members' calibration)",
            stale.display()
        );
    }
    Ok(loaded.len())
}

/// What makes two EDM folders read alike: the SHA-256 of the weights of a single EDM, or of its
/// members' weight hashes in order for an ensemble ([`facetwin_models::edm_ensemble`]), so a
/// copied folder is the same EDM and a retrained one is not.
pub fn weights_identity(dir: &Path) -> Result<String> {
    let mut hashes = Vec::new();
    for m in facetwin_models::edm_ensemble::member_dirs(dir)? {
        let w = m.join("edm.safetensors");
        hashes.push(facetwin_recordings::fsutil::sha256_hex(
            &std::fs::read(&w).with_context(|| format!("cannot read {}", w.display()))?,
        ));
    }
    Ok(match hashes.as_slice() {
        [one] => one.clone(),
        many => facetwin_recordings::fsutil::sha256_hex(many.join("\n").as_bytes()),
    })
}

/// An EDM read as the ETM's representation: AUs relative to a neutral face's, then the jaw angle.
/// The neutral is the EDM's mean reading of neutral human faces for human faces
/// ([`EdmReader::load`]; `edm_calibrate`, zero for an uncalibrated EDM) or its reading of the
/// twin's settled neutral face ([`EdmReader::relative_to_twin`]).
pub struct EdmReader {
    model: facetwin_models::edm_ensemble::LoadedEdm,
    pub saved: SavedConfig,
    head: facetwin_models::HeadModel,
    neutral_expression: Vec<f64>,
    /// The EDM's morphology of the neutral face (empty for [`EdmReader::load`]).
    pub neutral_shape: Vec<f64>,
}

impl EdmReader {
    /// The EDM in `dir`, reading human faces relative to its calibrated neutral human face
    /// (`human_neutral.json`, written by `facetwin edm calibrate`) when it has one.
    pub fn load(dir: &Path) -> Result<Self> {
        let mut r = Self::load_uncalibrated(dir)?;
        if let Some(n) = crate::human_neutral::load(dir, r.saved.edm.expr_dims)? {
            r.neutral_expression = n.expression;
        }
        Ok(r)
    }

    /// The EDM in `dir` with a zero neutral: its raw readings.
    pub fn load_uncalibrated(dir: &Path) -> Result<Self> {
        let model = facetwin_models::edm_ensemble::LoadedEdm::load(dir)?;
        let saved = model.saved().clone();
        let e = saved.edm.expr_dims;
        Ok(Self {
            model,
            saved,
            head: embedded(),
            neutral_expression: vec![0.0; e],
            neutral_shape: Vec::new(),
        })
    }

    /// Makes readings relative to the twin's settled neutral face rendered at `size` px.
    pub fn relative_to_twin(mut self, twin: &mut facetwin_sim::FaceSim, size: u32) -> Result<Self> {
        twin.reset();
        twin.settle(&facetwin_sim::SettleOptions {
            max_steps: 400,
            ..Default::default()
        })?;
        let p = self
            .predict(&[twin.render_rgb(size, size)?])?
            .into_iter()
            .next()
            .context("no EDM prediction for the neutral face")?;
        self.neutral_expression = p.expression;
        self.neutral_shape = p.shape;
        Ok(self)
    }

    /// The EDM's predictions for images of any size.
    pub fn predict(&self, images: &[RgbImage]) -> Result<Vec<edm_train::Prediction>> {
        let mut x = Vec::new();
        for img in images {
            to_chw(img, self.saved.edm.image_size, &mut x);
        }
        Ok(self.model.infer(&self.head, &x, images.len())?)
    }

    /// The representation of each image.
    pub fn read(&self, images: &[RgbImage]) -> Result<Vec<Vec<f64>>> {
        Ok(self
            .predict(images)?
            .into_iter()
            .map(|p| {
                let mut e: Vec<f64> = p
                    .expression
                    .iter()
                    .zip(&self.neutral_expression)
                    .map(|(v, n)| v - n)
                    .collect();
                e.push(p.pose.get(3).copied().unwrap_or(0.0));
                e
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("facetwin-edmcmd-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn an_ensembles_identity_follows_its_members_weights_not_its_folder() {
        let root = tmp("identity");
        for (name, bytes) in [("a", b"weights a"), ("b", b"weights b")] {
            std::fs::create_dir_all(root.join(name)).unwrap();
            std::fs::write(root.join(name).join("edm.safetensors"), bytes).unwrap();
        }
        let (a, b) = (root.join("a"), root.join("b"));
        let write = |dir: &str, members: &[std::path::PathBuf]| {
            facetwin_models::edm_ensemble::write_ensemble(&root.join(dir), members).unwrap();
            weights_identity(&root.join(dir)).unwrap()
        };
        let ab = write("ab", &[a.clone(), b.clone()]);
        assert_eq!(ab, write("ab_again", &[a.clone(), b.clone()]));
        assert_ne!(ab, write("ba", &[b.clone(), a.clone()]));
        let single = weights_identity(&a).unwrap();
        assert_eq!(
            single,
            facetwin_recordings::fsutil::sha256_hex(b"weights a")
        );
        assert_ne!(
            single,
            write("a_alone_is_not_an_ensemble_of_two", &[a.clone(), a.clone()])
        );
        // Retraining a member changes the ensemble.
        std::fs::write(b.join("edm.safetensors"), b"weights b, retrained").unwrap();
        assert_ne!(ab, weights_identity(&root.join("ab")).unwrap());
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_refused_ensemble_keeps_the_folders_calibration() {
        let root = tmp("keep");
        let calibration = root.join(crate::human_neutral::FILE);
        std::fs::write(&calibration, b"{}").unwrap();
        assert!(ensemble(&[root.join("missing")], &root).is_err());
        assert!(calibration.exists());
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn an_ensemble_is_not_written_over_a_single_edm() {
        let root = tmp("over");
        std::fs::write(root.join("edm.safetensors"), b"x").unwrap();
        let e = ensemble(std::slice::from_ref(&root), &root)
            .unwrap_err()
            .to_string();
        assert!(e.contains("holds a single EDM"), "{e}");
        assert!(
            !root
                .join(facetwin_models::edm_ensemble::ENSEMBLE_FILE)
                .exists()
        );
        std::fs::remove_dir_all(&root).unwrap();
    }
}
