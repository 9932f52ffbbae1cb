//! `facetwin generate`: the main job on the twin. Commands → the twin (a [`SimulatedFace`]) →
//! settle → its render ([`TwinCamera`]) and landmarks → MCAP shards + manifest (and optionally
//! a Rerun recording), through the one collection loop ([`super::run_loop`]).
//!
//! ## Determinism and scale-out
//! The unit of work is a shard of `--shard-size` consecutive samples. A shard starts from the
//! reset, settled neutral face. By default each sample then starts again from that face (its
//! saved state, [`SimulatedFace::save_state`]), so a sample's face depends on its command alone;
//! with `--sequential` (and always with the trajectory strategy) each settles from the pose of
//! the one before, as on a robot collecting without pause. The skin rests on soft tissue, so the
//! face a command reaches no longer depends on that history; settling from rest is the default
//! because a sample then depends on its index alone and because it starts at the predicted
//! equilibrium ([`EquilibriumPredictor`]; with the default Anderson-accelerated settle, in about
//! half the steps: the figures are in README.md, "Speed").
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

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use facetwin_mjcf::actuators::ACTUATOR_COUNT;
use facetwin_mjcf::landmarks::LANDMARK_COUNT;
use facetwin_recordings::{CameraIntrinsics, DatasetSpec, Manifest, Sample, SampleStatus};
use facetwin_sim::{CameraModel, EquilibriumPredictor, FaceSim, SettleOptions, SimError};
use facetwin_twin::{
    Camera, Command, FaceBus, SimulatedFace, TwinBus, TwinCamera, TwinError, TwinState,
};

use super::config::{GenConfig, ModelSource, RunOptions};
use super::randomise::{self, RandomiseConfig, SampleLook};
use super::run_loop::{self, Sampling, Station, Stations, Timings};
use super::sampler::{PURPOSE_LOOK, PURPOSE_VARIANT, Strategy, sample_rng};
use super::shard_plan;
use crate::error::{CollectError, Result};

/// One MJCF model instance (the nominal face, or a shard's randomised variant).
#[derive(Clone, Debug)]
pub struct ModelInstance {
    pub xml: PathBuf,
    pub hash: String,
    pub params: BTreeMap<String, f64>,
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
    shard_plan::check_counts(samples, shard_size)?;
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
    shard_plan::prepare_out_dir(opts)?;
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
    let plan = shard_plan::plan(&opts.out, spec, opts.partition)?;
    let rerun = match &opts.rerun {
        Some(sink) if !plan.todo.is_empty() => {
            let rec_id = format!("{}-seed{seed}", plan.manifest.dataset_id);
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
        _ => None,
    };

    // A predictor costs 200 settles to fit; it pays only when one model serves every shard. With
    // per-shard models (`--randomise stiffness|anchors`) each shard would fit its own for about as
    // many settles as its samples save.
    let predictor = if !plan.todo.is_empty()
        && cfg.warm_start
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
    let want_skin = rerun.is_some();
    let make = || TwinStation {
        cfg: &cfg,
        seed,
        models: &models,
        loaded: None,
        predictor: predictor.as_ref(),
        want_skin,
    };
    let sampling = Sampling {
        sampler: &cfg.sampler,
        vary: &vary,
        seed,
        keep_skin: cfg.skin,
    };
    let stations: Stations<'_, TwinStation, _> = Stations::Threads {
        workers: opts.workers,
        make,
    };
    let done = run_loop::run(plan, &opts.out, &sampling, stations, rerun.as_ref())?;
    let manifest = done.manifest;
    if done.nothing_to_do {
        return Ok(manifest);
    }
    let (secs, workers, counts, timings) = (done.secs, done.workers, done.counts, done.timings);
    let n = counts.total();
    let bytes: u64 = manifest.shards.iter().map(|s| s.bytes).sum();
    println!(
        "{n} samples in {secs:.1} s ({:.1} samples/s, {workers} worker(s)): {} ok, {} diverged, {} not settled",
        n as f64 / secs.max(1e-9),
        counts.ok,
        counts.diverged,
        counts.not_settled
    );
    let per = |d: Duration| d.as_secs_f64() * 1e3 / n.max(1) as f64;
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

/// The twin as a station of the collection loop: one worker's simulation (loaded on its thread,
/// reloaded when a shard's model differs), the state its samples start from, and its camera.
struct TwinStation<'a> {
    cfg: &'a GenConfig,
    seed: u64,
    models: &'a [ModelInstance],
    loaded: Option<Loaded>,
    /// The warm-start predictor of the one model (when the config asks for one).
    predictor: Option<&'a EquilibriumPredictor>,
    /// Make skin vertices for the recording even when the dataset does not store them.
    want_skin: bool,
}

