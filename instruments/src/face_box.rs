//! A face box in pixels, as both instruments use it: the detector finds one (dlib's), the judge
//! crops by one (`fer`'s Haar box, derived from dlib's). A module of its own so that the detector
//! and the judge do not import each other.

use serde::Serialize;

/// A face box in pixels: left, top, width, height (OpenCV's `(x, y, w, h)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct FaceBox {
    pub x: i64,
    pub y: i64,
    pub width: i64,
    pub height: i64,
}

/// Size of the box `fer`'s Haar cascade draws around a face, over dlib's box of the same face.
pub const HAAR_OVER_DLIB_SIZE: f64 = 1.14;
/// Height of the Haar box's centre above dlib's, in dlib box widths.
pub const HAAR_ABOVE_DLIB_CENTRE: f64 = 0.08;

impl FaceBox {
    /// The box `fer`'s own face finder (OpenCV's Haar cascade) would draw around the face dlib's
    /// detector boxed: larger, and centred higher (more forehead, less chin). The judge was used
    /// with Haar boxes, and on dlib's tighter box a smile reads weaker (0.48 against 0.78 happy on
    /// one test face). The two constants are medians over 15 faces of 6 photographs found by both
    /// detectors (`docs/instruments.md`).
    pub fn haar_equivalent_of_dlib(self) -> FaceBox {
        let (cx, cy) = (
            self.x as f64 + self.width as f64 / 2.0,
            self.y as f64 + self.height as f64 / 2.0 - HAAR_ABOVE_DLIB_CENTRE * self.width as f64,
        );
        let (w, h) = (
            (self.width as f64 * HAAR_OVER_DLIB_SIZE).round(),
            (self.height as f64 * HAAR_OVER_DLIB_SIZE).round(),
        );
        FaceBox {
            x: (cx - w / 2.0).round() as i64,
            y: (cy - h / 2.0).round() as i64,
            width: w as i64,
            height: h as i64,
        }
    }
}
