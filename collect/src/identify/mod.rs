//! `facetwin identify DATASET --description BASE.toml --out FITTED.toml`: real2sim. Fits the
//! physical parameters of a robot description to a recorded dataset of commands and landmarks,
//! so that twin simulations of the recorded commands put the landmarks where the camera saw them.
//!
//! **What is fitted** ([`params`]): the camera's pose and field of view; per linkage anchor, the
//! pad's offset on the skin (y, z) and its pull direction (two tilts across it); the silicone's
//! membrane stiffness, the jaw servo's stiffness, the soft tissue's foundation stiffness and the
//! couplers' stiffness (log-scales; the last two because a real robot's tissue and couplers are
//! not the description's, and the identifiability report says whether the landmarks see them).
//! The skin stretches and bends
//! (`elastic2d="both"`): its membrane stiffness goes as `E·t` and its bending as `E·t³`. Identify
//! scales `E` at the base thickness (one log-scale), so stretch and bending move together; telling
//! them apart would need the thickness as a parameter of its own, which the landmarks barely see
//! (the identifiability section of the report says how much each direction is seen).
//!
//! **How** (a choice, justified by cost): Levenberg-Marquardt on the landmark reprojection error
//! (pixels) of the fit samples, plus a weak prior toward the base (one prior standard deviation
//! costs as much as 1 px on one landmark coordinate; it only decides directions the data leave
//! free). The camera's columns of the Jacobian are cheap: reproject the simulated 3D landmarks,
//! no re-simulation. The 92 physical columns are forward differences, one twin simulation of
//! every fit sample per column, run on the worker threads and warm-started at the current
//! equilibrium of each sample, its positions matched by name where the step changed the model's
//! layout ([`simulate`]); each column still generates and compiles its own model, as a pad's
//! offset moves a skin vertex and its pull turns the pad's joints (docs/sim-to-real.md has the
//! time this takes). A gradient-free method (CMA-ES,
//! Nelder-Mead) would need hundreds of such simulations per step on 96 parameters; LM needs one
//! Jacobian and a few trial steps per iteration. Before the first iteration the camera alone is
//! fitted to the base twin's landmarks (reprojection only), and after every accepted step again.
//! Both fits are iterated by the project's one solver, `facetwin-lsq` (`lsq::minimise` for the
//! camera, one `lsq::iterate` per checkpointed iteration for the rest; each with its own rules,
//! `CAMERA_LSQ` and `physical_lsq`); [`Identified::log`] is its log.
//!
//! **Held out**: of a dataset, the samples of the project's test split (`facetwin_models::split`,
//! passed in as [`RunOptions::held_out`] so that this crate does not link the learning crate) are
//! never fitted; the report gives the landmark error before (the base description) and after on
//! them, in pixels and, where the dataset has 3D landmarks (twin or variant data), in mm.
//!
//! **Resume**: after every iteration the state (parameters, damping, costs) is written
//! atomically to `FITTED.toml.identify.json`; a killed run started again continues from the last
//! finished iteration (the checkpoint's key names the base description and the fit samples, so a
//! different problem never resumes from it). Same inputs, same fitted bytes: jobs are
//! deterministic and gathered in order.

pub mod detector_space;
pub mod identifiability;
pub mod params;
pub mod simulate;

use std::path::{Path, PathBuf};
use std::time::Instant;

use facetwin_lsq as lsq;
use facetwin_mjcf::{Description, vec3};
use serde::{Deserialize, Serialize};

use crate::error::{CollectError, Result};

use detector_space::{GapReport, LandmarkSpace};
use facetwin_instruments::Detector;
use params::{CAMERA_PARAMS, CameraPose, Space};
use simulate::{Job, Outcome, Recorded, Simulator};

/// Options of one identification.
#[derive(Clone, Debug)]
pub struct Options {
    pub iterations: usize,
    pub workers: usize,
    /// Where the checkpoint goes (`None`: no checkpoint, no resume).
    pub checkpoint: Option<PathBuf>,
    /// Scratch folder for the candidate models (removed job by job).
    pub scratch: PathBuf,
    pub quiet: bool,
    /// Which landmarks are compared ([`detector_space`]).
    pub landmarks: LandmarkSpace,
    /// The dataset's anti-aliasing ([`crate::observation::Observation`]): the twin's renders
    /// for the detector are made the way the robot's frames were.
    pub antialias_samples: u32,
}

/// Landmark error of a description against recorded samples.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct LandmarkError {
    /// Mean distance over visible landmarks, in pixels of the recorded images.
    pub mean_px: f64,
    /// Mean 3D distance (mm) where the samples have recorded 3D landmarks.
    pub mean_mm: Option<f64>,
    /// The same split into the part across the camera's view (the head frame's y and z, which
    /// one camera sees) and along it (x, depth, which a single view cannot see).
    #[serde(default)]
    pub mean_mm_across_view: Option<f64>,
    #[serde(default)]
    pub mean_mm_along_view: Option<f64>,
    pub samples: usize,
}

