//! `facetwin faces import DIR`: a folder of real face images with 68-point landmark files from any
//! detector, into the faces format (`faces.safetensors`, as `faces generate` writes, without the
//! true-parameter tensors), cropped square around the landmarks and resized.
//!
//! Input format: `NAME.png` / `NAME.jpg` / `NAME.jpeg` beside `NAME.pts` in the iBUG/300-W
//! format (what dlib, face-alignment and most detectors can write):
//!
//! ```text
//! version: 1
//! n_points: 68
//! {
//! 123.4 210.0
//! ... (68 lines "x y", pixels, origin at the top-left corner)
//! }
//! ```
//!
//! A VGGFace2-style tree (`DIR/<identity>/<image>.jpg` with `.pts` beside each) works too: the
//! folder is searched recursively, in sorted path order. An image without a `.pts` gets its landmarks
//! from dlib's 68-point detector (facetwin-instruments; the largest face); one in which the detector
//! finds no face is named on stderr and counted. The two pupil landmarks (68, 69) are marked not visible.

use std::path::{Path, PathBuf};

use crate::error::{Context, Result, bail};
use facetwin_recordings::{TensorData, write_safetensors};
use facetwin_sim::RgbImage;

/// Square crop around the landmarks (30 % margin), bilinear resize to `size`.
fn crop(img: &RgbImage, pts: &[[f64; 2]], size: u32) -> (RgbImage, Vec<[f64; 2]>) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let side = (hi[0] - lo[0]).max(hi[1] - lo[1]) * 1.6;
    let x0 = c[0] - side / 2.0;
    let y0 = c[1] - side / 2.0;
    let s = side / f64::from(size);
    let out = crate::image::resample(img, size, |x, y| (x0 + x * s, y0 + y * s));
    let moved = pts
        .iter()
        .map(|p| [(p[0] - x0) / s, (p[1] - y0) / s])
        .collect();
    (out, moved)
}

fn images_in(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            images_in(&p, out)?;
        } else if matches!(
            p.extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase)
                .as_deref(),
            Some("png" | "jpg" | "jpeg")
        ) {
            out.push(p);
        }
    }
    Ok(())
}

/// Images with their 68 landmarks, accumulated into the faces format (`faces.safetensors`, with
/// the true-parameter tensors when every image has a truth, and `preview.png`).
#[derive(Default)]
struct FacesWriter {
    lm_px: Vec<u8>,
    lm_vis: Vec<u8>,
    blob: Vec<u8>,
    offsets: Vec<u8>,
    names: Vec<String>,
    preview: Vec<(RgbImage, Vec<[f64; 2]>, Vec<bool>)>,
    /// Per image, when known: expression, shape and the jaw angle (rad).
    truth: Vec<(Vec<f64>, Vec<f64>, f64)>,
    /// Per image, when it came from a dataset: its sample index (the EDM then trains on the
    /// project's train split of them only, `facetwin_models::split`).
    sample_index: Vec<u64>,
}

impl FacesWriter {
    /// Adds one image, its 68 landmarks (pixels) and their visibility; the pupils are not visible.
    fn push(
        &mut self,
        img: RgbImage,
        pts: &[[f64; 2]],
        visible: &[bool],
        name: String,
    ) -> Result<()> {
        if self.offsets.is_empty() {
            self.offsets.extend_from_slice(&0u64.to_le_bytes());
        }
        let mut all: Vec<[f64; 2]> = pts.iter().take(68).copied().collect();
        all.resize(70, [0.0, 0.0]);
        let vis: Vec<bool> = (0..70)
            .map(|i| i < 68 && visible.get(i).copied().unwrap_or(false))
            .collect();
        for p in &all {
            self.lm_px.extend_from_slice(&(p[0] as f32).to_le_bytes());
            self.lm_px.extend_from_slice(&(p[1] as f32).to_le_bytes());
        }
        self.lm_vis.extend(vis.iter().map(|v| u8::from(*v)));
        self.blob.extend(facetwin_sim::encode_png(&img)?);
        self.offsets
            .extend_from_slice(&(self.blob.len() as u64).to_le_bytes());
        self.names.push(name);
        if self.preview.len() < 14 {
            self.preview.push((img, all, vis));
        }
        Ok(())
    }

