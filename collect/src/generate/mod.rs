//! Collecting datasets: the twin's (`facetwin generate`, [`run`]) and the robot's over the serial
//! bus ([`collect::run`]), through one loop.
//!
//! ## Design
//! A collection is shards of consecutive samples, each sample one pass of
//! command → face → settle or wait → picture → record. That pass, the shards, resume, the
//! `--shard K/N` partition, the manifest and the progress are the same whatever the face, and
//! live once in [`run_loop`]; a face enters it as a [`run_loop::Station`]:
//! - the twin ([`twin`]) is a `facetwin_twin::SimulatedFace` (reset, settle at once, save and
//!   restore) with a `facetwin_twin::TwinCamera` (its render), several workers at a time;
//! - the robot ([`collect`]) is a `FaceBus` behind the safety layer with a
//!   `facetwin_twin::ShellCamera`, one worker.
//!
//! What a run is asked for is [`config`] (the bytes-determining [`GenConfig`], the
//! [`RunOptions`] that do not change the data); [`shard_plan`] opens the output folder and lists
//! the shards left; [`sampler`] draws each sample's command from the seed (the same on twin and
//! robot) and [`randomise`] the twin's looks and model variants. Files here do not import each
//! other both ways: this module only declares and re-exports.

pub mod collect;
pub mod config;
mod in_order;
pub mod randomise;
pub mod run_loop;
pub mod sampler;
pub mod shard_plan;
pub mod twin;

pub use config::{GenConfig, ModelSource, RunOptions, parse_partition};
pub use run_loop::Timings;
pub use twin::{ModelInstance, SAMPLE_SLOT_NS, run};
