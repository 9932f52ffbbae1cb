//! `facetwin generate`: the main job. Commands → the twin (through `TwinBus`) → settle → observe
//! → MCAP shards + manifest (and optionally a Rerun recording).
//!
//! ## Determinism and scale-out
//! The unit of work is a shard of `--shard-size` consecutive samples. A shard starts from the
//! reset, settled neutral face. By default each sample then starts again from that face (its
//! saved state, [`TwinBus::save_state`]), so a sample's face depends on its command alone; with
//! `--sequential` (and always with the trajectory strategy) each settles from the pose of the one
//! before, as on a robot collecting without pause. The skin rests on soft tissue, so the face a
//! command reaches no longer depends on that history (on 100 samples the two agree within
//! 0.015 mm at the worst landmark); settling from rest is the default because a sample then
//! depends on its index alone and because it starts at the predicted equilibrium
//! ([`EquilibriumPredictor`]; with the default Anderson-accelerated settle, 6.8 steps on average
//! instead of 11.3 from neutral: the figures are in README.md, "Speed").
//! Either way a shard's bytes depend only on `(seed, shard, config)`: not on the
//! number of workers, not on which process made it, not on wall time.
//! Workers (threads, one simulation and one EGL context each) take shards from a queue; the main
//! thread records each finished shard in the manifest (atomically) and draws the progress bar.
//! `--shard K/N` (or `N` with the index from `SLURM_ARRAY_TASK_ID` / `JOB_COMPLETION_INDEX`)
//! makes this process do the shards `k ≡ K (mod N)` only; `facetwin dataset merge` joins them.
//!
//! ## Nothing lost
//! Shards are written to `.tmp`, fsynced and renamed; the manifest lists only finished ones, so
//! after a SIGKILL `--resume` redoes exactly the unfinished shards. A diverged sample is recorded
//! with status `diverged` (no image), the twin is reset, and the shard goes on.

pub mod collect;
mod in_order;
pub mod randomise;
pub mod sampler;
mod shard_plan;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use facetwin_mjcf::actuators::ACTUATOR_COUNT;
use facetwin_mjcf::landmarks::LANDMARK_COUNT;
use facetwin_recordings::{
    CameraIntrinsics, DatasetSpec, Manifest, Sample, SampleStatus, ShardInfo, StatusCounts,
};
use facetwin_sim::{EquilibriumPredictor, FaceSim, SettleOptions, SimError};
use facetwin_twin::{Command, FaceBus, TwinBus, TwinError, TwinState};
use serde::{Deserialize, Serialize};

use crate::error::{CollectError, Result};
use randomise::{RandomiseConfig, SampleLook};
use sampler::{
    PURPOSE_COMMAND, PURPOSE_LOOK, PURPOSE_VARIANT, PURPOSE_WAYPOINT, SamplerConfig, Strategy,
    sample_rng,
};

/// Everything that determines the samples' bytes (stored verbatim in the manifest; `--resume`
/// and `dataset merge` refuse a mismatch).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenConfig {
    pub sampler: SamplerConfig,
    pub image_size_px: u32,
    /// Multisample anti-aliasing of the renderer (0 = off; the model's own default is 4).
    pub antialias_samples: u32,
    pub depth: bool,
    pub skin: bool,
    pub settle_max_steps: usize,
    pub settle_disp_tol_m: f64,
    /// Each sample (of the uniform, sparse and mixture strategies) settles from the shard's
    /// settled neutral face (restored, not settled again),
    /// so its face depends on its command alone; `false` (`--sequential`): from the pose of the
    /// sample before, as a robot collecting without pause. Datasets made before this field
    /// existed were sequential, hence the serde default.
    #[serde(default)]
    pub from_rest: bool,
    /// Samples settled from rest start at the equilibrium an [`EquilibriumPredictor`] predicts
    /// for their command (fitted once per model and cached by its hash): the same face within the
    /// settle criterion, in about half the steps (`--no-warm-start` to step from the neutral
    /// face itself). Used only when one model serves every shard (no `stiffness`/`anchors`
    /// randomisation). Off for datasets made before this field existed.
    #[serde(default)]
    pub warm_start: bool,
    pub randomise: RandomiseConfig,
    /// Hash of the nominal model (or of the given MJCF file; or of the bus calibration for a real
    /// collection). Filled in by [`run`] / [`collect::run`]; callers leave it empty.
    pub model: String,
}

