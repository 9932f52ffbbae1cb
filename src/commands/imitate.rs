//! `facetwin imitate`: picture(s) → EDM → e → ETM → a → the face (the twin by default, or a robot
//! over its bus), through the safety layer (the work is `facetwin_learn::imitate`).

use std::path::PathBuf;

use anyhow::{Result, bail};
use facetwin_learn::{imitate, transfer};

use crate::args::{BusArg, ModelArg, RerunArg};
use crate::context::RunContext;
use crate::{bus, default_models};

/// `imitate --crop`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum CropArg {
    Detect,
    None,
}

#[derive(clap::Args)]
pub struct ImitateCmd {
    #[command(flatten)]
    pub model: ModelArg,
    #[command(flatten)]
    pub bus: BusArg,
    /// One PNG or JPEG picture (a photograph: see `--crop`).
    #[arg(long, conflicts_with = "dir")]
    pub image: Option<PathBuf>,
    /// A folder of PNG or JPEG frames (sorted by name).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    #[command(flatten)]
    pub models: default_models::ModelsArg,
    #[arg(long, default_value = "imitated")]
    pub out: PathBuf,
    /// Treat the frames as a video with this period (s, e.g. 0.0333 for 30 fps): each frame's
    /// command runs the face for one period, settled or not. Default: settle on each frame.
    #[arg(long)]
    pub frame_secs: Option<f64>,
    /// Refinement steps of each command through ETM-INV (default: the ETM folder's
    /// `refine.json`, none without it; 0 = the ETM alone, the fastest).
    #[arg(long)]
    pub refine_steps: Option<usize>,
    /// Ask the ETM for the reading times this (default: the ETM folder's `refine.json`, 1
    /// without it): the robot's expressions are weaker than a human's.
    #[arg(long)]
    pub expression_gain: Option<f64>,
    /// How each picture is framed for the EDM: `detect` finds the face with dlib's detector
    /// and frames it as the EDM's training faces were (for photographs); `none` reads the
    /// picture as it is (for renders already framed by the twin's camera).
    #[arg(long, value_enum, default_value_t = CropArg::Detect)]
    pub crop: CropArg,
    /// Read the input (as the EDM saw it) and the twin's face with the expression judge of
    /// real photographs (FER-2013), which nothing in the pipeline trained on: printed per
    /// frame and written to `judged.json` (twin only).
    #[arg(long)]
    pub judge: bool,
    #[command(flatten)]
    pub rerun: RerunArg,
}

impl ImitateCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        let (edm, etm) = self.models.resolve(|| ctx.default_models_dir())?;
        let frames = match (&self.image, &self.dir) {
            (Some(i), _) => vec![i.clone()],
            (None, Some(d)) => imitate::frames_in(d)?,
            (None, None) => bail!("give --image FILE or --dir DIR"),
        };
        let b = &self.bus;
        let spec = bus::BusSpec::parse(&b.bus)?;
        let target = if spec == bus::BusSpec::Twin {
            imitate::Target::Twin(Box::new(facetwin_twin::TwinBus::new(
                ctx.load(&self.model)?,
            )?))
        } else {
            imitate::Target::Bus(bus::open_bus(
                &spec,
                b.bus_clock,
                b.baud,
                b.bus_timeout_ms,
                || bail!("not the twin"),
            )?)
        };
        imitate::run(
            &frames,
            &edm,
            &etm,
            target,
            &self.out,
            &imitate::Options {
                frame_secs: self.frame_secs,
                rerun: self.rerun.sink(),
                mapping: transfer::MappingOverride {
                    refine_steps: self.refine_steps,
                    expression_gain: self.expression_gain,
                },
                crop_for_twin: match self.crop {
                    CropArg::Detect => Some(ctx.model_xml(&self.model)?),
                    CropArg::None => None,
                },
                judge: self.judge,
            },
        )?;
        self.rerun.print_where();
        Ok(())
    }
}
