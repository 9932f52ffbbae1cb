//! The crate's one error type. Every variant names the file (and where it helps, the shard,
//! sample index or channel) it is about.

use std::path::PathBuf;

pub type Result<T, E = RecordingsError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum RecordingsError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A sample that does not have the shape the format needs (e.g. 31 commands instead of 32).
    #[error("sample {index}: {what}: expected {expected}, got {got}")]
    BadSample { index: u64, what: &'static str, expected: String, got: String },
    /// Rerun logging failed (recording stream, file sink, viewer connection).
    #[error("rerun: {0}")]
    Rerun(String),
}

impl RecordingsError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        RecordingsError::Io { path: path.into(), source }
    }
}
