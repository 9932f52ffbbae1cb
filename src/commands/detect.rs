//! `facetwin detect`: dlib's 68-point landmarks of pictures or of a dataset's frames, written as
//! iBUG `.pts` files (the work is `facetwin_learn::detect`).

use std::path::PathBuf;

use anyhow::Result;
use facetwin_learn::detect::{detect_dataset, detect_pictures, open_detector};

#[derive(clap::Args)]
pub struct DetectCmd {
    /// Pictures (PNG or JPEG).
    #[arg(required_unless_present = "dataset", conflicts_with = "dataset")]
    pub images: Vec<PathBuf>,
    /// A dataset's frames instead: one `.pts` per sample, named by its index (`000012.pts`).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Folder for the `.pts` files (default: beside each picture; for a dataset, `DIR.pts/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Double the image this many times before detection (finds faces under dlib's 80 px window).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=3))]
    pub upsample: u32,
}

impl DetectCmd {
    pub fn run(&self) -> Result<()> {
        let detector = open_detector(self.upsample)?;
        if let Some(dir) = &self.dataset {
            let r = detect_dataset(&detector, dir, self.out.as_deref())?;
            println!(
                "{} of {} frames have a face; .pts files in {}",
                r.found,
                r.found + r.without_face.len() as u64,
                r.pts_dir.display()
            );
            return Ok(());
        }
        Ok(detect_pictures(
            &detector,
            &self.images,
            self.out.as_deref(),
        )?)
    }
}
