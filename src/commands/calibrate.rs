//! `facetwin calibrate`: each actuator's usable range, swept on the twin or a bus, into a
//! calibration file.

use std::path::PathBuf;

use anyhow::Result;

use crate::args::{BusArg, ModelArg};
use crate::bus;
use crate::context::RunContext;

#[derive(clap::Args)]
pub struct CalibrateCmd {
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
}

impl CalibrateCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        let b = &self.bus;
        let spec = bus::BusSpec::parse(&b.bus)?;
        let date = self.date.clone().unwrap_or_else(bus::today_utc);
        let face = bus::open_bus(&spec, b.bus_clock, b.baud, b.bus_timeout_ms, || {
            ctx.load(&self.model)
        })?;
        bus::run_calibrate(face, &self.only, &self.robot_id, &date, &self.out)
    }
}