impl GenConfig {
    /// The settle every sample (and the predictor's fit) uses.
    pub fn settle_opts(&self) -> SettleOptions {
        SettleOptions {
            max_steps: self.settle_max_steps,
            disp_tol_m: self.settle_disp_tol_m,
            ..SettleOptions::default()
        }
    }

    /// The default facial dataset the experiments generate (`experiment paper`, `experiment
    /// sim2real`): default sampler, no anti-aliasing, no depth or skin, each sample settled from
    /// rest with the warm start, no randomisation.
    pub fn plain(image_size_px: u32, settle_max_steps: usize) -> Self {
        Self {
            sampler: SamplerConfig::default(),
            image_size_px,
            antialias_samples: 0,
            depth: false,
            skin: false,
            settle_max_steps,
            from_rest: true,
            warm_start: true,
            settle_disp_tol_m: facetwin_sim::SettleOptions::default().disp_tol_m,
            randomise: RandomiseConfig::default(),
            model: String::new(),
        }
    }
}

/// One MJCF model instance (the nominal face, or a shard's randomised variant).
#[derive(Clone, Debug)]
pub struct ModelInstance {
    pub xml: PathBuf,
    pub hash: String,
    pub params: BTreeMap<String, f64>,
}

/// Where the model comes from.
pub enum ModelSource {
    /// Boxed: a description is large next to a path.
    Description(Box<facetwin_mjcf::Description>),
    Xml(PathBuf),
}

/// The options of one run that do not change the data.
pub struct RunOptions {
    pub out: PathBuf,
    pub workers: usize,
    pub resume: bool,
    pub force: bool,
    /// This process does shards `k % n == part` of `n`.
    pub partition: (u64, u64),
    pub rerun: Option<facetwin_recordings::rerun_log::RerunSink>,
    pub cache_dir: PathBuf,
}

/// Time spent per stage, summed over workers (wall clock, for the summary only).
#[derive(Clone, Copy, Debug, Default)]
pub struct Timings {
    pub settle: Duration,
    pub render: Duration,
    pub observe: Duration,
    pub encode: Duration,
    pub write: Duration,
}

impl Timings {
    fn add(&mut self, o: &Timings) {
        self.settle += o.settle;
        self.render += o.render;
        self.observe += o.observe;
        self.encode += o.encode;
        self.write += o.write;
    }
}

enum Msg {
    Sample(Box<Sample>, Timings),
    ShardDone(ShardInfo),
    Failed(CollectError),
}

/// Parses `--shard K/N` or `--shard N` (index from the cluster's environment).
pub fn parse_partition(s: Option<&str>) -> Result<(u64, u64)> {
    let Some(s) = s else { return Ok((0, 1)) };
    let (k, n) = match s.split_once('/') {
        Some((k, n)) => (
            k.trim()
                .parse::<u64>()
                .map_err(|source| CollectError::ShardNotANumber {
                    arg: s.to_string(),
                    what: "K in K/N is not a number",
                    source,
                })?,
            n.trim()
                .parse::<u64>()
                .map_err(|source| CollectError::ShardNotANumber {
                    arg: s.to_string(),
                    what: "N in K/N is not a number",
                    source,
                })?,
        ),
        None => {
            let n = s
                .trim()
                .parse::<u64>()
                .map_err(|source| CollectError::ShardNotANumber {
                    arg: s.to_string(),
                    what: "expected K/N or N",
                    source,
                })?;
            let from_env = ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"]
                .iter()
                .find_map(|v| std::env::var(v).ok().map(|x| (*v, x)));
            let Some((var, val)) = from_env else {
                return Err(CollectError::NoShardIndex { arg: s.to_string() });
            };
            (
                val.trim()
                    .parse::<u64>()
                    .map_err(|source| CollectError::ShardIndexNotANumber {
                        var,
                        value: val.clone(),
                        source,
                    })?,
                n,
            )
        }
    };
    if n == 0 || k >= n {
        return Err(CollectError::BadPartition {
            arg: s.to_string(),
            k,
            n,
        });
    }
    Ok((k, n))
}

