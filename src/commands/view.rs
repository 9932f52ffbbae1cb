//! `facetwin view`: a dataset into a Rerun recording (.rrd), or streamed to a viewer.

use std::path::PathBuf;

use anyhow::Result;

use crate::args::RerunArg;
use crate::context::RunContext;

#[derive(clap::Args)]
pub struct ViewCmd {
    /// Dataset folder.
    dataset: PathBuf,
    #[command(flatten)]
    rerun: RerunArg,
    /// Only samples with these statuses (comma-separated: ok, diverged, not_settled, safety).
    #[arg(long)]
    status: Option<String>,
}

impl ViewCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        let sink = self
            .rerun
            .sink()
            .unwrap_or(facetwin_recordings::rerun_log::RerunSink::File(
                self.dataset.with_extension("rrd"),
            ));
        super::dataset::view(&self.dataset, &sink, self.status.as_deref(), ctx)
    }
}
