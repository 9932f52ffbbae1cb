//! `facetwin`: the command-line front end of the Pengrui face twin.

mod bus;
mod cache;
mod dataset;
mod default_models;
mod detect_cmd;
mod edm_calibrate;
mod edm_cmd;
mod etm_cmd;
mod eval;
mod eval_expressions;
mod eval_imitation;
mod eval_perceived;
mod experiment;
mod face_crop;
mod faces;
mod fit_cmd;
mod human_neutral;
mod image;
mod imitate;
mod import;
mod judge_cmd;
mod mapping_choice;
mod paper;
mod plot;
mod prototype_set;
mod table3;
mod transfer;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use facetwin_collect::{generate, identify, pts_landmarks, rasteriser};
use facetwin_mjcf::actuators::{ACTUATORS, actuator_by_name};
use facetwin_mjcf::presets::{PRESET_NAMES, preset};
use facetwin_mjcf::{Description, GENERATED_DIR};
use facetwin_models::split::{Split, split_of};
use facetwin_sim::{FaceSim, SettleOptions, encode_png};
use rand::{Rng, SeedableRng};

#[derive(Parser)]
#[command(
    name = "facetwin",
    version,
    about = "Digital twin of the Pengrui animatronic face"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Args, Clone)]
struct ModelArg {
    /// MJCF model to load (default: the embedded face, generated into the cache).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Robot description (TOML) to generate the model from instead of the embedded one.
    #[arg(long, conflicts_with = "model")]
    description: Option<PathBuf>,
}

/// `imitate --crop`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum CropArg {
    Detect,
    None,
}