/// Materialises the model instances up front (main thread; workers only load them).
fn model_instances(
    src: &ModelSource,
    cfg: &RandomiseConfig,
    seed: u64,
    shards: u64,
    cache: &Path,
) -> Result<(String, Vec<ModelInstance>)> {
    match src {
        ModelSource::Xml(xml) => {
            if cfg.per_shard_model() {
                return Err(CollectError::PerShardModelNeedsDescription);
            }
            let bytes = std::fs::read(xml).map_err(CollectError::io("cannot read", xml))?;
            let hash = facetwin_recordings::fsutil::sha256_hex(&bytes);
            Ok((
                hash.clone(),
                vec![ModelInstance {
                    xml: xml.clone(),
                    hash,
                    params: BTreeMap::new(),
                }],
            ))
        }
        ModelSource::Description(desc) => {
            let (nominal_xml, nominal) = facetwin_sim::materialise_hashed(desc, cache)?;
            if !cfg.per_shard_model() {
                let xml = nominal_xml;
                return Ok((
                    nominal.clone(),
                    vec![ModelInstance {
                        xml,
                        hash: nominal,
                        params: BTreeMap::new(),
                    }],
                ));
            }
            let mut out = Vec::new();
            for k in 0..shards {
                let (d, params) =
                    randomise::draw_variant(cfg, desc, &mut sample_rng(seed, PURPOSE_VARIANT, k));
                d.validate()
                    .map_err(|source| CollectError::RandomisedModel { shard: k, source })?;
                let (xml, hash) = facetwin_sim::materialise_hashed(&d, cache)?;
                out.push(ModelInstance { xml, hash, params });
            }
            Ok((nominal, out))
        }
    }
}

pub(crate) fn prepare_out_dir(opts: &RunOptions) -> Result<()> {
    let dir = &opts.out;
    std::fs::create_dir_all(dir).map_err(CollectError::io("cannot create output folder", dir))?;
    let probe = dir.join(".facetwin-write-probe");
    std::fs::write(&probe, b"").map_err(|source| CollectError::NotWritable {
        path: dir.clone(),
        source,
    })?;
    let _ = std::fs::remove_file(&probe);
    let manifest = facetwin_recordings::manifest::manifest_path(dir);
    if manifest.exists() && opts.force {
        for e in std::fs::read_dir(dir).map_err(CollectError::io("cannot list", dir))? {
            let p = e.map_err(CollectError::io("cannot list", dir))?.path();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name == "manifest.json"
                || (name.starts_with("shard-")
                    && (name.ends_with(".mcap") || name.ends_with(".tmp")))
            {
                std::fs::remove_file(&p).map_err(CollectError::io("--force: cannot remove", &p))?;
            }
        }
    } else if manifest.exists() && !opts.resume {
        let m = Manifest::open(dir)?;
        return Err(CollectError::AlreadyHoldsDataset {
            dir: dir.clone(),
            finished_shards: m.shards.len(),
            total_shards: m.shard_count(),
        });
    }
    Ok(())
}

