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
    BadSample {
        index: u64,
        what: &'static str,
        expected: String,
        got: String,
    },
    /// Rerun logging failed (recording stream, file sink, viewer connection).
    #[error("rerun: {0}")]
    Rerun(String),
    /// The MCAP library refused to write or read a shard (truncated file, bad CRC, …).
    #[error("{path}: mcap: {source}")]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    /// A shard parses as MCAP but its messages are not what this crate writes.
    #[error("{path}: {what}")]
    Corrupt { path: PathBuf, what: String },
    /// `manifest.json` (or another JSON file) does not parse.
    #[error("{path}: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// A manifest that parses but is not valid (unknown format version, hash that does not
    /// match its config, overlapping shards, counts that do not add up, …).
    #[error("{path}: invalid manifest: {what}")]
    Manifest { path: PathBuf, what: String },
    /// `create` on a folder that already holds a dataset.
    #[error("{path}: a dataset manifest already exists here (resume it, or choose another folder)")]
    ManifestExists { path: PathBuf },
    /// A resume whose request differs from the dataset on disk.
    #[error(
        "{path}: {field} differs: the dataset has {dataset}, the request has {requested}; refusing to resume"
    )]
    Mismatch {
        path: PathBuf,
        field: String,
        dataset: String,
        requested: String,
    },
    /// A shard that does not fit the manifest or the writer's expectations.
    #[error("{path}: {what}: expected {expected}, got {got}")]
    Shard {
        path: PathBuf,
        what: String,
        expected: String,
        got: String,
    },
    /// Two merge inputs that are not parts of one dataset.
    #[error("cannot merge: {field} differs: {a_path} has {a}, {b_path} has {b}")]
    MergeMismatch {
        field: String,
        a_path: PathBuf,
        a: String,
        b_path: PathBuf,
        b: String,
    },
    /// The same shard in two merge inputs with different contents.
    #[error("cannot merge: samples {}..{} differ: {a_path} has sha256 {a_sha256}, {b_path} has {b_sha256}", indices.start, indices.end)]
    MergeConflict {
        indices: std::ops::Range<u64>,
        a_path: PathBuf,
        a_sha256: String,
        b_path: PathBuf,
        b_sha256: String,
    },
    /// A bad argument to a dataset operation (empty merge input list, zero shard size, …).
    #[error("{what}")]
    Invalid { what: String },
}

impl RecordingsError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        RecordingsError::Io {
            path: path.into(),
            source,
        }
    }

    pub fn mcap(path: impl Into<PathBuf>, source: mcap::McapError) -> Self {
        RecordingsError::Mcap {
            path: path.into(),
            source,
        }
    }

    pub fn manifest(path: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        RecordingsError::Manifest {
            path: path.into(),
            what: what.into(),
        }
    }
}
