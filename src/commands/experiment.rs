//! `facetwin experiment paper|sim2real`: experiments only a twin makes possible (the work is
//! `facetwin_learn::paper` and `facetwin_learn::experiment`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use facetwin_collect::generate;
use facetwin_learn::{experiment, paper};

use crate::args::LandmarksArg;
use crate::context::RunContext;

#[derive(Subcommand)]
pub enum ExperimentCmd {
    /// The paper's Tables I-III, the closed loop, the t-SNE and the imitation example on the
    /// embedded twin, into DIR (DIR/docs holds the repository's docs/ files); resumes if killed.
    Paper {
        #[arg(long, default_value = "paper")]
        out: PathBuf,
        /// A minute-long run through every stage (for tests), not the committed figures.
        #[arg(long)]
        tiny: bool,
    },
    /// ETM-INV pretrained on the twin (nominal or identified), fine-tuned with k samples of a described variant robot, vs the variant alone; floor and gap.
    Sim2real {
        #[arg(long, default_value = "sim2real")]
        out: PathBuf,
        /// The "real" robot's description (default: mjcf/variants/pengrui_real.toml, embedded).
        #[arg(long)]
        variant: Option<PathBuf>,
        /// Twin samples per twin (nominal and identified); a fifth are their test split.
        #[arg(long, default_value_t = 2000)]
        nominal: u64,
        /// Variant samples; a fifth are the test split, k goes up to the rest.
        #[arg(long, default_value_t = 1500)]
        variant_samples: u64,
        /// Training seeds (mean ± sd over them).
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Numbers of variant training samples.
        #[arg(long, value_delimiter = ',', default_value = "0,50,200,1000")]
        k: Vec<usize>,
        /// Variant samples identify fits.
        #[arg(long, default_value_t = 50)]
        identify_k: usize,
        /// Levenberg-Marquardt iterations of identify at most.
        #[arg(long, default_value_t = 6)]
        identify_iterations: usize,
        /// Image size of the generated datasets (px).
        #[arg(long, default_value_t = 128)]
        size: u32,
        /// The variant's labels: its exact landmarks, or the 68-point detector's on its frames
        /// (what a real collection has), for identify and for the fine-tuning and test targets.
        #[arg(long, value_enum, default_value_t = LandmarksArg::Exact)]
        landmarks: LandmarksArg,
        /// Vary the variant's frames in look as a real camera's would (e.g. `lighting,albedo`;
        /// the kinds of `generate --randomise`); the nominal twin's stay plain.
        #[arg(long, value_delimiter = ',')]
        variant_randomise: Vec<String>,
        /// With `--landmarks detector`: fit the variant's labels to the detected 2D points alone,
        /// as a real collection must (default: with the variant's exact 3D landmarks too, which
        /// only a simulated robot has; docs/sim-to-real.md measures both).
        #[arg(long)]
        labels_2d_only: bool,
    },
}

impl ExperimentCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        match self {
            ExperimentCmd::Paper { out, tiny } => {
                let cfg = if tiny {
                    paper::PaperConfig::tiny()
                } else {
                    paper::PaperConfig::full()
                };
                paper::run(&out, &cfg, &ctx.cache_dir)?
            }
            ExperimentCmd::Sim2real {
                out,
                variant,
                nominal,
                variant_samples,
                seeds,
                seed,
                k,
                identify_k,
                identify_iterations,
                size,
                landmarks,
                variant_randomise,
                labels_2d_only,
            } => experiment::sim2real(
                &experiment::Settings {
                    out,
                    variant,
                    nominal_samples: nominal,
                    variant_samples,
                    seeds,
                    seed,
                    ks: k,
                    identify_k,
                    identify_iterations,
                    image_size_px: size,
                    landmarks: landmarks.into(),
                    variant_randomise: generate::randomise::RandomiseConfig::parse(
                        &variant_randomise,
                    )?,
                    labels_2d_only,
                },
                &ctx.cache_dir,
            )?,
        }
        Ok(())
    }
}
