//! `facetwin train etm-inv|etm`, `facetwin eval etm`: the expression transfer module on a twin
//! dataset, with targets from the landmark fit (`--target fit`) or from the EDM on each sample's
//! image (`--target edm --edm MODEL`, the paper's way).
//!
//! `train etm-inv` writes `targets.json` beside the model (m_robot, the (index, a, e) pairs, and
//! the 20 % test split, by a seeded shuffle), so `train etm` and `eval etm` use the same pairs
//! and the same held-out samples.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use facetwin_models::etm::{self, Epoch, EtmConfig, FitOptions};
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
    /// Positions (into `index`) of the held-out 20 %.
    pub test: Vec<usize>,
    pub seed: u64,
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|x| *x as f32).collect()
}

fn split(n: usize, seed: u64) -> Vec<usize> {
    let mut test: Vec<usize> = etm::permutation(n, seed)[..n / 5].to_vec();
    test.sort_unstable();
    test
}

fn manifest_hash(dir: &Path) -> Result<String> {
    let p = dir.join("manifest.json");
    let b = std::fs::read(&p)
        .with_context(|| format!("{}: not a dataset (no manifest.json)", dir.display()))?;
    Ok(facetwin_recordings::fsutil::sha256_hex(&b))
}

pub fn read_targets(dir: &Path) -> Result<Targets> {
    let p = dir.join("targets.json");
    serde_json::from_str(
        &std::fs::read_to_string(&p)
            .with_context(|| format!("cannot read {} (train etm-inv writes it)", p.display()))?,
    )
    .with_context(|| format!("{}: malformed", p.display()))
}

fn train_rows<T: Clone>(t: &Targets, v: &[T], test: bool) -> Vec<T> {
    let held: std::collections::BTreeSet<usize> = t.test.iter().copied().collect();
    v.iter()
        .enumerate()
        .filter(|(i, _)| held.contains(i) == test)
        .map(|(_, x)| x.clone())
        .collect()
}

