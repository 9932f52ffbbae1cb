//! dlib's face detector (HOG + linear SVM, `get_frontal_face_detector`) and its 68-point shape
//! predictor (an ensemble of regression trees trained on iBUG 300-W), through the system dlib.
//!
//! Points come back in the project's pixel convention: continuous coordinates with the origin at the
//! top-left corner of the top-left pixel, so a pixel's centre is at `i + 0.5` (dlib reports integer
//! pixel indices; the twin's projections use the same convention as this module's output).
//!
//! The shape predictor is read once per [`Detector`] (about 100 MB); keep one per process or per
//! worker. dlib's detector is not thread-safe: a `Detector` is `Send`, not `Sync`.

use std::path::{Path, PathBuf};

use dlib_face_recognition::{
    FaceDetector, FaceDetectorTrait, ImageMatrix, LandmarkPredictor, LandmarkPredictorTrait,
    Rectangle,
};
use serde::Serialize;

use crate::error::{InstrumentsError, Result};
use crate::face_box::FaceBox;
use crate::image::RgbView;

/// Where Debian's `libdlib-data` puts the 68-point model.
pub const DEBIAN_SHAPE_PREDICTOR: &str = "/usr/share/dlib/shape_predictor_68_face_landmarks.dat";
/// Environment variable naming another copy of the model.
pub const SHAPE_PREDICTOR_ENV: &str = "FACETWIN_DLIB_SHAPE_PREDICTOR";

/// Landmarks per face (the iBUG 68-point scheme).
pub const POINTS: usize = 68;

/// One face the detector found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectedFace {
    /// The detector's box, in pixels.
    pub face_box: FaceBox,
    /// The 68 iBUG points, `[x, y]` in pixels (see the module docs for the convention).
    pub points_px: Vec<[f64; 2]>,
}

pub struct Detector {
    faces: FaceDetector,
    shapes: LandmarkPredictor,
    upsample: u32,
}

/// The shape predictor's path: `FACETWIN_DLIB_SHAPE_PREDICTOR` if set, else Debian's.
pub fn shape_predictor_path() -> PathBuf {
    std::env::var_os(SHAPE_PREDICTOR_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(DEBIAN_SHAPE_PREDICTOR))
}

impl Detector {
    /// Loads the shape predictor from [`shape_predictor_path`].
    pub fn open_default() -> Result<Self> {
        Self::open(&shape_predictor_path())
    }

    pub fn open(path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(InstrumentsError::ShapePredictor {
                path: path.to_path_buf(),
                why: "no such file".into(),
            });
        }
        let shapes =
            LandmarkPredictor::open(path).map_err(|why| InstrumentsError::ShapePredictor {
                path: path.to_path_buf(),
                why,
            })?;
        Ok(Self {
            faces: FaceDetector::new(),
            shapes,
            upsample: 0,
        })
    }

    /// Doubles the image `times` times before detection, as dlib's examples do to find faces smaller
    /// than its 80×80 px window; points and boxes stay in the input's pixels.
    pub fn with_upsample(mut self, times: u32) -> Self {
        self.upsample = times.min(3);
        self
    }

    /// Every face in the image, the largest first (ties: left to right, top to bottom).
    pub fn detect(&self, rgb: &RgbView) -> Vec<DetectedFace> {
        self.detect_with_box_shifts(rgb, 0)
    }

    /// Every face, as [`Detector::detect`], each face's 68 points the mean of the shape
    /// predictor's points from its box shifted over a 3×3 grid of `-shift_px, 0, shift_px`
    /// (in the input's pixels; `0` is one box, the same as `detect`).
    ///
    /// dlib reports whole pixels, so one reading moves in steps of a pixel: a landmark that moves
    /// 0.6 px reads as 0 or 1 px, and a floor made of such readings is a lattice distance (1,
    /// √2, √5 px). The predictor's cascade starts from the box, so shifted boxes end at slightly
    /// different continuous points before the rounding; their mean dithers the rounding away and
    /// also averages the predictor's dependence on where the box fell. The boxes, the image and the
    /// face are unchanged: this measures the same face more finely, it does not move it.
    pub fn detect_with_box_shifts(&self, rgb: &RgbView, shift_px: u32) -> Vec<DetectedFace> {
        // SAFETY: RgbView::new checked that `pixels` holds width × height × 3 bytes.
        let mut m = unsafe {
            ImageMatrix::new(
                rgb.width_px as usize,
                rgb.height_px as usize,
                rgb.pixels.as_ptr(),
            )
        };
        let k = 1i64 << self.upsample;
        if k > 1 {
            m = m.resize(
                rgb.width_px as usize * k as usize,
                rgb.height_px as usize * k as usize,
            );
        }
        let scale = k as f64;
        let mut out: Vec<DetectedFace> = self
            .faces
            .face_locations(&m)
            .iter()
            .map(|r| {
                let s = i64::from(shift_px) * k;
                let offsets: Vec<i64> = if s == 0 { vec![0] } else { vec![-s, 0, s] };
                let mut sum = vec![[0.0f64; 2]; POINTS];
                let mut boxes = 0.0;
                for &dy in &offsets {
                    for &dx in &offsets {
                        let shifted = Rectangle {
                            left: r.left + dx,
                            top: r.top + dy,
                            right: r.right + dx,
                            bottom: r.bottom + dy,
                        };
                        let shape = self.shapes.face_landmarks(&m, &shifted);
                        for (acc, p) in sum.iter_mut().zip(shape.iter()) {
                            acc[0] += p.x() as f64;
                            acc[1] += p.y() as f64;
                        }
                        boxes += 1.0;
                    }
                }
                let points_px = sum
                    .iter()
                    .map(|p| [(p[0] / boxes + 0.5) / scale, (p[1] / boxes + 0.5) / scale])
                    .collect();
                // dlib's coordinates are `long`, 64-bit on the platforms we build for.
                let (l, t) = (r.left, r.top);
                let (rr, b) = (r.right, r.bottom);
                DetectedFace {
                    face_box: FaceBox {
                        x: l.div_euclid(k),
                        y: t.div_euclid(k),
                        width: ((rr - l + 1) / k).max(1),
                        height: ((b - t + 1) / k).max(1),
                    },
                    points_px,
                }
            })
            .collect();
        out.sort_by_key(|f| {
            (
                std::cmp::Reverse(f.face_box.width * f.face_box.height),
                f.face_box.x,
                f.face_box.y,
            )
        });
        out
    }
}
