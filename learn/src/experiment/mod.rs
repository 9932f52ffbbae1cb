//! `facetwin experiment sim2real [--variant FILE.toml]`: does a twin help a real robot, and does
//! identifying the robot's twin first (real2sim, `facetwin identify`) help more?
//!
//! The "real" robot is a described variant of the twin (`--variant`, default
//! `mjcf/variants/pengrui_real.toml`: asymmetric pad errors of 1-2 mm, pull directions 8-12° off,
//! silicone 1.5× stiffer and thicker, a softer jaw servo, the camera 1 cm and 2° off). Targets `e`
//! come from the landmark fit, each robot calibrated on its own neutral face. The error is
//! ETM-INV's expression MSE on the variant's test split, reported as mean ± sd over `--seeds`
//! training seeds, for these arms:
//! - **floor**: the twin-pretrained model on the twin's own test split (in-domain);
//! - **gap**: the same model on the variant's test split (k = 0 of the pretrained arm);
//! - **pretrained + fine-tuned** on k variant samples, and **variant alone** on the same k;
//! - **identified twin**: `identify` on the first 50 of the variant's training samples, then a
//!   dataset generated on the identified description, pretraining on it, fine-tuning on the k;
//! - the trivial **baselines** ([`baselines`]: zeros, the mean `e`, the nearest neighbour in
//!   command space) from the same k samples, and at k = 0 from the twin's pretraining samples.
//!
//! Every cell also has a 95 % bootstrap interval over the test samples ([`cell`]). With
//! `--landmarks detector` the variant is still simulated, so its test samples also have targets
//! from their exact landmarks (`OUT/variant`): every arm and baseline is scored against those as
//! well, and the detector-label targets themselves are, so the report shows how much of an
//! arm's error is the test labels' own noise.
//!
//! The k samples of every arm are the first k of the variant's train + validation indices
//! (nested: the 50 identify sees are in every k ≥ 50); the seeds vary initialisation and batch
//! order. Hyperparameters are chosen on the validation part of the k ([`arms`]), never on the
//! test samples. Writes `sim2real.md`, `sim2real.json`, `sim2real.png` and the identified
//! description with its report; the datasets stay in `OUT/` so a rerun resumes them.

pub mod arms;
pub mod baselines;
pub mod cell;
mod report;

pub use cell::{Cell, mean_sd};

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::{Context, Result};
use facetwin_mjcf::Description;
use facetwin_models::split::Split;

use arms::Pairs;
use facetwin_collect::generate::randomise::RandomiseConfig;
use facetwin_collect::generate::{GenConfig, ModelSource, RunOptions};
use facetwin_collect::identify;
use facetwin_collect::identify::detector_space::LandmarkSpace;

/// The default variant (the text of `mjcf/variants/pengrui_real.toml`).
pub const DEFAULT_VARIANT_TOML: &str = include_str!("../../../mjcf/variants/pengrui_real.toml");

/// The default variant, parsed.
pub fn default_variant() -> Result<Description> {
    Ok(Description::from_toml_str(
        DEFAULT_VARIANT_TOML,
        Path::new("mjcf/variants/pengrui_real.toml"),
    )?)
}

/// Settings of one run.
pub struct Settings {
    pub out: PathBuf,
    pub variant: Option<PathBuf>,
    pub nominal_samples: u64,
    pub variant_samples: u64,
    pub seeds: u64,
    pub seed: u64,
    pub ks: Vec<usize>,
    pub identify_k: usize,
    pub identify_iterations: usize,
    pub image_size_px: u32,
    /// The variant's labels ([`LandmarkSpace`]).
    pub landmarks: LandmarkSpace,
    /// How the variant's frames vary in look (lighting, skin albedo, ...), as a real robot's
    /// camera frames differ from the twin's renders; the nominal twin's stay plain.
    pub variant_randomise: RandomiseConfig,
    /// With detector labels: fit them to the detected 2D points alone, as a real collection
    /// must, not with the variant's exact 3D landmarks too ([`crate::collected::fit_targets_as_collected`]).
    pub labels_2d_only: bool,
}