impl LandmarkError {
    /// `0.123 px, 0.456 mm (0.100 across the view, 0.400 along it)`.
    pub fn describe(&self) -> String {
        let mut s = format!("{:.3} px", self.mean_px);
        if let Some(m) = self.mean_mm {
            s.push_str(&format!(", {m:.3} mm"));
        }
        if let (Some(a), Some(b)) = (self.mean_mm_across_view, self.mean_mm_along_view) {
            s.push_str(&format!(" ({a:.3} across the view, {b:.3} along it)"));
        }
        s
    }
}

/// Result of [`identify`].
pub struct Identified {
    pub fitted: Description,
    pub theta: Vec<f64>,
    pub theta0: Vec<f64>,
    pub names: Vec<String>,
    pub fit_cost_px2: Vec<f64>,
    pub heldout_before: Option<LandmarkError>,
    pub heldout_after: Option<LandmarkError>,
    pub fit_before: LandmarkError,
    pub fit_after: LandmarkError,
    pub simulations: usize,
    /// What the landmarks pin down, from the last iteration's Jacobian (a resumed run's from its
    /// checkpoint; `None` only when no iteration ever ran, or from a checkpoint older than this
    /// field).
    pub identifiability: Option<identifiability::Identifiability>,
    pub landmarks: LandmarkSpace,
    /// In the detector's space: how far the detector's points sit from the twin's exact ones.
    pub label_gap: Option<GapReport>,
    /// The solver's log of the iterations run in this process (a resumed run's start after the
    /// checkpoint's; the checkpoint keeps the costs).
    pub log: Vec<lsq::Iteration>,
}

#[derive(Serialize, Deserialize)]
struct Checkpoint {
    key: String,
    /// For reading; the exact values are `theta_bits` (JSON text does not round-trip every f64).
    theta: Vec<f64>,
    #[serde(default)]
    theta_bits: Vec<u64>,
    lambda: f64,
    iteration: usize,
    costs: Vec<f64>,
    done: bool,
    /// The fit samples' settled state at `theta`, exact (`f64::to_bits`): the next iteration's
    /// simulations start from it, so a resumed run takes the very steps an unbroken one does.
    #[serde(default)]
    state_qpos_bits: Vec<Vec<u64>>,
    #[serde(default)]
    state_world_bits: Vec<Vec<[u64; 3]>>,
    /// The names of the state's positions ([`simulate::Outcome::names`]; empty in an older
    /// checkpoint).
    #[serde(default)]
    state_names: Vec<String>,
    /// The identifiability analysis of the last iteration's Jacobian, so that a finished run
    /// resumed reports it too (`None` in an older checkpoint).
    #[serde(default)]
    identifiability: Option<identifiability::Identifiability>,
}

impl Checkpoint {
    /// Records the settled state the next iteration starts from.
    fn keep_state(&mut self, s: &simulate::Outcome) {
        self.state_qpos_bits = s
            .qpos
            .iter()
            .map(|q| q.iter().map(|x| x.to_bits()).collect())
            .collect();
        self.state_world_bits = s
            .world
            .iter()
            .map(|w| w.iter().map(|p| p.map(f64::to_bits)).collect())
            .collect();
        self.state_names = s.names.clone();
    }

    /// The recorded state, if it is one of `samples` samples.
    fn state(&self, samples: usize) -> Option<simulate::Outcome> {
        (self.state_qpos_bits.len() == samples && self.state_world_bits.len() == samples).then(
            || simulate::Outcome {
                images: Vec::new(),
                qpos: self
                    .state_qpos_bits
                    .iter()
                    .map(|q| q.iter().map(|b| f64::from_bits(*b)).collect())
                    .collect(),
                world: self
                    .state_world_bits
                    .iter()
                    .map(|w| w.iter().map(|p| p.map(f64::from_bits)).collect())
                    .collect(),
                names: self.state_names.clone(),
            },
        )
    }
}

/// FNV-1a over the base description and the fit samples' indices and landmarks: the
/// checkpoint belongs to this problem only.
fn key(space: &Space, fit: &[Recorded]) -> Result<String> {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(space.base.to_toml()?.as_bytes());
    for s in fit {
        eat(&s.index.to_le_bytes());
        for p in &s.px {
            eat(&p[0].to_le_bytes());
            eat(&p[1].to_le_bytes());
        }
    }
    Ok(format!("{h:016x}"))
}

fn save(path: &Path, c: &mut Checkpoint) -> Result<()> {
    c.theta_bits = c.theta.iter().map(|x| x.to_bits()).collect();
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_vec_pretty(c)?)
        .map_err(CollectError::io("cannot write", &tmp))?;
    std::fs::rename(&tmp, path).map_err(CollectError::io("cannot write", path))
}

/// The data residuals (px): per sample and visible landmark, projected minus recorded, x and y.
fn data_residuals(cam: &CameraPose, world: &[Vec<[f64; 3]>], rec: &[Recorded]) -> Vec<f64> {
    let mut r = Vec::new();
    for (w, s) in world.iter().zip(rec) {
        let (wd, ht) = (f64::from(s.width_px), f64::from(s.height_px));
        for (l, p) in w.iter().enumerate() {
            if s.visible.get(l).copied().unwrap_or(false) && l < s.px.len() {
                let q = cam.project(*p, wd, ht);
                r.push(q[0] - s.px[l][0]);
                r.push(q[1] - s.px[l][1]);
            }
        }
    }
    r
}