/// Runs the job. Returns the manifest after the run.
pub fn run(
    mut cfg: GenConfig,
    seed: u64,
    samples: u64,
    shard_size: u64,
    src: &ModelSource,
    opts: &RunOptions,
) -> Result<Manifest> {
    // Every check before any work.
    if samples == 0 {
        return Err(CollectError::AtLeastOne {
            option: "--samples",
        });
    }
    if shard_size == 0 {
        return Err(CollectError::AtLeastOne {
            option: "--shard-size",
        });
    }
    if !(16..=4096).contains(&cfg.image_size_px) {
        return Err(CollectError::ImageSize {
            got_px: cfg.image_size_px,
        });
    }
    if cfg.settle_max_steps == 0
        || !(cfg.settle_disp_tol_m.is_finite() && cfg.settle_disp_tol_m > 0.0)
    {
        return Err(CollectError::SettleBudget);
    }
    let vary = cfg.sampler.vary_indices()?;
    prepare_out_dir(opts)?;
    let shards = samples.div_ceil(shard_size);
    let (nominal, models) = model_instances(src, &cfg.randomise, seed, shards, &opts.cache_dir)?;
    cfg.model = nominal;
    let mut hashes: Vec<String> = models.iter().map(|m| m.hash.clone()).collect();
    hashes.sort();
    hashes.dedup();
    let spec = DatasetSpec {
        config: serde_json::to_value(&cfg)?,
        seed,
        model_hashes: hashes,
        total_samples: samples,
        shard_size,
    };
    let (part, parts) = opts.partition;
    let shard_plan::ShardPlan {
        mut manifest,
        todo,
        todo_samples,
    } = shard_plan::plan(&opts.out, spec, opts.partition)?;
    let already = manifest.finished_samples();
    if todo.is_empty() {
        eprintln!(
            "nothing to do: every shard of this part is finished ({} samples in {})",
            already,
            opts.out.display()
        );
        return Ok(manifest);
    }
    if already > 0 {
        eprintln!(
            "resuming: {} samples already finished, {} to go",
            already, todo_samples
        );
    }
    let workers = opts.workers.clamp(1, todo.len().max(1));
    let rerun = match &opts.rerun {
        Some(sink) => {
            let rec_id = format!("{}-seed{seed}", manifest.dataset_id);
            let logger =
                facetwin_recordings::rerun_log::RerunLogger::new("facetwin", &rec_id, sink)?;
            let sim = FaceSim::load(&models[0].xml)?;
            let faces: Vec<[u32; 3]> = sim
                .skin_faces()
                .iter()
                .map(|f| f.map(|i| i as u32))
                .collect();
            let varied: Vec<&str> = vary
                .iter()
                .map(|&i| facetwin_mjcf::actuators::ACTUATORS[i].name)
                .collect();
            logger.log_static(&faces, &varied)?;
            Some(logger)
        }
        None => None,
    };

    // A predictor costs 200 settles to fit; it pays only when one model serves every shard. With
    // per-shard models (`--randomise stiffness|anchors`) each shard would fit its own for about as
    // many settles as its 100 samples save.
    let predictor = if cfg.warm_start
        && cfg.from_rest
        && cfg.sampler.strategy != Strategy::Trajectory
        && models.len() == 1
    {
        Some(warm_start_predictor(
            &models[0],
            &opts.cache_dir,
            &vary,
            &cfg.settle_opts(),
            opts.workers.max(1),
        )?)
    } else {
        None
    };
    let bar = indicatif::ProgressBar::new(todo_samples);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} samples  {per_sec}  ETA {eta}  {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::sync_channel::<Msg>(256);
    let mut counts = StatusCounts::default();
    let mut timings = Timings::default();
    let mut failure: Option<CollectError> = None;
    let want_skin_for_rerun = rerun.is_some();
    // Workers finish samples of different shards at the same time; the recording gets them in
    // index order (sorted timelines in the viewer). Without a recording nothing is held.
    let mut in_order = in_order::InOrder::new(if rerun.is_some() {
        todo.iter().flat_map(|&k| manifest.shard_range(k)).collect()
    } else {
        Vec::new()
    });
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let tx = tx.clone();
            let (todo, next, stop, models, cfg, vary, manifest_ro, predictor) = (
                &todo,
                &next,
                &stop,
                &models,
                &cfg,
                &vary,
                manifest.clone(),
                &predictor,
            );
            let out = opts.out.clone();
            scope.spawn(move || {
                let mut worker = Worker {
                    cfg,
                    vary,
                    seed,
                    models,
                    loaded: None,
                    predictor: predictor.as_ref(),
                    want_skin: want_skin_for_rerun,
                };
                loop {
                    if stop.load(Ordering::SeqCst) {
                        break;
                    }
                    let j = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&k) = todo.get(j) else { break };
                    match worker.shard(&manifest_ro, &out, k, &tx, stop) {
                        Ok(Some(info)) => {
                            if tx.send(Msg::ShardDone(info)).is_err() {
                                break;
                            }
                        }
                        Ok(None) => break,
                        Err(e) => {
                            let _ = tx.send(Msg::Failed(CollectError::Shard {
                                shard: k,
                                source: Box::new(e),
                            }));
                            break;
                        }
                    }
                }
            });
        }
        drop(tx);
        for msg in rx {
            match msg {
                Msg::Sample(s, t) => {
                    counts.add(s.status);
                    timings.add(&t);
                    bar.inc(1);
                    if counts.diverged + counts.not_settled > 0 {
                        bar.set_message(format!(
                            "{} diverged, {} not settled",
                            counts.diverged, counts.not_settled
                        ));
                    }
                    if let Some(r) = &rerun {
                        for s in in_order.push(s.index, s) {
                            if let Err(e) = r.log_sample(&s) {
                                failure.get_or_insert(CollectError::RerunLogging(Box::new(e)));
                                stop.store(true, Ordering::SeqCst);
                            }
                        }
                    }
                }
                Msg::ShardDone(info) => {
                    if let Err(e) = manifest.record_shard(&opts.out, info) {
                        failure.get_or_insert(CollectError::RecordShard(Box::new(e)));
                        stop.store(true, Ordering::SeqCst);
                    }
                }
                Msg::Failed(e) => {
                    failure.get_or_insert(e);
                    stop.store(true, Ordering::SeqCst);
                }
            }
        }
    });
    bar.finish_and_clear();
    if let Some(r) = &rerun {
        // A run cut short still records what it finished; a logging failure is reported below.
        for s in in_order.drain() {
            if let Err(e) = r.log_sample(&s) {
                failure.get_or_insert(CollectError::RerunLogging(Box::new(e)));
                break;
            }
        }
        r.flush()?;
    }
    if let Some(e) = failure {
        return Err(CollectError::GenerationStopped {
            out: opts.out.clone(),
            source: Box::new(e),
        });
    }
    let secs = started.elapsed().as_secs_f64();
    let done = counts.total();
    let bytes: u64 = manifest.shards.iter().map(|s| s.bytes).sum();
    println!(
        "{done} samples in {secs:.1} s ({:.1} samples/s, {workers} worker(s)): {} ok, {} diverged, {} not settled",
        done as f64 / secs.max(1e-9),
        counts.ok,
        counts.diverged,
        counts.not_settled
    );
    let per = |d: Duration| d.as_secs_f64() * 1e3 / done.max(1) as f64;
    println!(
        "time per sample (summed over workers): settle {:.1} ms, render {:.1} ms, landmarks+state {:.1} ms, encode {:.1} ms, write {:.1} ms",
        per(timings.settle),
        per(timings.render),
        per(timings.observe),
        per(timings.encode),
        per(timings.write)
    );
    println!(
        "dataset {}: {} of {} shards, {} of {} samples, {:.1} MiB ({})",
        opts.out.display(),
        manifest.shards.len(),
        manifest.shard_count(),
        manifest.finished_samples(),
        manifest.total_samples,
        bytes as f64 / (1024.0 * 1024.0),
        if parts > 1 {
            format!("part {part} of {parts}; join the parts with `facetwin dataset merge`")
        } else {
            "check it with `facetwin dataset verify`".into()
        }
    );
    Ok(manifest)
}

