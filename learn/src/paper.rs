//! `facetwin experiment paper --out DIR`: the paper's tables and pictures, reproduced by one
//! command on the embedded twin.
//!
//! Stages, each in a folder of `DIR` and skipped when its `.done` marker is there (a killed run
//! resumes where it stopped; delete a stage's folder to redo it):
//!
//! 1. `dataset/`: `generate` on the default face (the same renderer settings as every other
//!    image of the run: no anti-aliasing), commands drawn with 1 to `robot_max_active` of the 23
//!    facial actuators active (`--strategy sparse`; the others at neutral): from one-muscle faces
//!    near neutral, where human expressions lie, to the all-actuator faces of a uniform draw.
//!    Trained on uniform draws only, ETM-INV extrapolated to the neutral corner of the command
//!    box and read the neutral command as AU12 0.09 and AU5 0.06; its error on the imitations'
//!    commands was 0.0007 per component against 0.0002 trained on these draws (validation
//!    prototypes, with the EDM checked in before this change);
//! 2. `etm_inv/`, `etm/`, `table3/`: Table III with `e` from the landmark fit (λ swept and chosen
//!    on validation, the λ = 0 ablation, RI, RI-10, RG+ETM, NN, mean, zeros, closed loop with
//!    bootstrap intervals);
//! 3. `faces/`, `robot_faces/`, `prototypes/`, `prototypes_cal/`, `faces_etm/`,
//!    `prototypes_val/`: the face sets. Synthetic human faces and the twin dataset's
//!    train-split frames (labelled by the landmark fit, the robot's morphology held; validation
//!    frames validate, test frames are never read) train the EDM; the prototypes (morphologies
//!    no model saw, another seed) test; neutral faces of a third seed calibrate the EDM's reading
//!    of a neutral human; 2,000 faces of a fourth train the ETM's unpaired `L_rec`; the
//!    validation prototypes (`validation_morphologies` morphologies of a fifth) choose. The
//!    robot's frames are the domain adaptation: trained on humans alone, the EDM read the twin's
//!    expressions so weakly that the ETM learned to make one face for every input;
//! 4. per seed of `edm_seeds`, in `edm_seed-<s>/`: `edm/` (the EDM, calibrated), `etm_inv_edm/`
//!    (ETM-INV on `e` as that EDM reads the robot's images: the paper's pipeline, one EDM for
//!    human and robot), `etm_edm/` (the ETM on the robot's pairs) and `etm_edm_human/` (one that
//!    also learns `L_rec` on the EDM's readings of the `faces_etm/` humans, unpaired: no
//!    command), each at every swept λ; `etm_choice/`: `eval imitation` on the validation
//!    prototypes chooses among them by accuracy; `refine_choice/`: the number of refinement steps
//!    of the chosen ETM's commands through its ETM-INV ([`facetwin_models::refine`]) and the
//!    expression gain (the ETM asked for `g · e`, [`crate::transfer`]), chosen the same way
//!    among `refine_steps` × `expression_gains` ([`crate::mapping_choice`]). Retrained EDMs read the twin differently enough
//!    to move the imitation by 30 points (`docs/rerun_2026-12-15/`), so the seeds' ensemble
//!    (`edm_ensemble/edm/ensemble.json`: the mean of their readings,
//!    [`facetwin_models::edm_ensemble`]) gets the same downstream stages, and `edm_choice/` then
//!    chooses the EDM (a seed or the ensemble) whose pipeline imitates best on the validation
//!    prototypes;
//! 5. with the chosen seed's models: `representations/` (Tables I and II, the t-SNE),
//!    `table3_edm/` (Table III with the EDM's `e`), `imitate/` (the twin imitating the seven
//!    prototype expressions of one unseen human face), `eval_imitation/` (the same on every
//!    prototype face, measured: `eval imitation`) and `default_models/` (what `models/default/`
//!    holds, with the chosen refinement and gain in `etm/refine.json`); `retrainings/`: every
//!    seed's own pipeline (its EDM, ETM-INV and ETM, all trained from that seed, and its choices)
//!    on the test prototypes, judged by its EDM and by the FER judge, with the spread across
//!    seeds ([`crate::retrainings`]; reported only, chosen by nothing);
//! 6. the face judged from outside, by instruments nothing above trained on or chose with
//!    (`facetwin-instruments`): `eval_perceived/` (each facial actuator as dlib's landmark detector
//!    sees it) and `eval_expressions/` (the presets and `expression_sweep` random commands as the
//!    FER-2013 classifier reads them).
//!
//! `DIR/docs/` then holds the files `docs/` of the repository holds, under the same names, and
//! `DIR/run.json` the configuration, every seed, the commit, the command line and the time of
//! each stage. Apart from `run.json` (timings) the outputs depend on the configuration alone.
//! Splits are the project's one split by sample index (`facetwin_models::split`): nothing trains
//! on a test sample, the EDM included.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::{Context, Result, bail};
use facetwin_mjcf::Description;
use facetwin_models::artefacts::{EtmFolder, EtmInvFolder, ModelConfig};
use serde::Serialize;

