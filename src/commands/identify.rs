//! `facetwin identify`: real2sim, a description's physical parameters fitted to a recorded
//! dataset (the work is `facetwin_collect::identify`).

use std::path::PathBuf;

use anyhow::Result;
use facetwin_collect::identify;
use facetwin_models::split::{Split, split_of};

use crate::args::LandmarksArg;
use crate::context::RunContext;

#[derive(clap::Args)]
pub struct IdentifyCmd {
    /// Dataset of commands and landmarks (the real robot's, or a variant's).
    pub dataset: PathBuf,
    /// The description to start from (default: the embedded one).
    #[arg(long)]
    pub description: Option<PathBuf>,
    /// Fitted description (TOML); the report goes beside it (`.report.md`, `.report.json`).
    #[arg(long)]
    pub out: PathBuf,
    /// Fit only these groups (comma-separated: camera, silicone, jaw, anchors, or an anchor's actuator name); default all.
    #[arg(long, value_delimiter = ',')]
    pub params: Vec<String>,
    /// Levenberg-Marquardt iterations at most.
    #[arg(long, default_value_t = 6)]
    pub iterations: usize,
    /// Samples to fit at most (outside the test split, which is held out).
    #[arg(long, default_value_t = 100)]
    pub max_fit: usize,
    /// Simulation worker threads (default: all cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Which landmarks to compare: the dataset's and the twin's exact ones, or the 68-point
    /// detector's on the dataset's frames and on the twin's renders alike (a real robot's).
    #[arg(long, value_enum, default_value_t = LandmarksArg::Exact)]
    pub landmarks: LandmarksArg,
}

impl IdentifyCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        let workers = self
            .workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        identify::run(&identify::RunOptions {
            dataset: self.dataset,
            base: self.description,
            out: self.out,
            only: self.params,
            iterations: self.iterations,
            max_fit: self.max_fit,
            workers,
            cache: ctx.cache_dir.clone(),
            held_out: |i| split_of(i) == Split::Test,
            landmarks: self.landmarks.into(),
        })?;
        Ok(())
    }
}