struct Worker<'a> {
    cfg: &'a GenConfig,
    vary: &'a [usize],
    seed: u64,
    models: &'a [ModelInstance],
    loaded: Option<(String, TwinBus)>,
    /// The warm-start predictor of the one model (when the config asks for one).
    predictor: Option<&'a EquilibriumPredictor>,
    want_skin: bool,
}

fn is_divergence(e: &TwinError) -> bool {
    matches!(e, TwinError::Sim(SimError::Diverged { .. }))
}

impl Worker<'_> {
    fn model_of(&self, k: u64) -> &ModelInstance {
        if self.models.len() == 1 {
            &self.models[0]
        } else {
            &self.models[(k as usize) % self.models.len()]
        }
    }

    fn settle_opts(&self) -> SettleOptions {
        self.cfg.settle_opts()
    }

    /// Resets the twin to the settled neutral face (the start of every shard, and the recovery
    /// after a divergence).
    fn reset(bus: &mut TwinBus, opts: &SettleOptions) -> Result<()> {
        // TwinBus::reset homes the steppers; the look stays the last sample's until the next
        // sample sets its own (it does not touch the physics).
        bus.reset()?;
        let r = bus.settle_at_goals(&SettleOptions {
            max_steps: opts.max_steps.max(400),
            ..*opts
        })?;
        if !r.settled {
            return Err(CollectError::NeutralNotSettled {
                steps: r.steps,
                max_speed: r.max_speed,
            });
        }
        Ok(())
    }

    /// Generates shard `k`; `None` when asked to stop.
    fn shard(
        &mut self,
        manifest: &Manifest,
        dir: &Path,
        k: u64,
        tx: &mpsc::SyncSender<Msg>,
        stop: &AtomicBool,
    ) -> Result<Option<ShardInfo>> {
        let inst = self.model_of(k).clone();
        let opts = self.settle_opts();
        let antialias_samples = self.cfg.antialias_samples;
        let bus = match &mut self.loaded {
            Some((hash, bus)) if *hash == inst.hash => bus,
            slot => {
                let mut sim = FaceSim::load(&inst.xml)?;
                sim.set_antialias_samples(antialias_samples);
                &mut slot.insert((inst.hash.clone(), TwinBus::new(sim)?)).1
            }
        };
        Self::reset(bus, &opts)?;
        // Samples settled from rest start from this settled neutral face (module docs).
        let rest = (self.cfg.from_rest && self.cfg.sampler.strategy != Strategy::Trajectory)
            .then(|| bus.save_state());
        let mut writer = manifest.shard_writer(dir, k)?;
        let range = manifest.shard_range(k);
        for i in range {
            if stop.load(Ordering::SeqCst) {
                return Ok(None);
            }
            let (mut sample, mut t) = make_sample(
                self.cfg,
                self.vary,
                self.seed,
                i,
                &inst,
                bus,
                rest.as_ref(),
                &opts,
                self.want_skin,
                self.predictor,
            )?;
            let skin_for_rerun = if self.want_skin && !self.cfg.skin {
                sample.skin_vertices_m.take()
            } else {
                None
            };
            let w0 = Instant::now();
            writer.write(&sample)?;
            t.write = w0.elapsed();
            if skin_for_rerun.is_some() {
                sample.skin_vertices_m = skin_for_rerun;
            }
            if tx.send(Msg::Sample(Box::new(sample), t)).is_err() {
                return Ok(None);
            }
        }
        Ok(Some(writer.finish()?))
    }
}