fn prior_residuals(space: &Space, theta: &[f64]) -> Vec<f64> {
    let theta0 = space.initial();
    (0..space.len())
        .filter(|&i| space.active[i])
        .map(|i| (theta[i] - theta0[i]) / space.step_and_sigma(i).1)
        .collect()
}

fn residuals(space: &Space, theta: &[f64], world: &[Vec<[f64; 3]>], rec: &[Recorded]) -> Vec<f64> {
    let mut r = data_residuals(&space.camera(theta), world, rec);
    r.extend(prior_residuals(space, theta));
    r
}

fn cost(r: &[f64]) -> f64 {
    r.iter().map(|x| x * x).sum()
}

/// Mean landmark error of simulated landmarks against the recording.
pub fn landmark_error(
    cam: &CameraPose,
    world: &[Vec<[f64; 3]>],
    rec: &[Recorded],
) -> LandmarkError {
    let (mut px, mut npx, mut mm, mut nmm) = (0.0, 0usize, 0.0, 0usize);
    let (mut across, mut along) = (0.0, 0.0);
    for (w, s) in world.iter().zip(rec) {
        let (wd, ht) = (f64::from(s.width_px), f64::from(s.height_px));
        for (l, p) in w.iter().enumerate() {
            if !(s.visible.get(l).copied().unwrap_or(false) && l < s.px.len()) {
                continue;
            }
            let q = cam.project(*p, wd, ht);
            px += (q[0] - s.px[l][0]).hypot(q[1] - s.px[l][1]);
            npx += 1;
            if let Some(rw) = s.world_m.as_ref().and_then(|v| v.get(l)) {
                let d = vec3::sub(*p, *rw);
                mm += vec3::norm(d) * 1e3;
                across += d[1].hypot(d[2]) * 1e3;
                along += d[0].abs() * 1e3;
                nmm += 1;
            }
        }
    }
    LandmarkError {
        mean_px: px / npx.max(1) as f64,
        mean_mm: (nmm > 0).then(|| mm / nmm as f64),
        mean_mm_across_view: (nmm > 0).then(|| across / nmm as f64),
        mean_mm_along_view: (nmm > 0).then(|| along / nmm as f64),
        samples: rec.len(),
    }
}

/// The camera-only fit's rules: damping from `1e-3`, ×10 on an unsolvable step, ×4 on a
/// rejected one, ÷3 (floor `1e-9`) on an accepted one, 8 trials an iteration, 60 iterations at
/// most, done when an accepted step lowers the cost by `1e-10` of it or less.
const CAMERA_LSQ: lsq::Options = lsq::Options {
    initial_lambda: 1e-3,
    accept: lsq::Shrink::DividedBy(3.0),
    lambda_floor: 1e-9,
    reject_factor: 4.0,
    singular_factor: 10.0,
    trials: 8,
    stop: lsq::Stop::Decrease { fraction: 1e-10 },
    max_iterations: 60,
};

/// The fit over twin simulations' rules: damping from `1e-2`, ×10 on an unsolvable step, ×4 on
/// a rejected one or one whose simulation fails, ÷3 (floor `1e-7`) on an accepted one, 4 trials
/// an iteration (each one simulation of every fit sample), done when the relative decrease falls
/// below `1e-3`.
fn physical_lsq(iterations: usize) -> lsq::Options {
    lsq::Options {
        initial_lambda: 1e-2,
        accept: lsq::Shrink::DividedBy(3.0),
        lambda_floor: 1e-7,
        reject_factor: 4.0,
        singular_factor: 10.0,
        trials: 4,
        stop: lsq::Stop::RelativeDecrease {
            tolerance: 1e-3,
            floor: 1e-12,
        },
        max_iterations: iterations,
    }
}

/// Camera-only Levenberg-Marquardt on fixed simulated landmarks (reprojection only).
fn fit_camera(space: &Space, theta: &mut [f64], world: &[Vec<[f64; 3]>], rec: &[Recorded]) {
    if !space.camera_active() {
        return;
    }
    let r = residuals(space, theta, world, rec);
    let c = cost(&r);
    let mut problem = CameraFit {
        space,
        world,
        rec,
        theta: theta.to_vec(),
        r,
        normal: None,
        candidate: None,
    };
    lsq::minimise(&mut problem, c, &CAMERA_LSQ);
    theta.copy_from_slice(&problem.theta);
}

/// The camera-only fit as the solver sees it: the camera's columns by forward differences of
/// the reprojection (the landmarks stay where they are).
struct CameraFit<'a> {
    space: &'a Space,
    world: &'a [Vec<[f64; 3]>],
    rec: &'a [Recorded],
    theta: Vec<f64>,
    r: Vec<f64>,
    normal: Option<lsq::normal::Columns>,
    candidate: Option<(Vec<f64>, Vec<f64>)>,
}

impl lsq::Problem for CameraFit<'_> {
    fn linearise(&mut self) {
        let h = 1e-6;
        let cols: Vec<Vec<f64>> = (0..CAMERA_PARAMS)
            .map(|i| {
                let mut t = self.theta.clone();
                t[i] += h;
                residuals(self.space, &t, self.world, self.rec)
                    .iter()
                    .zip(&self.r)
                    .map(|(a, b)| (a - b) / h)
                    .collect()
            })
            .collect();
        self.normal = Some(lsq::normal::Columns::new(&cols, &self.r));
    }
}

