//! The crate's one error type, with the file, array or parameter it is about.

use std::path::PathBuf;

pub type Result<T, E = ModelsError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum ModelsError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A `.npz`/`.npy` file that cannot be read as one.
    #[error("{path}: {what}")]
    Npy { path: String, what: String },
    /// A FLAME file without a key we need, or with one of the wrong shape.
    #[error("{path}: array `{key}`: expected {expected}, got {got}")]
    BadArray {
        path: String,
        key: String,
        expected: String,
        got: String,
    },
    /// Parameters of the wrong size or not finite.
    #[error("{what}: expected {expected}, got {got}")]
    BadParams {
        what: &'static str,
        expected: String,
        got: String,
    },
    /// Fitting inputs that cannot be fitted (too few visible landmarks, ...).
    #[error("landmark fit: {0}")]
    Fit(String),
    /// A model folder's or face set's file that cannot be read, parsed or written as what it
    /// should be (wrong kind, missing key, bad weights, ...): the file and what went wrong.
    #[error("{}: {what}", path.display())]
    Storage { path: PathBuf, what: String },
}

impl ModelsError {
    /// A [`ModelsError::Storage`] about `path`.
    pub fn storage(path: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        ModelsError::Storage {
            path: path.into(),
            what: what.into(),
        }
    }
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ModelsError::Io {
            path: path.into(),
            source,
        }
    }
}
