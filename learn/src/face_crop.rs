//! A photograph framed as the EDM's training faces were: the face found by dlib's detector, then
//! the picture warped so that its 68 landmarks sit where they sit on the head model's mean
//! neutral face, rendered as `faces generate` renders its faces.
//!
//! The EDM only ever saw the head model filling the twin camera's view. A photograph shows a face
//! anywhere, at any size, rolled. The warp is the least-squares similarity (scale, rotation,
//! translation: no shear, so the face keeps its proportions) from the detected landmarks to the
//! template's. The template comes from the same detector on the rendered mean face, not from the
//! head model's exact landmarks, so the detector's own bias on a face cancels.

use crate::error::{Context, Result, bail};
use facetwin_judging::faces::FaceJudge;
use facetwin_sim::RgbImage;

/// Size at which the template face is rendered for the detector (its landmarks are then scaled
/// to the EDM's input size).
const TEMPLATE_RENDER_PX: u32 = 448;

/// Where the detector finds the 68 landmarks of the mean neutral training face, at `size_px`.
pub struct Framing {
    pub size_px: u32,
    pub landmarks_px: Vec<[f64; 2]>,
}

impl Framing {
    /// The framing of `faces generate`'s faces on the twin `twin_xml`, for pictures of
    /// `size_px` (the EDM's input size).
    pub fn of_training_faces(
        twin_xml: &std::path::Path,
        size_px: u32,
        det: &FaceJudge,
    ) -> Result<Self> {
        let img = crate::faces::render_mean_neutral(twin_xml, TEMPLATE_RENDER_PX)?;
        let face = det
            .detect(img.width, img.height, &img.data)?
            .context("the landmark detector finds no face in the head model's mean neutral face")?;
        let k = f64::from(size_px) / f64::from(TEMPLATE_RENDER_PX);
        Ok(Self {
            size_px,
            landmarks_px: face
                .points_px
                .iter()
                .map(|p| [p[0] * k, p[1] * k])
                .collect(),
        })
    }

    /// The largest face of `img` framed as the training faces: a `size_px` square picture.
    /// Fails, naming `what`, where the detector finds no face.
    pub fn crop(&self, img: &RgbImage, det: &FaceJudge, what: &str) -> Result<RgbImage> {
        let face = det.detect(img.width, img.height, &img.data)?;
        let Some(face) = face else {
            bail!(
                "{what}: the landmark detector finds no face ({}×{} px); give a picture with a \
                 frontal face, or --crop none for a picture already \
                 framed as the twin's camera frames the face",
                img.width,
                img.height
            );
        };
        let t = similarity(&face.points_px, &self.landmarks_px)?;
        Ok(warp(img, &t, self.size_px))
    }
}

/// `x' = a·x − b·y + tx`, `y' = b·x + a·y + ty`: [a, b, tx, ty].
pub type Similarity = [f64; 4];

/// The least-squares similarity taking `from` onto `to` (Umeyama's closed form in 2D).
pub fn similarity(from: &[[f64; 2]], to: &[[f64; 2]]) -> Result<Similarity> {
    if from.len() != to.len() || from.len() < 2 {
        bail!(
            "a similarity needs at least 2 matched points, got {} and {}",
            from.len(),
            to.len()
        );
    }
    let n = from.len() as f64;
    let mean = |p: &[[f64; 2]]| {
        let s = p.iter().fold([0.0, 0.0], |a, q| [a[0] + q[0], a[1] + q[1]]);
        [s[0] / n, s[1] / n]
    };
    let (mf, mt) = (mean(from), mean(to));
    let (mut dot, mut cross, mut norm) = (0.0, 0.0, 0.0);
    for (f, t) in from.iter().zip(to) {
        let (fx, fy) = (f[0] - mf[0], f[1] - mf[1]);
        let (tx, ty) = (t[0] - mt[0], t[1] - mt[1]);
        dot += fx * tx + fy * ty;
        cross += fx * ty - fy * tx;
        norm += fx * fx + fy * fy;
    }
    if norm <= f64::EPSILON {
        bail!("the detected landmarks all lie on one point");
    }
    let (a, b) = (dot / norm, cross / norm);
    Ok([
        a,
        b,
        mt[0] - (a * mf[0] - b * mf[1]),
        mt[1] - (b * mf[0] + a * mf[1]),
    ])
}

