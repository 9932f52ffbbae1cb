//! `facetwin detect`: dlib's 68-point landmarks (facetwin-instruments) of pictures or of a dataset's
//! frames, written as iBUG `.pts` files. A picture without a face is named on stderr, never skipped
//! in silence.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use facetwin_instruments::{DetectedFace, Detector, RgbView, pts};
use facetwin_recordings::{Dataset, StatusFilter};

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

/// What a run over a dataset did.
pub struct DatasetDetection {
    pub pts_dir: PathBuf,
    pub found: u64,
    pub without_face: Vec<u64>,
}

/// The faces of one decoded picture, the largest first.
pub fn faces_in(detector: &Detector, img: &facetwin_sim::RgbImage) -> Result<Vec<DetectedFace>> {
    Ok(detector.detect(&RgbView::new(img.width, img.height, &img.data)?))
}

pub fn open_detector(upsample: u32) -> Result<Detector> {
    Ok(Detector::open_default()?.with_upsample(upsample))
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
        if let Some(out) = &self.out {
            std::fs::create_dir_all(out)
                .with_context(|| format!("cannot create {}", out.display()))?;
        }
        let mut missing = Vec::new();
        for path in &self.images {
            let img = crate::image::read(path)?;
            let faces = faces_in(&detector, &img)?;
            let Some(face) = faces.first() else {
                eprintln!("{}: no face found", path.display());
                missing.push(path.display().to_string());
                continue;
            };
            let stem = path
                .file_stem()
                .map(|s| s.to_os_string())
                .unwrap_or_default();
            let target = match &self.out {
                Some(o) => o.join(stem).with_extension("pts"),
                None => path.with_extension("pts"),
            };
            pts::write(&target, &face.points_px)?;
            let b = face.face_box;
            println!(
                "{}: {} face(s); the largest at ({}, {}) {}x{} px → {}",
                path.display(),
                faces.len(),
                b.x,
                b.y,
                b.width,
                b.height,
                target.display()
            );
        }
        crate::image::all_had_a_face(&missing, self.images.len())
    }
}

/// Detects the face of every frame of a dataset into `out` (default `DIR.pts/`), one `.pts` per frame
/// with a face (the largest); frames without one are listed in the result and on stderr.
pub fn detect_dataset(
    detector: &Detector,
    dir: &Path,
    out: Option<&Path>,
) -> Result<DatasetDetection> {
    let ds = Dataset::open(dir)?;
    let pts_dir = match out {
        Some(o) => o.to_path_buf(),
        None => {
            let name = dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "dataset".into());
            dir.with_file_name(format!("{name}.pts"))
        }
    };
    std::fs::create_dir_all(&pts_dir)
        .with_context(|| format!("cannot create {}", pts_dir.display()))?;
    let bar = indicatif::ProgressBar::new(ds.len());
    let mut r = DatasetDetection {
        pts_dir: pts_dir.clone(),
        found: 0,
        without_face: Vec::new(),
    };
    for s in ds.samples(StatusFilter::All) {
        let s = s?;
        let img = crate::image::decode(&s.image)
            .with_context(|| format!("{}: sample {}", dir.display(), s.index))?;
        match faces_in(detector, &img)?.first() {
            Some(f) => {
                pts::write(&pts_dir.join(format!("{:06}.pts", s.index)), &f.points_px)?;
                r.found += 1;
            }
            None => {
                bar.suspend(|| eprintln!("{}: sample {}: no face found", dir.display(), s.index));
                r.without_face.push(s.index);
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if r.found == 0 {
        bail!(
            "{}: the detector finds no face in any of its {} frames",
            dir.display(),
            ds.len()
        );
    }
    Ok(r)
}
