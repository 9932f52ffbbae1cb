//! Small image helpers shared by the commands that read pictures (import, EDM, ETM targets).

use crate::error::Result;
use facetwin_sim::RgbImage;

/// Bilinear sample of channel `c` at pixel-centre coordinates `(sx, sy)`, clamped to the image.
pub fn bilinear(img: &RgbImage, sx: f64, sy: f64, c: usize) -> f64 {
    let (w, h) = (img.width as usize, img.height as usize);
    let sx = sx.clamp(0.0, (w - 1) as f64);
    let sy = sy.clamp(0.0, (h - 1) as f64);
    let (ix, iy) = (sx.floor() as usize, sy.floor() as usize);
    let (fx, fy) = (sx - ix as f64, sy - iy as f64);
    let (ix1, iy1) = ((ix + 1).min(w - 1), (iy + 1).min(h - 1));
    let at = |xx: usize, yy: usize| f64::from(img.data[(yy * w + xx) * 3 + c]);
    at(ix, iy) * (1.0 - fx) * (1.0 - fy)
        + at(ix1, iy) * fx * (1.0 - fy)
        + at(ix, iy1) * (1.0 - fx) * fy
        + at(ix1, iy1) * fx * fy
}

/// A `size × size` image whose pixel `(x, y)` is the bilinear sample of `img` at
/// `at(x + 0.5, y + 0.5)` (the output pixel's centre, mapped into `img`'s pixel coordinates,
/// whose centres are at `+0.5`).
pub fn resample(img: &RgbImage, size: u32, at: impl Fn(f64, f64) -> (f64, f64)) -> RgbImage {
    let mut out = RgbImage {
        width: size,
        height: size,
        data: vec![0; (size * size * 3) as usize],
    };
    for y in 0..size as usize {
        for x in 0..size as usize {
            let (sx, sy) = at(x as f64 + 0.5, y as f64 + 0.5);
            for ch in 0..3 {
                let v = bilinear(img, sx - 0.5, sy - 0.5, ch);
                out.data[(y * size as usize + x) * 3 + ch] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

/// The whole image, bilinear resize to `size × size`.
pub fn resize(img: &RgbImage, size: u32) -> RgbImage {
    if img.width == size && img.height == size {
        return img.clone();
    }
    let (sx, sy) = (
        f64::from(img.width) / f64::from(size),
        f64::from(img.height) / f64::from(size),
    );
    resample(img, size, |x, y| (x * sx, y * sy))
}

/// Decodes a PNG or a JPEG (as datasets store them under `--randomise jpeg`) into RGB
/// (`facetwin_recordings::image_decode`, the decoder the exports use too).
pub fn decode(bytes: &[u8]) -> Result<RgbImage> {
    let px = facetwin_recordings::image_decode::decode_rgb(bytes)?;
    Ok(RgbImage {
        width: px.width_px,
        height: px.height_px,
        data: px.data,
    })
}

/// Reads and decodes a PNG or JPEG file; errors name the file.
pub fn read(path: &std::path::Path) -> Result<RgbImage> {
    use crate::error::Context;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    decode(&bytes).with_context(|| format!("{}: not a PNG or JPEG picture", path.display()))
}

/// `Ok` when every picture had a face; otherwise one error naming the pictures without one
/// (`detect` and `judge` report each picture, then fail once at the end).
pub fn all_had_a_face(missing: &[String], pictures: usize) -> Result<()> {
    if missing.is_empty() {
        return Ok(());
    }
    crate::error::bail!(
        "no face found in {} of {pictures} pictures: {}",
        missing.len(),
        missing.join(", ")
    )
}