/// Settles fitting a warm-start predictor (`EquilibriumPredictor::fit`).
const WARM_START_SAMPLES: usize = 200;

/// The warm-start predictor of the model `inst` for the varied actuators `vary`: read from its
/// cache file in `cache_dir`, or fitted (its settles shared among `threads`) and written there
/// atomically. The file is a pure function of the model, `vary` and the tolerance.
fn warm_start_predictor(
    inst: &ModelInstance,
    cache_dir: &Path,
    vary: &[usize],
    opts: &SettleOptions,
    threads: usize,
) -> Result<EquilibriumPredictor> {
    let key: Vec<String> = vary.iter().map(|i| i.to_string()).collect();
    let path = cache_dir.join(format!(
        "{}.equilibrium-{}-{:e}.bin",
        inst.hash,
        key.join("_"),
        opts.disp_tol_m
    ));
    let _ = std::fs::create_dir_all(cache_dir);
    if let Ok(bytes) = std::fs::read(&path)
        && let Ok(p) = EquilibriumPredictor::from_bytes(&bytes)
    {
        return Ok(p);
    }
    eprintln!(
        "fitting the warm-start predictor of this model: {WARM_START_SAMPLES} settles on {threads} \
         thread(s), once per model (cached in {})",
        cache_dir.display()
    );
    let t0 = Instant::now();
    let p =
        EquilibriumPredictor::fit_parallel(&inst.xml, threads, vary, WARM_START_SAMPLES, 0, opts)?;
    eprintln!("fitted in {:.1} s", t0.elapsed().as_secs_f64());
    // One temporary name per process: several processes (shards of one array job) may race.
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    if std::fs::write(&tmp, p.to_bytes()).is_ok() && std::fs::rename(&tmp, &path).is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    Ok(p)
}

/// Nanoseconds of simulation time reserved per sample on the log timeline: sample `i` is logged
/// at `i × SAMPLE_SLOT_NS + (simulation time it took to settle)`, so log times are simulation
/// time, monotone in the index, and independent of which worker made the sample.
pub const SAMPLE_SLOT_NS: u64 = 10_000_000_000;

