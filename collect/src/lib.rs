//! facetwin-collect: collecting data from the twin or the robot, and fitting the twin to it.
//!
//! What it is for:
//! - [`generate`]: the twin's datasets (sampling strategies, domain randomisation, render workers,
//!   crash-safe MCAP shards that resume to the same bytes) and the same job on a real robot over
//!   the serial bus ([`generate::collect`]);
//! - [`identify`]: real2sim, the Levenberg-Marquardt fit of a robot description's physical
//!   parameters to a recorded dataset's landmarks (checkpointed; the iterations are
//!   `facetwin-lsq`'s, the solver the head model's landmark fit runs too);
//! - [`pts_landmarks`]: a detector's iBUG `.pts` landmarks into a dataset that has none;
//! - [`observation`]: how a dataset's frames were rendered, so the twin renders the same way;
//! - [`rasteriser`]: llvmpipe's thread count from the number of render workers;
//! - [`bench`]: the twin's settle and render times (`facetwin bench`).
//!
//! What it is not for: the command line (clap, progress of the CLI's own commands and its
//! one-line error reports stay in the `facetwin` binary, which passes plain option structs in),
//! learning (the EDM, ETM and their metrics are `facetwin-models`; [`identify`] takes the
//! project's test split as a predicate rather than linking the learning crate), and drawing
//! (figures and contact sheets are `facetwin-learn`'s `plot.rs`).
//!
//! Every fallible function returns [`CollectError`], the crate's one error type.

pub mod bench;
pub mod error;
pub mod generate;
pub mod identify;
pub mod observation;
pub mod pts_landmarks;
pub mod rasteriser;

pub use error::{CollectError, Result};
