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
//! folder is searched recursively, in sorted path order. Images without a `.pts` are skipped and
//! counted. The two pupil landmarks (68, 69) are marked not visible.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use facetwin_recordings::{TensorData, write_safetensors};
use facetwin_sim::RgbImage;

/// Parses an iBUG `.pts` file.
pub fn parse_pts(text: &str, path: &Path) -> Result<Vec<[f64; 2]>> {
    let n: usize = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("n_points:").map(|v| v.trim().to_string()))
        .with_context(|| format!("{}: no `n_points:` line", path.display()))?
        .parse()
        .with_context(|| format!("{}: bad n_points", path.display()))?;
    let body = text.split_once('{').and_then(|(_, b)| b.split_once('}')).map(|(b, _)| b).with_context(|| format!("{}: no {{ ... }} block", path.display()))?;
    let pts: Vec<[f64; 2]> = body
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().filter_map(|x| x.parse().ok()).collect();
            if v.len() == 2 && v.iter().all(|x| x.is_finite()) { Ok([v[0], v[1]]) } else { bail!("{}: bad point line `{l}`", path.display()) }
        })
        .collect::<Result<_>>()?;
    if pts.len() != n || n != 68 {
        bail!("{}: expected 68 points (n_points {n}), got {}", path.display(), pts.len());
    }
    Ok(pts)
}

fn decode(path: &Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    if bytes.starts_with(b"\x89PNG") {
        crate::image::decode_png(&bytes).with_context(|| format!("{}: bad PNG", path.display()))
    } else {
        let opts = zune_core::options::DecoderOptions::default().jpeg_set_out_colorspace(zune_core::colorspace::ColorSpace::RGB);
        let mut dec = zune_jpeg::JpegDecoder::new_with_options(zune_core::bytestream::ZCursor::new(&bytes), opts);
        let data = dec.decode().map_err(|e| anyhow::anyhow!("{}: bad JPEG: {e:?}", path.display()))?;
        let (w, h) = dec.dimensions().with_context(|| format!("{}: JPEG without size", path.display()))?;
        Ok(RgbImage { width: w as u32, height: h as u32, data })
    }
}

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
    let mut out = RgbImage { width: size, height: size, data: vec![0; (size * size * 3) as usize] };
    for y in 0..size as usize {
        for x in 0..size as usize {
            let sx = x0 + (x as f64 + 0.5) * s - 0.5;
            let sy = y0 + (y as f64 + 0.5) * s - 0.5;
            for ch in 0..3 {
                let v = crate::image::bilinear(img, sx, sy, ch);
                out.data[(y * size as usize + x) * 3 + ch] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    let moved = pts.iter().map(|p| [(p[0] - x0) / s, (p[1] - y0) / s]).collect();
    (out, moved)
}

fn images_in(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            images_in(&p, out)?;
        } else if matches!(p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(), Some("png" | "jpg" | "jpeg")) {
            out.push(p);
        }
    }
    Ok(())
}

pub fn import(dir: &Path, out: &Path, size: u32) -> Result<()> {
    let mut files = Vec::new();
    images_in(dir, &mut files)?;
    let mut lm_px = Vec::new();
    let mut lm_vis = Vec::new();
    let mut blob = Vec::new();
    let mut offsets: Vec<u8> = 0u64.to_le_bytes().to_vec();
    let mut names = Vec::new();
    let mut skipped = 0;
    let mut preview = Vec::new();
    for f in &files {
        let pts_path = f.with_extension("pts");
        let Ok(text) = std::fs::read_to_string(&pts_path) else {
            skipped += 1;
            continue;
        };
        let pts = parse_pts(&text, &pts_path)?;
        let img = decode(f)?;
        let (cropped, moved) = crop(&img, &pts, size);
        for p in moved.iter().chain([[0.0, 0.0], [0.0, 0.0]].iter()) {
            lm_px.extend_from_slice(&(p[0] as f32).to_le_bytes());
            lm_px.extend_from_slice(&(p[1] as f32).to_le_bytes());
        }
        lm_vis.extend((0..70).map(|i| u8::from(i < 68)));
        blob.extend(facetwin_sim::encode_png(&cropped)?);
        offsets.extend_from_slice(&(blob.len() as u64).to_le_bytes());
        names.push(f.strip_prefix(dir).unwrap_or(f).display().to_string());
        if preview.len() < 14 {
            let mut vis = vec![true; 68];
            vis.extend([false, false]);
            let mut all = moved.clone();
            all.extend([[0.0, 0.0], [0.0, 0.0]]);
            preview.push((cropped, all, vis));
        }
    }
    if names.is_empty() {
        bail!("{}: no image with a .pts landmark file beside it ({} images seen)", dir.display(), files.len());
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let n = names.len() as u64;
    let tensors = vec![
        TensorData { name: "landmarks_px".into(), dtype: "F32", shape: vec![n, 70, 2], data: lm_px },
        TensorData { name: "landmarks_visible".into(), dtype: "U8", shape: vec![n, 70], data: lm_vis },
        TensorData { name: "class".into(), dtype: "U8", shape: vec![n], data: vec![255; n as usize] },
        TensorData { name: "image_offsets".into(), dtype: "U64", shape: vec![n + 1], data: offsets },
        TensorData { name: "image_bytes".into(), dtype: "U8", shape: vec![blob.len() as u64], data: blob },
    ];
    let mut meta = serde_json::Map::new();
    meta.insert("format".into(), "facetwin-faces-1".into());
    meta.insert("source".into(), dir.display().to_string().into());
    meta.insert("files".into(), names.join("\n").into());
    meta.insert("image_size_px".into(), size.to_string().into());
    meta.insert("truth".into(), "none (real images: landmarks only)".into());
    let path = out.join("faces.safetensors");
    write_safetensors(&path, &tensors, &meta)?;
    std::fs::write(out.join("preview.png"), facetwin_sim::encode_png(&crate::faces::contact_sheet(&preview, 7))?).context("cannot write preview.png")?;
    println!("imported {n} images from {} into {} ({skipped} without a .pts skipped)", dir.display(), path.display());
    Ok(())
}