impl lsq::Trials for CameraFit<'_> {
    fn step(&mut self, lambda: f64) -> Option<Vec<f64>> {
        self.normal.as_ref()?.step(lambda)
    }

    fn trial(&mut self, step: &[f64]) -> Option<f64> {
        let mut t = self.theta.clone();
        for (x, dx) in t.iter_mut().zip(step) {
            *x += dx;
        }
        let r = residuals(self.space, &t, self.world, self.rec);
        let c = cost(&r);
        self.candidate = Some((t, r));
        Some(c)
    }

    fn accept(&mut self) {
        if let Some((t, r)) = self.candidate.take() {
            self.theta = t;
            self.r = r;
        }
    }
}

/// The trial steps of one iteration over twin simulations, from the Jacobian of its columns:
/// each candidate is one simulation of every fit sample (warm-started at the current
/// equilibrium), with the camera refitted to it.
struct PhysicalTrials<'a> {
    space: &'a Space,
    sim: &'a Simulator,
    fit: &'a [Recorded],
    theta: &'a [f64],
    /// The parameter of each column.
    columns: &'a [usize],
    starts: simulate::Starts<'a>,
    normal: lsq::normal::Columns,
    simulations: usize,
    candidate: Option<(Vec<f64>, Outcome)>,
    accepted: Option<(Vec<f64>, Outcome)>,
    quiet: bool,
    /// Trial steps made so far this iteration (each one after the first follows a rejection).
    tried: usize,
}

impl lsq::Trials for PhysicalTrials<'_> {
    fn step(&mut self, lambda: f64) -> Option<Vec<f64>> {
        let step = self.normal.step(lambda)?;
        // Every trial after the first of an iteration follows a rejected one: the trust region
        // halves (the damping grows too, which turns the step toward the gradient).
        let radius = 0.5f64.powi(self.tried as i32);
        self.tried += 1;
        let (step, scale) = self.space.bounded_step(self.columns, &step, radius);
        if scale < 1.0 && !self.quiet {
            eprintln!(
                "identify: trial step at damping {lambda:.1e} scaled by {scale:.3} to the trust region ({radius} of it)"
            );
        }
        Some(step)
    }

    fn trial(&mut self, step: &[f64]) -> Option<f64> {
        let mut t = self.theta.to_vec();
        for (&i, di) in self.columns.iter().zip(step) {
            t[i] += di;
        }
        let trial = self
            .sim
            .run_split(&self.space.apply(&t), self.fit, Some(self.starts));
        self.simulations += self.fit.len();
        let trial = match trial {
            Ok(t) => t,
            Err(e) => {
                // A rejected trial: the damping grows and the next one is shorter.
                if !self.quiet {
                    eprintln!("identify: trial step refused ({e})");
                }
                return None;
            }
        };
        fit_camera(self.space, &mut t, &trial.world, self.fit);
        let c = cost(&residuals(self.space, &t, &trial.world, self.fit));
        self.candidate = Some((t, trial));
        Some(c)
    }

    fn accept(&mut self) {
        self.accepted = self.candidate.take();
    }
}

/// Per sample, the detector's points (`None`: no face found).
type Detected = Vec<Option<Vec<[f64; 2]>>>;

/// The landmark error of a simulated outcome: in the detector's space (`det`), its pixels are the
/// twin's rendered and detected points against the recorded ones; the mm (exact 3D landmarks,
/// where recorded) are the same either way. Also returns the detected points.
fn scored(
    cam: &CameraPose,
    out: &Outcome,
    rec: &[Recorded],
    det: Option<&Detector>,
) -> Result<(LandmarkError, Option<Detected>)> {
    let mut e = landmark_error(cam, &out.world, rec);
    let Some(det) = det else {
        return Ok((e, None));
    };
    let twin = detector_space::detect_renders(det, &out.images)?;
    e.mean_px = detector_space::detector_error_px(rec, &twin).unwrap_or(f64::NAN);
    Ok((e, Some(twin)))
}

