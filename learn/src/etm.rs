//! `facetwin train etm-inv|etm`: the expression transfer module on a twin dataset, with targets
//! from the landmark fit (`--target fit`) or from the EDM on each sample's image (`--target edm
//! --edm MODEL`, the paper's way). Table III (`eval etm`) is [`crate::table3`].
//!
//! `train etm-inv` writes `targets.json` beside the model (m_robot and the (index, a, e) pairs),
//! so `train etm` and `eval etm` use the same pairs. Which pair trains, validates or tests is
//! the project's one split by sample index ([`facetwin_models::split`]): both trainings fit on
//! the train split, keep the epoch that is best on the validation split, and never see the test
//! split. `train etm` sweeps λ (the weight of L_rec) and keeps the λ whose ETM has the lowest
//! validation command error; every swept model is saved under `lambda-<λ>/` for the ablation.

use std::path::{Path, PathBuf};

use crate::error::{Context, Result, bail};
use facetwin_models::Split;
use facetwin_models::artefacts::etm_folder::lambda_dir;
use facetwin_models::artefacts::{
    EtmFolderConfig, EtmInvConfig, EtmInvFolder, HumanFaces, ModelConfig, SweepEntry, Target,
};
use facetwin_models::etm::{self, Epoch, EtmConfig, FitOptions, Pairs};
use facetwin_models::metrics::mse_mae_f32;
use serde::{Deserialize, Serialize};

#[derive(Serialize, Deserialize)]
pub struct Targets {
    pub target: String,
    pub dataset: String,
    pub manifest_sha256: String,
    pub m_robot: Vec<f64>,
    pub index: Vec<u64>,
    pub a: Vec<Vec<f32>>,
    pub e: Vec<Vec<f32>>,
    /// Positions (into `index`) of the test split (recomputed from `index` on reading).
    pub test: Vec<usize>,
    /// Positions (into `index`) of the validation split (recomputed from `index` on reading).
    #[serde(default)]
    pub validation: Vec<usize>,
    pub seed: u64,
    /// How the dataset's frames were rendered, so that the twin renders its images the same way
    /// wherever they are read against these targets (absent in folders from before it was kept).
    #[serde(default)]
    pub observation: Option<facetwin_collect::observation::Observation>,
}

impl Targets {
    /// How the dataset's frames were rendered: as recorded, or (folders from before it was
    /// recorded) read from the dataset, which must then still be there.
    pub fn observation_or_dataset(&self) -> Result<facetwin_collect::observation::Observation> {
        if let Some(obs) = self.observation {
            return Ok(obs);
        }
        let ds =
            facetwin_recordings::Dataset::open(Path::new(&self.dataset)).with_context(|| {
                format!(
                    "these targets do not record how their images were rendered and their dataset \
                 {} cannot be opened; retrain with `facetwin train etm-inv`",
                    self.dataset
                )
            })?;
        Ok(facetwin_collect::observation::Observation::of_dataset(&ds)?)
    }
    /// The rows of `v` (one per pair) in `split`.
    pub fn rows<T: Clone>(&self, v: &[T], split: Split) -> Vec<T> {
        facetwin_models::split::positions(&self.index, split)
            .into_iter()
            .filter_map(|p| v.get(p).cloned())
            .collect()
    }
    /// `[e, m_robot]` rows, the ETM's inputs.
    pub fn em_rows(&self, e: &[Vec<f32>]) -> Vec<Vec<f32>> {
        e.iter()
            .map(|x| {
                x.iter()
                    .copied()
                    .chain(self.m_robot.iter().map(|m| *m as f32))
                    .collect()
            })
            .collect()
    }
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|x| *x as f32).collect()
}

fn manifest_hash(dir: &Path) -> Result<String> {
    let p = dir.join("manifest.json");
    let b = std::fs::read(&p)
        .with_context(|| format!("{}: not a dataset (no manifest.json)", dir.display()))?;
    Ok(facetwin_recordings::fsutil::sha256_hex(&b))
}

pub fn read_targets(dir: &Path) -> Result<Targets> {
    let p = dir.join("targets.json");
    let mut t: Targets = serde_json::from_str(
        &std::fs::read_to_string(&p)
            .with_context(|| format!("cannot read {} (train etm-inv writes it)", p.display()))?,
    )
    .with_context(|| format!("{}: malformed", p.display()))?;
    // Older files held a seeded 20 % shuffle; the split is the index's, always.
    t.test = facetwin_models::split::positions(&t.index, Split::Test);
    t.validation = facetwin_models::split::positions(&t.index, Split::Validation);
    Ok(t)
}

