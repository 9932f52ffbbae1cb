//! Arguments several commands share (flattened into theirs), and the command line's names of
//! the libraries' enums (the libraries have no clap).

use std::path::PathBuf;

use facetwin_collect::{generate, identify};
use facetwin_learn::etm;

#[derive(clap::Args, Clone)]
pub struct ModelArg {
    /// MJCF model to load (default: the embedded face, generated into the cache).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Robot description (TOML) to generate the model from instead of the embedded one.
    #[arg(long, conflicts_with = "model")]
    pub description: Option<PathBuf>,
}

#[derive(clap::Args, Clone)]
pub struct BusArg {
    /// Which face: `twin` (the MuJoCo twin), `mock` (ideal steppers) or `serial:PATH` (DYNAMIXEL 2.0 bus: the real robot, or the path `facetwin emulate` prints).
    #[arg(long, default_value = "twin")]
    pub bus: String,
    /// Clock of a serial bus: the device's (real robot, `emulate --clock wall`) or lock-step with `emulate --clock lockstep`.
    #[arg(long, value_enum, default_value_t = crate::bus::BusClock::Device)]
    pub bus_clock: crate::bus::BusClock,
    /// Baud rate of a serial bus.
    #[arg(long, default_value_t = 1_000_000)]
    pub baud: u32,
    /// Longest wait for one status packet on a serial bus (ms); raise it for an emulator on a busy machine.
    #[arg(long, default_value_t = 20)]
    pub bus_timeout_ms: u64,
}

#[derive(clap::Args, Clone, Default)]
pub struct RerunArg {
    /// Write a Rerun recording to this .rrd file.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// Spawn a Rerun viewer and stream to it.
    #[arg(long, conflicts_with = "rerun")]
    pub spawn: bool,
    /// Stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy.
    #[arg(long, value_name = "URL", conflicts_with_all = ["rerun", "spawn"])]
    pub connect: Option<String>,
}

impl RerunArg {
    pub fn sink(&self) -> Option<facetwin_recordings::rerun_log::RerunSink> {
        use facetwin_recordings::rerun_log::RerunSink;
        match (&self.rerun, self.spawn, &self.connect) {
            (Some(p), _, _) => Some(RerunSink::File(p.clone())),
            (_, true, _) => Some(RerunSink::Spawn),
            (_, _, Some(u)) => Some(RerunSink::Connect(u.clone())),
            _ => None,
        }
    }

    /// Tells the user where the recording went, if it went to a file.
    pub fn print_where(&self) {
        if let Some(p) = &self.rerun {
            println!(
                "Rerun recording: {} (open it with `rerun {}`)",
                p.display(),
                p.display()
            );
        }
    }
}

/// `--strategy`: the command line's names of [`generate::sampler::Strategy`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StrategyArg {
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

/// `--landmarks`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LandmarksArg {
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

/// The ETM and ETM-INV training settings (`train etm-inv`, `train etm`, `eval etm`).
#[derive(clap::Args, Clone)]
pub struct EtmArg {
    /// Hidden layer sizes of the MLPs (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "256,256")]
    pub hidden: Vec<usize>,
    /// `train etm`: the weights λ of L_rec to sweep (comma-separated); the one with the lowest
    /// validation command MSE is kept, every one saved under `OUT/lambda-<λ>/` for the ablation.
    #[arg(long = "lambda", value_delimiter = ',', default_value = "0,0.1,1,10")]
    pub lambdas: Vec<f64>,
    /// Maximum epochs (early stopping on the validation loss).
    #[arg(long, default_value_t = 200)]
    pub epochs: usize,
    /// Epochs without improvement before stopping.
    #[arg(long, default_value_t = 15)]
    pub patience: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Adam's learning rate (default: 1e-3, the paper's; 3e-5 when fine-tuning with `--init`,
    /// the best of those measured in `experiment sim2real`).
    #[arg(long)]
    pub lr: Option<f64>,
}

impl EtmArg {
    pub fn args(&self) -> etm::EtmArgs {
        etm::EtmArgs {
            hidden: self.hidden.clone(),
            lambdas: self.lambdas.clone(),
            epochs: self.epochs,
            patience: self.patience,
            seed: self.seed,
            learning_rate: self.lr,
        }
    }
}