/// The simulation a worker has loaded, and the shard it is on.
struct Loaded {
    bus: TwinBus,
    /// The model of the current shard.
    inst: ModelInstance,
    /// The state each sample starts from (settled from rest), or `None` (sequential).
    rest: Option<TwinState>,
}

/// How sample `i` reached its command on the twin.
pub struct TwinReached {
    command: [f64; ACTUATOR_COUNT],
    look: SampleLook,
    /// `None`: the simulation diverged.
    status: Option<SampleStatus>,
    settle_steps: u32,
    time_ns: u64,
    settle_time: Duration,
}

fn is_divergence(e: &TwinError) -> bool {
    matches!(e, TwinError::Sim(SimError::Diverged { .. }))
}

/// Resets the twin to the settled neutral face (the start of every shard, and the recovery
/// after a divergence).
fn reset_neutral<F: SimulatedFace>(face: &mut F, opts: &SettleOptions) -> Result<()> {
    // The reset homes the steppers; the look stays the last sample's until the next sample sets
    // its own (it does not touch the physics).
    face.reset()?;
    let r = face.settle(
        &SettleOptions {
            max_steps: opts.max_steps.max(400),
            ..*opts
        },
        None,
    )?;
    if !r.settled {
        return Err(CollectError::NeutralNotSettled {
            steps: r.steps,
            max_speed: r.max_speed,
        });
    }
    Ok(())
}

impl TwinStation<'_> {
    fn model_of(&self, k: u64) -> &ModelInstance {
        if self.models.len() == 1 {
            &self.models[0]
        } else {
            &self.models[(k as usize) % self.models.len()]
        }
    }

    fn loaded(&mut self) -> Result<&mut Loaded> {
        self.loaded.as_mut().ok_or(CollectError::ShardNotStarted)
    }

    fn camera(&self) -> TwinCamera {
        let size = self.cfg.image_size_px;
        TwinCamera {
            width_px: size,
            height_px: size,
            depth: self.cfg.depth,
        }
    }
}

impl Station for TwinStation<'_> {
    type Reached = TwinReached;

    fn start_shard(&mut self, k: u64) -> Result<()> {
        let inst = self.model_of(k).clone();
        let opts = self.cfg.settle_opts();
        let loaded = match self.loaded.take() {
            Some(l) if l.inst.hash == inst.hash => Loaded { inst, ..l },
            _ => {
                let mut sim = FaceSim::load(&inst.xml)?;
                sim.set_antialias_samples(self.cfg.antialias_samples);
                Loaded {
                    bus: TwinBus::new(sim)?,
                    inst,
                    rest: None,
                }
            }
        };
        let l = self.loaded.insert(loaded);
        reset_neutral(&mut l.bus, &opts)?;
        // Samples settled from rest start from this settled neutral face (module docs).
        l.rest = (self.cfg.from_rest && self.cfg.sampler.strategy != Strategy::Trajectory)
            .then(|| SimulatedFace::save_state(&l.bus));
        Ok(())
    }

    fn reach(&mut self, i: u64, command: [f64; ACTUATOR_COUNT]) -> Result<TwinReached> {
        let (cfg, seed, predictor) = (self.cfg, self.seed, self.predictor);
        let opts = cfg.settle_opts();
        let l = self.loaded()?;
        let bus = &mut l.bus;
        // Restore, look and warm start only set state; the settle's first step recomputes what they
        // would each recompute (bit-identical, three `mj_forward`s fewer per sample).
        bus.sim_mut().defer_forward();
        if let Some(rest) = &l.rest {
            SimulatedFace::restore_state(bus, rest)?;
        }
        let look = randomise::draw_look(&cfg.randomise, &mut sample_rng(seed, PURPOSE_LOOK, i));
        bus.sim_mut().set_appearance(&look.appearance)?;
        let t0 = Instant::now();
        let sim_t0 = bus.sim().time_secs();
        let steps0 = bus.sim().steps_total();
        let outcome =
            bus.command(&Command::all(&command))
                .and_then(|_| match cfg.sampler.strategy {
                    Strategy::Trajectory => bus
                        .step(cfg.sampler.trajectory_dt_secs)
                        .map(|()| SampleStatus::Ok),
                    _ => SimulatedFace::settle(bus, &opts, predictor).map(|rep| {
                        if rep.settled {
                            SampleStatus::Ok
                        } else {
                            SampleStatus::NotSettled
                        }
                    }),
                });
        let settle_time = t0.elapsed();
        let settle_steps = (bus.sim().steps_total() - steps0) as u32;
        let settle_ns = ((bus.sim().time_secs() - sim_t0).max(0.0) * 1e9) as u64;
        let time_ns = i * SAMPLE_SLOT_NS + settle_ns.min(SAMPLE_SLOT_NS - 1);
        let status = match outcome {
            Ok(s) => Some(s),
            Err(e) if is_divergence(&e) => None,
            Err(e) => return Err(e.into()),
        };
        Ok(TwinReached {
            command,
            look,
            status,
            settle_steps,
            time_ns,
            settle_time,
        })
    }

    fn capture(&mut self, i: u64, r: TwinReached) -> Result<(Sample, Timings)> {
        let (cfg, seed, want_skin) = (self.cfg, self.seed, self.want_skin);
        let mut camera = self.camera();
        let opts = cfg.settle_opts();
        let l = self.loaded()?;
        let (bus, inst) = (&mut l.bus, &l.inst);
        let mut t = Timings {
            settle: r.settle_time,
            ..Timings::default()
        };
        let mut randomisation = r.look.params.clone();
        randomisation.extend(inst.params.iter().map(|(k, v)| (k.clone(), *v)));
        let Some(status) = r.status else {
            let stored = Stored {
                seed,
                index: i,
                time_ns: r.time_ns,
                settle_steps: r.settle_steps,
                command: r.command,
                randomisation,
                model_hash: inst.hash.clone(),
            };
            let sample = stored.diverged(&camera.model(bus), bus);
            reset_neutral(bus, &opts)?;
            return Ok((sample, t));
        };
        let max_speed = bus.sim().max_speed();
        let t1 = Instant::now();
        let mut shot = camera.capture(bus)?;
        t.render = t1.elapsed();
        let t2 = Instant::now();
        let size = cfg.image_size_px;
        let lm = bus.sim().landmarks(size, size);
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
        let look = &r.look;
        let mut noise_rng = sample_rng(seed, PURPOSE_LOOK ^ 0xff, i);
        randomise::degrade(
            &mut shot.rgb,
            look.blur_sigma_px,
            look.noise_sigma,
            &mut noise_rng,
        );
        let (image, image_format) = match look.jpeg_quality {
            Some(q) => (randomise::encode_jpeg(&shot.rgb, q)?, "jpeg"),
            None => (facetwin_sim::encode_png(&shot.rgb)?, "png"),
        };
        t.encode = t3.elapsed();
        let pose = shot.camera.world_from_camera_cv();
        let sample = Sample {
            seed,
            index: i,
            time_ns: r.time_ns,
            status,
            settle_steps: r.settle_steps,
            max_speed,
            command: r.command.to_vec(),
            positions_si,
            positions_steps,
            image,
            image_format: image_format.into(),
            camera: intrinsics(&shot.camera),
            world_from_camera_translation_m: pose.translation_m_array(),
            world_from_camera_rotation_xyzw: pose.rotation_xyzw(),
            landmarks_px: lm.pixels,
            landmarks_world_m: lm.world_m,
            landmarks_visible: lm.visible,
            skin_vertices_m: skin,
            depth_m: cfg.depth.then_some(shot.depth_m),
            randomisation,
            model_hash: inst.hash.clone(),
            safety_events: vec![],
        };
        Ok((sample, t))
    }
}