    /// Writes `faces.safetensors` and `preview.png` into `out`, recording where the images came
    /// from and what truth they carry; returns the faces file.
    fn finish(self, out: &Path, source: &Path, truth: &str, size: u32) -> Result<PathBuf> {
        let mut meta = serde_json::Map::new();
        meta.insert("source".into(), source.display().to_string().into());
        meta.insert("truth".into(), truth.into());
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let n = self.names.len() as u64;
        let mut tensors = vec![
            TensorData {
                name: "landmarks_px".into(),
                dtype: "F32",
                shape: vec![n, 70, 2],
                data: self.lm_px,
            },
            TensorData {
                name: "landmarks_visible".into(),
                dtype: "U8",
                shape: vec![n, 70],
                data: self.lm_vis,
            },
            TensorData {
                name: "class".into(),
                dtype: "U8",
                shape: vec![n],
                data: vec![255; n as usize],
            },
            TensorData {
                name: "image_offsets".into(),
                dtype: "U64",
                shape: vec![n + 1],
                data: self.offsets,
            },
            TensorData {
                name: "image_bytes".into(),
                dtype: "U8",
                shape: vec![self.blob.len() as u64],
                data: self.blob,
            },
        ];
        if !self.sample_index.is_empty() && self.sample_index.len() == self.names.len() {
            tensors.push(TensorData {
                name: "sample_index".into(),
                dtype: "U64",
                shape: vec![n],
                data: self
                    .sample_index
                    .iter()
                    .flat_map(|i| i.to_le_bytes())
                    .collect(),
            });
        }
        // The true-parameter tensors of `faces generate`'s layout (pose: jaw first, then five
        // zeros), when every image has them.
        if let Some((e0, m0, _)) = self.truth.first()
            && self.truth.len() == self.names.len()
        {
            let f32s = |v: &mut Vec<u8>, x: f64| v.extend_from_slice(&(x as f32).to_le_bytes());
            let (mut e, mut m, mut p) = (Vec::new(), Vec::new(), Vec::new());
            for (te, tm, jaw) in &self.truth {
                te.iter().for_each(|x| f32s(&mut e, *x));
                tm.iter().for_each(|x| f32s(&mut m, *x));
                [*jaw, 0.0, 0.0, 0.0, 0.0, 0.0]
                    .iter()
                    .for_each(|x| f32s(&mut p, *x));
            }
            tensors.push(TensorData {
                name: "expression".into(),
                dtype: "F32",
                shape: vec![n, e0.len() as u64],
                data: e,
            });
            tensors.push(TensorData {
                name: "shape".into(),
                dtype: "F32",
                shape: vec![n, m0.len() as u64],
                data: m,
            });
            tensors.push(TensorData {
                name: "pose".into(),
                dtype: "F32",
                shape: vec![n, 6],
                data: p,
            });
        }
        meta.insert("format".into(), "facetwin-faces-1".into());
        meta.insert("files".into(), self.names.join("\n").into());
        meta.insert("image_size_px".into(), size.to_string().into());
        let path = out.join("faces.safetensors");
        write_safetensors(&path, &tensors, &meta)?;
        std::fs::write(
            out.join("preview.png"),
            facetwin_sim::encode_png(&crate::plot::landmark_sheet(&self.preview, 7)?)?,
        )
        .context("cannot write preview.png")?;
        Ok(path)
    }
}