#[derive(Subcommand)]
enum Cmd {
    /// Robot description → MJCF.
    Model {
        #[command(subcommand)]
        cmd: ModelCmd,
    },
    /// Set actuators, settle, write a PNG from the robot camera.
    Pose {
        #[command(flatten)]
        model: ModelArg,
        /// Expression preset to start from (neutral, happy, sad, surprise, fear, anger, disgust, smile, jaw_open, brows_lowered, gaze_left).
        #[arg(long, default_value = "neutral")]
        preset: String,
        /// Actuator values on top of the preset, e.g. `--set jaw_open=0.5` (normalised 0..1).
        #[arg(long = "set", value_name = "NAME=VALUE")]
        set: Vec<String>,
        /// Output PNG.
        #[arg(long, default_value = "pose.png")]
        out: PathBuf,
        /// Image size in pixels (square).
        #[arg(long, default_value_t = 448)]
        size: u32,
    },
    /// Render every preset into one contact sheet PNG.
    Sheet {
        #[command(flatten)]
        model: ModelArg,
        #[arg(long, default_value = "contact_sheet.png")]
        out: PathBuf,
        #[arg(long, default_value_t = 256)]
        size: u32,
        /// Also every left and midline facial actuator alone at full command, after the presets.
        #[arg(long)]
        actuators: bool,
    },
    /// Find each actuator's usable range (home, sweep until feedback stops following or a configured stop) and write a calibration file.
    Calibrate {
        #[command(flatten)]
        model: ModelArg,
        #[command(flatten)]
        bus: BusArg,
        /// Calibration file to write (JSON, versioned).
        #[arg(long, default_value = "calibration.json")]
        out: PathBuf,
        /// Robot id written into the file.
        #[arg(long, default_value = "pengrui")]
        robot_id: String,
        /// Date written into the file (default: today, UTC).
        #[arg(long)]
        date: Option<String>,
        /// Sweep only these actuators (comma-separated names); the others keep the nominal calibration.
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
    },
    /// Serve the device side of the DYNAMIXEL 2.0 bus on a pseudo-terminal: a virtual Pengrui face (prints its path).
    Emulate {
        #[command(flatten)]
        model: ModelArg,
        /// Plain kinematic steppers instead of the MuJoCo twin.
        #[arg(long)]
        kinematic: bool,
        /// `wall`: real time, like the robot; `lockstep`: time advances only when the host says (deterministic; use `--bus-clock lockstep` on the host).
        #[arg(long, value_enum, default_value_t = EmuClock::Wall)]
        clock: EmuClock,
        /// Stop after this many seconds (default: until Ctrl-C).
        #[arg(long)]
        for_secs: Option<f64>,
        #[command(flatten)]
        faults: bus::EmulatorFaults,
    },
    /// The main job: sample commands, drive the twin, settle, observe, write a dataset of MCAP shards (+ Rerun).
    Generate(Box<GenerateArgs>),
    /// Check, join and export datasets.
    Dataset {
        #[command(subcommand)]
        cmd: dataset::DatasetCmd,
    },
    /// Turn a dataset into a Rerun recording (.rrd), or stream it to a viewer.
    View {
        /// Dataset folder.
        dataset: PathBuf,
        #[command(flatten)]
        rerun: RerunArg,
        /// Only samples with these statuses (comma-separated: ok, diverged, not_settled, safety).
        #[arg(long)]
        status: Option<String>,
    },
    /// Synthetic human faces of the head model, rendered in the twin's scene.
    Faces {
        #[command(subcommand)]
        cmd: FacesCmd,
    },
    /// Train the learned modules.
    Train {
        #[command(subcommand)]
        cmd: TrainCmd,
    },
    /// Run the EDM.
    Edm {
        #[command(subcommand)]
        cmd: EdmCmd,
    },
    /// Image(s) → EDM → e → ETM → a → the face (twin by default), through the safety layer.
    Imitate {
        #[command(flatten)]
        model: ModelArg,
        #[command(flatten)]
        bus: BusArg,
        /// One PNG or JPEG picture (a photograph: see `--crop`).
        #[arg(long, conflicts_with = "dir")]
        image: Option<PathBuf>,
        /// A folder of PNG or JPEG frames (sorted by name).
        #[arg(long)]
        dir: Option<PathBuf>,
        #[command(flatten)]
        models: default_models::ModelsArg,
        #[arg(long, default_value = "imitated")]
        out: PathBuf,
        /// Treat the frames as a video with this period (s, e.g. 0.0333 for 30 fps): each frame's
        /// command runs the face for one period, settled or not. Default: settle on each frame.
        #[arg(long)]
        frame_secs: Option<f64>,
        /// Refinement steps of each command through ETM-INV (default: the ETM folder's
        /// `refine.json`, none without it; 0 = the ETM alone, the fastest).
        #[arg(long)]
        refine_steps: Option<usize>,
        /// Ask the ETM for the reading times this (default: the ETM folder's `refine.json`, 1
        /// without it): the robot's expressions are weaker than a human's.
        #[arg(long)]
        expression_gain: Option<f64>,
        /// How each picture is framed for the EDM: `detect` finds the face with dlib's detector
        /// and frames it as the EDM's training faces were (for photographs); `none` reads the
        /// picture as it is (for renders already framed by the twin's camera).
        #[arg(long, value_enum, default_value_t = CropArg::Detect)]
        crop: CropArg,
        /// Read the input (as the EDM saw it) and the twin's face with the expression judge of
        /// real photographs (FER-2013), which nothing in the pipeline trained on: printed per
        /// frame and written to `judged.json` (twin only).
        #[arg(long)]
        judge: bool,
        #[command(flatten)]
        rerun: RerunArg,
    },
    /// Real2sim: fit a description's physical parameters (anchors, pull directions, silicone, jaw, camera) to a recorded dataset.
    Identify {
        /// Dataset of commands and landmarks (the real robot's, or a variant's).
        dataset: PathBuf,
        /// The description to start from (default: the embedded one).
        #[arg(long)]
        description: Option<PathBuf>,
        /// Fitted description (TOML); the report goes beside it (`.report.md`, `.report.json`).
        #[arg(long)]
        out: PathBuf,
        /// Fit only these groups (comma-separated: camera, silicone, jaw, anchors, or an anchor's actuator name); default all.
        #[arg(long, value_delimiter = ',')]
        params: Vec<String>,
        /// Levenberg-Marquardt iterations at most.
        #[arg(long, default_value_t = 6)]
        iterations: usize,
        /// Samples to fit at most (outside the test split, which is held out).
        #[arg(long, default_value_t = 100)]
        max_fit: usize,
        /// Simulation worker threads (default: all cores).
        #[arg(long)]
        workers: Option<usize>,
        /// Which landmarks to compare: the dataset's and the twin's exact ones, or the 68-point
        /// detector's on the dataset's frames and on the twin's renders alike (a real robot's).
        #[arg(long, value_enum, default_value_t = LandmarksArg::Exact)]
        landmarks: LandmarksArg,
    },
    /// Experiments only a twin makes possible.
    Experiment {
        #[command(subcommand)]
        cmd: ExperimentCmd,
    },
    /// The paper's evaluation tables.
    Eval {
        #[command(subcommand)]
        cmd: EvalCmd,
    },
    /// dlib's 68-point face landmarks of pictures or of a dataset's frames, as iBUG `.pts` files.
    Detect(detect_cmd::DetectCmd),
    /// The FER-2013 expression classifier on the faces of pictures: 7 probabilities per face.
    Judge(judge_cmd::JudgeCmd),
    /// Fit the embedded head model to every ok sample's landmarks: (e, p, m) per sample as JSON lines.
    Fit {
        #[command(flatten)]
        model: ModelArg,
        /// Dataset folder.
        dataset: PathBuf,
        #[arg(long, default_value = "fits.jsonl")]
        out: PathBuf,
        /// Use only the 2D landmarks (default: 2D and the twin's exact 3D ones).
        #[arg(long)]
        only_2d: bool,
        /// Prior weight on the shape components (px² per unit²; one unit = one standard deviation).
        #[arg(long, default_value_t = fit_cmd::LAMBDA_SHAPE)]
        lambda_shape: f64,
        /// Prior weight on the action units (px² per unit²; one unit = a full AU).
        #[arg(long, default_value_t = fit_cmd::LAMBDA_EXPRESSION)]
        lambda_expression: f64,
    },
    /// Measure settle and render times (prints figures).
    Bench {
        #[command(flatten)]
        model: ModelArg,
        /// Random commands to settle (at least 1).
        #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
        commands: u64,
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
}

#[derive(clap::Args, Clone)]
struct BusArg {
    /// Which face: `twin` (the MuJoCo twin), `mock` (ideal steppers) or `serial:PATH` (DYNAMIXEL 2.0 bus: the real robot, or the path `facetwin emulate` prints).
    #[arg(long, default_value = "twin")]
    bus: String,
    /// Clock of a serial bus: the device's (real robot, `emulate --clock wall`) or lock-step with `emulate --clock lockstep`.
    #[arg(long, value_enum, default_value_t = bus::BusClock::Device)]
    bus_clock: bus::BusClock,
    /// Baud rate of a serial bus.
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
    /// Longest wait for one status packet on a serial bus (ms); raise it for an emulator on a busy machine.
    #[arg(long, default_value_t = 20)]
    bus_timeout_ms: u64,
}

#[derive(clap::Args, Clone, Default)]
struct RerunArg {
    /// Write a Rerun recording to this .rrd file.
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
    /// Spawn a Rerun viewer and stream to it.
    #[arg(long, conflicts_with = "rerun")]
    spawn: bool,
    /// Stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy.
    #[arg(long, value_name = "URL", conflicts_with_all = ["rerun", "spawn"])]
    connect: Option<String>,
}

impl RerunArg {
    fn sink(&self) -> Option<facetwin_recordings::rerun_log::RerunSink> {
        use facetwin_recordings::rerun_log::RerunSink;
        match (&self.rerun, self.spawn, &self.connect) {
            (Some(p), _, _) => Some(RerunSink::File(p.clone())),
            (_, true, _) => Some(RerunSink::Spawn),
            (_, _, Some(u)) => Some(RerunSink::Connect(u.clone())),
            _ => None,
        }
    }
}

/// `--strategy`: the command line's names of [`generate::sampler::Strategy`] (the library has no clap).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum StrategyArg {
    /// Uniform in `[0,1]` for every varied actuator.
    Uniform,
    /// A few varied actuators active (uniform), the rest neutral: like single expressions.
    Sparse,
    /// A random mixture of two expression presets plus Gaussian noise.
    Mixture,
    /// Smooth sequences: random waypoints reached through the stepper profile, observed at a fixed
    /// rate while moving (like the paper's real-robot collection).
    Trajectory,
}

impl From<generate::sampler::Strategy> for StrategyArg {
    fn from(s: generate::sampler::Strategy) -> Self {
        use generate::sampler::Strategy as S;
        match s {
            S::Uniform => Self::Uniform,
            S::Sparse => Self::Sparse,
            S::Mixture => Self::Mixture,
            S::Trajectory => Self::Trajectory,
        }
    }
}

impl From<StrategyArg> for generate::sampler::Strategy {
    fn from(s: StrategyArg) -> Self {
        match s {
            StrategyArg::Uniform => Self::Uniform,
            StrategyArg::Sparse => Self::Sparse,
            StrategyArg::Mixture => Self::Mixture,
            StrategyArg::Trajectory => Self::Trajectory,
        }
    }
}

