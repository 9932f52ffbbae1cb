//! The one decoder of stored pictures: a PNG (as the twin writes them; RGB, RGBA or grey, 8 or 16
//! bit) or a JPEG (`--randomise jpeg`, or a real camera's) into 8-bit RGB. The LeRobot export's
//! image statistics and the CLI's image readers (import, EDM, ETM targets) both use it, so a
//! picture means the same pixels everywhere.

use crate::error::{RecordingsError, Result};

/// Decoded pixels, row-major RGB, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbPixels {
    pub width_px: u32,
    pub height_px: u32,
    pub data: Vec<u8>,
}

fn invalid(what: String) -> RecordingsError {
    RecordingsError::Invalid { what }
}

/// Decodes a PNG (by its signature) or else a JPEG.
pub fn decode_rgb(bytes: &[u8]) -> Result<RgbPixels> {
    if bytes.starts_with(b"\x89PNG") {
        let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
        dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut r = dec
            .read_info()
            .map_err(|e| invalid(format!("bad PNG: {e}")))?;
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r
            .next_frame(&mut buf)
            .map_err(|e| invalid(format!("bad PNG: {e}")))?;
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
        return Ok(RgbPixels {
            width_px: info.width,
            height_px: info.height,
            data,
        });
    }
    let opts = zune_core::options::DecoderOptions::default()
        .jpeg_set_out_colorspace(zune_core::colorspace::ColorSpace::RGB);
    let mut dec =
        zune_jpeg::JpegDecoder::new_with_options(zune_core::bytestream::ZCursor::new(bytes), opts);
    let data = dec
        .decode()
        .map_err(|e| invalid(format!("neither a PNG nor a readable JPEG: {e:?}")))?;
    let (w, h) = dec
        .dimensions()
        .ok_or_else(|| invalid("JPEG without a size".into()))?;
    Ok(RgbPixels {
        width_px: w as u32,
        height_px: h as u32,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_png_becomes_rgb_and_garbage_is_an_error() {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, 2, 1);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[10, 200]).unwrap();
        }
        let px = decode_rgb(&bytes).unwrap();
        assert_eq!((px.width_px, px.height_px), (2, 1));
        assert_eq!(px.data, vec![10, 10, 10, 200, 200, 200]);
        assert!(decode_rgb(b"not an image").is_err());
    }
}