/// Identifies `space`'s parameters from `fit`; scores on `heldout` before and after. In the
/// detector's space ([`Options::landmarks`]) the samples' landmarks must be the detector's
/// ([`detector_space::relabel`]).
pub fn identify(
    space: &Space,
    fit: &[Recorded],
    heldout: &[Recorded],
    opts: &Options,
) -> Result<Identified> {
    if fit.is_empty() {
        return Err(CollectError::NothingToFit);
    }
    let detector = match opts.landmarks {
        LandmarkSpace::Detector => Some(detector_space::open_for(fit[0].width_px)?),
        LandmarkSpace::Exact => None,
    };
    let render = detector.as_ref().map(|_| opts.antialias_samples);
    let fit_recorded = fit;
    let sim = Simulator {
        workers: opts.workers,
        scratch: opts.scratch.clone(),
    };
    let say = |m: String| {
        if !opts.quiet {
            eprintln!("{m}");
        }
    };
    let theta0 = space.initial();
    let mut simulations = 0usize;
    let base = sim.run_split_rendered(&space.base, fit, None, render)?;
    simulations += fit.len();
    let (fit_before, base_detected) =
        scored(&space.camera(&theta0), &base, fit, detector.as_ref())?;
    // In the detector's space the fit compares exact projections with the recorded points moved
    // by the twin's own label gap (detector_space's docs).
    let shifted;
    let mut label_gap = None;
    let fit: &[Recorded] = match (&detector, &base_detected) {
        (Some(det), Some(twin)) => {
            let exact = detector_space::exact_px(&space.camera(&theta0), &base.world, fit);
            let commands = detector_space::label_gap(twin, &exact);
            if commands.samples == 0 {
                return Err(CollectError::TwinFaceNotDetected);
            }
            let mut neutral_sample = fit[0].clone();
            for (t, a) in neutral_sample
                .targets_si
                .iter_mut()
                .zip(facetwin_mjcf::actuators::ACTUATORS.iter())
            {
                *t = a.neutral_si();
            }
            let neutral_sample = [neutral_sample];
            let n = sim.run_split_rendered(&space.base, &neutral_sample, None, render)?;
            simulations += 1;
            let neutral = detector_space::label_gap(
                &detector_space::detect_renders(det, &n.images)?,
                &detector_space::exact_px(&space.camera(&theta0), &n.world, &neutral_sample),
            );
            say(format!(
                "identify: detector space; the detector sits {:.2} px from the twin's exact landmarks at neutral, {:.2} px (p90 {:.2}) across the {} fit commands",
                neutral.mean_px, commands.mean_px, commands.p90_px, commands.samples
            ));
            label_gap = Some(GapReport {
                neutral,
                commands,
                fitted_commands: None,
            });
            shifted = detector_space::shift_targets(fit, twin, &exact);
            &shifted
        }
        _ => fit,
    };
    let k = key(space, fit)?;
    let lsq_opts = physical_lsq(opts.iterations);
    let mut log = Vec::new();
    let resumed = opts
        .checkpoint
        .as_ref()
        .filter(|p| p.exists())
        .and_then(|p| std::fs::read(p).ok())
        .and_then(|b| serde_json::from_slice::<Checkpoint>(&b).ok())
        .filter(|c| c.key == k && c.theta.len() == space.len())
        .map(|mut c| {
            if c.theta_bits.len() == c.theta.len() {
                c.theta = c.theta_bits.iter().map(|b| f64::from_bits(*b)).collect();
            }
            c
        });
    let mut ck = match resumed {
        Some(c) => {
            say(format!(
                "identify: resuming after iteration {} (cost {:.1} px²)",
                c.iteration,
                c.costs.last().copied().unwrap_or(f64::NAN)
            ));
            c
        }
        None => {
            let mut theta = theta0.clone();
            fit_camera(space, &mut theta, &base.world, fit);
            let c = cost(&residuals(space, &theta, &base.world, fit));
            say(format!(
                "identify: base twin {:.3} px mean on {} fit samples; camera alone {:.3} px (exact projections)",
                fit_before.mean_px,
                fit.len(),
                landmark_error(&space.camera(&theta), &base.world, fit).mean_px
            ));
            Checkpoint {
                key: k,
                theta,
                theta_bits: Vec::new(),
                lambda: lsq_opts.initial_lambda,
                iteration: 0,
                costs: vec![c],
                done: false,
                state_qpos_bits: Vec::new(),
                state_world_bits: Vec::new(),
                state_names: Vec::new(),
                identifiability: None,
            }
        }
    };
    if let Some(p) = &opts.checkpoint {
        save(p, &mut ck)?;
    }
    let phys: Vec<usize> = (CAMERA_PARAMS..space.len())
        .filter(|&i| space.active[i])
        .collect();
    let cam_cols = if space.camera_active() {
        CAMERA_PARAMS
    } else {
        0
    };
    let mut current = if ck.iteration == 0 {
        base
    } else if let Some(state) = ck.state(fit.len()) {
        state
    } else {
        // A checkpoint without the state (an older one): settle from rest, close to but not
        // bit for bit where an unbroken run would have been.
        simulations += fit.len();
        sim.run_split(&space.apply(&ck.theta), fit, None)?
    };
    let mut analysis = ck.identifiability.clone();
    while !ck.done && ck.iteration < lsq_opts.max_iterations {
        let t0 = Instant::now();
        let theta = ck.theta.clone();
        let r0 = residuals(space, &theta, &current.world, fit);
        let c0 = cost(&r0);
        // Jacobian: camera columns by reprojection, physical ones by forward differences.
        let mut cols: Vec<Vec<f64>> = Vec::with_capacity(space.len());
        for i in 0..cam_cols {
            let h = 1e-6;
            let mut t = theta.clone();
            t[i] += h;
            let r = residuals(space, &t, &current.world, fit);
            cols.push(r.iter().zip(&r0).map(|(a, b)| (a - b) / h).collect());
        }
        let jobs: Vec<Job> = phys
            .iter()
            .map(|&i| {
                let mut t = theta.clone();
                t[i] += space.step_and_sigma(i).0;
                Job {
                    desc: space.apply(&t),
                    samples: fit,
                    starts: Some(current.starts()),
                    render_antialias: None,
                }
            })
            .collect();
        let bar = if opts.quiet {
            indicatif::ProgressBar::hidden()
        } else {
            indicatif::ProgressBar::new(jobs.len() as u64)
        };
        bar.set_message(format!("iteration {}: Jacobian", ck.iteration + 1));
        let outs = sim.run_each(&jobs, &|| bar.inc(1))?;
        bar.finish_and_clear();
        simulations += jobs.len() * fit.len();
        // A forward step the generator refuses (it would put two pads on one skin vertex) or
        // that does not settle is taken backward instead. A parameter that can move neither way
        // gets a zero column: the step leaves it where it is this iteration.
        let refused: Vec<usize> = (0..outs.len()).filter(|&k| outs[k].is_err()).collect();
        let back_jobs: Vec<Job> = refused
            .iter()
            .map(|&k| {
                let mut t = theta.clone();
                t[phys[k]] -= space.step_and_sigma(phys[k]).0;
                Job {
                    desc: space.apply(&t),
                    samples: fit,
                    starts: Some(current.starts()),
                    render_antialias: None,
                }
            })
            .collect();
        let back = sim.run_each(&back_jobs, &|| {})?;
        simulations += back_jobs.len() * fit.len();
        let names = space.names();
        for (k, (&i, o)) in phys.iter().zip(&outs).enumerate() {
            let h = space.step_and_sigma(i).0;
            let (sign, world) = match o {
                Ok(o) => (1.0, Some(&o.world)),
                Err(forward) => {
                    let b = refused
                        .iter()
                        .position(|&x| x == k)
                        .and_then(|j| back.get(j));
                    match b {
                        Some(Ok(o)) => (-1.0, Some(&o.world)),
                        _ => {
                            say(format!(
                                "identify: {} cannot move either way this iteration ({forward}); held",
                                names.get(i).map_or("?", String::as_str)
                            ));
                            (1.0, None)
                        }
                    }
                }
            };
            let col = match world {
                Some(w) => {
                    let mut t = theta.clone();
                    t[i] += sign * h;
                    let r = residuals(space, &t, w, fit);
                    r.iter().zip(&r0).map(|(a, b)| sign * (a - b) / h).collect()
                }
                None => vec![0.0; r0.len()],
            };
            cols.push(col);
        }
        let columns: Vec<usize> = (0..cam_cols).chain(phys.iter().copied()).collect();
        analysis = Some(identifiability::analyse(
            &cols,
            r0.len() - prior_residuals(space, &theta).len(),
            &columns
                .iter()
                .map(|&i| space.step_and_sigma(i).1)
                .collect::<Vec<_>>(),
            &columns
                .iter()
                .map(|&i| names.get(i).cloned().unwrap_or_default())
                .collect::<Vec<_>>(),
        ));
        // Trial steps: accept the first that lowers the cost.
        let mut trials = PhysicalTrials {
            space,
            sim: &sim,
            fit,
            theta: &theta,
            columns: &columns,
            starts: current.starts(),
            normal: lsq::normal::Columns::new(&cols, &r0),
            simulations: 0,
            candidate: None,
            accepted: None,
            quiet: opts.quiet,
            tried: 0,
        };
        let it = lsq::iterate(&mut trials, c0, &mut ck.lambda, &lsq_opts);
        simulations += trials.simulations;
        if let Some((t, trial)) = trials.accepted {
            ck.theta = t;
            current = trial;
        }
        ck.iteration += 1;
        let c = it.cost;
        ck.costs.push(c);
        ck.done = it.done;
        log.push(it);
        say(format!(
            "identify: iteration {} cost {:.1} -> {:.1} px² ({:.2} px mean), lambda {:.1e}, {:.1} s",
            ck.iteration,
            c0,
            c,
            landmark_error(&space.camera(&ck.theta), &current.world, fit).mean_px,
            ck.lambda,
            t0.elapsed().as_secs_f64()
        ));
        if let Some(p) = &opts.checkpoint {
            ck.keep_state(&current);
            ck.identifiability = analysis.clone();
            save(p, &mut ck)?;
        }
    }
    let fitted = space.apply(&ck.theta);
    let fit_after = match &detector {
        None => landmark_error(&space.camera(&ck.theta), &current.world, fit),
        Some(det) => {
            // The fitted twin's settled state of these commands is `current`'s: settled from it,
            // each sample only needs its render.
            let a =
                sim.run_split_rendered(&fitted, fit_recorded, Some(current.starts()), render)?;
            simulations += fit.len();
            let (e, twin) = scored(&space.camera(&ck.theta), &a, fit_recorded, Some(det))?;
            if let (Some(g), Some(twin)) = (label_gap.as_mut(), twin) {
                let exact =
                    detector_space::exact_px(&space.camera(&ck.theta), &a.world, fit_recorded);
                g.fitted_commands = Some(detector_space::label_gap(&twin, &exact));
            }
            e
        }
    };
    let (heldout_before, heldout_after) = if heldout.is_empty() {
        (None, None)
    } else {
        let b = sim.run_split_rendered(&space.base, heldout, None, render)?;
        let a = sim.run_split_rendered(&fitted, heldout, None, render)?;
        simulations += 2 * heldout.len();
        (
            Some(scored(&space.camera(&theta0), &b, heldout, detector.as_ref())?.0),
            Some(scored(&space.camera(&ck.theta), &a, heldout, detector.as_ref())?.0),
        )
    };
    Ok(Identified {
        fitted,
        theta: ck.theta,
        theta0,
        names: space.names(),
        fit_cost_px2: ck.costs,
        heldout_before,
        heldout_after,
        fit_before,
        fit_after,
        simulations,
        identifiability: analysis,
        landmarks: opts.landmarks,
        label_gap,
        log,
    })
}

