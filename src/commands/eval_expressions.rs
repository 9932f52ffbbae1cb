//! `facetwin eval expressions` (the work is `facetwin_learn::eval_expressions`).

use std::path::PathBuf;

use anyhow::Result;
use facetwin_judging::expressions::{ExpressionOptions, ExpressionReport};
use facetwin_learn::eval_expressions::run;
use facetwin_sim::FaceSim;

#[derive(clap::Args)]
pub struct EvalExpressionsCmd {
    #[arg(long, default_value = "eval_expressions")]
    pub out: PathBuf,
    /// Random commands of the sweep (0: presets only).
    #[arg(long, default_value_t = 200)]
    pub sweep: usize,
    /// Most facial actuators active in one sweep command.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=23))]
    pub max_active: u64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Side of the robot-camera render, px.
    #[arg(long, default_value_t = 448, value_parser = clap::value_parser!(u32).range(64..=2048))]
    pub size: u32,
    /// Largest shift of the 3×3 grid of judged crops, px.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(i64).range(0..=64))]
    pub shift_px: i64,
}

impl EvalExpressionsCmd {
    pub fn run(&self, mut sim: FaceSim) -> Result<ExpressionReport> {
        let opts = ExpressionOptions {
            size_px: self.size,
            shift_px: self.shift_px,
            sweep: self.sweep,
            sweep_max_active: self.max_active as usize,
            seed: self.seed,
        };
        Ok(run(&mut sim, &opts, &self.out)?)
    }
}