#[derive(clap::Args)]
struct GenerateArgs {
    #[command(flatten)]
    model: ModelArg,
    /// Number of samples.
    #[arg(long, default_value_t = 300)]
    samples: u64,
    /// Output dataset folder.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads, one simulation each (default: the number of cores). Does not change the output.
    #[arg(long)]
    workers: Option<usize>,
    /// Complete an interrupted dataset in --out (same config required).
    #[arg(long)]
    resume: bool,
    /// Delete the dataset in --out and start over.
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// How commands are drawn.
    #[arg(long, value_enum, default_value_t = StrategyArg::from(generate::sampler::SamplerConfig::default().strategy))]
    strategy: StrategyArg,
    /// Actuators that vary (comma-separated names; default: the 23 facial ones, eyes and neck at neutral).
    #[arg(long, value_delimiter = ',')]
    vary: Vec<String>,
    /// Sparse strategy: most actuators active at once.
    #[arg(long, default_value_t = generate::sampler::SamplerConfig::default().sparse_max_active)]
    sparse_max_active: usize,
    /// Mixture strategy: noise (standard deviation) on the preset mixture.
    #[arg(long, default_value_t = generate::sampler::SamplerConfig::default().mixture_noise)]
    mixture_noise: f64,
    /// Trajectory strategy: a new waypoint every this many samples.
    #[arg(long, default_value_t = generate::sampler::SamplerConfig::default().trajectory_waypoint_every)]
    waypoint_every: u64,
    /// Trajectory strategy: observation period (s of simulated time).
    #[arg(long, default_value_t = generate::sampler::SamplerConfig::default().trajectory_dt_secs)]
    trajectory_dt_secs: f64,
    /// Image size (square, pixels).
    #[arg(long, default_value_t = 224)]
    size: u32,
    /// Multisample anti-aliasing samples (0 = off: about 2x faster rendering on a CPU; the model's default is 4).
    #[arg(long, default_value_t = 0)]
    antialias: u32,
    /// Also record depth images.
    #[arg(long)]
    depth: bool,
    /// Also record the skin's vertices.
    #[arg(long)]
    skin: bool,
    /// Domain randomisation (comma-separated): all, lighting, camera, albedo, background, noise, blur, jpeg, stiffness, anchors.
    #[arg(long, value_delimiter = ',')]
    randomise: Vec<String>,
    /// Samples per shard (the unit of work, resume and merge).
    #[arg(long, default_value_t = 100)]
    shard_size: u64,
    /// Do only part K of N of the shards (`K/N`), or `N` with K from SLURM_ARRAY_TASK_ID / JOB_COMPLETION_INDEX.
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// Settle budget per sample (simulation steps).
    #[arg(long, default_value_t = 200)]
    settle_max_steps: usize,
    /// Settle each sample from the pose of the one before (as a robot collecting without pause
    /// does) instead of from the settled neutral face. The face reached is the same within the
    /// settle criterion (the skin has one equilibrium per command), but the bytes then depend on
    /// the order of the samples; the default is as fast. The trajectory strategy is always
    /// sequential.
    #[arg(long)]
    sequential: bool,
    /// Settle each sample from the neutral face itself, not from the predicted equilibrium of its
    /// command (the same face within the settle criterion, about twice the steps).
    #[arg(long)]
    no_warm_start: bool,
    /// The face: the twin (default), or `serial:PATH` / `mock` with --camera-cmd for a real collection.
    #[command(flatten)]
    bus: BusArg,
    /// Real collection: shell command that writes one PNG/JPEG of the face to stdout per call.
    #[arg(long)]
    camera_cmd: Option<String>,
    #[command(flatten)]
    rerun: RerunArg,
}

#[derive(Subcommand)]
enum TrainCmd {
    /// ETM-INV (a → e) on a twin dataset; targets from the landmark fit. Writes model + targets.json.
    EtmInv {
        #[command(flatten)]
        model: ModelArg,
        dataset: PathBuf,
        /// Where e comes from: `fit` (the landmark fit on the twin's exact landmarks) or `edm` (the EDM on each image).
        #[arg(long, default_value = "fit")]
        target: String,
        /// The EDM for `--target edm`.
        #[arg(long)]
        edm: Option<PathBuf>,
        /// Start from this ETM-INV (fine-tuning a twin-pretrained model).
        #[arg(long)]
        init: Option<PathBuf>,
        #[arg(long, default_value = "etm_inv")]
        out: PathBuf,
        #[command(flatten)]
        etm: EtmArg,
    },
    /// ETM ([e, m_robot] → a) through the frozen ETM-INV (L_com + λ·L_rec, λ = 1).
    Etm {
        /// The ETM-INV folder (its targets.json gives the pairs and the test split).
        #[arg(long)]
        inv: PathBuf,
        #[arg(long, default_value = "etm")]
        out: PathBuf,
        /// Human faces (`faces generate`, never the ones an evaluation tests on) whose EDM
        /// readings join the training as unpaired L_rec rows, so the ETM learns what to do with
        /// a human's reading, not only with the robot's own (ETM-INV with `--target edm` only).
        #[arg(long)]
        human_faces: Option<PathBuf>,
        #[command(flatten)]
        etm: EtmArg,
    },
    /// The EDM (image → e, p, m), self-supervised by the landmark loss through the head model.
    Edm {
        /// Faces folder(s) (`faces generate`, `faces import`, `faces from-dataset`); several are
        /// trained on together (e.g. synthetic humans and the robot's own frames with
        /// `--fit-truth`, the paper run's domain adaptation). Truth must cover all or none.
        #[arg(required = true, num_args = 1..)]
        faces: Vec<PathBuf>,
        #[arg(long, default_value = "edm")]
        out: PathBuf,
        /// ResNet depth: 18, 34 or 50 (the paper's).
        #[arg(long, default_value_t = 18)]
        depth: usize,
        /// Channels of the first stage (64 in the paper; 16 trains in minutes on a CPU).
        #[arg(long, default_value_t = 16)]
        width: usize,
        /// Input size (pixels).
        #[arg(long, default_value_t = 64)]
        size: usize,
        #[arg(long, default_value_t = 10)]
        epochs: usize,
        #[arg(long, default_value_t = 32)]
        batch: usize,
        #[arg(long, default_value_t = 1e-3)]
        lr: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Weight of a supervised loss on the faces' true expression, morphology and jaw (faces
        /// from `faces generate` have them); 0 = the paper's landmark-only training.
        #[arg(long, default_value_t = 0.0)]
        supervised: f64,
        /// Continue an interrupted training in OUT (a checkpoint is saved after every epoch).
        #[arg(long, conflicts_with = "force")]
        resume: bool,
        /// Overwrite a model already in OUT.
        #[arg(long)]
        force: bool,
    },
}