/// A copy of the variant's dataset labelled by the detector, as a real collection's would be
/// (`OUT/variant-detected/`, made once; a rerun finds it). Frames without a face keep no
/// visible landmark.
fn detector_labelled(variant: &Path, size_px: u32) -> Result<PathBuf> {
    let out = variant.with_file_name("variant-detected");
    let done = out.join(".labelled");
    if done.exists() {
        return Ok(out);
    }
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    for e in
        std::fs::read_dir(variant).with_context(|| format!("cannot read {}", variant.display()))?
    {
        let p = e?.path();
        if p.is_file() {
            let to = out.join(p.file_name().unwrap_or_default());
            std::fs::copy(&p, &to)
                .with_context(|| format!("cannot copy {} to {}", p.display(), to.display()))?;
        }
    }
    let det = identify::detector_space::open_for(size_px)?;
    let pts = variant.with_file_name("variant-detected.pts");
    let r = crate::detect::detect_dataset(&det, &out, Some(&pts))?;
    eprintln!(
        "variant labelled by the detector: {} frames with a face, {} without",
        r.found,
        r.without_face.len()
    );
    facetwin_collect::pts_landmarks::attach(&out, &pts)?;
    std::fs::write(&done, b"").with_context(|| format!("cannot write {}", done.display()))?;
    Ok(out)
}

fn dataset(
    desc: &Description,
    out: &Path,
    samples: u64,
    seed: u64,
    size: u32,
    randomise: &RandomiseConfig,
    cache: &Path,
) -> Result<()> {
    let mut cfg = GenConfig::plain(size, 200);
    cfg.randomise = randomise.clone();
    let opts = RunOptions {
        out: out.to_path_buf(),
        workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
        resume: out.join("manifest.json").exists(),
        force: false,
        partition: (0, 1),
        rerun: None,
        cache_dir: cache.to_path_buf(),
    };
    facetwin_collect::generate::run(
        cfg,
        seed,
        samples,
        100,
        &ModelSource::Description(Box::new(desc.clone())),
        &opts,
    )?;
    Ok(())
}

/// Training pairs of a dataset by the landmark fit, the robot calibrated on its own neutral face.
fn pairs(dir: &Path, desc: &Description, cache: &Path) -> Result<Pairs> {
    Ok(as_pairs(&crate::fit::fit_targets(
        dir,
        &mut twin(desc, cache)?,
    )?))
}

/// The twin of a description, loaded from the model cache.
fn twin(desc: &Description, cache: &Path) -> Result<facetwin_sim::FaceSim> {
    let xml = facetwin_sim::materialise(desc, cache)?;
    Ok(facetwin_sim::FaceSim::load(&xml)?)
}

fn as_pairs(t: &crate::fit::FitTargets) -> Pairs {
    let f = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<f32>>();
    Pairs {
        index: t.rows.iter().map(|r| r.0).collect(),
        a: t.rows.iter().map(|r| f(&r.1)).collect(),
        e: t.rows.iter().map(|r| f(&r.2)).collect(),
    }
}

/// [`pairs`] of a detector-labelled dataset, as a real collection makes them: the robot's neutral
/// calibrated on its neutral frame through the same detector, with the exact 3D landmarks unless
/// `two_d_only` ([`crate::collected::fit_targets_as_collected`]).
fn pairs_as_collected(
    dir: &Path,
    desc: &Description,
    cache: &Path,
    size_px: u32,
    two_d_only: bool,
) -> Result<Pairs> {
    let det = identify::detector_space::open_for(size_px)?;
    Ok(as_pairs(&crate::collected::fit_targets_as_collected(
        dir,
        &mut twin(desc, cache)?,
        &det,
        !two_d_only,
    )?))
}

