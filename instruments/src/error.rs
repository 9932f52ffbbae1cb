//! The crate's one error type; every variant names what it is about (a file, a face, an image size).

use std::path::PathBuf;

pub type Result<T, E = InstrumentsError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum InstrumentsError {
    /// The landmark model file is missing or unreadable.
    #[error(
        "{path}: cannot load dlib's 68-point shape predictor ({why}); install Debian's libdlib-data (scripts/setup does) or set FACETWIN_DLIB_SHAPE_PREDICTOR"
    )]
    ShapePredictor { path: PathBuf, why: String },
    /// The judge's weights do not parse or do not have the mini-Xception's shapes.
    #[error("{source_name}: expression classifier weights: {what}")]
    Weights { source_name: String, what: String },
    /// Pixels that do not make the image they claim to be.
    #[error("image of {width_px}x{height_px} px needs {expected} bytes of RGB, got {got}")]
    ImageSize {
        width_px: u32,
        height_px: u32,
        expected: usize,
        got: usize,
    },
    /// A face box that does not overlap the image.
    #[error("face box {box_xywh:?} lies outside the {width_px}x{height_px} px image")]
    BoxOutside {
        box_xywh: [i64; 4],
        width_px: u32,
        height_px: u32,
    },
    /// An iBUG `.pts` file that does not parse.
    #[error("{path}: {what}")]
    Pts { path: PathBuf, what: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}
