//! The pixels the instruments read: borrowed 8-bit RGB, and the grey image of OpenCV's
//! `cvtColor(BGR2GRAY)` (fixed-point BT.601 weights, as the `fer` package computes it).

use crate::error::{InstrumentsError, Result};

/// Row-major 8-bit RGB, 3 bytes a pixel, borrowed from whoever decoded it.
#[derive(Clone, Copy, Debug)]
pub struct RgbView<'a> {
    pub width_px: u32,
    pub height_px: u32,
    pub pixels: &'a [u8],
}

impl<'a> RgbView<'a> {
    /// Checks that `pixels` holds `width_px × height_px` RGB pixels.
    pub fn new(width_px: u32, height_px: u32, pixels: &'a [u8]) -> Result<Self> {
        let expected = width_px as usize * height_px as usize * 3;
        if pixels.len() != expected || width_px == 0 || height_px == 0 {
            return Err(InstrumentsError::ImageSize {
                width_px,
                height_px,
                expected,
                got: pixels.len(),
            });
        }
        Ok(Self {
            width_px,
            height_px,
            pixels,
        })
    }
}

/// Row-major 8-bit grey.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Gray {
    pub width_px: u32,
    pub height_px: u32,
    pub pixels: Vec<u8>,
}

impl Gray {
    /// OpenCV's 8-bit RGB → grey: `(4899 R + 9617 G + 1868 B + 2^13) >> 14`.
    pub fn from_rgb(rgb: &RgbView) -> Self {
        let pixels = rgb
            .pixels
            .chunks_exact(3)
            .map(|p| {
                let y = 4899 * u32::from(p[0]) + 9617 * u32::from(p[1]) + 1868 * u32::from(p[2]);
                ((y + (1 << 13)) >> 14) as u8
            })
            .collect();
        Self {
            width_px: rgb.width_px,
            height_px: rgb.height_px,
            pixels,
        }
    }

    pub fn at(&self, x: usize, y: usize) -> u8 {
        self.pixels[y * self.width_px as usize + x]
    }
}

/// OpenCV's `resize(..., INTER_LINEAR)` of an 8-bit grey region, bit for bit: half-pixel centres,
/// 11-bit fixed-point weights, clamped borders, and the SIMD rounding of its vertical pass.
/// `src(x, y)` reads the region, `(src_w, src_h)` its size.
pub fn resize_linear(
    src: impl Fn(usize, usize) -> u8,
    src_w: usize,
    src_h: usize,
    dst_w: usize,
    dst_h: usize,
) -> Vec<u8> {
    const SCALE: f32 = 2048.0;
    let taps = |dst: usize, src_n: usize| -> Vec<(usize, usize, i32, i32)> {
        let scale = src_n as f64 / dst as f64;
        (0..dst)
            .map(|d| {
                let f = ((d as f64 + 0.5) * scale - 0.5) as f32;
                let mut s = f.floor() as i64;
                let mut frac = f - s as f32;
                if s < 0 {
                    s = 0;
                    frac = 0.0;
                }
                if s >= src_n as i64 - 1 {
                    s = src_n as i64 - 1;
                    frac = 0.0;
                }
                let a0 = ((1.0 - frac) * SCALE).round() as i32;
                let s = s as usize;
                (s, (s + 1).min(src_n - 1), a0, 2048 - a0)
            })
            .collect()
    };
    let xs = taps(dst_w, src_w);
    let ys = taps(dst_h, src_h);
    let row = |y: usize| -> Vec<i32> {
        xs.iter()
            .map(|&(x0, x1, a0, a1)| i32::from(src(x0, y)) * a0 + i32::from(src(x1, y)) * a1)
            .collect()
    };
    let mut out = Vec::with_capacity(dst_w * dst_h);
    for &(y0, y1, b0, b1) in &ys {
        let (r0, r1) = (row(y0), row(y1));
        for (s0, s1) in r0.iter().zip(&r1) {
            let v = ((b0 * (s0 >> 4)) >> 16) + ((b1 * (s1 >> 4)) >> 16) + 2;
            out.push((v >> 2).clamp(0, 255) as u8);
        }
    }
    out
}