use crate::mapping_choice::{
    MappingChoice, best_by_validation, choose_mapping, read_mapping_choice, validation_score,
    write_choice,
};
use crate::transfer::MappingOverride;
use facetwin_collect::generate::randomise::RandomiseConfig;
use facetwin_collect::generate::{GenConfig, ModelSource, RunOptions};

/// Sizes of one reproduction.
#[derive(Clone, Debug, Serialize)]
pub struct PaperConfig {
    /// Twin samples for ETM-INV / ETM (Table III).
    pub robot_samples: u64,
    /// Image size of the twin's dataset (pixels).
    pub robot_size_px: u32,
    /// Closed-loop test samples per method.
    pub closed_loop: usize,
    /// Synthetic human faces for the EDM.
    pub faces: usize,
    pub faces_size_px: u32,
    /// Morphologies of the prototype set (7 expressions each).
    pub prototype_morphologies: usize,
    pub edm_epochs: usize,
    pub edm_width: usize,
    pub edm_size_px: usize,
    pub edm_supervised: f64,
    /// Train the EDM on the twin dataset's train-split frames too, labelled by the landmark fit
    /// (`faces from-dataset --fit-truth`), so that it reads the robot's face in the same
    /// representation as the humans' (domain adaptation; see the module docs).
    pub edm_robot_frames: bool,
    pub edm_lr: f64,
    pub etm_hidden: Vec<usize>,
    pub etm_epochs: usize,
    /// Human faces whose EDM readings train the (EDM-target) ETM's unpaired L_rec (0 = none).
    pub etm_human_faces: usize,
    /// Seed of those faces (differs from `seed` and `prototype_seed`).
    pub etm_faces_seed: u64,
    /// Morphologies of the validation prototypes that choose between the ETMs.
    pub validation_morphologies: usize,
    /// Their seed (differs from every other face set's).
    pub validation_prototype_seed: u64,
    pub lambdas: Vec<f64>,
    pub seed: u64,
    /// Seed of the prototype faces (their morphologies differ from the EDM's training faces').
    pub prototype_seed: u64,
    /// Morphologies whose neutral faces calibrate the EDM's reading of a neutral human face
    /// (`edm_calibrate`), and their seed (differs from every other face set's).
    pub calibration_morphologies: usize,
    pub calibration_prototype_seed: u64,
    /// Seeds of the EDMs trained, one pipeline each; the validation prototypes choose one.
    pub edm_seeds: Vec<u64>,
    /// Offer the seeds' ensemble (the mean of their readings, `edm_ensemble/`) as one more
    /// candidate EDM, with its own downstream pipeline (needs two seeds or more).
    pub edm_ensemble: bool,
    /// The twin dataset's commands: 1 to this many of the facial actuators active (sparse).
    pub robot_max_active: usize,
    /// Refinement step counts to choose from on the validation prototypes (0 = the ETM alone).
    pub refine_steps: Vec<usize>,
    /// Expression gains to choose from with them (1 = the reading as it is; `crate::transfer`).
    pub expression_gains: Vec<f64>,
    /// Random commands of `eval expressions`' sweep (the judge from outside; it chooses nothing).
    pub expression_sweep: usize,
}

impl PaperConfig {
    /// The configuration of the committed `docs/`.
    pub fn full() -> Self {
        Self {
            robot_samples: 5000,
            robot_size_px: 128,
            closed_loop: 200,
            faces: 16000,
            faces_size_px: 96,
            prototype_morphologies: 20,
            edm_epochs: 4,
            edm_width: 16,
            edm_size_px: 96,
            edm_supervised: 3.0,
            edm_robot_frames: true,
            edm_lr: 1e-3,
            etm_hidden: vec![256, 256],
            etm_epochs: 200,
            etm_human_faces: 2000,
            etm_faces_seed: 1,
            validation_morphologies: 20,
            validation_prototype_seed: 78,
            lambdas: vec![0.0, 0.1, 1.0, 10.0],
            seed: 0,
            prototype_seed: 77,
            calibration_morphologies: 30,
            calibration_prototype_seed: 3,
            edm_seeds: vec![0, 1, 2],
            edm_ensemble: true,
            robot_max_active: facetwin_mjcf::FACIAL_COUNT,
            refine_steps: vec![0, 25, 100],
            expression_gains: vec![1.0, 1.5, 2.0],
            expression_sweep: 500,
        }
    }
    /// A minute-long run that exercises every stage (the test's).
    pub fn tiny() -> Self {
        Self {
            robot_samples: 80,
            robot_size_px: 48,
            closed_loop: 6,
            faces: 60,
            faces_size_px: 48,
            prototype_morphologies: 2,
            edm_epochs: 1,
            edm_width: 8,
            edm_size_px: 32,
            etm_hidden: vec![16],
            etm_epochs: 3,
            etm_human_faces: 40,
            validation_morphologies: 2,
            calibration_morphologies: 2,
            lambdas: vec![0.0, 1.0],
            refine_steps: vec![0, 5],
            expression_gains: vec![1.0, 2.0],
            edm_seeds: vec![0, 1],
            expression_sweep: 2,
            ..Self::full()
        }
    }
}

