//! Twin simulations of recorded commands: one job is one candidate description and a list of
//! recorded samples; the twin settles each sample's actuator positions from its settled neutral
//! face and returns the landmarks' world positions. Jobs run on worker threads (one model per
//! job, loaded from a scratch folder that is removed again), and the results come back in job
//! order whatever the thread timing.
//!
//! A job may start each sample at a nearby candidate's equilibrium ([`Starts`]): the same
//! equilibrium in fewer steps. The positions are matched to the job's model by name
//! ([`FaceSim::position_names`]), not by place: moving a pad by a finite-difference step can
//! change which skin vertices it holds, and so the model's layout of positions (a vertex the pad
//! lets go gets three joints, one it takes loses them). Matched by place, such a start was refused
//! (another length) or, with the same length, put positions on the wrong joints, and the settle
//! took as many steps as from the neutral face. Where the layouts agree the start is copied as
//! it is.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use facetwin_mjcf::{ACTUATOR_COUNT, Description};
use facetwin_recordings::{Dataset, SampleStatus, StatusFilter};
use facetwin_sim::{FaceSim, SettleOptions};

use crate::error::{CollectError, Result};

/// One recorded sample, as identify uses it.
#[derive(Clone, Debug)]
pub struct Recorded {
    pub index: u64,
    /// The actuator positions reached (SI), the twin's targets.
    pub targets_si: [f64; ACTUATOR_COUNT],
    pub px: Vec<[f64; 2]>,
    pub visible: Vec<bool>,
    /// The recorded 3D landmarks (twin or variant datasets; `None` for a real robot's).
    pub world_m: Option<Vec<[f64; 3]>>,
    pub width_px: u32,
    pub height_px: u32,
}

/// The ok samples of a dataset with any visible landmark; a dataset with none is the error that
/// says how to attach them.
pub fn read(dir: &Path) -> Result<Vec<Recorded>> {
    read_with(dir, true)
}

/// Every settled sample of `dir`, with landmarks or without (a real collection's frames, which a
/// detector labels: [`super::detector_space::relabel`]).
pub fn read_frames(dir: &Path) -> Result<Vec<Recorded>> {
    read_with(dir, false)
}

fn read_with(dir: &Path, require_landmarks: bool) -> Result<Vec<Recorded>> {
    let ds = Dataset::open(dir)?;
    let mut out = Vec::new();
    for meta in ds.metadata(StatusFilter::Only(SampleStatus::Ok)) {
        let s = meta?.sample;
        if require_landmarks && !s.landmarks_visible.iter().any(|&v| v) {
            continue;
        }
        if s.positions_si.len() < ACTUATOR_COUNT {
            return Err(CollectError::ActuatorPositions {
                dir: dir.to_path_buf(),
                index: s.index,
                got: s.positions_si.len(),
                expected: ACTUATOR_COUNT,
            });
        }
        let mut targets_si = [0.0; ACTUATOR_COUNT];
        targets_si.copy_from_slice(&s.positions_si[..ACTUATOR_COUNT]);
        let world = s
            .landmarks_world_m
            .iter()
            .any(|p| p.iter().any(|x| *x != 0.0))
            .then(|| s.landmarks_world_m.clone());
        out.push(Recorded {
            index: s.index,
            targets_si,
            px: s.landmarks_px.clone(),
            visible: s.landmarks_visible.clone(),
            world_m: world,
            width_px: s.camera.width_px,
            height_px: s.camera.height_px,
        });
    }
    if out.is_empty() {
        return Err(CollectError::NoLandmarks {
            dir: dir.to_path_buf(),
        });
    }
    Ok(out)
}