pub fn sim2real(s: &Settings, cache: &Path) -> Result<()> {
    let t_all = Instant::now();
    crate::error::ensure!(s.seeds >= 1, "--seeds must be at least 1");
    crate::error::ensure!(
        s.nominal_samples >= 50 && s.variant_samples >= 100,
        "sim2real needs at least 100 variant samples (a fifth are the test split) and 50 nominal ones"
    );
    let nominal = Description::embedded();
    let real = match &s.variant {
        Some(p) => Description::from_file(p)?,
        None => default_variant()?,
    };
    std::fs::create_dir_all(&s.out)
        .with_context(|| format!("cannot create {}", s.out.display()))?;
    let mut times: Vec<(String, f64)> = Vec::new();
    let mut lap = Instant::now();
    let mut tick = |what: &str, times: &mut Vec<(String, f64)>| {
        times.push((what.to_string(), lap.elapsed().as_secs_f64()));
        lap = Instant::now();
    };
    eprintln!("twin (nominal) dataset ...");
    dataset(
        &nominal,
        &s.out.join("nominal"),
        s.nominal_samples,
        s.seed,
        s.image_size_px,
        &RandomiseConfig::default(),
        cache,
    )?;
    eprintln!("variant (\"real\" robot) dataset ...");
    dataset(
        &real,
        &s.out.join("variant"),
        s.variant_samples,
        s.seed + 1,
        s.image_size_px,
        &s.variant_randomise,
        cache,
    )?;
    tick("generate nominal + variant", &mut times);
    let labelled = match s.landmarks {
        LandmarkSpace::Exact => s.out.join("variant"),
        LandmarkSpace::Detector => detector_labelled(&s.out.join("variant"), s.image_size_px)?,
    };
    let nom = pairs(&s.out.join("nominal"), &nominal, cache)?;
    let var = match s.landmarks {
        LandmarkSpace::Exact => pairs(&labelled, &real, cache)?,
        LandmarkSpace::Detector => {
            pairs_as_collected(&labelled, &real, cache, s.image_size_px, s.labels_2d_only)?
        }
    };
    let nom_train = nom.select(&nom.pool());
    let nom_test = nom.select(&nom.positions(Split::Test));
    let var_test = var.select(&var.positions(Split::Test));
    // The exact-landmark targets of the same test samples (the detector's labels only; with
    // exact labels they are the test targets themselves). They score, never train or select.
    let exact_test = match s.landmarks {
        LandmarkSpace::Exact => None,
        LandmarkSpace::Detector => {
            eprintln!("exact-landmark fits of the variant (scoring only) ...");
            let exact = pairs(&s.out.join("variant"), &real, cache)?;
            Some(
                exact
                    .select(&exact.positions(Split::Test))
                    .at_indices(&var_test.index),
            )
        }
    };
    // The detector-label targets of those samples, scored against their exact ones, and the
    // part of that which is one offset shared by every sample.
    let label_noise = exact_test.as_ref().map(|x| {
        let det = var_test.at_indices(&x.index);
        (
            arms::per_sample_se(&det.e, &x.e),
            arms::shared_offset_se(&det.e, &x.e),
        )
    });
    tick("landmark fits", &mut times);
    let pool = var.pool();
    let ks: Vec<usize> = s.ks.iter().copied().filter(|&k| k <= pool.len()).collect();
    let k_set = |k: usize| var.select(&pool[..k]);

    // Identification from the first identify_k training samples, held out: the variant's test split.
    eprintln!(
        "identify from {} variant samples ...",
        s.identify_k.min(pool.len())
    );
    let t_id = Instant::now();
    // In the detector's space, the labelled copy's 2D landmarks are the detector's (its 3D ones
    // stay the exact ones, for the mm error), and frames without a face are left out.
    let recorded = identify::simulate::read(&labelled)?;
    let antialias_samples = facetwin_collect::observation::Observation::of_dataset(
        &facetwin_recordings::Dataset::open(&s.out.join("variant"))?,
    )?
    .antialias_samples;
    let id_fit_idx: Vec<u64> = pool[..s.identify_k.min(pool.len())]
        .iter()
        .map(|&p| var.index[p])
        .collect();
    let test_idx: Vec<u64> = var_test.index.clone();
    let fit: Vec<_> = recorded
        .iter()
        .filter(|r| id_fit_idx.contains(&r.index))
        .cloned()
        .collect();
    let held: Vec<_> = recorded
        .iter()
        .filter(|r| test_idx.contains(&r.index))
        .cloned()
        .collect();
    let space = identify::params::Space::new(&nominal);
    let fitted_path = s.out.join("identified.toml");
    let id = identify::identify(
        &space,
        &fit,
        &held,
        &identify::Options {
            iterations: s.identify_iterations,
            workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
            checkpoint: Some(s.out.join("identified.toml.identify.json")),
            scratch: cache.join("identify-scratch"),
            quiet: false,
            landmarks: s.landmarks,
            antialias_samples,
        },
    )?;
    let id_secs = t_id.elapsed().as_secs_f64();
    std::fs::write(&fitted_path, id.fitted.to_toml()?)
        .with_context(|| format!("cannot write {}", fitted_path.display()))?;
    std::fs::write(
        s.out.join("identified.toml.report.md"),
        identify::report_md(&space, &id, id_secs),
    )?;
    tick("identify", &mut times);
    eprintln!("identified twin dataset ...");
    dataset(
        &id.fitted,
        &s.out.join("identified"),
        s.nominal_samples,
        s.seed,
        s.image_size_px,
        &RandomiseConfig::default(),
        cache,
    )?;
    let idt = pairs(&s.out.join("identified"), &id.fitted, cache)?;
    let idt_train = idt.select(&idt.pool());
    tick("generate + fit identified twin", &mut times);

    // Baselines: no training, no seed.
    let mut baselines_out: Vec<(&str, Vec<Cell>)> = Vec::new();
    for b in baselines::Baseline::ALL {
        let mut cells = Vec::with_capacity(ks.len());
        for &k in &ks {
            let train = if k == 0 { nom_train.clone() } else { k_set(k) };
            let mut c = Cell::default();
            arms::score(
                &mut c,
                |a| b.predict(&train, a),
                &var_test,
                exact_test.as_ref(),
            )?;
            cells.push(c);
        }
        baselines_out.push((b.name(), cells));
    }

    // Arms.
    let mut floor = Cell::default();
    let mut id_floor = Cell::default();
    let idt_test = idt.select(&idt.positions(Split::Test));
    let mut arms_out: Vec<(&str, Vec<Cell>)> = vec![
        ("pretrained + fine-tuned", vec![Cell::default(); ks.len()]),
        ("variant alone", vec![Cell::default(); ks.len()]),
        (
            "identified twin + fine-tuned",
            vec![Cell::default(); ks.len()],
        ),
    ];
    let runs = s.seeds as usize * (2 + ks.iter().filter(|&&k| k > 0).count() * 8);
    let bar = indicatif::ProgressBar::new(runs as u64);
    bar.set_message("training");
    for seed in s.seed..s.seed + s.seeds {
        let pre = arms::pretrain(&nom_train, seed)?;
        bar.inc(1);
        let pre_id = arms::pretrain(&idt_train, seed)?;
        bar.inc(1);
        arms::score_model(&mut floor, &pre, &nom_test, None)?;
        arms::score_model(&mut id_floor, &pre_id, &idt_test, None)?;
        for (ki, &k) in ks.iter().enumerate() {
            if k == 0 {
                for (arm, m) in [(0usize, &pre), (2, &pre_id)] {
                    let c = &mut arms_out[arm].1[ki];
                    arms::score_model(c, m, &var_test, exact_test.as_ref())?;
                    c.chosen_lr.push(0.0);
                    c.val_mse.push(f64::NAN);
                }
                continue;
            }
            let kp = k_set(k);
            for (arm, init, grid) in [
                (0usize, Some(&pre), &arms::FINETUNE_GRID[..]),
                (1, None, &arms::SCRATCH_GRID[..]),
                (2, Some(&pre_id), &arms::FINETUNE_GRID[..]),
            ] {
                let ch = arms::train_selected(&kp, init, grid, seed)?;
                bar.inc(grid.len() as u64);
                let c = &mut arms_out[arm].1[ki];
                arms::score_model(c, &ch.model, &var_test, exact_test.as_ref())?;
                c.chosen_lr.push(ch.lr);
                c.val_mse.push(ch.val_mse);
            }
        }
    }
    bar.finish_and_clear();
    tick("training (all arms and seeds)", &mut times);
    let total = t_all.elapsed().as_secs_f64();
    let r = report::Report {
        variant_name: s
            .variant
            .as_ref()
            .map_or("mjcf/variants/pengrui_real.toml".into(), |p| {
                p.display().to_string()
            }),
        landmarks: s.landmarks,
        labels_2d_only: s.labels_2d_only,
        variant_look: s
            .variant_randomise
            .kinds()
            .into_iter()
            .map(String::from)
            .collect(),
        nominal_train: nom_train.len(),
        nominal_test: nom_test.len(),
        variant_test: var_test.len(),
        ks: ks.clone(),
        seeds: s.seeds,
        floor,
        id_floor,
        arms: arms_out,
        baselines: baselines_out,
        exact_test: exact_test.as_ref().map(Pairs::len),
        label_noise,
        id: &id,
        space: &space,
        truth: &real,
    };
    let md = r.markdown();
    std::fs::write(s.out.join("sim2real.md"), &md).context("cannot write sim2real.md")?;
    std::fs::write(
        s.out.join("sim2real.json"),
        serde_json::to_string_pretty(&r.json()?)?,
    )
    .context("cannot write sim2real.json")?;
    crate::plot::save_png(&r.plot()?, &s.out.join("sim2real.png"))?;
    let timing = serde_json::json!({
        "total_secs": total,
        "identify_secs": id_secs,
        "stages": times.iter().map(|(k, v)| serde_json::json!({"stage": k, "secs": v})).collect::<Vec<_>>(),
    });
    std::fs::write(
        s.out.join("timings.json"),
        serde_json::to_string_pretty(&timing)?,
    )?;
    print!("{md}");
    println!("wall time: {total:.0} s in all, identify {id_secs:.0} s");
    for (k, v) in &times {
        println!("  {k}: {v:.0} s");
    }
    println!(
        "wrote {}, sim2real.json, sim2real.png, identified.toml (+ report), timings.json",
        s.out.join("sim2real.md").display()
    );
    Ok(())
}