/// Runs `eval imitation` on the validation prototypes for every candidate ETM (without the NN
/// baseline, which chooses nothing) and writes `choice.json`: each candidate's accuracy and
/// expression error, and the one with the highest accuracy (ties: the lower error against the
/// human's reading; then the first).
fn choose_etm(
    candidates: &[(String, PathBuf)],
    protos_val: &Path,
    edm: &Path,
    dir: &Path,
    twin: &mut facetwin_sim::FaceSim,
) -> Result<()> {
    let mut scored = Vec::new();
    for (name, etm) in candidates {
        // Each candidate as it is, unrefined: the refinement and the gain are chosen after it.
        let mapping = MappingOverride {
            refine_steps: Some(0),
            expression_gain: Some(1.0),
        };
        let v = validation_score(protos_val, edm, etm, mapping, twin, &dir.join(name))?;
        scored.push((
            name.to_string(),
            v.accuracy,
            v.expression_mse_vs_human_reading,
        ));
    }
    let best = best_by_validation(scored.iter().map(|s| (s.1, s.2)))
        .map(|i| scored[i].0.clone())
        .context("no candidate ETM")?;
    let json = serde_json::json!({
        "chosen": best,
        "criterion": "imitation accuracy on the validation prototypes (ties: lower e error vs the human's reading)",
        "validation": scored.iter().map(|(n, a, e)| serde_json::json!({"etm": n, "accuracy": a, "expression_mse_vs_human_reading": e})).collect::<Vec<_>>(),
    });
    write_choice(dir, &json)?;
    eprintln!("[paper] ETM chosen on validation: {best} ({scored:?})");
    Ok(())
}

/// One EDM's pipeline (a seed's, or the seeds' ensemble), with its choices and its validation
/// figures.
struct Pipeline {
    /// `seed 1`, `ensemble of seeds 0, 1, 2`.
    label: String,
    /// The seed of a single EDM (`None`: the ensemble).
    seed: Option<u64>,
    base: PathBuf,
    edm: PathBuf,
    inv_e: PathBuf,
    etm_e: PathBuf,
    etm_name: String,
    /// Its refinement steps and gain, with the validation accuracy and error they scored (the
    /// pipeline's figures: every choice before them was made at steps 0, gain 1).
    mapping: MappingChoice,
}

/// What every EDM's downstream stages share.
struct Downstream<'a> {
    cfg: &'a PaperConfig,
    ds: &'a Path,
    faces_etm: &'a Path,
    protos_val: &'a Path,
    protos_cal: &'a Path,
    etm_args: &'a crate::etm::EtmArgs,
    xml: &'a Path,
}

impl Downstream<'_> {
    /// The stages after the EDM in `base/edm` (trained, or an ensemble's `ensemble.json`):
    /// its calibration, `etm_inv_edm/`, `etm_edm/`, `etm_edm_human/`, `etm_choice/` and
    /// `refine_choice/` (module docs), timed as `<stage>_<tag>`.
    fn pipeline(
        &self,
        label: &str,
        tag: &str,
        seed: Option<u64>,
        base: PathBuf,
        timed: &mut dyn FnMut(&str, Option<f64>),
    ) -> Result<Pipeline> {
        let (cfg, ds) = (self.cfg, self.ds);
        // A seed's pipeline is retrained whole from that seed: its ETM-INV and ETM too, so the
        // spread across seeds (`retrainings/`) is that of full retrainings. The ensemble's use
        // the run's seed.
        let etm_args = &crate::etm::EtmArgs {
            seed: seed.unwrap_or(cfg.seed),
            ..self.etm_args.clone()
        };
        let twin = || facetwin_sim::FaceSim::load(self.xml).map_err(crate::error::LearnError::from);
        let tag = |name: &str| format!("{name}_{tag}");
        let edm = base.join("edm");
        crate::edm_calibrate::calibrate(&edm, self.protos_cal)?;
        let (inv_e, etm_paired) = (base.join("etm_inv_edm"), base.join("etm_edm"));
        timed(
            &tag("etm_inv_edm"),
            stage(&inv_e, &format!("ETM-INV (EDM target, {label})"), |dir| {
                crate::etm::train_inv(ds, "edm", Some(&edm), None, dir, etm_args, &mut twin()?)
            })?,
        );
        timed(
            &tag("etm_edm"),
            stage(&etm_paired, &format!("ETM (EDM target, {label})"), |dir| {
                crate::etm::train_etm(&inv_e, dir, etm_args, None)
            })?,
        );
        // The ETM with the humans' readings as unpaired L_rec rows.
        let mut etms = vec![("paired", etm_paired.clone())];
        if cfg.etm_human_faces > 0 {
            let etm_human = base.join("etm_edm_human");
            timed(
                &tag("etm_edm_human"),
                stage(
                    &etm_human,
                    &format!("ETM (EDM target) + humans' readings, {label}"),
                    |dir| crate::etm::train_etm(&inv_e, dir, etm_args, Some(self.faces_etm)),
                )?,
            );
            etms.push(("humans", etm_human));
        }
        // Both ETMs at every swept λ: the λ, too, is chosen by the imitation accuracy on the
        // validation prototypes (the sweep's own criterion, the robot's validation command MSE,
        // does not measure imitation).
        let candidates: Vec<(String, PathBuf)> = etms
            .iter()
            .flat_map(|(name, dir)| {
                cfg.lambdas.iter().map(move |l| {
                    let sub = facetwin_models::artefacts::etm_folder::lambda_dir(*l);
                    (format!("{name}/{sub}"), dir.join(sub))
                })
            })
            .collect();
        let choice = base.join("etm_choice");
        timed(
            &tag("etm_choice"),
            stage(&choice, "ETM chosen on validation prototypes", |dir| {
                choose_etm(&candidates, self.protos_val, &edm, dir, &mut twin()?)
            })?,
        );
        let chosen = read_choice(&choice)?;
        let etm_dir = candidates
            .iter()
            .find(|(name, _)| *name == chosen)
            .map(|(_, dir)| dir.clone())
            .with_context(|| format!("etm_choice chose `{chosen}`, which is not a candidate"))?;
        let refine_choice = base.join("refine_choice");
        timed(
            &tag("refine_choice"),
            stage(
                &refine_choice,
                "refinement steps and expression gain chosen on validation prototypes",
                |dir| {
                    let c = choose_mapping(
                        &cfg.refine_steps,
                        &cfg.expression_gains,
                        &etm_dir,
                        self.protos_val,
                        &edm,
                        dir,
                        &mut twin()?,
                    )?;
                    eprintln!(
                        "[paper] mapping chosen on validation ({label}): {} steps, gain {} ({:.1} %)",
                        c.steps,
                        c.expression_gain,
                        100.0 * c.accuracy
                    );
                    Ok(())
                },
            )?,
        );
        let mapping = read_mapping_choice(&refine_choice)?;
        Ok(Pipeline {
            label: label.to_string(),
            seed,
            base,
            edm,
            inv_e,
            etm_e: etm_dir,
            etm_name: chosen,
            mapping,
        })
    }
}

