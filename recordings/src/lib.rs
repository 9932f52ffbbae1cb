//! # facetwin-recordings: datasets and recordings of face-twin runs
//!
//! **For:** the on-disk form of everything `facetwin generate` (and later `imitate`) produces: a
//! [`Sample`] type, MCAP shards whose channels use Foxglove's protobuf schemas (so Foxglove and
//! `rerun file.mcap` open them as they are) plus project messages with their schemas in the file,
//! the dataset manifest with checksums, crash-safe shard writing, the reader the training code
//! uses, `verify`/`merge`, an export for Python users, and Rerun logging.
//!
//! **Not for:** simulation, rendering or sampling commands (those are `sim` and the CLI), and
//! nothing here talks to a bus. Depends on `mjcf` only (actuator names).

pub mod error;
pub mod sample;
#[cfg(feature = "rerun")]
pub mod rerun_log;

pub use error::{RecordingsError, Result};
pub use sample::{CameraIntrinsics, Sample, SampleStatus};
