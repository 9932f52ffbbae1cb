//! `facetwin sheet`: every preset (and, with `--actuators`, every facial actuator alone) in one
//! contact sheet PNG (the work is `facetwin_learn::sheet`).

use std::path::PathBuf;

use anyhow::Result;
use facetwin_learn::plot::save_png;
use facetwin_learn::sheet::{contact_sheet, sheet_items};

use crate::args::ModelArg;
use crate::context::RunContext;

#[derive(clap::Args)]
pub struct SheetCmd {
    #[command(flatten)]
    model: ModelArg,
    #[arg(long, default_value = "contact_sheet.png")]
    out: PathBuf,
    #[arg(long, default_value_t = 256)]
    size: u32,
    /// Also every left and midline facial actuator alone at full command, after the presets.
    #[arg(long)]
    actuators: bool,
}

impl SheetCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        let mut sim = ctx.load(&self.model)?;
        let items = sheet_items(self.actuators)?;
        let sheet = contact_sheet(&mut sim, &items, self.size)?;
        save_png(&sheet, &self.out)?;
        let names: Vec<&str> = items.iter().map(|i| i.0.as_str()).collect();
        println!("wrote {} ({})", self.out.display(), names.join(", "));
        Ok(())
    }
}