/// The pipeline with the highest validation accuracy (ties: the lower error, then the first:
/// seeds before the ensemble), recorded in `dir/choice.json` with every candidate's figures.
fn choose_edm<'a>(pipelines: &'a [Pipeline], dir: &Path) -> Result<&'a Pipeline> {
    let best = best_by_validation(
        pipelines
            .iter()
            .map(|p| (p.mapping.accuracy, p.mapping.error)),
    )
    .map(|i| &pipelines[i])
    .context("no EDM seed to choose from (edm_seeds is empty)")?;
    let folder = |p: &Pipeline| p.base.file_name().map(|n| n.to_string_lossy().into_owned());
    let json = serde_json::json!({
        "chosen": folder(best),
        "chosen_seed": best.seed,
        "criterion": "imitation accuracy on the validation prototypes of each EDM's chosen ETM and refinement (ties: lower e error vs the human's reading, then the first: seeds before the ensemble)",
        "validation": pipelines.iter().map(|p| serde_json::json!({
            "edm": p.label,
            "seed": p.seed,
            "folder": folder(p),
            "etm": p.etm_name,
            "refine_steps": p.mapping.steps,
            "expression_gain": p.mapping.expression_gain,
            "accuracy": p.mapping.accuracy,
            "expression_mse_vs_human_reading": p.mapping.error,
        })).collect::<Vec<_>>(),
    });
    write_choice(dir, &json)?;
    eprintln!(
        "[paper] EDM chosen on validation: {} ({:.1} %)",
        best.label,
        100.0 * best.mapping.accuracy
    );
    Ok(best)
}

/// What [`read_choice`] takes from a `choice.json` of [`choose_etm`] or [`choose_edm`].
#[derive(serde::Deserialize)]
struct Chosen {
    /// `null` when the chosen EDM's folder has no name.
    chosen: Option<String>,
}

fn read_choice(dir: &Path) -> Result<String> {
    let path = dir.join("choice.json");
    let v: Chosen = serde_json::from_str(
        &std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?,
    )
    .with_context(|| format!("{}: not a choice", path.display()))?;
    v.chosen
        .with_context(|| format!("{}: no `chosen`", path.display()))
}

/// What `run.json` records.
#[derive(Serialize)]
struct RunRecord<'a> {
    config: &'a PaperConfig,
    commit: String,
    command_line: Vec<String>,
    /// Seconds per stage (a resumed run keeps the times of the stages it skipped).
    stages: Vec<(String, f64)>,
    /// The sum of the stages: the run's time on this machine had it not been interrupted.
    total_secs: f64,
}

/// Runs `f` unless `dir/.done` exists, then writes the marker; returns the seconds it took
/// (`None`: skipped).
fn stage(dir: &Path, name: &str, f: impl FnOnce(&Path) -> Result<()>) -> Result<Option<f64>> {
    let marker = dir.join(".done");
    if marker.exists() {
        eprintln!("[paper] {name}: done before, skipped ({})", dir.display());
        return Ok(None);
    }
    eprintln!("[paper] {name} ...");
    let t0 = Instant::now();
    // A stage interrupted before its marker starts again from an empty folder.
    if dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("cannot clear {}", dir.display()))?;
    }
    f(dir).with_context(|| format!("stage {name}"))?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::write(&marker, b"").with_context(|| format!("cannot write {}", marker.display()))?;
    let secs = t0.elapsed().as_secs_f64();
    eprintln!("[paper] {name}: {secs:.0} s");
    Ok(Some(secs))
}

