//! `facetwin pose`: set actuators, settle, write a PNG from the robot camera.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use facetwin_learn::plot::save_png;
use facetwin_learn::sheet::POSE_MAX_STEPS;
use facetwin_mjcf::actuators::actuator_by_name;
use facetwin_mjcf::presets::{PRESET_NAMES, preset};

use crate::args::ModelArg;
use crate::context::RunContext;

#[derive(clap::Args)]
pub struct PoseCmd {
    #[command(flatten)]
    model: ModelArg,
    /// Expression preset to start from (neutral, happy, sad, surprise, fear, anger, disgust, smile, jaw_open, brows_lowered, gaze_left).
    #[arg(long, default_value = "neutral")]
    preset: String,
    /// Actuator values on top of the preset, e.g. `--set jaw_open=0.5` (normalised 0..1).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// Output PNG.
    #[arg(long, default_value = "pose.png")]
    out: PathBuf,
    /// Image size in pixels (square).
    #[arg(long, default_value_t = 448)]
    size: u32,
}

impl PoseCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        let p = &self.preset;
        let mut a = preset(p).with_context(|| {
            format!("unknown preset `{p}` (known: {})", PRESET_NAMES.join(", "))
        })?;
        parse_sets(&mut a, &self.set)?;
        let mut sim = ctx.load(&self.model)?;
        sim.set_command(&a)?;
        sim.settle_or_fail(POSE_MAX_STEPS)?;
        let img = sim.render_rgb(self.size, self.size)?;
        save_png(&img, &self.out)?;
        println!("wrote {}", self.out.display());
        Ok(())
    }
}

/// `--set NAME=VALUE` pairs onto a command.
fn parse_sets(base: &mut [f64; 32], sets: &[String]) -> Result<()> {
    for s in sets {
        let Some((name, value)) = s.split_once('=') else {
            bail!("`--set {s}`: expected NAME=VALUE, e.g. jaw_open=0.5");
        };
        let spec = actuator_by_name(name.trim()).with_context(|| {
            format!("unknown actuator `{name}` (run `facetwin model check` for the list)")
        })?;
        let v: f64 = value
            .trim()
            .parse()
            .with_context(|| format!("`{name}`: `{value}` is not a number"))?;
        if !v.is_finite() || !(0.0..=1.0).contains(&v) {
            bail!("`{name}` = {v}: normalised commands must be finite and in [0, 1]");
        }
        base[spec.index] = v;
    }
    Ok(())
}
