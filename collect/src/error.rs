//! The crate's one error type. Every variant carries what a user needs to act on it: the file or
//! folder, the option and the value given, the sample, shard or actuator, what was expected.
//! Errors of the crates below pass through unchanged (`#[from]`), or wrapped in a variant that
//! says what was being done when they happened.

use std::path::PathBuf;

use facetwin_instruments::InstrumentsError;
use facetwin_mjcf::MjcfError;
use facetwin_recordings::RecordingsError;
use facetwin_sim::SimError;
use facetwin_twin::TwinError;

/// Result alias of this crate.
pub type Result<T, E = CollectError> = std::result::Result<T, E>;

/// Everything that can go wrong in facetwin-collect.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Twin(#[from] TwinError),
    /// Boxed, as in the variants below that carry one: the recordings' and the twin's errors are
    /// large, and every `Result` of this crate would carry their size.
    #[error(transparent)]
    Recordings(Box<RecordingsError>),
    #[error(transparent)]
    Mjcf(#[from] MjcfError),
    #[error(transparent)]
    Instruments(#[from] InstrumentsError),
    #[error(transparent)]
    Json(#[from] serde_json::Error),

    /// A file operation failed; `action` is what was tried (`cannot read`, `cannot write`, ...).
    #[error("{action} {}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot move {} to {}", from.display(), to.display())]
    Move {
        from: PathBuf,
        to: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("output folder {} is not writable", path.display())]
    NotWritable {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "{} already holds a dataset ({finished_shards} of {total_shards} shards finished): use --resume to complete it, or --force to delete it and start over",
        dir.display()
    )]
    AlreadyHoldsDataset {
        dir: PathBuf,
        finished_shards: usize,
        total_shards: u64,
    },

    /// `--shard ARG`: a part of it is not a number (`what`: which part).
    #[error("--shard {arg}: {what}")]
    ShardNotANumber {
        arg: String,
        what: &'static str,
        #[source]
        source: std::num::ParseIntError,
    },
    #[error(
        "--shard {arg}: no shard index: give K/N, or run under SLURM (SLURM_ARRAY_TASK_ID) or a Kubernetes Indexed Job (JOB_COMPLETION_INDEX)"
    )]
    NoShardIndex { arg: String },
    #[error("{var}={value} is not a number")]
    ShardIndexNotANumber {
        var: &'static str,
        value: String,
        #[source]
        source: std::num::ParseIntError,
    },
    #[error("--shard {arg}: need 0 <= K < N, got K={k}, N={n}")]
    BadPartition { arg: String, k: u64, n: u64 },

    /// A count option (`option`: its flag, or several) that was 0.
    #[error("{option} must be at least 1")]
    AtLeastOne { option: &'static str },
    #[error("--size {got_px} px: expected 16..4096")]
    ImageSize { got_px: u32 },
    #[error("settle budget must be >= 1 step and the displacement tolerance > 0")]
    SettleBudget,
    #[error("--vary: no actuators to vary")]
    NoActuatorsToVary,
    #[error("--vary: unknown actuator `{name}` (run `facetwin model check` for the list)")]
    UnknownActuator { name: String },
    #[error("--mixture-noise must be finite and >= 0, got {got}")]
    MixtureNoise { got: f64 },
    #[error("trajectory: waypoint period must be >= 1 sample and dt > 0 s")]
    TrajectoryTiming,
    #[error("--randomise: unknown kind `{kind}` (known: all, {known})")]
    UnknownRandomiseKind { kind: String, known: String },
    #[error(
        "--randomise stiffness/anchors needs a robot description (--description or the embedded one), not a fixed MJCF file (--model)"
    )]
    PerShardModelNeedsDescription,
    #[error("randomised model of shard {shard}")]
    RandomisedModel {
        shard: u64,
        #[source]
        source: MjcfError,
    },
    #[error("the neutral face does not settle within {steps} steps (max speed {max_speed:.2e})")]
    NeutralNotSettled { steps: usize, max_speed: f64 },
    #[error("JPEG: a {width_px}x{height_px} px image is larger than 65535 px a side")]
    JpegTooLarge { width_px: u32, height_px: u32 },
    #[error("JPEG encoding")]
    Jpeg(#[from] jpeg_encoder::EncodingError),

    /// Generation of shard `shard` failed.
    #[error("shard {shard}")]
    Shard {
        shard: u64,
        #[source]
        source: Box<CollectError>,
    },
    /// A station was asked for a sample before it started a shard (a bug of the loop).
    #[error("a sample was asked for before its shard was started")]
    ShardNotStarted,
    #[error("rerun logging")]
    RerunLogging(#[source] Box<RecordingsError>),
    #[error("recording a finished shard")]
    RecordShard(#[source] Box<RecordingsError>),
    #[error(
        "generation stopped; finished shards are kept in {} (run again with --resume)",
        out.display()
    )]
    GenerationStopped {
        out: PathBuf,
        #[source]
        source: Box<CollectError>,
    },

    #[error(
        "--randomise, --depth and --skin are for the twin; a real collection records what the camera sees"
    )]
    TwinOnlyOptions,
    #[error("test picture before the collection")]
    TestPicture(#[source] Box<CollectError>),
    #[error("safety layer on {backend}")]
    SafetyLayer {
        backend: String,
        #[source]
        source: Box<TwinError>,
    },
    #[error("the bus keeps failing")]
    BusKeepsFailing(#[source] TwinError),
    /// The emergency stop latched during a collection; `events` lists what happened, in order.
    #[error(
        "emergency stop: the collection stops; no sample of the unfinished shard is stored. Safety events: {events}"
    )]
    EmergencyStop {
        events: String,
        #[source]
        source: Box<TwinError>,
    },

    #[error(
        "{}: the dataset has no landmarks (a real collection stores none); attach a detector's iBUG 68-point .pts files, one per frame named by sample index, with `facetwin dataset landmarks {} --from PTS_DIR`",
        dir.display(),
        dir.display()
    )]
    NoLandmarks { dir: PathBuf },
    #[error("{}: sample {index} has {got} actuator positions, expected {expected}", dir.display())]
    ActuatorPositions {
        dir: PathBuf,
        index: u64,
        got: usize,
        expected: usize,
    },
    #[error(
        "{}: the file name has no sample index (expected trailing digits, e.g. 000012.pts)",
        path.display()
    )]
    PtsWithoutIndex { path: PathBuf },
    #[error("two .pts files for sample {index}: {} and {}", first.display(), second.display())]
    PtsTwice {
        index: u64,
        first: PathBuf,
        second: PathBuf,
    },
    #[error("{}: no .pts files", dir.display())]
    NoPtsFiles { dir: PathBuf },
    #[error("the rewritten dataset in {} does not verify:\n{report}", dir.display())]
    RewrittenDoesNotVerify { dir: PathBuf, report: String },

    #[error("identify needs at least one sample to fit")]
    NothingToFit,
    #[error("{}: no samples to fit outside the test split", dataset.display())]
    NoFitSamples { dataset: PathBuf },
    #[error(
        "--params: unknown parameter group `{group}`: expected camera, silicone, jaw, anchors or an anchor's actuator ({anchors})"
    )]
    UnknownParameterGroup { group: String, anchors: String },
    #[error("the candidate's neutral face did not settle")]
    CandidateNeutralNotSettled,
    #[error("sample {index}")]
    SimulateSample {
        index: u64,
        #[source]
        source: SimError,
    },
    #[error("a simulation worker panicked")]
    SimulationWorkerPanicked,
    #[error("simulation job {job} never ran")]
    SimulationJobNeverRan { job: usize },
    #[error(
        "the detector finds no face in the twin's renders of any fit sample (the label gap cannot be measured)"
    )]
    TwinFaceNotDetected,
}

impl From<RecordingsError> for CollectError {
    fn from(e: RecordingsError) -> Self {
        Self::Recordings(Box::new(e))
    }
}

impl CollectError {
    /// A [`CollectError::Io`] for `path`, to hand to `map_err`.
    pub fn io(
        action: &'static str,
        path: impl Into<PathBuf>,
    ) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Self::Io {
            action,
            path,
            source,
        }
    }
}