#[derive(clap::Args, Clone)]
struct EtmArg {
    /// Hidden layer sizes of the MLPs (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "256,256")]
    hidden: Vec<usize>,
    /// `train etm`: the weights λ of L_rec to sweep (comma-separated); the one with the lowest
    /// validation command MSE is kept, every one saved under `OUT/lambda-<λ>/` for the ablation.
    #[arg(long = "lambda", value_delimiter = ',', default_value = "0,0.1,1,10")]
    lambdas: Vec<f64>,
    /// Maximum epochs (early stopping on the validation loss).
    #[arg(long, default_value_t = 200)]
    epochs: usize,
    /// Epochs without improvement before stopping.
    #[arg(long, default_value_t = 15)]
    patience: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Adam's learning rate (default: 1e-3, the paper's; 3e-5 when fine-tuning with `--init`,
    /// the best of those measured in `experiment sim2real`).
    #[arg(long)]
    lr: Option<f64>,
}

impl EtmArg {
    fn args(&self) -> etm_cmd::EtmArgs {
        etm_cmd::EtmArgs {
            hidden: self.hidden.clone(),
            lambdas: self.lambdas.clone(),
            epochs: self.epochs,
            patience: self.patience,
            seed: self.seed,
            learning_rate: self.lr,
        }
    }
}

#[derive(Subcommand)]
enum EdmCmd {
    /// Print e, p, m for a PNG image and draw the reconstructed landmarks over it.
    Infer {
        image: PathBuf,
        #[arg(long, default_value = "edm")]
        model: PathBuf,
        #[arg(long, default_value = "edm_overlay.png")]
        out: PathBuf,
    },
    /// Make an ensemble EDM folder: it reads an image as the mean of its members' readings (EDMs trained alike from different seeds). Calibrate it afterwards with `edm calibrate`: members' own calibrations are not used.
    Ensemble {
        /// Single EDM folders (`train edm`), all with the same image size and dimensions.
        #[arg(required = true, num_args = 1..)]
        members: Vec<PathBuf>,
        /// The ensemble's folder (gets `ensemble.json`, members named relative to it).
        #[arg(long)]
        out: PathBuf,
    },
    /// Measure the EDM's reading of neutral human faces (the neutral faces of a prototype set no model trained on) and save it beside the weights: human faces are then read relative to it, as the twin's are relative to the twin's neutral face.
    Calibrate {
        #[arg(long, default_value = "edm")]
        model: PathBuf,
        /// A prototype set (`faces generate --prototypes N`, N morphologies; only its neutral faces are read).
        #[arg(long)]
        faces: PathBuf,
    },
}

#[derive(Subcommand)]
enum ExperimentCmd {
    /// The paper's Tables I-III, the closed loop, the t-SNE and the imitation example on the
    /// embedded twin, into DIR (DIR/docs holds the repository's docs/ files); resumes if killed.
    Paper {
        #[arg(long, default_value = "paper")]
        out: PathBuf,
        /// A minute-long run through every stage (for tests), not the committed figures.
        #[arg(long)]
        tiny: bool,
    },
    /// ETM-INV pretrained on the twin (nominal or identified), fine-tuned with k samples of a described variant robot, vs the variant alone; floor and gap.
    Sim2real {
        #[arg(long, default_value = "sim2real")]
        out: PathBuf,
        /// The "real" robot's description (default: mjcf/variants/pengrui_real.toml, embedded).
        #[arg(long)]
        variant: Option<PathBuf>,
        /// Twin samples per twin (nominal and identified); a fifth are their test split.
        #[arg(long, default_value_t = 2000)]
        nominal: u64,
        /// Variant samples; a fifth are the test split, k goes up to the rest.
        #[arg(long, default_value_t = 1500)]
        variant_samples: u64,
        /// Training seeds (mean ± sd over them).
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Numbers of variant training samples.
        #[arg(long, value_delimiter = ',', default_value = "0,50,200,1000")]
        k: Vec<usize>,
        /// Variant samples identify fits.
        #[arg(long, default_value_t = 50)]
        identify_k: usize,
        /// Levenberg-Marquardt iterations of identify at most.
        #[arg(long, default_value_t = 6)]
        identify_iterations: usize,
        /// Image size of the generated datasets (px).
        #[arg(long, default_value_t = 128)]
        size: u32,
        /// The variant's labels: its exact landmarks, or the 68-point detector's on its frames
        /// (what a real collection has), for identify and for the fine-tuning and test targets.
        #[arg(long, value_enum, default_value_t = LandmarksArg::Exact)]
        landmarks: LandmarksArg,
        /// Vary the variant's frames in look as a real camera's would (e.g. `lighting,albedo`;
        /// the kinds of `generate --randomise`); the nominal twin's stay plain.
        #[arg(long, value_delimiter = ',')]
        variant_randomise: Vec<String>,
    },
}

/// `--landmarks`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum LandmarksArg {
    Exact,
    Detector,
}

impl From<LandmarksArg> for identify::detector_space::LandmarkSpace {
    fn from(a: LandmarksArg) -> Self {
        match a {
            LandmarksArg::Exact => Self::Exact,
            LandmarksArg::Detector => Self::Detector,
        }
    }
}