/// Settle criterion of identify's simulations: tighter than `generate`'s 10 µm so that the
/// finite differences of a 0.5 mm pad offset are not settle noise. Plain steps, not the default
/// Anderson-accelerated settle: the mixed path, and so where within the tolerance a settle stops,
/// jumps with the parameters, which the finite differences read as noise. Measured with
/// `experiment sim2real`: accelerated, identification cut the held-out landmark error by 78.1 % in
/// mm (0.034 px left); with plain steps by 92.4 % (0.012 px).
pub fn settle_options() -> SettleOptions {
    SettleOptions {
        max_steps: 300,
        disp_tol_m: 3e-6,
        anderson_memory: 0,
    }
}

/// Per sample, the pose a settle starts from: a nearby candidate's settled positions and their
/// names in that candidate's model ([`FaceSim::position_names`]; empty: unknown, then a start is
/// used only where its length is the model's).
#[derive(Clone, Copy)]
pub struct Starts<'a> {
    pub qpos: &'a [Vec<f64>],
    pub names: &'a [String],
}

impl<'a> Starts<'a> {
    /// The starts of samples `a..b`.
    fn part(self, a: usize, b: usize) -> Starts<'a> {
        Starts {
            qpos: &self.qpos[a..b],
            names: self.names,
        }
    }
}

/// A job: one candidate description and the samples it simulates, each optionally starting at
/// a given pose (a nearby candidate's equilibrium: the same equilibrium in fewer steps).
pub struct Job<'a> {
    pub desc: Description,
    pub samples: &'a [Recorded],
    pub starts: Option<Starts<'a>>,
    /// Also render each settled sample at its recorded size, with this many anti-aliasing
    /// samples (`None`: no render).
    pub render_antialias: Option<u32>,
}

/// What a job returns: per sample, the landmarks' world positions and the settled `qpos`.
pub struct Outcome {
    pub world: Vec<Vec<[f64; 3]>>,
    pub qpos: Vec<Vec<f64>>,
    /// The names of `qpos`' entries (one model made every sample; empty: unknown).
    pub names: Vec<String>,
    /// Per sample, the twin's render (only for a job with `render_antialias`).
    pub images: Vec<facetwin_sim::RgbImage>,
}

impl Outcome {
    /// Its settled poses, as the starts of a nearby candidate's settles.
    pub fn starts(&self) -> Starts<'_> {
        Starts {
            qpos: &self.qpos,
            names: &self.names,
        }
    }
}

/// Runs jobs on worker threads.
pub struct Simulator {
    pub workers: usize,
    pub scratch: PathBuf,
}

impl Simulator {
    fn one(&self, job: &Job, j: usize) -> Result<Outcome> {
        let dir = self.scratch.join(format!("job-{}-{j}", std::process::id()));
        let xml = facetwin_sim::materialise(&job.desc, &dir)?;
        let loaded = FaceSim::load(&xml);
        let _ = std::fs::remove_dir_all(&dir);
        let mut sim = loaded?;
        if let Some(aa) = job.render_antialias {
            sim.set_antialias_samples(aa);
        }
        let opts = settle_options();
        sim.reset();
        let r = sim.settle(&SettleOptions {
            max_steps: 600,
            ..opts
        })?;
        if !r.settled {
            return Err(CollectError::CandidateNeutralNotSettled);
        }
        let rest = sim.save_state();
        let names = sim.position_names();
        // The starts' layout is this model's (copied as they are), another (matched by name), or
        // unknown (used where the length agrees).
        let same_layout = job.starts.map(|st| {
            if st.names.is_empty() {
                None
            } else {
                Some(st.names == names.as_slice())
            }
        });
        let mut out = Outcome {
            world: Vec::with_capacity(job.samples.len()),
            qpos: Vec::with_capacity(job.samples.len()),
            names,
            images: Vec::new(),
        };
        for (k, s) in job.samples.iter().enumerate() {
            sim.defer_forward(); // the settle's first step recomputes what these would
            sim.restore_state(&rest)?;
            sim.set_targets_si(&s.targets_si)?;
            if let Some((st, q)) = job.starts.and_then(|st| Some((st, st.qpos.get(k)?))) {
                match same_layout.flatten() {
                    Some(true) => sim.set_positions_at_rest(q)?,
                    Some(false) => {
                        sim.set_positions_at_rest_matched(st.names, q)?;
                    }
                    None if q.len() == sim.positions().len() => sim.set_positions_at_rest(q)?,
                    None => {}
                }
            }
            sim.settle(&opts)
                .map_err(|source| CollectError::SimulateSample {
                    index: s.index,
                    source,
                })?;
            out.world
                .push(sim.landmarks(s.width_px, s.height_px).world_m);
            out.qpos.push(sim.positions().to_vec());
            if job.render_antialias.is_some() {
                out.images.push(sim.render_rgb(s.width_px, s.height_px)?);
            }
        }
        Ok(out)
    }

