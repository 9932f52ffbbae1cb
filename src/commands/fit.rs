//! `facetwin fit`: the embedded head model's landmark fit of every ok sample of a dataset (the
//! work is `facetwin_learn::fit`).

use std::path::PathBuf;

use anyhow::Result;
use facetwin_collect::pts_landmarks;
use facetwin_learn::fit;

use crate::args::ModelArg;
use crate::context::RunContext;

#[derive(clap::Args)]
pub struct FitCmd {
    #[command(flatten)]
    pub model: ModelArg,
    /// Dataset folder.
    pub dataset: PathBuf,
    #[arg(long, default_value = "fits.jsonl")]
    pub out: PathBuf,
    /// Use only the 2D landmarks (default: 2D and the twin's exact 3D ones).
    #[arg(long)]
    only_2d: bool,
    /// Prior weight on the shape components (px² per unit²; one unit = one standard deviation).
    #[arg(long, default_value_t = fit::LAMBDA_SHAPE)]
    pub lambda_shape: f64,
    /// Prior weight on the action units (px² per unit²; one unit = a full AU).
    #[arg(long, default_value_t = fit::LAMBDA_EXPRESSION)]
    pub lambda_expression: f64,
}

impl FitCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        pts_landmarks::ensure_landmarks(&self.dataset)?;
        let mut twin = ctx.load(&self.model)?;
        Ok(fit::run(
            &self.dataset,
            &self.out,
            !self.only_2d,
            self.lambda_shape,
            self.lambda_expression,
            &mut twin,
        )?)
    }
}