#[allow(clippy::too_many_arguments)]
/// `rest`: the state each sample starts from (settled from rest), or `None` (sequential).
fn make_sample(
    cfg: &GenConfig,
    vary: &[usize],
    seed: u64,
    i: u64,
    inst: &ModelInstance,
    bus: &mut TwinBus,
    rest: Option<&TwinState>,
    opts: &SettleOptions,
    want_skin: bool,
    predictor: Option<&EquilibriumPredictor>,
) -> Result<(Sample, Timings)> {
    let mut t = Timings::default();
    // Restore, look and warm start only set state; the settle's first step recomputes what they
    // would each recompute (bit-identical, three `mj_forward`s fewer per sample).
    bus.sim_mut().defer_forward();
    if let Some(rest) = rest {
        bus.restore_state(rest)?;
    }
    let look: SampleLook =
        randomise::draw_look(&cfg.randomise, &mut sample_rng(seed, PURPOSE_LOOK, i));
    bus.sim_mut().set_appearance(&look.appearance)?;
    let t0 = Instant::now();
    let sim_t0 = bus.sim().time_secs();
    let steps0 = bus.sim().steps_total();
    let (command, outcome) = match cfg.sampler.strategy {
        Strategy::Trajectory => {
            let w = i / cfg.sampler.trajectory_waypoint_every;
            let target = sampler::draw_command(
                &cfg.sampler,
                vary,
                &mut sample_rng(seed, PURPOSE_WAYPOINT, w),
            );
            let r = bus
                .command(&Command::all(&target))
                .and_then(|_| bus.step(cfg.sampler.trajectory_dt_secs));
            (target, r.map(|()| SampleStatus::Ok))
        }
        _ => {
            let a = sampler::draw_command(
                &cfg.sampler,
                vary,
                &mut sample_rng(seed, PURPOSE_COMMAND, i),
            );
            let r = bus
                .command(&Command::all(&a))
                .and_then(|_| match predictor {
                    Some(p) => bus.settle_at_goals_warm(opts, p),
                    None => bus.settle_at_goals(opts),
                });
            (
                a,
                r.map(|rep| {
                    if rep.settled {
                        SampleStatus::Ok
                    } else {
                        SampleStatus::NotSettled
                    }
                }),
            )
        }
    };
    t.settle = t0.elapsed();
    let settle_steps = (bus.sim().steps_total() - steps0) as u32;
    let settle_ns = ((bus.sim().time_secs() - sim_t0).max(0.0) * 1e9) as u64;
    let time_ns = i * SAMPLE_SLOT_NS + settle_ns.min(SAMPLE_SLOT_NS - 1);
    let mut randomisation = look.params.clone();
    randomisation.extend(inst.params.iter().map(|(k, v)| (k.clone(), *v)));
    let size = cfg.image_size_px;
    let status = match outcome {
        Ok(s) => s,
        Err(e) if is_divergence(&e) => {
            let sample = empty_sample(
                seed,
                i,
                time_ns,
                settle_steps,
                command,
                size,
                randomisation,
                &inst.hash,
                bus,
            );
            Worker::reset(bus, opts)?;
            return Ok((sample, t));
        }
        Err(e) => return Err(e.into()),
    };
    let max_speed = bus.sim().max_speed();
    let t1 = Instant::now();
    let (mut img, depth) = if cfg.depth {
        bus.sim_mut().render(size, size)?
    } else {
        (bus.sim_mut().render_rgb(size, size)?, Vec::new())
    };
    t.render = t1.elapsed();
    let t2 = Instant::now();
    let lm = bus.sim().landmarks(size, size);
    let cam = bus.sim().camera(size, size);
    let state = bus.state();
    let positions_si: Vec<f64> = state.actuators.iter().map(|a| a.position_si).collect();
    let positions_steps: Vec<i32> = state.actuators.iter().map(|a| a.position_steps).collect();
    let skin = (cfg.skin || want_skin).then(|| {
        bus.sim()
            .skin_vertices()
            .iter()
            .map(|v| v.map(|x| x as f32))
            .collect()
    });
    t.observe = t2.elapsed();
    let t3 = Instant::now();
    let mut noise_rng = sample_rng(seed, PURPOSE_LOOK ^ 0xff, i);
    randomise::degrade(
        &mut img,
        look.blur_sigma_px,
        look.noise_sigma,
        &mut noise_rng,
    );
    let (image, image_format) = match look.jpeg_quality {
        Some(q) => (randomise::encode_jpeg(&img, q)?, "jpeg"),
        None => (facetwin_sim::encode_png(&img)?, "png"),
    };
    t.encode = t3.elapsed();
    let (translation, rotation) = camera_pose_cv(&cam);
    let sample = Sample {
        seed,
        index: i,
        time_ns,
        status,
        settle_steps,
        max_speed,
        command: command.to_vec(),
        positions_si,
        positions_steps,
        image,
        image_format: image_format.into(),
        camera: intrinsics(&cam),
        world_from_camera_translation_m: translation,
        world_from_camera_rotation_xyzw: rotation,
        landmarks_px: lm.pixels,
        landmarks_world_m: lm.world_m,
        landmarks_visible: lm.visible,
        skin_vertices_m: skin,
        depth_m: cfg.depth.then_some(depth),
        randomisation,
        model_hash: inst.hash.clone(),
        safety_events: vec![],
    };
    Ok((sample, t))
}