#[derive(Subcommand)]
enum EvalCmd {
    /// Each facial actuator at full command as dlib's landmark detector sees it, against the detector's noise floor.
    Perceived {
        #[command(flatten)]
        model: ModelArg,
        #[command(flatten)]
        cmd: eval_perceived::EvalPerceivedCmd,
    },
    /// The expression presets and a random-command sweep as the FER-2013 classifier reads them.
    Expressions {
        #[command(flatten)]
        model: ModelArg,
        #[command(flatten)]
        cmd: eval_expressions::EvalExpressionsCmd,
    },
    /// Table III: command MSE/MAE on the held-out 20 % for the ETM and the RI, RI-10, NN and RG+ETM baselines.
    Etm {
        #[command(flatten)]
        model: ModelArg,
        #[arg(long)]
        inv: PathBuf,
        #[arg(long)]
        etm: PathBuf,
        #[arg(long, default_value = "eval_etm")]
        out: PathBuf,
        /// Test samples to run in closed loop on the twin, per method.
        #[arg(long, default_value_t = 200)]
        closed_loop: usize,
        #[command(flatten)]
        args: EtmArg,
    },
    /// Human → robot imitation on a prototype face set no model trained on: expression error,
    /// recognisability (nearest centroid over e, confusion matrix), morphology independence,
    /// baselines (NN in landmark space, RG, neutral), a picture grid.
    Imitation {
        #[command(flatten)]
        model: ModelArg,
        /// Folder of `facetwin faces generate --prototypes M` (other morphologies than the EDM's).
        #[arg(long)]
        faces: PathBuf,
        #[command(flatten)]
        models: default_models::ModelsArg,
        /// A twin dataset with landmarks for the NN-in-landmark-space baseline.
        #[arg(long)]
        dataset: Option<PathBuf>,
        /// Refinement steps of each command through ETM-INV (default: the ETM folder's
        /// `refine.json`, none without it; 0 = the ETM alone).
        #[arg(long)]
        refine_steps: Option<usize>,
        /// Ask the ETM for the human's reading times this (default: the ETM folder's
        /// `refine.json`, 1 without it); the imitation is still judged against the reading.
        #[arg(long)]
        expression_gain: Option<f64>,
        #[arg(long, default_value = "eval_imitation")]
        out: PathBuf,
    },
    /// Choose an ETM's refinement steps and expression gain on VALIDATION prototypes (never the test ones): `eval imitation` at every pair, the most accurate wins.
    ChooseMapping {
        #[command(flatten)]
        model: ModelArg,
        /// Validation prototypes (`facetwin faces generate --prototypes M`), of other
        /// morphologies than the test prototypes and the EDM's training faces.
        #[arg(long)]
        faces: PathBuf,
        #[command(flatten)]
        models: default_models::ModelsArg,
        /// Refinement step counts to try.
        #[arg(long, value_delimiter = ',', default_values_t = vec![0usize, 25, 100])]
        steps: Vec<usize>,
        /// Expression gains to try (1 = the reading as it is).
        #[arg(long, value_delimiter = ',', default_values_t = vec![1.0f64, 1.5, 2.0])]
        gains: Vec<f64>,
        /// Record the choice in the ETM folder's `refine.json` (what `imitate` follows).
        #[arg(long)]
        write: bool,
        #[arg(long, default_value = "mapping_choice")]
        out: PathBuf,
    },
    /// Tables I and II (CV per class, MSE/MAE vs truth, RG baseline) and t-SNE on a prototype face set.
    Representations {
        /// Folder of `facetwin faces generate --prototypes M`.
        faces: PathBuf,
        #[arg(long, default_value = "eval")]
        out: PathBuf,
        /// Also evaluate this EDM (a folder written by `facetwin train edm`).
        #[arg(long)]
        edm: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum FacesCmd {
    /// Real images: a folder of PNG/JPEG files with iBUG `.pts` 68-point landmark files beside them, into the faces format.
    Import {
        /// Folder (searched recursively, e.g. a VGGFace2-style tree).
        dir: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Square crop size (pixels).
        #[arg(long, default_value_t = 224)]
        size: u32,
    },
    /// The ok samples of a twin (or robot) dataset with landmarks, into the faces format: EDM training on the robot's own face.
    FromDataset {
        #[command(flatten)]
        model: ModelArg,
        dataset: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Image size (pixels; whole frames, resized).
        #[arg(long, default_value_t = 128)]
        size: u32,
        /// Record each frame's landmark fit (robot morphology held) as its truth, for `train edm --supervised`.
        #[arg(long)]
        fit_truth: bool,
    },
    /// Sample (e, p, m), render, record image, landmarks and the true parameters (safetensors + preview.png).
    Generate {
        #[command(flatten)]
        model: ModelArg,
        #[arg(long, default_value_t = 1000)]
        samples: usize,
        /// Instead of random faces: the seven prototypical expressions on this many morphologies.
        #[arg(long)]
        prototypes: Option<usize>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = 224)]
        size: u32,
        /// Domain randomisation as in `generate` (lighting, camera, albedo, background, noise, blur, jpeg).
        #[arg(long, value_delimiter = ',')]
        randomise: Vec<String>,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum EmuClock {
    Wall,
    Lockstep,
}

#[derive(Subcommand)]
enum ModelCmd {
    /// Generate MJCF + assets from a description.
    Build {
        /// Description file (default: the embedded mjcf/pengrui.toml).
        #[arg(long)]
        description: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = GENERATED_DIR)]
        out: PathBuf,
    },
    /// Load a model and print its actuator table, joint count and skin size.
    Check {
        #[command(flatten)]
        model: ModelArg,
    },
}

fn model_xml(arg: &ModelArg) -> Result<PathBuf> {
    Ok(match (&arg.model, &arg.description) {
        (Some(m), _) => m.clone(),
        (None, Some(d)) => {
            facetwin_sim::materialise(&Description::from_file(d)?, &cache::cache_dir())?
        }
        (None, None) => facetwin_sim::materialise(&Description::embedded(), &cache::cache_dir())?,
    })
}

fn load(arg: &ModelArg) -> Result<FaceSim> {
    Ok(FaceSim::load(&model_xml(arg)?)?)
}

fn run_generate(g: GenerateArgs) -> Result<()> {
    let spec = bus::BusSpec::parse(&g.bus.bus)?;
    if spec != bus::BusSpec::Twin && g.camera_cmd.is_none() {
        bail!(
            "--bus {}: a real collection needs a camera source: --camera-cmd CMD (a shell command that writes one PNG or JPEG to stdout)",
            g.bus.bus
        );
    }
    let src = match (&g.model.model, &g.model.description) {
        (Some(m), _) => generate::ModelSource::Xml(m.clone()),
        (None, Some(d)) => generate::ModelSource::Description(Box::new(Description::from_file(d)?)),
        (None, None) => generate::ModelSource::Description(Box::new(Description::embedded())),
    };
    let cfg = generate::GenConfig {
        sampler: generate::sampler::SamplerConfig {
            strategy: g.strategy.into(),
            vary: if g.vary.is_empty() {
                generate::sampler::SamplerConfig::default_vary()
            } else {
                g.vary.clone()
            },
            sparse_max_active: g.sparse_max_active,
            mixture_noise: g.mixture_noise,
            trajectory_waypoint_every: g.waypoint_every,
            trajectory_dt_secs: g.trajectory_dt_secs,
        },
        image_size_px: g.size,
        antialias_samples: g.antialias,
        depth: g.depth,
        skin: g.skin,
        settle_max_steps: g.settle_max_steps,
        from_rest: !g.sequential,
        warm_start: !g.no_warm_start,
        settle_disp_tol_m: SettleOptions::default().disp_tol_m,
        randomise: generate::randomise::RandomiseConfig::parse(&g.randomise)?,
        model: String::new(),
    };
    let workers = g
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if workers == 0 {
        bail!("--workers must be at least 1");
    }
    let opts = generate::RunOptions {
        out: g.out.clone(),
        workers,
        resume: g.resume,
        force: g.force,
        partition: generate::parse_partition(g.shard.as_deref())?,
        rerun: g.rerun.sink(),
        cache_dir: cache::cache_dir(),
    };
    if let (Some(cmd), true) = (&g.camera_cmd, spec != bus::BusSpec::Twin) {
        let face = bus::open_bus(
            &spec,
            g.bus.bus_clock,
            g.bus.baud,
            g.bus.bus_timeout_ms,
            || bail!("not the twin"),
        )?;
        generate::collect::run(face, cmd, cfg, g.seed, g.samples, g.shard_size, &opts)?;
        return Ok(());
    }
    generate::run(cfg, g.seed, g.samples, g.shard_size, &src, &opts)?;
    if let Some(p) = &g.rerun.rerun {
        println!(
            "Rerun recording: {} (open it with `rerun {}`)",
            p.display(),
            p.display()
        );
    }
    Ok(())
}