/// What a sample stores whether or not the twin reached its command.
struct Stored {
    seed: u64,
    index: u64,
    time_ns: u64,
    settle_steps: u32,
    command: [f64; ACTUATOR_COUNT],
    randomisation: BTreeMap<String, f64>,
    model_hash: String,
}

impl Stored {
    /// The sample of a diverged simulation: no picture, no landmarks, the camera it would have
    /// had.
    fn diverged(self, cam: &CameraModel, bus: &TwinBus) -> Sample {
        let pose = cam.world_from_camera_cv();
        let state = bus.state();
        Sample {
            seed: self.seed,
            index: self.index,
            time_ns: self.time_ns,
            status: SampleStatus::Diverged,
            settle_steps: self.settle_steps,
            max_speed: f64::NAN,
            command: self.command.to_vec(),
            positions_si: state.actuators.iter().map(|a| a.position_si).collect(),
            positions_steps: state.actuators.iter().map(|a| a.position_steps).collect(),
            image: Vec::new(),
            image_format: "png".into(),
            camera: intrinsics(cam),
            world_from_camera_translation_m: pose.translation_m_array(),
            world_from_camera_rotation_xyzw: pose.rotation_xyzw(),
            landmarks_px: vec![[0.0; 2]; LANDMARK_COUNT],
            landmarks_world_m: vec![[0.0; 3]; LANDMARK_COUNT],
            landmarks_visible: vec![false; LANDMARK_COUNT],
            skin_vertices_m: None,
            depth_m: None,
            randomisation: self.randomisation,
            model_hash: self.model_hash,
            safety_events: vec![],
        }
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

fn intrinsics(cam: &CameraModel) -> CameraIntrinsics {
    CameraIntrinsics {
        width_px: cam.width_px,
        height_px: cam.height_px,
        fx_px: cam.focal_px,
        fy_px: cam.focal_px,
        cx_px: f64::from(cam.width_px) / 2.0,
        cy_px: f64::from(cam.height_px) / 2.0,
    }
}