    /// Every job's outcome, in job order; `on_done` is called once per finished job.
    pub fn run(&self, jobs: &[Job], on_done: &(dyn Fn() + Sync)) -> Result<Vec<Outcome>> {
        self.run_each(jobs, on_done)?.into_iter().collect()
    }

    /// Runs jobs on worker threads and keeps each job's own outcome: one job's failure (a
    /// description the generator refuses, a pose that does not settle) does not fail the others.
    /// The outer error is the runner's own (scratch folder, a worker that panicked).
    pub fn run_each(
        &self,
        jobs: &[Job],
        on_done: &(dyn Fn() + Sync),
    ) -> Result<Vec<Result<Outcome>>> {
        std::fs::create_dir_all(&self.scratch)
            .map_err(CollectError::io("cannot create", &self.scratch))?;
        let next = AtomicUsize::new(0);
        let results: Mutex<Vec<Option<Result<Outcome>>>> =
            Mutex::new((0..jobs.len()).map(|_| None).collect());
        std::thread::scope(|s| {
            for _ in 0..self.workers.clamp(1, jobs.len().max(1)) {
                s.spawn(|| {
                    loop {
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        if j >= jobs.len() {
                            break;
                        }
                        let r = self.one(&jobs[j], j);
                        on_done();
                        if let Ok(mut g) = results.lock() {
                            g[j] = Some(r);
                        }
                    }
                });
            }
        });
        let results = results
            .into_inner()
            .map_err(|_| CollectError::SimulationWorkerPanicked)?;
        Ok(results
            .into_iter()
            .enumerate()
            .map(|(j, r)| r.unwrap_or(Err(CollectError::SimulationJobNeverRan { job: j })))
            .collect())
    }

    /// One description over all `samples`, split across the workers; outcomes joined in order.
    pub fn run_split(
        &self,
        desc: &Description,
        samples: &[Recorded],
        starts: Option<Starts>,
    ) -> Result<Outcome> {
        self.run_split_rendered(desc, samples, starts, None)
    }

    /// [`Simulator::run_split`], rendering each sample too when `render_antialias` is set.
    pub fn run_split_rendered(
        &self,
        desc: &Description,
        samples: &[Recorded],
        starts: Option<Starts>,
        render_antialias: Option<u32>,
    ) -> Result<Outcome> {
        let n = samples.len();
        let chunk = n.div_ceil(self.workers.max(1)).max(1);
        let jobs: Vec<Job> = (0..n)
            .step_by(chunk)
            .map(|a| {
                let b = (a + chunk).min(n);
                Job {
                    desc: desc.clone(),
                    samples: &samples[a..b],
                    starts: starts.map(|s| s.part(a, b)),
                    render_antialias,
                }
            })
            .collect();
        let mut out = Outcome {
            world: Vec::with_capacity(n),
            qpos: Vec::with_capacity(n),
            names: Vec::new(),
            images: Vec::new(),
        };
        for o in self.run(&jobs, &|| {})? {
            out.world.extend(o.world);
            out.qpos.extend(o.qpos);
            out.names = o.names;
            out.images.extend(o.images);
        }
        Ok(out)
    }
}