pub fn import(dir: &Path, out: &Path, size: u32) -> Result<()> {
    let mut files = Vec::new();
    images_in(dir, &mut files)?;
    let mut w = FacesWriter::default();
    let mut skipped = 0;
    let mut detected = 0;
    let mut detector = None;
    for f in &files {
        let pts_path = f.with_extension("pts");
        let img = crate::image::read(f)?;
        let pts = match std::fs::read_to_string(&pts_path) {
            Ok(text) => facetwin_instruments::pts::parse(&text, &pts_path)?,
            Err(_) => {
                if detector.is_none() {
                    detector = Some(crate::detect::open_detector(0)?);
                }
                let Some(d) = detector.as_ref() else { continue };
                match crate::detect::faces_in(d, &img)?.into_iter().next() {
                    Some(face) => {
                        detected += 1;
                        face.points_px
                    }
                    None => {
                        eprintln!("{}: no .pts beside it and no face found", f.display());
                        skipped += 1;
                        continue;
                    }
                }
            }
        };
        let (cropped, moved) = crop(&img, &pts, size);
        w.push(
            cropped,
            &moved,
            &[true; 68],
            f.strip_prefix(dir).unwrap_or(f).display().to_string(),
        )?;
    }
    if w.names.is_empty() {
        bail!(
            "{}: no image with a .pts landmark file beside it or a face the detector finds ({} images seen)",
            dir.display(),
            files.len()
        );
    }
    let n = w.names.len();
    let path = w.finish(out, dir, "none (real images: landmarks only)", size)?;
    println!(
        "imported {n} images from {} into {} ({detected} landmarked by dlib's detector, {skipped} without a face skipped)",
        dir.display(),
        path.display()
    );
    Ok(())
}

/// `facetwin faces from-dataset DATASET`: the ok samples of a twin (or real-robot) dataset with
/// landmarks, into the faces format, so the EDM can be trained on the robot's own face (whole
/// frames, as `imitate` and the `edm` target read them, resized to `size`).
///
/// With `fit` (the twin, for its neutral face), each frame also gets the landmark fit's
/// parameters (the robot's morphology held, as `facetwin fit` does) as its truth, so
/// `train edm --supervised` learns to read the robot's face in the fit's representation from the
/// image alone, e.g. for real-robot frames that have no landmarks.
pub fn from_dataset(
    dataset: &Path,
    out: &Path,
    size: u32,
    fit: Option<&mut facetwin_sim::FaceSim>,
) -> Result<()> {
    let ds = facetwin_recordings::Dataset::open(dataset)?;
    let head = facetwin_models::embedded();
    let nf = match fit {
        Some(twin) => Some(crate::fit::NeutralFit::calibrate(
            &head,
            twin,
            crate::fit::image_size(&ds)?,
            true,
            crate::fit::LAMBDA_SHAPE,
            crate::fit::LAMBDA_EXPRESSION,
        )?),
        None => None,
    };
    let mut w = FacesWriter::default();
    let mut skipped = 0;
    for s in ds.samples(facetwin_recordings::StatusFilter::Only(
        facetwin_recordings::SampleStatus::Ok,
    )) {
        let s = s?;
        if s.image.is_empty()
            || s.landmarks_px.len() < 68
            || !s.landmarks_visible.iter().take(68).any(|v| *v)
        {
            skipped += 1;
            continue;
        }
        let img = crate::image::decode(&s.image)
            .with_context(|| format!("{}: sample {}", dataset.display(), s.index))?;
        let (sx, sy) = (
            f64::from(size) / f64::from(img.width),
            f64::from(size) / f64::from(img.height),
        );
        let resized = crate::image::resize(&img, size);
        let pts: Vec<[f64; 2]> = s
            .landmarks_px
            .iter()
            .take(68)
            .map(|p| [p[0] * sx, p[1] * sy])
            .collect();
        if let Some(nf) = &nf {
            let r = nf
                .fit(&s.landmarks_px, &s.landmarks_visible, &s.landmarks_world_m)
                .with_context(|| format!("fitting sample {}", s.index))?;
            w.truth.push((
                r.params.expression.clone(),
                r.params.shape.clone(),
                r.params.pose.joints_aa_rad[facetwin_models::head::JOINT_JAW][1],
            ));
        }
        w.push(
            resized,
            &pts,
            &s.landmarks_visible,
            format!("sample {}", s.index),
        )?;
        w.sample_index.push(s.index);
    }
    if w.names.is_empty() {
        bail!(
            "{}: no ok sample with an image and landmarks ({skipped} skipped)",
            dataset.display()
        );
    }
    let n = w.names.len();
    let truth = if nf.is_some() {
        "the landmark fit with the robot's morphology held (facetwin fit)"
    } else {
        "none (robot images: landmarks only)"
    };
    let path = w.finish(out, dataset, truth, size)?;
    println!(
        "wrote {n} robot faces from {} into {} ({skipped} samples without image or landmarks skipped)",
        dataset.display(),
        path.display()
    );
    Ok(())
}