/// The fit and held-out samples of a dataset: the samples whose index `held_out` names (the
/// project's test split) are held out; the rest is fitted, at most `max_fit` of it (in index
/// order).
pub fn split_samples(
    all: Vec<Recorded>,
    max_fit: usize,
    held_out: fn(u64) -> bool,
) -> (Vec<Recorded>, Vec<Recorded>) {
    let (held, mut fit): (Vec<Recorded>, Vec<Recorded>) =
        all.into_iter().partition(|s| held_out(s.index));
    fit.truncate(max_fit);
    (fit, held)
}

/// The report of an identification: every parameter before and after, the errors, the time.
pub fn report_md(space: &Space, id: &Identified, wall_secs: f64) -> String {
    let mut md = String::from("# identify: fitted parameters\n\n");
    if id.landmarks == LandmarkSpace::Detector {
        md.push_str(
            "Landmarks: **the detector's** (68 iBUG points) on the recorded frames and on the twin's renders \
             alike; pixel errors below are between detected points, mm errors between exact 3D landmarks.\n\n",
        );
    }
    let e = |x: &Option<LandmarkError>| x.map_or("–".to_string(), |e| e.describe());
    md.push_str(&format!(
        "Landmark error (mean over visible landmarks), base description → fitted:\n\n| samples | before | after |\n|---|---|---|\n| fitted ({}) | {} | {} |\n| held out ({}) | {} | {} |\n\n",
        id.fit_before.samples,
        e(&Some(id.fit_before)),
        e(&Some(id.fit_after)),
        id.heldout_before.map_or(0, |h| h.samples),
        e(&id.heldout_before),
        e(&id.heldout_after),
    ));
    if let (Some(b), Some(a)) = (id.heldout_before, id.heldout_after) {
        md.push_str(&format!(
            "Held-out error cut by {:.1} % in px{}{}.\n\n",
            100.0 * (1.0 - a.mean_px / b.mean_px),
            match (b.mean_mm, a.mean_mm) {
                (Some(x), Some(y)) => format!(" and {:.1} % in mm", 100.0 * (1.0 - y / x)),
                _ => String::new(),
            },
            match (b.mean_mm_across_view, a.mean_mm_across_view) {
                (Some(x), Some(y)) => format!(
                    " ({:.1} % across the camera's view, what one camera sees)",
                    100.0 * (1.0 - y / x)
                ),
                _ => String::new(),
            }
        ));
    }
    md.push_str(&format!(
        "{} LM iterations (cost in px²: {}), {} twin settles, {wall_secs:.0} s wall time.\n\n",
        id.fit_cost_px2.len().saturating_sub(1),
        id.fit_cost_px2
            .iter()
            .map(|c| format!("{c:.0}"))
            .collect::<Vec<_>>()
            .join(" → "),
        id.simulations
    ));
    let (b, f) = (&space.base, &id.fitted);
    md.push_str("| parameter | before | after |\n|---|---|---|\n");
    let v3 = |v: [f64; 3]| format!("[{:.4}, {:.4}, {:.4}]", v[0], v[1], v[2]);
    md.push_str(&format!(
        "| camera.pos_m | {} | {} |\n| camera.target_m | {} | {} |\n| camera.fovy_deg | {:.3} | {:.3} |\n",
        v3(b.camera.pos_m),
        v3(f.camera.pos_m),
        v3(b.camera.target_m),
        v3(f.camera.target_m),
        b.camera.fovy_deg,
        f.camera.fovy_deg
    ));
    md.push_str(&format!(
        "| silicone E·t (N/m; written as young_pa at the base thickness {} mm) | {:.1} | {:.1} |\n| sim.jaw_kp (N m/rad) | {:.0} | {:.0} |\n",
        b.silicone.thickness_m * 1e3,
        b.silicone.young_pa * b.silicone.thickness_m,
        f.silicone.young_pa * f.silicone.thickness_m,
        b.sim.jaw_kp,
        f.sim.jaw_kp
    ));
    md.push_str(&format!(
        "| tissue E/t, foundation stiffness (Pa/m; written as young_pa at the base thickness {} mm) | {:.3e} | {:.3e} |\n",
        b.tissue.thickness_m * 1e3,
        b.tissue.young_pa / b.tissue.thickness_m,
        f.tissue.young_pa / f.tissue.thickness_m,
    ));
    if let (Some(k0), Some(k1)) = (b.sim.coupler_n_per_m, f.sim.coupler_n_per_m) {
        md.push_str(&format!(
            "| sim.coupler_n_per_m (N/m) | {k0:.0} | {k1:.0} |\n"
        ));
    }
    for (a0, a1) in b.anchors.iter().zip(&f.anchors) {
        md.push_str(&format!(
            "| {} uv_m (mm) / pull | [{:.2}, {:.2}] / {} | [{:.2}, {:.2}] / {} (moved {:.2} mm, turned {:.1}°) |\n",
            a0.actuator,
            a0.uv_m[0] * 1e3,
            a0.uv_m[1] * 1e3,
            v3(params::tilt(a0.pull, 0.0, 0.0)),
            a1.uv_m[0] * 1e3,
            a1.uv_m[1] * 1e3,
            v3(a1.pull),
            (a1.uv_m[0] - a0.uv_m[0]).hypot(a1.uv_m[1] - a0.uv_m[1]) * 1e3,
            params::angle_between(a0.pull, a1.pull).to_degrees()
        ));
    }
    if let Some(g) = &id.label_gap {
        md.push('\n');
        md.push_str(&g.markdown());
    }
    if let Some(a) = &id.identifiability {
        md.push('\n');
        md.push_str(&identifiability::report_md(a));
    }
    md
}