/// The commit of the source checkout this binary belongs to, with `-dirty` when tracked files differ
/// from it (`unknown` outside a git checkout or without git).
fn commit() -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(["-C", env!("CARGO_MANIFEST_DIR")])
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(head) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{head}-dirty") } else { head }
        }
        None => "unknown".into(),
    }
}

fn copy(from: &Path, to: &Path) -> Result<()> {
    std::fs::copy(from, to)
        .with_context(|| format!("cannot copy {} to {}", from.display(), to.display()))?;
    Ok(())
}

/// The first morphology's seven prototype images of a faces folder, as PNG files in `dir`.
fn prototype_pngs(faces: &Path, dir: &Path) -> Result<Vec<PathBuf>> {
    let path = faces.join("faces.safetensors");
    let (header, start) = facetwin_recordings::export::read_safetensors_header(&path)?;
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let pngs = crate::edm::face_pngs(&bytes, &header, start)?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut out = Vec::new();
    for (k, (name, _, _)) in crate::faces::PROTOTYPES.iter().enumerate() {
        let Some(png) = pngs.get(k) else {
            bail!("{}: fewer than 7 prototype images", path.display());
        };
        let p = dir.join(format!("{k}_{name}.png"));
        std::fs::write(&p, png).with_context(|| format!("cannot write {}", p.display()))?;
        out.push(p);
    }
    Ok(out)
}

/// The models `imitate` uses by default (`models/default/` in the repository): the EDM (an
/// ensemble with its members copied inside), the
/// ETM-INV trained on its reading of the twin's images, and the ETM of the λ chosen on
/// validation, with the folders they name made relative, and the hash of the twin they were
/// trained on (`twin.json`; a test fails when the embedded twin changes and they are stale).
fn write_default_models(
    edm: &Path,
    inv: &Path,
    etm: &Path,
    out: &Path,
    desc: &Description,
) -> Result<()> {
    if out.exists() {
        std::fs::remove_dir_all(out).with_context(|| format!("cannot clear {}", out.display()))?;
    }
    let (d_edm, d_inv, d_etm) = (out.join("edm"), out.join("etm_inv"), out.join("etm"));
    for d in [&d_edm, &d_inv, &d_etm] {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    // A single EDM's files, or an ensemble's members, each in `member-<k>/`.
    let members = facetwin_models::edm_ensemble::member_dirs(edm)?;
    if edm
        .join(facetwin_models::edm_ensemble::ENSEMBLE_FILE)
        .exists()
    {
        let mut copied = Vec::new();
        for (k, m) in members.iter().enumerate() {
            let d = d_edm.join(format!("member-{k}"));
            std::fs::create_dir_all(&d)
                .with_context(|| format!("cannot create {}", d.display()))?;
            copy(&m.join("edm.safetensors"), &d.join("edm.safetensors"))?;
            copy(&m.join("config.json"), &d.join("config.json"))?;
            copied.push(d);
        }
        facetwin_models::edm_ensemble::write_ensemble(&d_edm, &copied)?;
    } else {
        copy(&edm.join("edm.safetensors"), &d_edm.join("edm.safetensors"))?;
        copy(&edm.join("config.json"), &d_edm.join("config.json"))?;
    }
    let neutral = edm.join(crate::human_neutral::FILE);
    if neutral.exists() {
        copy(&neutral, &d_edm.join(crate::human_neutral::FILE))?;
    }
    copy(
        &inv.join("model.safetensors"),
        &d_inv.join("model.safetensors"),
    )?;
    copy(
        &etm.join("model.safetensors"),
        &d_etm.join("model.safetensors"),
    )?;
    let rewrite = |from: &Path, to: &Path, edits: &[(&str, serde_json::Value)]| -> Result<()> {
        let mut v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(from)
                .with_context(|| format!("cannot read {}", from.display()))?,
        )?;
        for (k, x) in edits {
            v[*k] = x.clone();
        }
        std::fs::write(to, serde_json::to_string_pretty(&v)?)
            .with_context(|| format!("cannot write {}", to.display()))
    };
    let mut inv_config = EtmInvFolder::read(inv)?.config;
    inv_config.edm = Some("../edm".into());
    inv_config.write_config(&d_inv)?;
    rewrite(
        &inv.join("targets.json"),
        &d_inv.join("targets.json"),
        &[("dataset", "dataset".into())],
    )?;
    let mut etm_config = EtmFolder::read(etm)?.config;
    etm_config.inv = "../etm_inv".into();
    etm_config.write_config(&d_etm)?;
    let hash = facetwin_mjcf::generate(desc)?.model_hash;
    std::fs::write(
        out.join("twin.json"),
        serde_json::to_string_pretty(&serde_json::json!({ "model_hash": hash }))?,
    )
    .context("cannot write twin.json")
}

