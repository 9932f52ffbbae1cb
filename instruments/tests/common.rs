//! Shared by the instruments' tests: the photographs of `tests/data/` decoded to RGB.

use std::path::PathBuf;

pub fn data(name: &str) -> PathBuf {
    manifest_dir().join("tests/data").join(name)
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

/// This package's folder, read when the test runs: `cargo test` sets `CARGO_MANIFEST_DIR` for the
/// test process. The compile-time `env!` value would name whichever checkout last built the
/// test binary when several checkouts share one target dir (cargo then reuses the binary).
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(
        || std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")),
        std::path::PathBuf::from,
    )
}