/// What `facetwin identify` asks for.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The recorded dataset.
    pub dataset: PathBuf,
    /// The base description (`None`: the embedded one).
    pub base: Option<PathBuf>,
    /// The fitted description's file; the report and checkpoint go beside it.
    pub out: PathBuf,
    /// Parameter groups to fit (empty: all; see [`params::Space::only`]).
    pub only: Vec<String>,
    pub iterations: usize,
    /// At most this many fit samples (in index order).
    pub max_fit: usize,
    pub workers: usize,
    /// The cache folder (its `identify-scratch/` holds the candidate models).
    pub cache: PathBuf,
    /// Whether a sample index is held out (the project's test split).
    pub held_out: fn(u64) -> bool,
    /// Which landmarks are compared ([`detector_space`]).
    pub landmarks: LandmarkSpace,
}

/// Reads the dataset, identifies, writes `out` (TOML), `out.report.md` and `out.report.json`.
pub fn run(o: &RunOptions) -> Result<()> {
    let (dataset, out, workers) = (o.dataset.as_path(), o.out.as_path(), o.workers);
    let base = o.base.as_deref();
    let t0 = Instant::now();
    let base_desc = match base {
        Some(p) => Description::from_file(p)?,
        None => Description::embedded(),
    };
    let base_name = base.map_or("the embedded description".to_string(), |p| {
        p.display().to_string()
    });
    let mut all = match o.landmarks {
        LandmarkSpace::Exact => simulate::read(dataset)?,
        LandmarkSpace::Detector => simulate::read_frames(dataset)?,
    };
    if o.landmarks == LandmarkSpace::Detector {
        let size = all.first().map_or(0, |r| r.width_px);
        let (relabelled, missed) =
            detector_space::relabel(dataset, &detector_space::open_for(size)?, all)?;
        if !missed.is_empty() {
            eprintln!(
                "identify: the detector finds no face in {} of the dataset's frames (samples {:?}); they are left out",
                missed.len(),
                &missed[..missed.len().min(10)]
            );
        }
        all = relabelled;
    }
    let antialias_samples =
        crate::observation::Observation::of_dataset(&facetwin_recordings::Dataset::open(dataset)?)?
            .antialias_samples;
    let (fit, held) = split_samples(all, o.max_fit, o.held_out);
    if fit.is_empty() {
        return Err(CollectError::NoFitSamples {
            dataset: dataset.to_path_buf(),
        });
    }
    let space = Space::new(&base_desc).only(&o.only)?;
    eprintln!(
        "identify: {} parameters from {} samples ({} held out), {} workers",
        space.active.iter().filter(|&&a| a).count(),
        fit.len(),
        held.len(),
        workers
    );
    let opts = Options {
        iterations: o.iterations,
        workers,
        checkpoint: Some(PathBuf::from(format!("{}.identify.json", out.display()))),
        scratch: o.cache.join("identify-scratch"),
        quiet: false,
        landmarks: o.landmarks,
        antialias_samples,
    };
    let id = identify(&space, &fit, &held, &opts)?;
    let secs = t0.elapsed().as_secs_f64();
    let toml = format!(
        "# Identified by `facetwin identify {}` (base: {base_name}).\n{}",
        dataset.display(),
        id.fitted.to_toml()?
    );
    std::fs::write(out, toml).map_err(CollectError::io("cannot write", out))?;
    let md = report_md(&space, &id, secs);
    let rp = PathBuf::from(format!("{}.report.md", out.display()));
    std::fs::write(&rp, &md).map_err(CollectError::io("cannot write", &rp))?;
    let json = serde_json::json!({
        "names": id.names, "before": id.theta0, "after": id.theta,
        "fit_before": id.fit_before, "fit_after": id.fit_after,
        "heldout_before": id.heldout_before, "heldout_after": id.heldout_after,
        "cost_px2": id.fit_cost_px2, "simulations": id.simulations, "wall_secs": secs,
        "identifiability": id.identifiability,
        "landmarks": id.landmarks, "label_gap": id.label_gap,
    });
    let jp = PathBuf::from(format!("{}.report.json", out.display()));
    std::fs::write(&jp, serde_json::to_string_pretty(&json)?)
        .map_err(CollectError::io("cannot write", &jp))?;
    print!("{md}");
    println!("wrote {} and {} ({secs:.0} s)", out.display(), rp.display());
    Ok(())
}
