//! Small image helpers shared by the commands that read pictures (import, EDM, ETM targets).

use anyhow::{Context, Result};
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

/// Decodes a PNG (RGB/RGBA/grey) into RGB.
pub fn decode_png(bytes: &[u8]) -> Result<RgbImage> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut r = dec.read_info().context("bad PNG")?;
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).context("bad PNG")?;
    let ch = info.color_type.samples();
    let data = buf[..(info.width * info.height) as usize * ch]
        .chunks_exact(ch)
        .flat_map(|p| {
            if ch >= 3 {
                [p[0], p[1], p[2]]
            } else {
                [p[0]; 3]
            }
        })
        .collect();
    Ok(RgbImage {
        width: info.width,
        height: info.height,
        data,
    })
}

/// Decodes a PNG or a JPEG (as datasets store them under `--randomise jpeg`) into RGB.
pub fn decode(bytes: &[u8]) -> Result<RgbImage> {
    if bytes.starts_with(b"\x89PNG") {
        return decode_png(bytes);
    }
    let opts = zune_core::options::DecoderOptions::default()
        .jpeg_set_out_colorspace(zune_core::colorspace::ColorSpace::RGB);
    let mut dec =
        zune_jpeg::JpegDecoder::new_with_options(zune_core::bytestream::ZCursor::new(bytes), opts);
    let data = dec
        .decode()
        .map_err(|e| anyhow::anyhow!("bad JPEG: {e:?}"))?;
    let (w, h) = dec.dimensions().context("JPEG without size")?;
    Ok(RgbImage {
        width: w as u32,
        height: h as u32,
        data,
    })
}
