//! `facetwin bench`: the twin's settle and render times, printed (the work is
//! `facetwin_collect::bench`).

use anyhow::{Context, Result};

use crate::args::ModelArg;
use crate::context::RunContext;

#[derive(clap::Args)]
pub struct BenchCmd {
    #[command(flatten)]
    model: ModelArg,
    /// Random commands to settle (at least 1).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    commands: u64,
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

impl BenchCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        let commands = usize::try_from(self.commands).context("--commands")?;
        let mut sim = ctx.load(&self.model)?;
        let r = facetwin_collect::bench::run(&mut sim, commands, self.seed)?;
        println!(
            "model: {} DOFs, {} flex (physics) vertices, {} render skin vertices",
            r.dofs, r.flex_vertices, r.render_vertices
        );
        println!(
            "settle random facial command from previous pose: median {:.2} ms, p90 {:.2} ms, median steps {:.0} ({} commands, {} not settled)",
            r.settle_median_ms, r.settle_p90_ms, r.settle_median_steps, r.commands, r.not_settled
        );
        println!(
            "render 224x224 RGB+depth, 4x multisampling (the model's default): median {:.2} ms (50 frames)",
            r.render_multisampled_median_ms
        );
        println!(
            "render 224x224 RGB only, no multisampling (generate's default): median {:.2} ms (50 frames)",
            r.render_plain_median_ms
        );
        Ok(())
    }
}
