//! `facetwin edm infer|ensemble|calibrate`: running the EDM (the work is `facetwin_learn::edm`
//! and `facetwin_learn::edm_calibrate`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use facetwin_learn::{edm, edm_calibrate, human_neutral};

#[derive(Subcommand)]
pub enum EdmCmd {
    /// Print e, p, m for a PNG image and draw the reconstructed landmarks over it.
    Infer {
        image: PathBuf,
        #[arg(long, default_value = "edm")]
        model: PathBuf,
        #[arg(long, default_value = "edm_overlay.png")]
        out: PathBuf,
    },
    /// Make an ensemble EDM folder: it reads an image as the mean of its members' readings (EDMs trained alike from different seeds). Calibrate it afterwards with `edm calibrate`: members' own calibrations are not used.
    Ensemble {
        /// Single EDM folders (`train edm`), all with the same image size and dimensions.
        #[arg(required = true, num_args = 1..)]
        members: Vec<PathBuf>,
        /// The ensemble's folder (gets `ensemble.json`, members named relative to it).
        #[arg(long)]
        out: PathBuf,
    },
    /// Measure the EDM's reading of neutral human faces (the neutral faces of a prototype set no model trained on) and save it beside the weights: human faces are then read relative to it, as the twin's are relative to the twin's neutral face.
    Calibrate {
        #[arg(long, default_value = "edm")]
        model: PathBuf,
        /// A prototype set (`faces generate --prototypes N`, N morphologies; only its neutral faces are read).
        #[arg(long)]
        faces: PathBuf,
    },
}

impl EdmCmd {
    pub fn run(self) -> Result<()> {
        match self {
            EdmCmd::Infer { image, model, out } => edm::infer(&image, &model, &out)?,
            EdmCmd::Ensemble { members, out } => {
                let n = edm::ensemble(&members, &out)?;
                println!(
                    "wrote {} ({n} members); calibrate it with `facetwin edm calibrate --model {} --faces PROTOTYPES`",
                    out.join(facetwin_models::edm_ensemble::ENSEMBLE_FILE)
                        .display(),
                    out.display()
                );
            }
            EdmCmd::Calibrate { model, faces } => {
                let n = edm_calibrate::calibrate(&model, &faces)?;
                let norm = n.expression.iter().map(|x| x * x).sum::<f64>().sqrt();
                println!(
                    "{}: the EDM reads {} neutral faces of {} as e with norm {norm:.3} (largest standard error {:.3}); human faces are now read relative to it",
                    model.join(human_neutral::FILE).display(),
                    n.neutral_faces,
                    faces.display(),
                    n.standard_error.iter().copied().fold(0.0, f64::max)
                );
            }
        }
        Ok(())
    }
}
