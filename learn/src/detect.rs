//! dlib's 68-point landmarks (facetwin-instruments) of pictures or of a dataset's frames, written
//! as iBUG `.pts` files (`facetwin detect`, `dataset landmarks --detect`, the evaluations' and
//! sim2real's detector). A picture without a face is named on stderr, never skipped in silence.

use std::path::{Path, PathBuf};

use crate::error::{Context, Result, bail};
use facetwin_instruments::{DetectedFace, Detector, RgbView, pts};
use facetwin_recordings::{Dataset, StatusFilter};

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

/// dlib's detector with its default model, doubling pictures `upsample` times first.
pub fn open_detector(upsample: u32) -> Result<Detector> {
    Ok(Detector::open_default()?.with_upsample(upsample))
}

/// The detector that labels a dataset's frames as `identify --landmarks detector` and the
/// collected labels' neutral read them ([`facetwin_collect::identify::detector_space::open_for`]):
/// frames below 256 px are doubled first. A real robot's labels and its neutral frame are then read
/// by the same detector at every frame size.
pub fn open_for_dataset(dir: &Path) -> Result<Detector> {
    let size = crate::fit::image_size(&Dataset::open(dir)?)?;
    Ok(facetwin_collect::identify::detector_space::open_for(size)?)
}

/// Detects the largest face of each picture into a `.pts` file: in `out`, or beside the picture.
/// Every picture is tried; the run fails at the end if one had no face.
pub fn detect_pictures(detector: &Detector, images: &[PathBuf], out: Option<&Path>) -> Result<()> {
    if let Some(out) = out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    }
    let mut missing = Vec::new();
    for path in images {
        let img = crate::image::read(path)?;
        let faces = faces_in(detector, &img)?;
        let Some(face) = faces.first() else {
            eprintln!("{}: no face found", path.display());
            missing.push(path.display().to_string());
            continue;
        };
        let stem = path
            .file_stem()
            .map(|s| s.to_os_string())
            .unwrap_or_default();
        let target = match out {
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
    crate::image::all_had_a_face(&missing, images.len())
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