fn parse_sets(base: &mut [f64; 32], sets: &[String]) -> Result<()> {
    for s in sets {
        let Some((name, value)) = s.split_once('=') else {
            bail!("`--set {s}`: expected NAME=VALUE, e.g. jaw_open=0.5");
        };
        let spec = actuator_by_name(name.trim()).with_context(|| {
            format!("unknown actuator `{name}` (run `facetwin model check` for the list)")
        })?;
        let v: f64 = value
            .trim()
            .parse()
            .with_context(|| format!("`{name}`: `{value}` is not a number"))?;
        if !v.is_finite() || !(0.0..=1.0).contains(&v) {
            bail!("`{name}` = {v}: normalised commands must be finite and in [0, 1]");
        }
        base[spec.index] = v;
    }
    Ok(())
}

fn settle_or_fail(sim: &mut FaceSim) -> Result<()> {
    let r = sim.settle(&SettleOptions {
        max_steps: 400,
        ..SettleOptions::default()
    })?;
    if !r.settled {
        bail!(
            "pose did not settle within {} steps (max speed {:.2e})",
            r.steps,
            r.max_speed
        );
    }
    Ok(())
}

fn write_png(path: &Path, img: &facetwin_sim::RgbImage) -> Result<()> {
    let bytes = encode_png(img)?;
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {}", error_line(&e));
        std::process::exit(1);
    }
}

/// The error and its causes on one line, `a: b: c`, leaving out a cause whose text the message
/// before it already ends with (a library error that prints its source, e.g. `path: <os error>`,
/// would otherwise show the OS error twice).
fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line.replace('\n', " ")
}

/// The command line, or one line on stderr and exit code 2 for a bad one (clap's own error is
/// several lines with a usage block; `--help` and `--version` print as usual).
fn parse_cli() -> Cli {
    use clap::error::ErrorKind;
    match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) => {
            e.exit()
        }
        Err(e) => {
            let text = e.to_string();
            let first = text
                .lines()
                .map(str::trim)
                .find(|l| !l.is_empty())
                .unwrap_or("bad command line");
            let first = first.strip_prefix("error: ").unwrap_or(first);
            let message = if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                "a subcommand is required".to_string()
            } else {
                first.to_string()
            };
            eprintln!("error: {message} (see `facetwin --help`)");
            std::process::exit(2);
        }
    }
}

