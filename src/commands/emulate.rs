//! `facetwin emulate`: the device side of the DYNAMIXEL 2.0 bus on a pseudo-terminal, a virtual
//! Pengrui face.

use anyhow::Result;

use crate::args::ModelArg;
use crate::bus;
use crate::context::RunContext;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum EmuClock {
    Wall,
    Lockstep,
}

#[derive(clap::Args)]
pub struct EmulateCmd {
    #[command(flatten)]
    model: ModelArg,
    /// Plain kinematic steppers instead of the MuJoCo twin.
    #[arg(long)]
    kinematic: bool,
    /// `wall`: real time, like the robot; `lockstep`: time advances only when the host says (deterministic; use `--bus-clock lockstep` on the host).
    #[arg(long, value_enum, default_value_t = EmuClock::Wall)]
    clock: EmuClock,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    for_secs: Option<f64>,
    #[command(flatten)]
    faults: bus::EmulatorFaults,
}

impl EmulateCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        let sim = if self.kinematic {
            None
        } else {
            Some(ctx.load(&self.model)?)
        };
        let clock = match self.clock {
            EmuClock::Wall => facetwin_twin::EmulatorClock::Wall,
            EmuClock::Lockstep => facetwin_twin::EmulatorClock::Lockstep,
        };
        bus::run_emulate(sim, clock, self.for_secs, &self.faults)
    }
}
