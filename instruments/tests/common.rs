//! Shared by the instruments' tests: the photographs of `tests/data/` decoded to RGB.

use std::path::PathBuf;

pub fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// A JPEG of `tests/data/` as (width, height, RGB bytes).
pub fn photo(name: &str) -> (u32, u32, Vec<u8>) {
    let bytes = std::fs::read(data(name)).unwrap();
    let opts = zune_core::options::DecoderOptions::default()
        .jpeg_set_out_colorspace(zune_core::colorspace::ColorSpace::RGB);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(std::io::Cursor::new(bytes), opts);
    let px = dec.decode().unwrap();
    let (w, h) = dec.dimensions().unwrap();
    (w as u32, h as u32, px)
}
