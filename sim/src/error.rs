//! The crate's error type. It lives in its own module, imported by every other one and importing
//! none of them, so that no two modules of the crate import each other.

use std::path::PathBuf;

/// Everything that can go wrong in the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{path}: cannot load model: {message}")]
    Load { path: PathBuf, message: String },
    #[error("{path}: landmark file: {message}")]
    Landmarks { path: PathBuf, message: String },
    #[error("model does not match the actuator map: {message}")]
    ModelMismatch { message: String },
    #[error(
        "command for `{actuator}` is {value}: normalised commands must be finite and in [0, 1]"
    )]
    BadCommand { actuator: String, value: f64 },
    #[error("simulation diverged at step {step} (t = {time_secs:.3} s): {reason}")]
    Diverged {
        step: usize,
        time_secs: f64,
        reason: String,
    },
    #[error(
        "appearance has a non-finite or out-of-range value (intensity >= 0, fovy scale 0.2..5): {message}"
    )]
    BadAppearance { message: String },
    #[error("rendering failed: {message}")]
    Render { message: String },
    #[error("no {kind} named `{name}` in the model")]
    UnknownName { kind: &'static str, name: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot restore the simulation state: {message}")]
    State { message: String },
    #[error("warm start: {message}")]
    WarmStart { message: String },
    #[error("pose did not settle within {steps} steps (max speed {max_speed:.2e})")]
    NotSettled { steps: usize, max_speed: f64 },
    #[error(transparent)]
    Mjcf(#[from] facetwin_mjcf::MjcfError),
}