/// The `size_px` square picture whose pixel `q` shows `img` at `t⁻¹(q)` (bilinear; outside the
/// picture, its nearest edge pixel).
fn warp(img: &RgbImage, t: &Similarity, size_px: u32) -> RgbImage {
    let [a, b, tx, ty] = *t;
    let det = a * a + b * b;
    let (w, h) = (img.width as usize, img.height as usize);
    let at = |x: usize, y: usize, c: usize| f64::from(img.data[(y * w + x) * 3 + c]);
    let mut data = Vec::with_capacity(size_px as usize * size_px as usize * 3);
    for qy in 0..size_px {
        for qx in 0..size_px {
            // Pixel centres: the inverse of q = R·s·p + t.
            let (u, v) = (f64::from(qx) + 0.5 - tx, f64::from(qy) + 0.5 - ty);
            let (px, py) = ((a * u + b * v) / det - 0.5, (-b * u + a * v) / det - 0.5);
            let x0 = px.floor().clamp(0.0, (w - 1) as f64) as usize;
            let y0 = py.floor().clamp(0.0, (h - 1) as f64) as usize;
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            let fx = (px - x0 as f64).clamp(0.0, 1.0);
            let fy = (py - y0 as f64).clamp(0.0, 1.0);
            for c in 0..3 {
                let top = at(x0, y0, c) * (1.0 - fx) + at(x1, y0, c) * fx;
                let bottom = at(x0, y1, c) * (1.0 - fx) + at(x1, y1, c) * fx;
                data.push((top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    RgbImage {
        width: size_px,
        height: size_px,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_similarity_recovers_a_known_scale_rotation_and_shift() {
        let from = [[10.0, 20.0], [40.0, 25.0], [30.0, 60.0], [5.0, 45.0]];
        let (s, r, t) = (1.7_f64, 0.3_f64, [12.0, -4.0]);
        let to: Vec<[f64; 2]> = from
            .iter()
            .map(|p| {
                [
                    s * (r.cos() * p[0] - r.sin() * p[1]) + t[0],
                    s * (r.sin() * p[0] + r.cos() * p[1]) + t[1],
                ]
            })
            .collect();
        let [a, b, tx, ty] = similarity(&from, &to).unwrap();
        assert!((a - s * r.cos()).abs() < 1e-9 && (b - s * r.sin()).abs() < 1e-9);
        assert!((tx - t[0]).abs() < 1e-9 && (ty - t[1]).abs() < 1e-9);
        assert!(similarity(&from[..1], &to[..1]).is_err());
        assert!(similarity(&[[1.0, 1.0]; 3], &to[..3]).is_err());
    }

    #[test]
    fn the_warp_moves_a_bright_pixel_where_the_similarity_sends_it() {
        // A 40 px picture, dark but for a bright 2×2 block at (10..12, 20..22): doubled in scale
        // and shifted by (−10, −30), the block lands at (10..14, 10..14) of a 32 px crop.
        let mut data = vec![0u8; 40 * 40 * 3];
        for y in 20..22 {
            for x in 10..12 {
                data[(y * 40 + x) * 3..(y * 40 + x) * 3 + 3].copy_from_slice(&[255, 255, 255]);
            }
        }
        let img = RgbImage {
            width: 40,
            height: 40,
            data,
        };
        let out = warp(&img, &[2.0, 0.0, -10.0, -30.0], 32);
        let px = |x: usize, y: usize| out.data[(y * 32 + x) * 3];
        assert_eq!(px(12, 12), 255);
        assert_eq!(px(2, 2), 0);
        assert_eq!(px(20, 20), 0);
    }
}
