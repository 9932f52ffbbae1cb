//! `facetwin faces import|from-dataset|generate`: face sets in the faces format (the work is
//! `facetwin_learn::import` and `facetwin_learn::faces`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use facetwin_collect::{generate, pts_landmarks};
use facetwin_learn::{faces, import};

use crate::args::ModelArg;
use crate::context::RunContext;

#[derive(Subcommand)]
pub enum FacesCmd {
    /// Real images: a folder of PNG/JPEG files with iBUG `.pts` 68-point landmark files beside them, into the faces format.
    Import {
        /// Folder (searched recursively, e.g. a VGGFace2-style tree).
        dir: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Square crop size (pixels).
        #[arg(long, default_value_t = 224)]
        size: u32,
    },
    /// The ok samples of a twin (or robot) dataset with landmarks, into the faces format: EDM training on the robot's own face.
    FromDataset {
        #[command(flatten)]
        model: ModelArg,
        dataset: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Image size (pixels; whole frames, resized).
        #[arg(long, default_value_t = 128)]
        size: u32,
        /// Record each frame's landmark fit (robot morphology held) as its truth, for `train edm --supervised`.
        #[arg(long)]
        fit_truth: bool,
    },
    /// Sample (e, p, m), render, record image, landmarks and the true parameters (safetensors + preview.png).
    Generate {
        #[command(flatten)]
        model: ModelArg,
        #[arg(long, default_value_t = 1000)]
        samples: usize,
        /// Instead of random faces: the seven prototypical expressions on this many morphologies.
        #[arg(long)]
        prototypes: Option<usize>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = 224)]
        size: u32,
        /// Domain randomisation as in `generate` (lighting, camera, albedo, background, noise, blur, jpeg).
        #[arg(long, value_delimiter = ',')]
        randomise: Vec<String>,
        /// Render the skin without the expressions' folds, furrows and bulges (the detail layer:
        /// nasolabial fold, forehead lines, glabellar furrows, crow's feet), as before it existed.
        #[arg(long)]
        plain_skin: bool,
    },
}

impl FacesCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        match self {
            FacesCmd::Import { dir, out, size } => import::import(&dir, &out, size)?,
            FacesCmd::FromDataset {
                model,
                dataset,
                out,
                size,
                fit_truth,
            } => {
                pts_landmarks::ensure_landmarks(&dataset)?;
                let mut twin = if fit_truth {
                    Some(ctx.load(&model)?)
                } else {
                    None
                };
                import::from_dataset(&dataset, &out, size, twin.as_mut())?
            }
            FacesCmd::Generate {
                model,
                samples,
                prototypes,
                out,
                seed,
                size,
                randomise,
                plain_skin,
            } => {
                let xml = ctx.model_xml(&model)?;
                let randomise = generate::randomise::RandomiseConfig::parse(&randomise)?;
                faces::generate(
                    &xml,
                    &out,
                    &faces::FacesOptions {
                        samples,
                        prototypes,
                        seed,
                        size,
                        randomise: &randomise,
                        expression_detail: !plain_skin,
                    },
                )?;
            }
        }
        Ok(())
    }
}
