//! The logger: [`RerunLogger`] (a recording stream opened to a [`RerunSink`], flushed on request)
//! and the two errors every layout raises ([`rerun_err`] for the SDK's, [`bad`] for a sample or frame
//! of the wrong shape). What it logs is in `dataset.rs` and `imitation.rs`, each an `impl` of its
//! own; this file imports nothing of `rerun_log`.

use std::path::PathBuf;
use std::sync::OnceLock;
use std::sync::atomic::AtomicBool;

use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::error::{RecordingsError, Result};

/// Where the logged data goes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RerunSink {
    /// Write an `.rrd` file (created or truncated).
    File(PathBuf),
    /// Spawn a Rerun viewer from `PATH` (or reuse one already listening on the default port)
    /// and stream to it over gRPC.
    Spawn,
    /// Stream to a running viewer or server, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    Connect(String),
}

/// A Rerun recording stream that knows the facetwin entity layout (module docs).
///
/// Logging is asynchronous (the SDK batches on its own thread); [`RerunLogger::flush`] waits
/// for everything logged so far to reach the sink. Dropping the logger flushes too, but
/// reports no error.
pub struct RerunLogger {
    pub(super) rec: RecordingStream,
    /// Skin triangle indices from [`RerunLogger::log_static`], for the per-sample normals.
    pub(super) skin_faces: OnceLock<Vec<[u32; 3]>>,
    /// Expression series names of an imitation run ([`RerunLogger::log_imitation_static`]).
    pub(super) expression_names: OnceLock<Vec<String>>,
    /// Whether a depth image was logged (only then does a sample without one clear it).
    pub(super) had_depth: AtomicBool,
}

/// An error of the SDK, with what was being done.
pub(super) fn rerun_err(what: &str, e: impl std::fmt::Display) -> RecordingsError {
    RecordingsError::Rerun(format!("{what}: {e}"))
}

/// A sample (or imitation frame) `index` whose `what` is not what was `expected`.
pub(super) fn bad(
    index: u64,
    what: &'static str,
    expected: impl Into<String>,
    got: impl ToString,
) -> RecordingsError {
    RecordingsError::BadSample {
        index,
        what,
        expected: expected.into(),
        got: got.to_string(),
    }
}

impl RerunLogger {
    /// Opens a recording stream to `sink`. `application_id` groups recordings in the viewer
    /// (e.g. `facetwin`); `recording_id` names this one (e.g. the dataset name and seed) and
    /// lets several processes log into the same recording.
    ///
    /// The stream is enabled whatever the `RERUN` environment variable says: the caller asked
    /// for a sink explicitly.
    pub fn new(application_id: &str, recording_id: &str, sink: &RerunSink) -> Result<Self> {
        let app_id = rerun::ApplicationId::try_new(application_id)
            .map_err(|e| rerun_err(&format!("invalid application id {application_id:?}"), e))?;
        let builder = RecordingStreamBuilder::new(app_id)
            .recording_id(recording_id.to_owned())
            .enabled(true);
        let rec = match sink {
            RerunSink::File(path) => builder
                .save(path)
                .map_err(|e| rerun_err(&format!("cannot create {}", path.display()), e))?,
            RerunSink::Spawn => builder
                .spawn()
                .map_err(|e| rerun_err("cannot spawn a viewer", e))?,
            RerunSink::Connect(url) => builder
                .connect_grpc_opts(url.clone())
                .map_err(|e| rerun_err(&format!("cannot connect to {url}"), e))?,
        };
        rec.set_log_time_enabled(false);
        rec.set_log_tick_enabled(false);
        Ok(Self {
            rec,
            skin_faces: OnceLock::new(),
            expression_names: OnceLock::new(),
            had_depth: AtomicBool::new(false),
        })
    }

    /// The underlying stream, for logging anything beyond the facetwin layout.
    pub fn stream(&self) -> &RecordingStream {
        &self.rec
    }

    /// Blocks until everything logged so far has reached the sink (file written, or sent to
    /// the viewer). With a gRPC sink that cannot reach its viewer it fails after the SDK's
    /// connect timeout (about 5 s) rather than blocking.
    pub fn flush(&self) -> Result<()> {
        self.rec.flush_blocking().map_err(|e| rerun_err("flush", e))
    }
}