fn run() -> Result<()> {
    let cli = parse_cli();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let render_workers = match &cli.cmd {
        Cmd::Generate(g) => Some(g.workers.unwrap_or(cores)),
        Cmd::Experiment { .. } => Some(cores),
        _ => None,
    };
    let user_value = std::env::var(rasteriser::LLVMPIPE_THREADS_VAR).ok();
    if render_workers
        .is_some_and(|w| rasteriser::rasterise_in_caller(w, cores, user_value.as_deref()))
    {
        // SAFETY: nothing else runs yet (no thread has been started, no renderer made), so no
        // other thread can read the environment while it changes.
        unsafe { std::env::set_var(rasteriser::LLVMPIPE_THREADS_VAR, "0") };
    }
    match cli.cmd {
        Cmd::Model {
            cmd: ModelCmd::Build { description, out },
        } => {
            let desc = match description {
                Some(p) => Description::from_file(&p)?,
                None => Description::embedded(),
            };
            let m = facetwin_mjcf::generate(&desc)?;
            m.write_to(&out)?;
            println!(
                "wrote {} files to {} (physics vertices {}, render vertices {}, hash {})",
                m.files.len(),
                out.display(),
                m.physics_vertices,
                m.render_vertices,
                &m.model_hash[..16]
            );
        }
        Cmd::Model {
            cmd: ModelCmd::Check { model },
        } => {
            let sim = load(&model)?;
            let m = sim.model().ffi();
            println!(
                "{:>3}  {:<22} {:>4}  {:>10} {:>10} {:>8}  {:<5} {:>12}",
                "#", "name", "node", "min", "max", "neutral", "unit", "SI/step"
            );
            for a in ACTUATORS.iter() {
                println!(
                    "{:>3}  {:<22} {:>4}  {:>10.4} {:>10.4} {:>8.2}  {:<5} {:>12.3e}",
                    a.index,
                    a.name,
                    a.node_id(),
                    a.min_si,
                    a.max_si,
                    a.neutral,
                    a.motion.unit(),
                    a.si_per_step()
                );
            }
            println!(
                "joints {}  dofs {}  bodies {}  equality constraints {}  tendons {}",
                m.njnt, m.nv, m.nbody, m.neq, m.ntendon
            );
            println!(
                "skin: flex vertices {}  render vertices {}  render faces {}",
                m.nflexvert,
                sim.skin_vertex_count(),
                sim.skin_faces().len()
            );
        }
        Cmd::Pose {
            model,
            preset: p,
            set,
            out,
            size,
        } => {
            let mut a = preset(&p).with_context(|| {
                format!("unknown preset `{p}` (known: {})", PRESET_NAMES.join(", "))
            })?;
            parse_sets(&mut a, &set)?;
            let mut sim = load(&model)?;
            sim.set_command(&a)?;
            settle_or_fail(&mut sim)?;
            let img = sim.render_rgb(size, size)?;
            write_png(&out, &img)?;
            println!("wrote {}", out.display());
        }
        Cmd::Sheet {
            model,
            out,
            size,
            actuators,
        } => {
            let mut sim = load(&model)?;
            let mut items: Vec<(String, [f64; facetwin_mjcf::ACTUATOR_COUNT])> = PRESET_NAMES
                .iter()
                .map(|n| Ok((n.to_string(), preset(n).context("preset")?)))
                .collect::<Result<_>>()?;
            if actuators {
                for spec in facetwin_mjcf::ACTUATORS
                    .iter()
                    .take(facetwin_mjcf::FACIAL_COUNT)
                    .filter(|s| !s.name.ends_with("_r"))
                {
                    let mut a = facetwin_mjcf::actuators::neutral_command();
                    a[spec.index] = 1.0;
                    items.push((format!("{} = 1", spec.name), a));
                }
            }
            let mut frames = Vec::with_capacity(items.len());
            for (name, a) in &items {
                sim.reset();
                settle_or_fail(&mut sim)?;
                sim.set_command(a)?;
                settle_or_fail(&mut sim)?;
                frames.push(plot::CaptionedItem {
                    image: sim.render_rgb(size, size)?,
                    dots: Vec::new(),
                    caption: vec![name.clone()],
                });
            }
            let sheet = plot::captioned_sheet(&frames, 4)?;
            write_png(&out, &sheet)?;
            let names: Vec<&str> = items.iter().map(|i| i.0.as_str()).collect();
            println!("wrote {} ({})", out.display(), names.join(", "));
        }
        Cmd::Calibrate {
            model,
            bus: b,
            out,
            robot_id,
            date,
            only,
        } => {
            let spec = bus::BusSpec::parse(&b.bus)?;
            let date = date.unwrap_or_else(bus::today_utc);
            let face = bus::open_bus(&spec, b.bus_clock, b.baud, b.bus_timeout_ms, || {
                load(&model)
            })?;
            bus::run_calibrate(face, &only, &robot_id, &date, &out)?;
        }
        Cmd::Emulate {
            model,
            kinematic,
            clock,
            for_secs,
            faults,
        } => {
            let sim = if kinematic { None } else { Some(load(&model)?) };
            let clock = match clock {
                EmuClock::Wall => facetwin_twin::EmulatorClock::Wall,
                EmuClock::Lockstep => facetwin_twin::EmulatorClock::Lockstep,
            };
            bus::run_emulate(sim, clock, for_secs, &faults)?;
        }
        Cmd::Generate(g) => run_generate(*g)?,
        Cmd::Dataset { cmd } => dataset::run(cmd)?,
        Cmd::Train {
            cmd:
                TrainCmd::Edm {
                    faces,
                    out,
                    depth,
                    width,
                    size,
                    epochs,
                    batch,
                    lr,
                    seed,
                    supervised,
                    resume,
                    force,
                },
        } => edm_cmd::train(
            &faces,
            &out,
            &edm_cmd::TrainArgs {
                depth,
                width,
                size,
                epochs,
                batch,
                lr,
                seed,
                supervised,
                resume,
                force,
            },
        )?,
        Cmd::Edm {
            cmd: EdmCmd::Infer { image, model, out },
        } => edm_cmd::infer(&image, &model, &out)?,
        Cmd::Edm {
            cmd: EdmCmd::Ensemble { members, out },
        } => {
            let n = edm_cmd::ensemble(&members, &out)?;
            println!(
                "wrote {} ({n} members); calibrate it with `facetwin edm calibrate --model {} --faces PROTOTYPES`",
                out.join(facetwin_models::edm_ensemble::ENSEMBLE_FILE)
                    .display(),
                out.display()
            );
        }
        Cmd::Edm {
            cmd: EdmCmd::Calibrate { model, faces },
        } => {
            let n = edm_calibrate::calibrate(&model, &faces)?;
            let norm = n.expression.iter().map(|x| x * x).sum::<f64>().sqrt();
            println!(
                "{}: the EDM reads {} neutral faces of {} as e with norm {norm:.3} (largest standard error {:.3}); human faces are now read relative to it",
                model.join(human_neutral::FILE).display(),
                n.neutral_faces,
                faces.display(),
                n.standard_error.iter().copied().fold(0.0, f64::max)
            );
        }
        Cmd::Train {
            cmd:
                TrainCmd::EtmInv {
                    model,
                    dataset,
                    target,
                    edm,
                    init,
                    out,
                    etm,
                },
        } => {
            let mut twin = load(&model)?;
            etm_cmd::train_inv(
                &dataset,
                &target,
                edm.as_deref(),
                init.as_deref(),
                &out,
                &etm.args(),
                &mut twin,
            )?
        }
        Cmd::Train {
            cmd:
                TrainCmd::Etm {
                    inv,
                    out,
                    human_faces,
                    etm,
                },
        } => etm_cmd::train_etm(&inv, &out, &etm.args(), human_faces.as_deref())?,
        Cmd::Eval {
            cmd:
                EvalCmd::Etm {
                    model,
                    inv,
                    etm,
                    out,
                    closed_loop,
                    args,
                },
        } => {
            let mut twin = load(&model)?;
            table3::eval(&inv, &etm, &out, &args.args(), &mut twin, closed_loop)?
        }
        Cmd::Imitate {
            model,
            bus: b,
            image,
            dir,
            models,
            out,
            frame_secs,
            rerun,
            refine_steps,
            expression_gain,
            crop,
            judge,
        } => {
            let (edm, etm) = models.resolve()?;
            let frames = match (image, dir) {
                (Some(i), _) => vec![i],
                (None, Some(d)) => imitate::frames_in(&d)?,
                (None, None) => bail!("give --image FILE or --dir DIR"),
            };
            let spec = bus::BusSpec::parse(&b.bus)?;
            let target = if spec == bus::BusSpec::Twin {
                imitate::Target::Twin(Box::new(facetwin_twin::TwinBus::new(load(&model)?)?))
            } else {
                imitate::Target::Bus(bus::open_bus(
                    &spec,
                    b.bus_clock,
                    b.baud,
                    b.bus_timeout_ms,
                    || bail!("not the twin"),
                )?)
            };
            imitate::run(
                &frames,
                &edm,
                &etm,
                target,
                &out,
                &imitate::Options {
                    frame_secs,
                    rerun: rerun.sink(),
                    mapping: transfer::MappingOverride {
                        refine_steps,
                        expression_gain,
                    },
                    crop_for_twin: match crop {
                        CropArg::Detect => Some(model_xml(&model)?),
                        CropArg::None => None,
                    },
                    judge,
                },
            )?;
            if let Some(p) = &rerun.rerun {
                println!(
                    "Rerun recording: {} (open it with `rerun {}`)",
                    p.display(),
                    p.display()
                );
            }
        }
        Cmd::Experiment {
            cmd: ExperimentCmd::Paper { out, tiny },
        } => {
            let cfg = if tiny {
                paper::PaperConfig::tiny()
            } else {
                paper::PaperConfig::full()
            };
            paper::run(&out, &cfg, &cache::cache_dir())?
        }
        Cmd::Experiment {
            cmd:
                ExperimentCmd::Sim2real {
                    out,
                    variant,
                    nominal,
                    variant_samples,
                    seeds,
                    seed,
                    k,
                    identify_k,
                    identify_iterations,
                    size,
                    landmarks,
                    variant_randomise,
                },
        } => experiment::sim2real(
            &experiment::Settings {
                out,
                variant,
                nominal_samples: nominal,
                variant_samples,
                seeds,
                seed,
                ks: k,
                identify_k,
                identify_iterations,
                image_size_px: size,
                landmarks: landmarks.into(),
                variant_randomise: generate::randomise::RandomiseConfig::parse(&variant_randomise)?,
            },
            &cache::cache_dir(),
        )?,
        Cmd::Identify {
            dataset,
            description,
            out,
            params,
            iterations,
            max_fit,
            workers,
            landmarks,
        } => {
            let workers = workers
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            identify::run(&identify::RunOptions {
                dataset,
                base: description,
                out,
                only: params,
                iterations,
                max_fit,
                workers,
                cache: cache::cache_dir(),
                held_out: |i| split_of(i) == Split::Test,
                landmarks: landmarks.into(),
            })?
        }
        Cmd::Eval {
            cmd:
                EvalCmd::Imitation {
                    model,
                    faces,
                    models,
                    dataset,
                    refine_steps,
                    expression_gain,
                    out,
                },
        } => {
            let (edm, etm) = models.resolve()?;
            let mut twin = load(&model)?;
            eval_imitation::run(
                &faces,
                &edm,
                &etm,
                dataset.as_deref(),
                transfer::MappingOverride {
                    refine_steps,
                    expression_gain,
                },
                &mut twin,
                &out,
            )?;
        }
        Cmd::Eval {
            cmd:
                EvalCmd::ChooseMapping {
                    model,
                    faces,
                    models,
                    steps,
                    gains,
                    write,
                    out,
                },
        } => {
            let (edm, etm) = models.resolve()?;
            let mut twin = load(&model)?;
            let c = mapping_choice::choose_mapping(
                &steps, &gains, &etm, &faces, &edm, &out, &mut twin,
            )?;
            println!(
                "chosen on {}: {} refinement steps, expression gain {} ({:.1} % accuracy, e MSE {:.4}); every candidate in {}",
                faces.display(),
                c.steps,
                c.expression_gain,
                100.0 * c.accuracy,
                c.error,
                out.join("choice.json").display()
            );
            if write {
                mapping_choice::write_into_etm(
                    &etm,
                    &c,
                    &format!(
                        "facetwin eval choose-mapping on {} (imitation accuracy; {})",
                        faces.display(),
                        out.join("choice.json").display()
                    ),
                )?;
                println!("wrote {}", etm.join(transfer::REFINE_FILE).display());
            }
        }
        Cmd::Eval {
            cmd: EvalCmd::Representations { faces, out, edm },
        } => eval::representations(&faces, &out, edm.as_deref())?,
        Cmd::Eval {
            cmd: EvalCmd::Perceived { model, cmd },
        } => {
            cmd.run(load(&model)?)?;
        }
        Cmd::Eval {
            cmd: EvalCmd::Expressions { model, cmd },
        } => {
            cmd.run(load(&model)?)?;
        }
        Cmd::Detect(cmd) => cmd.run()?,
        Cmd::Judge(cmd) => cmd.run()?,
        Cmd::Faces {
            cmd: FacesCmd::Import { dir, out, size },
        } => import::import(&dir, &out, size)?,
        Cmd::Faces {
            cmd:
                FacesCmd::FromDataset {
                    model,
                    dataset,
                    out,
                    size,
                    fit_truth,
                },
        } => {
            pts_landmarks::ensure_landmarks(&dataset)?;
            let mut twin = if fit_truth { Some(load(&model)?) } else { None };
            import::from_dataset(&dataset, &out, size, twin.as_mut())?
        }
        Cmd::Faces {
            cmd:
                FacesCmd::Generate {
                    model,
                    samples,
                    prototypes,
                    out,
                    seed,
                    size,
                    randomise,
                },
        } => {
            let xml = model_xml(&model)?;
            let randomise = generate::randomise::RandomiseConfig::parse(&randomise)?;
            faces::generate(
                &xml,
                &out,
                &faces::FacesOptions {
                    samples,
                    prototypes,
                    seed,
                    size,
                    randomise: &randomise,
                },
            )?;
        }
        Cmd::View {
            dataset,
            rerun,
            status,
        } => {
            let sink = rerun
                .sink()
                .unwrap_or(facetwin_recordings::rerun_log::RerunSink::File(
                    dataset.with_extension("rrd"),
                ));
            dataset::view(&dataset, &sink, status.as_deref())?;
        }
        Cmd::Fit {
            model,
            dataset,
            out,
            only_2d,
            lambda_shape,
            lambda_expression,
        } => {
            pts_landmarks::ensure_landmarks(&dataset)?;
            let mut twin = load(&model)?;
            fit_cmd::run(
                &dataset,
                &out,
                !only_2d,
                lambda_shape,
                lambda_expression,
                &mut twin,
            )?
        }
        Cmd::Bench {
            model,
            commands,
            seed,
        } => {
            let commands = usize::try_from(commands).context("--commands")?;
            let mut sim = load(&model)?;
            settle_or_fail(&mut sim)?;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut settle_ms = Vec::with_capacity(commands);
            let mut steps = Vec::with_capacity(commands);
            let mut unsettled = 0;
            for _ in 0..commands {
                let mut a = facetwin_mjcf::actuators::neutral_command();
                for x in a.iter_mut().take(facetwin_mjcf::FACIAL_COUNT) {
                    *x = rng.random::<f64>();
                }
                sim.set_command(&a)?;
                let t = Instant::now();
                let r = sim.settle(&SettleOptions::default())?;
                settle_ms.push(t.elapsed().as_secs_f64() * 1e3);
                steps.push(r.steps as f64);
                if !r.settled {
                    unsettled += 1;
                }
            }
            let mut render_ms = Vec::new();
            sim.render(224, 224)?;
            for _ in 0..50 {
                let t = Instant::now();
                sim.render(224, 224)?;
                render_ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            let med = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let m = sim.model().ffi();
            println!(
                "model: {} DOFs, {} flex (physics) vertices, {} render skin vertices",
                m.nv,
                m.nflexvert,
                sim.skin_vertex_count()
            );
            println!(
                "settle random facial command from previous pose: median {:.2} ms, p90 {:.2} ms, median steps {:.0} ({} commands, {} not settled)",
                med(&mut settle_ms.clone()),
                {
                    let mut s = settle_ms.clone();
                    s.sort_by(f64::total_cmp);
                    s[s.len() * 9 / 10]
                },
                med(&mut steps),
                commands,
                unsettled
            );
            let mut rgb_ms = Vec::new();
            sim.set_antialias_samples(0);
            sim.render_rgb(224, 224)?;
            for _ in 0..50 {
                let t = Instant::now();
                sim.render_rgb(224, 224)?;
                rgb_ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            println!(
                "render 224x224 RGB+depth, 4x multisampling (the model's default): median {:.2} ms (50 frames)",
                med(&mut render_ms)
            );
            println!(
                "render 224x224 RGB only, no multisampling (generate's default): median {:.2} ms (50 frames)",
                med(&mut rgb_ms)
            );
        }
    }
    Ok(())
}