#[allow(clippy::too_many_arguments)]
fn empty_sample(
    seed: u64,
    i: u64,
    time_ns: u64,
    settle_steps: u32,
    command: [f64; ACTUATOR_COUNT],
    size: u32,
    randomisation: BTreeMap<String, f64>,
    hash: &str,
    bus: &TwinBus,
) -> Sample {
    let cam = bus.sim().camera(size, size);
    let (translation, rotation) = camera_pose_cv(&cam);
    Sample {
        seed,
        index: i,
        time_ns,
        status: SampleStatus::Diverged,
        settle_steps,
        max_speed: f64::NAN,
        command: command.to_vec(),
        positions_si: bus
            .state()
            .actuators
            .iter()
            .map(|a| a.position_si)
            .collect(),
        positions_steps: bus
            .state()
            .actuators
            .iter()
            .map(|a| a.position_steps)
            .collect(),
        image: Vec::new(),
        image_format: "png".into(),
        camera: intrinsics(&cam),
        world_from_camera_translation_m: translation,
        world_from_camera_rotation_xyzw: rotation,
        landmarks_px: vec![[0.0; 2]; LANDMARK_COUNT],
        landmarks_world_m: vec![[0.0; 3]; LANDMARK_COUNT],
        landmarks_visible: vec![false; LANDMARK_COUNT],
        skin_vertices_m: None,
        depth_m: None,
        randomisation,
        model_hash: hash.to_string(),
        safety_events: vec![],
    }
}

fn intrinsics(cam: &facetwin_sim::CameraModel) -> CameraIntrinsics {
    CameraIntrinsics {
        width_px: cam.width_px,
        height_px: cam.height_px,
        fx_px: cam.focal_px,
        fy_px: cam.focal_px,
        cx_px: f64::from(cam.width_px) / 2.0,
        cy_px: f64::from(cam.height_px) / 2.0,
    }
}

/// The camera pose in the OpenCV/Foxglove convention (x right, y down, z forward) from MuJoCo's
/// (x right, y up, looking along -z): `R_cv = R_mj · diag(1, -1, -1)`.
fn camera_pose_cv(cam: &facetwin_sim::CameraModel) -> ([f64; 3], [f64; 4]) {
    let r = cam.world_from_camera_rot;
    let m = [r[0], -r[1], -r[2], r[3], -r[4], -r[5], r[6], -r[7], -r[8]];
    (cam.world_from_camera_pos, quat_xyzw_from_mat(&m))
}

fn quat_xyzw_from_mat(m: &[f64; 9]) -> [f64; 4] {
    let (m00, m01, m02, m10, m11, m12, m20, m21, m22) =
        (m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]);
    let tr = m00 + m11 + m22;
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [(m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s]
    } else if m00 > m11 && m00 > m22 {
        let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
        [0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s]
    } else if m11 > m22 {
        let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
        [(m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s]
    } else {
        let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
        [(m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s]
    };
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    q.map(|x| x / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partition_parsing() {
        assert_eq!(parse_partition(None).unwrap(), (0, 1));
        assert_eq!(parse_partition(Some("2/5")).unwrap(), (2, 5));
        assert!(
            parse_partition(Some("5/5"))
                .unwrap_err()
                .to_string()
                .contains("0 <= K < N")
        );
        assert!(parse_partition(Some("a/5")).is_err());
    }

    #[test]
    fn rotation_quaternion_round_trip() {
        // 90 degrees about z.
        let q = quat_xyzw_from_mat(&[0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(
            (q[2] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12,
            "{q:?}"
        );
    }
}