pub fn run(out: &Path, cfg: &PaperConfig, cache: &Path) -> Result<()> {
    // The checkout as this invocation starts, when it matches the binary just built; read at the
    // end it would name whatever was committed while the run went on.
    let started_at_commit = commit();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let desc = Description::embedded();
    let xml = facetwin_sim::materialise(&desc, cache)?;
    let etm_args = crate::etm::EtmArgs {
        hidden: cfg.etm_hidden.clone(),
        lambdas: cfg.lambdas.clone(),
        epochs: cfg.etm_epochs,
        patience: 15,
        seed: cfg.seed,
        learning_rate: None,
    };
    // A resumed run keeps the times its finished stages took before (a stage resumed then too
    // has none: `null`, which must not lose the others').
    let before: Vec<(String, f64)> = std::fs::read_to_string(out.join("run.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| {
            serde_json::from_value::<Vec<(String, Option<f64>)>>(v["stages"].clone()).ok()
        })
        .unwrap_or_default()
        .into_iter()
        .filter_map(|(name, secs)| secs.map(|s| (name, s)))
        .collect();
    let mut stages = Vec::new();
    let mut timed = |name: &str, secs: Option<f64>| {
        let secs = secs.unwrap_or_else(|| {
            before
                .iter()
                .find(|(n, _)| n == name)
                .map_or(f64::NAN, |(_, s)| *s)
        });
        stages.push((name.to_string(), secs));
    };

    let ds = out.join("dataset");
    timed(
        "dataset",
        stage(&ds, "dataset", |dir| {
            let mut gen_cfg = GenConfig::plain(
                cfg.robot_size_px,
                facetwin_sim::SettleOptions::default().max_steps,
            );
            gen_cfg.sampler.strategy = facetwin_collect::generate::sampler::Strategy::Sparse;
            gen_cfg.sampler.sparse_max_active = cfg.robot_max_active;
            let opts = RunOptions {
                out: dir.to_path_buf(),
                workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
                resume: false,
                force: false,
                partition: (0, 1),
                rerun: None,
                cache_dir: cache.to_path_buf(),
            };
            facetwin_collect::generate::run(
                gen_cfg,
                cfg.seed,
                cfg.robot_samples,
                500,
                &ModelSource::Description(Box::new(desc.clone())),
                &opts,
            )?;
            Ok(())
        })?,
    );
    let (inv, etm, t3) = (out.join("etm_inv"), out.join("etm"), out.join("table3"));
    let twin = || facetwin_sim::FaceSim::load(&xml).map_err(crate::error::LearnError::from);
    timed(
        "etm_inv",
        stage(&inv, "ETM-INV (fit target)", |dir| {
            crate::etm::train_inv(&ds, "fit", None, None, dir, &etm_args, &mut twin()?)
        })?,
    );
    timed(
        "etm",
        stage(&etm, "ETM (λ sweep)", |dir| {
            crate::etm::train_etm(&inv, dir, &etm_args, None)
        })?,
    );
    timed(
        "table3",
        stage(&t3, "Table III (fit target)", |dir| {
            crate::table3::eval(&inv, &etm, dir, &etm_args, &mut twin()?, cfg.closed_loop)
        })?,
    );

    let (faces, protos, reps) = (
        out.join("faces"),
        out.join("prototypes"),
        out.join("representations"),
    );
    let none = RandomiseConfig::default();
    // A face set of the run's size and renderer: `samples` random faces, or the prototypes of
    // `prototypes` morphologies, from `seed`.
    let face_set = |samples: usize, prototypes: Option<usize>, seed: u64| {
        let (xml, none) = (&xml, &none);
        move |dir: &Path| {
            crate::faces::generate(
                xml,
                dir,
                &crate::faces::FacesOptions {
                    samples,
                    prototypes,
                    seed,
                    size: cfg.faces_size_px,
                    randomise: none,
                    expression_detail: true,
                },
            )
        }
    };
    timed(
        "faces",
        stage(
            &faces,
            "synthetic human faces",
            face_set(cfg.faces, None, cfg.seed),
        )?,
    );
    let robot_faces = out.join("robot_faces");
    let mut edm_sets = vec![faces.clone()];
    if cfg.edm_robot_frames {
        timed(
            "robot_faces",
            stage(
                &robot_faces,
                "the twin's frames, labelled by the fit",
                |dir| crate::import::from_dataset(&ds, dir, cfg.faces_size_px, Some(&mut twin()?)),
            )?,
        );
        edm_sets.push(robot_faces.clone());
    }
    timed(
        "prototypes",
        stage(
            &protos,
            "prototype faces",
            face_set(0, Some(cfg.prototype_morphologies), cfg.prototype_seed),
        )?,
    );
    // Human faces are read relative to the EDM's reading of neutral human faces (`edm_calibrate`,
    // chosen on the validation prototypes; Tables I-II read the EDM raw). Deterministic and a
    // second or two, so it is redone on every run, also after a resumed EDM stage.
    let protos_cal = out.join("prototypes_cal");
    timed(
        "prototypes_cal",
        stage(
            &protos_cal,
            "neutral faces calibrating the EDM",
            face_set(
                0,
                Some(cfg.calibration_morphologies),
                cfg.calibration_prototype_seed,
            ),
        )?,
    );
    // Human faces for the ETM's unpaired L_rec: another seed than the EDM's faces and the
    // prototypes, so neither the EDM nor any evaluation has seen them.
    let faces_etm = out.join("faces_etm");
    if cfg.etm_human_faces > 0 {
        timed(
            "faces_etm",
            stage(
                &faces_etm,
                "human faces for the ETM",
                face_set(cfg.etm_human_faces, None, cfg.etm_faces_seed),
            )?,
        );
    }
    // Validation prototypes (other morphologies than the test prototypes'): they choose the ETM,
    // its λ, the refinement and the EDM by imitation accuracy; the test prototypes only report.
    let protos_val = out.join("prototypes_val");
    timed(
        "prototypes_val",
        stage(
            &protos_val,
            "validation prototype faces",
            face_set(
                0,
                Some(cfg.validation_morphologies),
                cfg.validation_prototype_seed,
            ),
        )?,
    );
    // One EDM per seed, each with its own ETM-INV, ETMs and choices (`edm_seed-<s>/`): retrained
    // EDMs read the twin differently enough to move the imitation by 30 points, so the EDM, too,
    // is chosen on the validation prototypes; the seeds' mean (`edm_ensemble/`) is one more
    // candidate.
    let shared = Downstream {
        cfg,
        ds: &ds,
        faces_etm: &faces_etm,
        protos_val: &protos_val,
        protos_cal: &protos_cal,
        etm_args: &etm_args,
        xml: &xml,
    };
    let mut pipelines = Vec::new();
    for &seed in &cfg.edm_seeds {
        let base = out.join(format!("edm_seed-{seed}"));
        let edm = base.join("edm");
        timed(
            &format!("edm_seed-{seed}"),
            stage(&edm, &format!("EDM (seed {seed})"), |dir| {
                crate::edm::train(
                    &edm_sets,
                    dir,
                    &crate::edm::TrainArgs {
                        depth: 18,
                        width: cfg.edm_width,
                        size: cfg.edm_size_px,
                        epochs: cfg.edm_epochs,
                        batch: 32,
                        lr: cfg.edm_lr,
                        seed,
                        supervised: cfg.edm_supervised,
                        resume: false,
                        force: true,
                    },
                )
            })?,
        );
        pipelines.push(shared.pipeline(
            &format!("seed {seed}"),
            &format!("seed-{seed}"),
            Some(seed),
            base,
            &mut timed,
        )?);
    }
    if cfg.edm_ensemble && cfg.edm_seeds.len() > 1 {
        let base = out.join("edm_ensemble");
        let members: Vec<PathBuf> = cfg
            .edm_seeds
            .iter()
            .map(|s| out.join(format!("edm_seed-{s}")).join("edm"))
            .collect();
        // Rewritten on every run (a file, instantly): the members' folders are the stages.
        facetwin_models::edm_ensemble::write_ensemble(&base.join("edm"), &members)?;
        let seeds: Vec<String> = cfg.edm_seeds.iter().map(u64::to_string).collect();
        pipelines.push(shared.pipeline(
            &format!("ensemble of seeds {}", seeds.join(", ")),
            "ensemble",
            None,
            base,
            &mut timed,
        )?);
    }
    let best = choose_edm(&pipelines, &out.join("edm_choice"))?;
    let (edm, inv_e, etm_e) = (best.edm.clone(), best.inv_e.clone(), best.etm_e.clone());
    let mapping = MappingOverride {
        refine_steps: Some(best.mapping.steps),
        expression_gain: Some(best.mapping.expression_gain),
    };
    let t3_e = out.join("table3_edm");
    timed(
        "representations",
        stage(&reps, "Tables I and II", |dir| {
            crate::eval::representations(&protos, dir, Some(&edm))
        })?,
    );
    timed(
        "table3_edm",
        stage(&t3_e, "Table III (EDM target)", |dir| {
            crate::table3::eval(
                &inv_e,
                &etm_e,
                dir,
                &etm_args,
                &mut twin()?,
                cfg.closed_loop,
            )
        })?,
    );
    let imi = out.join("imitate");
    timed(
        "imitate",
        stage(&imi, "imitation of an unseen human face", |dir| {
            let frames = prototype_pngs(&protos, &dir.join("human"))?;
            let bus = facetwin_twin::TwinBus::new(twin()?)?;
            crate::imitate::run(
                &frames,
                &edm,
                &etm_e,
                crate::imitate::Target::Twin(Box::new(bus)),
                &dir.join("out"),
                &crate::imitate::Options {
                    frame_secs: None,
                    rerun: None,
                    mapping,
                    // The frames are prototype faces, framed as the training faces already.
                    crop_for_twin: None,
                    judge: false,
                },
            )
        })?,
    );

    let evi = out.join("eval_imitation");
    timed(
        "eval_imitation",
        stage(&evi, "imitation of unseen human faces, measured", |dir| {
            crate::eval_imitation::run(&protos, &edm, &etm_e, Some(&ds), mapping, &mut twin()?, dir)
                .map(|_| ())
        })?,
    );
    // Every seed's own pipeline on the test prototypes: the spread across full retrainings.
    // Reported only; the EDM was chosen above on validation.
    let retrained = out.join("retrainings");
    timed(
        "retrainings",
        stage(
            &retrained,
            "every seed's pipeline on the test prototypes",
            |dir| {
                let each: Vec<crate::retrainings::Retrained> = pipelines
                    .iter()
                    .filter_map(|p| {
                        p.seed.map(|seed| crate::retrainings::Retrained {
                            seed,
                            edm: &p.edm,
                            etm: &p.etm_e,
                            mapping: MappingOverride {
                                refine_steps: Some(p.mapping.steps),
                                expression_gain: Some(p.mapping.expression_gain),
                            },
                        })
                    })
                    .collect();
                crate::retrainings::run(&each, &protos, &xml, dir).map(|_| ())
            },
        )?,
    );
    // The face judged from outside (facetwin-instruments): nothing above trained on or chose by these.
    let perceived = out.join("eval_perceived");
    timed(
        "eval_perceived",
        stage(
            &perceived,
            "the actuators as a landmark detector sees them",
            |dir| {
                let opts = facetwin_judging::perceived::PerceivedOptions::default();
                crate::eval_perceived::run(&mut twin()?, &opts, dir).map(|_| ())
            },
        )?,
    );
    let expressions = out.join("eval_expressions");
    timed(
        "eval_expressions",
        stage(
            &expressions,
            "the expressions as a classifier of real faces reads them",
            |dir| {
                let opts = facetwin_judging::expressions::ExpressionOptions {
                    sweep: cfg.expression_sweep,
                    seed: cfg.seed,
                    ..Default::default()
                };
                crate::eval_expressions::run(&mut twin()?, &opts, dir).map(|_| ())
            },
        )?,
    );
    write_default_models(&edm, &inv_e, &etm_e, &out.join("default_models"), &desc)?;
    crate::mapping_choice::write_into_etm(
        &out.join("default_models").join("etm"),
        &best.mapping,
        "experiment paper: imitation accuracy on the validation prototypes (refine_choice/choice.json)",
    )?;

    // The repository's docs/ files, under their names.
    let docs = out.join("docs");
    std::fs::create_dir_all(&docs).with_context(|| format!("cannot create {}", docs.display()))?;
    for (from, to) in [
        (t3.join("table3.md"), "table3_etm.md"),
        (t3.join("table3.json"), "table3_etm.json"),
        (t3.join("closed_loop.png"), "closed_loop.png"),
        (
            best.base.join("etm_choice").join("choice.json"),
            "etm_choice.json",
        ),
        (
            best.base.join("refine_choice").join("choice.json"),
            "refine_choice.json",
        ),
        (
            out.join("edm_choice").join("choice.json"),
            "edm_choice.json",
        ),
        (t3_e.join("table3.md"), "table3_etm_edm_target.md"),
        (t3_e.join("table3.json"), "table3_etm_edm_target.json"),
        (reps.join("report.md"), "eval_representations.md"),
        (reps.join("report.json"), "eval_representations.json"),
        (reps.join("tsne.png"), "tsne_representations.png"),
        (protos.join("preview.png"), "faces_prototypes.png"),
        (evi.join("imitation.md"), "eval_imitation.md"),
        (evi.join("imitation.json"), "eval_imitation.json"),
        (evi.join("imitation.png"), "eval_imitation.png"),
        (
            retrained.join("retrainings.md"),
            "eval_imitation_retrainings.md",
        ),
        (
            retrained.join("retrainings.json"),
            "eval_imitation_retrainings.json",
        ),
        (perceived.join("eval_perceived.md"), "eval_perceived.md"),
        (perceived.join("eval_perceived.json"), "eval_perceived.json"),
        (perceived.join("eval_perceived.png"), "eval_perceived.png"),
        (
            expressions.join("eval_expressions.md"),
            "eval_expressions.md",
        ),
        (
            expressions.join("eval_expressions.json"),
            "eval_expressions.json",
        ),
        (
            expressions.join("eval_expressions.png"),
            "eval_expressions.png",
        ),
    ] {
        if from.exists() {
            copy(&from, &docs.join(to))?;
        }
    }
    // The imitation picture: per expression, the human face beside the twin's (`imitate` writes
    // them as `<frame>_imitated.png`).
    let mut items = Vec::new();
    for (k, (name, _, _)) in crate::faces::PROTOTYPES.iter().enumerate() {
        let p = imi.join("out").join(format!("{k}_{name}_imitated.png"));
        if p.exists() {
            let img = crate::image::decode(
                &std::fs::read(&p).with_context(|| format!("cannot read {}", p.display()))?,
            )?;
            items.push((img, Vec::new(), Vec::new()));
        }
    }
    if !items.is_empty() {
        std::fs::write(
            docs.join("imitate_example.png"),
            facetwin_sim::encode_png(&crate::plot::landmark_sheet(&items, 2)?)?,
        )
        .context("cannot write imitate_example.png")?;
    }
    crate::results_page::write(&docs)?;
    let total_secs = stages
        .iter()
        .map(|(_, s)| s)
        .filter(|s| s.is_finite())
        .sum();
    let record = RunRecord {
        config: cfg,
        commit: started_at_commit,
        command_line: std::env::args().collect(),
        stages,
        total_secs,
    };
    std::fs::write(out.join("run.json"), serde_json::to_string_pretty(&record)?)
        .context("cannot write run.json")?;
    println!(
        "wrote {} ({:.0} s); the repository's docs/ files are in {}",
        out.display(),
        record.total_secs,
        docs.display()
    );
    Ok(())
}
