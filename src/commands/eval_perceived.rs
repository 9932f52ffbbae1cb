//! `facetwin eval perceived` (the work is `facetwin_learn::eval_perceived`).

use std::path::PathBuf;

use anyhow::Result;
use facetwin_judging::perceived::{PerceivedOptions, PerceivedReport};
use facetwin_learn::eval_perceived::run;
use facetwin_sim::FaceSim;

#[derive(clap::Args)]
pub struct EvalPerceivedCmd {
    #[arg(long, default_value = "eval_perceived")]
    pub out: PathBuf,
    /// Side of the robot-camera render, px.
    #[arg(long, default_value_t = 448, value_parser = clap::value_parser!(u32).range(64..=2048))]
    pub size: u32,
    /// Perceived when the region moves ≥ this × its noise floor.
    #[arg(long, default_value_t = 2.0)]
    pub threshold: f64,
    /// Each reading is the mean of the detector's points over its box shifted by this many px
    /// on a 3×3 grid (dithers dlib's whole-pixel output); 0 reads one box.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=32))]
    pub box_shift: u32,
}

impl EvalPerceivedCmd {
    pub fn run(&self, mut sim: FaceSim) -> Result<PerceivedReport> {
        let opts = PerceivedOptions {
            size_px: self.size,
            threshold: self.threshold,
            box_shift_px: self.box_shift,
            ..PerceivedOptions::default()
        };
        Ok(run(&mut sim, &opts, &self.out)?)
    }
}
