//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong while reading a description or emitting a model.
#[derive(Debug, thiserror::Error)]
pub enum MjcfError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: malformed description: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("invalid description field `{field}`: {message}")]
    Invalid { field: String, message: String },
    #[error("unknown actuator `{name}` (see `facetwin model check` for the 32 names)")]
    UnknownActuator { name: String },
    #[error(
        "anchors of `{first}` and `{second}` grip the same skin vertex {vertex}; move one of them"
    )]
    AnchorClash {
        first: String,
        second: String,
        vertex: usize,
    },
    #[error("{path}: landmark file: {message}")]
    Landmarks { path: PathBuf, message: String },
}