fn cfg_of(t: &Targets, hidden: &[usize]) -> EtmConfig {
    EtmConfig {
        a_dims: t.a.first().map_or(23, Vec::len),
        e_dims: t.e.first().map_or(21, Vec::len),
        m_dims: t.m_robot.len(),
        hidden: hidden.to_vec(),
        lambda_rec: 1.0,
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

pub struct EtmArgs {
    pub hidden: Vec<usize>,
    pub epochs: usize,
    pub patience: usize,
    pub seed: u64,
    /// `None`: 1e-3 from scratch, [`etm::FINETUNE_LR`] when fine-tuning.
    pub learning_rate: Option<f64>,
}

impl EtmArgs {
    fn opts(&self) -> FitOptions {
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

/// ETM pairs with `e` from the EDM on each sample's image (the paper's way): AUs relative to the
/// EDM's reading of the robot's settled neutral face, then the jaw angle; `m_robot` is the EDM's
/// morphology of that neutral face.
fn edm_targets(
    dataset: &Path,
    edm_dir: &Path,
    twin: &mut facetwin_sim::FaceSim,
) -> Result<crate::fit_cmd::FitTargets> {
    let ds = facetwin_recordings::Dataset::open(dataset)?;
    let edm = crate::edm_cmd::EdmReader::load(edm_dir)?
        .relative_to_twin(twin, crate::fit_cmd::image_size(&ds)?)?;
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
    drop(flush);
    Ok(crate::fit_cmd::FitTargets {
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
    let ft = match (target, edm) {
        ("fit", _) => crate::fit_cmd::fit_targets(dataset, twin)?,
        ("edm", Some(dir)) => edm_targets(dataset, dir, twin)?,
        ("edm", None) => {
            bail!("--target edm needs --edm MODEL (a folder from `facetwin train edm`)")
        }
        (other, _) => bail!("--target {other}: expected `fit` or `edm`"),
    };
    if ft.rows.len() < 10 {
        bail!(
            "{}: {} ok samples; ETM training needs at least 10",
            dataset.display(),
            ft.rows.len()
        );
    }
    let t = Targets {
        target: target.into(),
        // Absolute, so `eval etm` finds it from any working directory.
        dataset: absolute(dataset).display().to_string(),
        manifest_sha256: manifest_hash(dataset)?,
        m_robot: ft.m_robot.clone(),
        index: ft.rows.iter().map(|r| r.0).collect(),
        a: ft.rows.iter().map(|r| f32s(&r.1)).collect(),
        e: ft.rows.iter().map(|r| f32s(&r.2)).collect(),
        test: split(ft.rows.len(), args.seed),
        seed: args.seed,
    };
    let cfg = cfg_of(&t, &args.hidden);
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
    anyhow::ensure!(
        opts.learning_rate.is_finite() && opts.learning_rate > 0.0,
        "--lr {}: expected a positive learning rate",
        opts.learning_rate
    );
    let bar = EpochBar::new("ETM-INV", opts.epochs);
    let (model, history) = etm::train_inv(
        &cfg,
        &train_rows(&t, &t.a, false),
        &train_rows(&t, &t.e, false),
        init_model.as_ref(),
        &opts,
        |e| bar.tick(e),
    )?;
    bar.finish(&history);
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(out.join("targets.json"), serde_json::to_string(&t)?)
        .context("cannot write targets.json")?;
    let config = serde_json::json!({"kind": "etm-inv", "etm": cfg, "train": opts, "target": target, "edm": edm.map(|p| p.display().to_string()), "dataset_manifest_sha256": t.manifest_sha256, "init": init.map(|p| p.display().to_string()), "history": history});
    etm::save(&model, &config, out)?;
    println!(
        "wrote {} (ETM-INV {:?}, {} training pairs, {} held out)",
        out.display(),
        cfg.inv_dims(),
        t.index.len() - t.test.len(),
        t.test.len()
    );
    Ok(())
}

fn em_rows(t: &Targets, e: &[Vec<f32>]) -> Vec<Vec<f32>> {
    e.iter()
        .map(|x| {
            x.iter()
                .copied()
                .chain(t.m_robot.iter().map(|m| *m as f32))
                .collect()
        })
        .collect()
}

pub fn train_etm(inv_dir: &Path, out: &Path, args: &EtmArgs) -> Result<()> {
    let t = read_targets(inv_dir)?;
    let cfg = cfg_of(&t, &args.hidden);
    let inv = etm::load(inv_dir, &cfg.inv_dims())?;
    let e = train_rows(&t, &t.e, false);
    let bar = EpochBar::new("ETM", args.epochs);
    let (model, history) = etm::train_etm(
        &cfg,
        &em_rows(&t, &e),
        &train_rows(&t, &t.a, false),
        &inv,
        &args.opts(),
        |e| bar.tick(e),
    )?;
    bar.finish(&history);
    let config = serde_json::json!({"kind": "etm", "etm": cfg, "train": args.opts(), "target": t.target, "dataset_manifest_sha256": t.manifest_sha256, "inv": absolute(inv_dir).display().to_string(), "history": history});
    etm::save(&model, &config, out)?;
    println!(
        "wrote {} (ETM {:?}, λ = {})",
        out.display(),
        cfg.etm_dims(),
        cfg.lambda_rec
    );
    Ok(())
}

/// `p` made absolute (canonical where it exists), for the paths a model's config records.
pub fn absolute(p: &Path) -> PathBuf {
    p.canonicalize()
        .or_else(|_| std::env::current_dir().map(|d| d.join(p)))
        .unwrap_or_else(|_| p.to_path_buf())
}

/// The reference row of Table III: the true commands replayed from rest.
const REPLAY: &str = "true command, replayed from rest (reference)";

/// Table III: command MSE/MAE on the held-out 20 % for the ETM and the baselines, plus the
/// expression error of each method's commands through ETM-INV.
pub fn eval(
    inv_dir: &Path,
    etm_dir: &Path,
    out: &Path,
    args: &EtmArgs,
    twin: &mut facetwin_sim::FaceSim,
    closed_loop: usize,
) -> Result<()> {
    let t = read_targets(inv_dir)?;
    let cfg = cfg_of(&t, &args.hidden);
    let inv = etm::load(inv_dir, &cfg.inv_dims())?;
    let etm_model = etm::load(etm_dir, &cfg.etm_dims())
        .with_context(|| format!("{} (trained with other --hidden sizes?)", etm_dir.display()))?;
    let (tr_e, tr_a) = (train_rows(&t, &t.e, false), train_rows(&t, &t.a, false));
    let (te_e, te_a) = (train_rows(&t, &t.e, true), train_rows(&t, &t.a, true));
    let q = em_rows(&t, &te_e);
    let mut methods: Vec<(String, Vec<Vec<f32>>)> =
        vec![("ETM (ours)".into(), etm::predict(&etm_model, &q, true))];
    let (ri, _) = etm::train_etm(
        &cfg,
        &em_rows(&t, &tr_e),
        &tr_a,
        &inv,
        &FitOptions {
            epochs: 0,
            ..args.opts()
        },
        |_| {},
    )?;
    methods.push(("RI (random init)".into(), etm::predict(&ri, &q, true)));
    let (ri10, _) = etm::train_etm(
        &cfg,
        &em_rows(&t, &tr_e),
        &tr_a,
        &inv,
        &FitOptions {
            epochs: 10,
            patience: 0,
            ..args.opts()
        },
        |_| {},
    )?;
    methods.push((
        "RI-10 (10 cycles = epochs)".into(),
        etm::predict(&ri10, &q, true),
    ));
    methods.push((
        "NN (nearest training e)".into(),
        etm::nearest_neighbour(&tr_e, &tr_a, &te_e),
    ));
    // RG+ETM: trained on random representations (the training e's shuffled across samples).
    let rg_e: Vec<Vec<f32>> = etm::permutation(tr_e.len(), args.seed ^ 0xabc)
        .into_iter()
        .map(|i| tr_e[i].clone())
        .collect();
    let (rg, _) = etm::train_etm(&cfg, &em_rows(&t, &rg_e), &tr_a, &inv, &args.opts(), |_| {})?;
    methods.push((
        "RG+ETM (random representations)".into(),
        etm::predict(&rg, &q, true),
    ));
    // Reference, not a method: the held-out samples' own commands, replayed on the twin from its
    // rest pose. Its closed-loop error is the floor the others are measured against: the
    // dataset settled its samples one after another, and the membrane's pose depends on that
    // history, so even the true command does not give back the target's e exactly.
    methods.push((REPLAY.into(), te_a.clone()));
    // Closed loop on the twin: command → settle → landmarks → fit → e, against the target e.
    let ds = facetwin_recordings::Dataset::open(Path::new(&t.dataset))?;
    let size = ds
        .metadata(facetwin_recordings::StatusFilter::All)
        .next()
        .transpose()?
        .map_or(224, |m| m.sample.camera.width_px);
    let head = facetwin_models::embedded();
    let nf = crate::fit_cmd::NeutralFit::calibrate(
        &head,
        twin,
        size,
        true,
        crate::fit_cmd::LAMBDA_SHAPE,
        crate::fit_cmd::LAMBDA_EXPRESSION,
    )?;
    // The closed loop reads e the way the targets were made: the fit, or the EDM.
    let inv_cfg: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(inv_dir.join("config.json")).context("ETM-INV config.json")?,
    )?;
    let edm = match (t.target.as_str(), inv_cfg["edm"].as_str()) {
        ("edm", Some(dir)) => {
            Some(crate::edm_cmd::EdmReader::load(Path::new(dir))?.relative_to_twin(twin, size)?)
        }
        ("edm", None) => bail!(
            "{}: target edm but no EDM recorded in its config",
            inv_dir.display()
        ),
        _ => None,
    };
    let k = closed_loop.min(te_a.len());
    let bar = indicatif::ProgressBar::new((k * methods.len()) as u64);
    let mut closed = Vec::new();
    let mut first_faces: Vec<facetwin_sim::RgbImage> = Vec::new();
    for (m, (_, pred)) in methods.iter().enumerate() {
        let mut got = Vec::with_capacity(k);
        for (i, a) in pred.iter().take(k).enumerate() {
            let mut cmd = facetwin_mjcf::actuators::neutral_command();
            for (slot, x) in cmd.iter_mut().zip(a) {
                *slot = f64::from(*x).clamp(0.0, 1.0);
            }
            twin.reset();
            twin.set_command(&cmd)?;
            twin.settle(&facetwin_sim::SettleOptions::default())?;
            let e = match &edm {
                None => {
                    let lm = twin.landmarks(size, size);
                    nf.representation(&nf.fit(&lm.pixels, &lm.visible, &lm.world_m)?)
                }
                Some(reader) => reader
                    .read(&[twin.render_rgb(size, size)?])?
                    .into_iter()
                    .next()
                    .context("EDM prediction")?,
            };
            got.push(e.iter().map(|x| *x as f32).collect::<Vec<f32>>());
            if m == 0 && i < 4 {
                first_faces.push(twin.render_rgb(size, size)?);
            }
            bar.inc(1);
        }
        closed.push(if k == 0 {
            f64::NAN
        } else {
            mse_mae_f32(&got, &te_e[..k]).0
        });
    }
    bar.finish_and_clear();
    let mut md = format!(
        "# Table III on {} ({} held-out samples, target `{}`)\n\nCommand errors on all held-out samples; expression errors of each method's commands: through ETM-INV, and in closed loop on the twin (command → settle from rest → landmarks → fit → e, first {k} held-out samples). The last row replays each held-out sample's own command from rest: the floor of the closed-loop column (well above zero for a dataset made with `generate --sequential`, whose skin poses depend on the samples before).\n\n| method | command MSE | command MAE | expression MSE through ETM-INV | closed-loop expression MSE |\n|---|---|---|---|---|\n",
        t.dataset,
        te_a.len(),
        t.target
    );
    let mut json = Vec::new();
    for ((name, pred), cl) in methods.iter().zip(&closed) {
        let (mse, mae) = mse_mae_f32(pred, &te_a);
        let (emse, _) = mse_mae_f32(&etm::predict(&inv, pred, false), &te_e);
        md.push_str(&format!(
            "| {name} | {mse:.4} | {mae:.4} | {emse:.4} | {cl:.4} |\n"
        ));
        json.push(serde_json::json!({"method": name, "command_mse": mse, "command_mae": mae, "expression_mse_via_etm_inv": emse, "closed_loop_expression_mse": cl.is_finite().then_some(*cl), "closed_loop_samples": k}));
    }
    // Picture: the target face (the dataset's image of the held-out sample) beside the face the
    // ETM's command gives the twin.
    let test_index: std::collections::BTreeSet<u64> = t
        .test
        .iter()
        .take(first_faces.len())
        .map(|&i| t.index[i])
        .collect();
    let mut pairs = Vec::new();
    for s in ds.samples(facetwin_recordings::StatusFilter::Only(
        facetwin_recordings::SampleStatus::Ok,
    )) {
        let s = s?;
        if test_index.contains(&s.index) {
            pairs.push(
                crate::image::decode(&s.image).with_context(|| format!("sample {}", s.index))?,
            );
        }
    }
    let mut items = Vec::new();
    for (target, ours) in pairs.into_iter().zip(first_faces) {
        items.push((target, Vec::new(), Vec::new()));
        items.push((ours, Vec::new(), Vec::new()));
    }
    if !items.is_empty() {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        std::fs::write(
            out.join("closed_loop.png"),
            facetwin_sim::encode_png(&crate::faces::contact_sheet(&items, 2))?,
        )
        .context("cannot write closed_loop.png")?;
        md.push_str("\n`closed_loop.png`: per row, a held-out sample's face (left) and the twin's face under the ETM's command for its expression (right).\n");
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(out.join("table3.md"), &md).context("cannot write table3.md")?;
    std::fs::write(
        out.join("table3.json"),
        serde_json::to_string_pretty(&json)?,
    )
    .context("cannot write table3.json")?;
    print!("{md}");
    Ok(())
}