pub fn cfg_of(t: &Targets, hidden: &[usize], lambda_rec: f64) -> EtmConfig {
    EtmConfig {
        a_dims: t.a.first().map_or(23, Vec::len),
        e_dims: t.e.first().map_or(21, Vec::len),
        m_dims: t.m_robot.len(),
        hidden: hidden.to_vec(),
        lambda_rec,
    }
}

/// A progress bar over the epochs (early stopping may end it before the last), with the losses;
/// every epoch's losses also go to stderr as a line when stderr is not a terminal (logs, CI).
struct EpochBar(indicatif::ProgressBar, &'static str);

impl EpochBar {
    fn new(label: &'static str, epochs: usize) -> Self {
        let bar = indicatif::ProgressBar::new(epochs as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{elapsed_precise}] {wide_bar} epoch {pos}/{len}  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_prefix(label);
        Self(bar, label)
    }
    fn tick(&self, e: &Epoch) {
        self.0.set_position(e.epoch as u64 + 1);
        self.0
            .set_message(format!("train {:.5}  val {:.5}", e.train_loss, e.val_loss));
        if self.0.is_hidden() {
            eprintln!(
                "{} epoch {:>3}: train {:.5}  val {:.5}",
                self.1,
                e.epoch + 1,
                e.train_loss,
                e.val_loss
            );
        }
    }
    fn finish(&self, history: &[Epoch]) {
        self.0.finish_and_clear();
        if let Some(best) = history
            .iter()
            .min_by(|a, b| a.val_loss.total_cmp(&b.val_loss))
        {
            eprintln!(
                "{}: {} epochs, best validation loss {:.5} at epoch {}",
                self.1,
                history.len(),
                best.val_loss,
                best.epoch + 1
            );
        }
    }
}

#[derive(Clone, Debug)]
pub struct EtmArgs {
    pub hidden: Vec<usize>,
    /// The λ values `train etm` sweeps (the one best on validation is kept).
    pub lambdas: Vec<f64>,
    pub epochs: usize,
    pub patience: usize,
    pub seed: u64,
    /// `None`: 1e-3 from scratch, [`etm::FINETUNE_LR`] when fine-tuning.
    pub learning_rate: Option<f64>,
}

impl EtmArgs {
    pub fn opts(&self) -> FitOptions {
        FitOptions {
            epochs: self.epochs,
            batch: 32,
            learning_rate: self.learning_rate.unwrap_or(1e-3),
            seed: self.seed,
            patience: self.patience,
        }
    }
    fn finetune_opts(&self) -> FitOptions {
        FitOptions {
            learning_rate: self.learning_rate.unwrap_or(etm::FINETUNE_LR),
            ..self.opts()
        }
    }
}

/// The EDM reading the twin relative to its neutral face, rendered as `obs` says. With the model's
/// default anti-aliasing (4 samples) for a dataset rendered without, every target was offset by
/// the reading's change between the two: at 128 px a near-neutral command read AU5 +0.05, AU12
/// +0.04 and AU25 +0.05 with the EDM checked in before the fix.
fn twin_reader(
    obs: &facetwin_collect::observation::Observation,
    edm_dir: &Path,
    twin: &mut facetwin_sim::FaceSim,
) -> Result<crate::edm::EdmReader> {
    obs.apply(twin);
    crate::edm::EdmReader::load(edm_dir)?.relative_to_twin(twin, obs.size_px)
}

/// ETM pairs with `e` from the EDM on each sample's image (the paper's way): AUs relative to the
/// EDM's reading of the robot's settled neutral face, rendered as `obs` (the dataset's frames)
/// says, then the jaw angle; `m_robot` is the EDM's morphology of that neutral face.
fn edm_targets(
    dataset: &Path,
    obs: &facetwin_collect::observation::Observation,
    edm_dir: &Path,
    twin: &mut facetwin_sim::FaceSim,
) -> Result<crate::fit::FitTargets> {
    let ds = facetwin_recordings::Dataset::open(dataset)?;
    let edm = twin_reader(obs, edm_dir, twin)?;
    let mut rows = Vec::new();
    let mut batch: Vec<(u64, Vec<f64>)> = Vec::new();
    let mut images = Vec::new();
    let mut flush = |batch: &mut Vec<(u64, Vec<f64>)>,
                     images: &mut Vec<facetwin_sim::RgbImage>|
     -> Result<()> {
        for ((index, a), e) in batch.drain(..).zip(edm.read(images)?) {
            rows.push((index, a, e));
        }
        images.clear();
        Ok(())
    };
    for s in ds.samples(facetwin_recordings::StatusFilter::Only(
        facetwin_recordings::SampleStatus::Ok,
    )) {
        let s = s?;
        images.push(crate::image::decode(&s.image).with_context(|| format!("sample {}", s.index))?);
        batch.push((s.index, s.command[..facetwin_mjcf::FACIAL_COUNT].to_vec()));
        if batch.len() == 64 {
            flush(&mut batch, &mut images)?;
        }
    }
    flush(&mut batch, &mut images)?;
    Ok(crate::fit::FitTargets {
        m_robot: edm.neutral_shape.clone(),
        rows,
    })
}

pub fn train_inv(
    dataset: &Path,
    target: &str,
    edm: Option<&Path>,
    init: Option<&Path>,
    out: &Path,
    args: &EtmArgs,
    twin: &mut facetwin_sim::FaceSim,
) -> Result<()> {
    let obs = facetwin_collect::observation::Observation::of_dataset(
        &facetwin_recordings::Dataset::open(dataset)?,
    )?;
    let Some(target_kind) = Target::from_name(target) else {
        bail!("--target {target}: expected `fit` or `edm`");
    };
    let ft = match (target_kind, edm) {
        (Target::Fit, _) => crate::collected::fit_targets_for(dataset, twin)?,
        (Target::Edm, Some(dir)) => edm_targets(dataset, &obs, dir, twin)?,
        (Target::Edm, None) => {
            bail!("--target edm needs --edm MODEL (a folder from `facetwin train edm`)")
        }
    };
    if ft.rows.len() < 10 {
        bail!(
            "{}: {} ok samples; ETM training needs at least 10",
            dataset.display(),
            ft.rows.len()
        );
    }
    let index: Vec<u64> = ft.rows.iter().map(|r| r.0).collect();
    let t = Targets {
        target: target.into(),
        // Absolute, so `eval etm` finds it from any working directory.
        dataset: absolute(dataset).display().to_string(),
        manifest_sha256: manifest_hash(dataset)?,
        m_robot: ft.m_robot.clone(),
        a: ft.rows.iter().map(|r| f32s(&r.1)).collect(),
        e: ft.rows.iter().map(|r| f32s(&r.2)).collect(),
        test: facetwin_models::split::positions(&index, Split::Test),
        validation: facetwin_models::split::positions(&index, Split::Validation),
        index,
        seed: args.seed,
        observation: Some(obs),
    };
    crate::error::ensure!(
        !t.validation.is_empty() && t.index.len() > t.test.len() + t.validation.len(),
        "{}: {} ok samples leave no validation or training pairs after the split",
        dataset.display(),
        t.index.len()
    );
    let cfg = cfg_of(&t, &args.hidden, 1.0);
    let init_model = match init {
        Some(d) => {
            Some(etm::load(d, &cfg.inv_dims()).with_context(|| format!("--init {}", d.display()))?)
        }
        None => None,
    };
    let opts = if init_model.is_some() {
        args.finetune_opts()
    } else {
        args.opts()
    };
    crate::error::ensure!(
        opts.learning_rate.is_finite() && opts.learning_rate > 0.0,
        "--lr {}: expected a positive learning rate",
        opts.learning_rate
    );
    let bar = EpochBar::new("ETM-INV", opts.epochs);
    let (tr_a, tr_e) = (t.rows(&t.a, Split::Train), t.rows(&t.e, Split::Train));
    let (va_a, va_e) = (
        t.rows(&t.a, Split::Validation),
        t.rows(&t.e, Split::Validation),
    );
    let (model, history) = etm::train_inv_val(
        &cfg,
        Pairs { x: &tr_a, y: &tr_e },
        Pairs { x: &va_a, y: &va_e },
        init_model.as_ref(),
        &opts,
        |e| bar.tick(e),
    )?;
    bar.finish(&history);
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(out.join("targets.json"), serde_json::to_string(&t)?)
        .context("cannot write targets.json")?;
    let config = EtmInvConfig {
        etm: cfg.clone(),
        train: opts,
        target: target_kind,
        edm: edm.map(|p| p.display().to_string()),
        dataset_manifest_sha256: t.manifest_sha256.clone(),
        init: init.map(|p| p.display().to_string()),
        history,
    };
    config.save(&model, out)?;
    println!(
        "wrote {} (ETM-INV {:?}, {} training, {} validation and {} test pairs)",
        out.display(),
        cfg.inv_dims(),
        tr_a.len(),
        va_a.len(),
        t.test.len()
    );
    Ok(())
}

/// The EDM's readings of every face of `faces` (a `faces generate` folder), as unpaired ETM
/// inputs `[e, m_robot]`: human faces read as `imitate` reads them (neutral = zero AUs).
fn human_rows(faces: &Path, edm_dir: &Path, m_robot: &[f64]) -> Result<Vec<Vec<f32>>> {
    let path = faces.join("faces.safetensors");
    let (header, start) = facetwin_recordings::export::read_safetensors_header(&path)?;
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let pngs = crate::edm::face_pngs(&bytes, &header, start)?;
    let reader = crate::edm::EdmReader::load(edm_dir)?;
    let bar = indicatif::ProgressBar::new(pngs.len() as u64);
    let mut rows = Vec::with_capacity(pngs.len());
    for (k, chunk) in pngs.chunks(64).enumerate() {
        let images = chunk
            .iter()
            .enumerate()
            .map(|(i, png)| {
                crate::image::decode(png)
                    .with_context(|| format!("{}: image {}", path.display(), k * 64 + i))
            })
            .collect::<Result<Vec<_>>>()?;
        for e in reader.read(&images)? {
            rows.push(
                e.iter()
                    .chain(m_robot)
                    .map(|x| *x as f32)
                    .collect::<Vec<f32>>(),
            );
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    Ok(rows)
}

/// `facetwin train etm`: one ETM per λ, the one with the lowest validation command error kept.
/// With `human_faces` (ETM-INV trained on EDM targets only), that EDM's readings of those faces
/// join the training as unpaired `L_rec` rows ([`etm::train_etm_val_unpaired`]): they must not
/// be faces any evaluation tests on.
pub fn train_etm(
    inv_dir: &Path,
    out: &Path,
    args: &EtmArgs,
    human_faces: Option<&Path>,
) -> Result<()> {
    let t = read_targets(inv_dir)?;
    crate::error::ensure!(
        !args.lambdas.is_empty() && args.lambdas.iter().all(|l| l.is_finite() && *l >= 0.0),
        "--lambda {:?}: expected one or more values ≥ 0",
        args.lambdas
    );
    let Some(target) = Target::from_name(&t.target) else {
        bail!(
            "{}: targets of an unknown kind `{}` (expected `fit` or `edm`)",
            inv_dir.join("targets.json").display(),
            t.target
        );
    };
    let inv = etm::load(inv_dir, &cfg_of(&t, &args.hidden, 1.0).inv_dims())?;
    let (unpaired, human_record) = match human_faces {
        Some(faces) => {
            let inv_folder = EtmInvFolder::read(inv_dir)?;
            let Some(edm) = inv_folder.targets_edm() else {
                bail!(
                    "--human-faces: {} was trained on `{}` targets; the humans' readings need an ETM-INV trained with `--target edm`",
                    inv_dir.display(),
                    t.target
                );
            };
            let rows = human_rows(faces, edm, &t.m_robot)?;
            eprintln!(
                "{} human faces of {} as unpaired L_rec rows (read by {})",
                rows.len(),
                faces.display(),
                edm.display()
            );
            let sha = facetwin_recordings::fsutil::sha256_hex(
                &std::fs::read(faces.join("faces.safetensors"))
                    .with_context(|| format!("cannot read {}", faces.display()))?,
            );
            let record = HumanFaces {
                path: absolute(faces).display().to_string(),
                sha256: sha,
                faces: rows.len(),
            };
            (rows, Some(record))
        }
        None => (Vec::new(), None),
    };
    let (tr_em, tr_a) = (
        t.em_rows(&t.rows(&t.e, Split::Train)),
        t.rows(&t.a, Split::Train),
    );
    let (va_em, va_a) = (
        t.em_rows(&t.rows(&t.e, Split::Validation)),
        t.rows(&t.a, Split::Validation),
    );
    let mut sweep = Vec::new();
    let mut best: Option<(f64, etm::Mlp, EtmFolderConfig)> = None;
    for &lambda in &args.lambdas {
        let cfg = cfg_of(&t, &args.hidden, lambda);
        let bar = EpochBar::new("ETM", args.epochs);
        let (model, history) = etm::train_etm_val_unpaired(
            &cfg,
            Pairs {
                x: &tr_em,
                y: &tr_a,
            },
            Pairs {
                x: &va_em,
                y: &va_a,
            },
            &unpaired,
            &inv,
            &args.opts(),
            |e| bar.tick(e),
        )?;
        bar.finish(&history);
        let val_mse = mse_mae_f32(&etm::predict(&model, &va_em, true), &va_a).0;
        eprintln!("ETM λ = {lambda}: validation command MSE {val_mse:.5}");
        let config = EtmFolderConfig {
            etm: cfg,
            train: args.opts(),
            target,
            dataset_manifest_sha256: t.manifest_sha256.clone(),
            inv: absolute(inv_dir).display().to_string(),
            history,
            validation_command_mse: val_mse,
            human_faces: human_record.clone(),
            lambda_sweep: None,
        };
        config.save(&model, &out.join(lambda_dir(lambda)))?;
        sweep.push(SweepEntry {
            lambda_rec: lambda,
            dir: lambda_dir(lambda),
            validation_command_mse: val_mse,
            epochs: config.history.len(),
        });
        if best.as_ref().is_none_or(|(b, _, _)| val_mse < *b) {
            best = Some((val_mse, model, config));
        }
    }
    let Some((val_mse, model, mut config)) = best else {
        bail!("no λ to train");
    };
    config.lambda_sweep = Some(sweep);
    config.save(&model, out)?;
    println!(
        "wrote {} (ETM {:?}, λ = {:?} chosen on validation: command MSE {:.5}; swept {:?})",
        out.display(),
        cfg_of(&t, &args.hidden, 1.0).etm_dims(),
        config.etm.lambda_rec,
        val_mse,
        args.lambdas
    );
    Ok(())
}

/// `p` made absolute (canonical where it exists), for the paths a model's config records.
pub fn absolute(p: &Path) -> PathBuf {
    p.canonicalize()
        .or_else(|_| std::env::current_dir().map(|d| d.join(p)))
        .unwrap_or_else(|_| p.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::twin_reader;
    use facetwin_collect::observation::Observation;
    use std::path::Path;

    /// Guards ETM-INV's EDM targets: the twin's neutral face, rendered as the dataset's frames
    /// were, reads as no expression. When the reference was rendered with the model's default
    /// anti-aliasing for a dataset rendered without, the neutral frame read up to 0.09 off (with the
    /// EDM checked in then).
    #[test]
    fn the_neutral_face_reads_as_zero_when_the_dataset_was_rendered_without_antialiasing() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut twin =
            facetwin_sim::FaceSim::load(&root.join("mjcf/generated/pengrui.xml")).unwrap();
        let obs = Observation {
            size_px: 96,
            antialias_samples: 0,
        };
        let reader = twin_reader(&obs, &root.join("models/default/edm"), &mut twin).unwrap();
        // The dataset's neutral frame: settled from rest, rendered without anti-aliasing.
        twin.reset();
        twin.settle(&facetwin_sim::SettleOptions {
            max_steps: 400,
            ..Default::default()
        })
        .unwrap();
        let mut read_at = |samples: u32| {
            twin.set_antialias_samples(samples);
            let frame = twin.render_rgb(96, 96).unwrap();
            let e = reader.read(&[frame]).unwrap().remove(0);
            e[..e.len() - 1].iter().fold(0.0f64, |m, x| m.max(x.abs()))
        };
        let worst = read_at(0);
        assert!(
            worst < 1e-3,
            "the neutral frame read {worst} away from zero"
        );
        // The model's own setting (4 samples) reads differently: what the offset was.
        let antialiased = read_at(4);
        assert!(antialiased > 0.01, "{antialiased}");
    }
}
