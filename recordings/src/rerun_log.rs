//! Logging samples to [Rerun](https://rerun.io): an `.rrd` file, a viewer spawned from `PATH`,
//! or a running viewer reached over gRPC.
//!
//! Open a file with `rerun recording.rrd`; [`RerunSink::Spawn`] needs the `rerun` binary
//! (`pip install rerun-sdk==0.36.3` or `cargo install rerun-cli@0.36.3 --locked`) on `PATH`.
//!
//! # Timelines
//!
//! Every sample is logged on two timelines, both set explicitly from the sample (never from the
//! wall clock):
//!
//! * `sample`: a sequence, the sample's global [`Sample::index`](crate::Sample::index);
//! * `sim_time`: a duration, [`Sample::time_ns`](crate::Sample::time_ns) (simulation time).
//!
//! The SDK's automatic wall-clock `log_time` timeline is switched off
//! (`set_log_time_enabled(false)`), and `log_tick` stays off. The recording-properties chunk
//! (which would carry the wall-clock start time) is not sent, because the recording id is set
//! explicitly.
//!
//! # Entity layout
//!
//! Units are SI throughout: metres, radians, seconds.
//!
//! | entity path | what | when |
//! |---|---|---|
//! | `readme` | `TextDocument`: this layout, in short | static |
//! | `actuators` | `TextDocument`: table index, name, SI unit of the 32 actuators | static |
//! | `world` | `ViewCoordinates` BRU (the skull frame, x out of the face, y to the face's left, z up, described as a person facing the robot sees it: x toward them, y to their right; see [`world_view_coordinates`]) and the landmark `AnnotationContext` (names of the 68 iBUG points + 2 pupils, and the lines joining them) | static |
//! | `world/camera` | `Transform3D` world-from-camera (translation m, rotation quaternion) and `Pinhole` (intrinsics in pixels, camera axes RDF = OpenCV: x right, y down, z forward) | every sample |
//! | `world/camera/image` | `EncodedImage` (the PNG/JPEG bytes as recorded) | samples with an image |
//! | `world/camera/image/landmarks` | `Points2D`, pixels (origin at the top-left pixel corner); visible landmarks green, hidden ones grey | samples with landmarks |
//! | `world/camera/depth` | `DepthImage`, metres (`meter = 1`) | samples with depth |
//! | `world/landmarks` | `Points3D`, world metres, same colours | samples with landmarks |
//! | `world/skin` | `Mesh3D`: triangle indices (static, from [`RerunLogger::log_static`]), vertex positions and normals per sample | samples with skin vertices |
//! | `commands/<actuator>` | `Scalars`: normalised command (0..1) | every sample |
//! | `positions/<actuator>` | `Scalars`: position reached, SI (m or rad; the series name says which) | every sample |
//! | `settle/steps` | `Scalars`: simulation steps the settle took | every sample |
//! | `settle/max_speed_si_per_s` | `Scalars`: largest DOF speed at the end of the settle (m/s or rad/s) | every sample |
//! | `status` | `TextLog`: `ok` (INFO), `not_settled` (WARN) or `diverged` (ERROR), with seed and model hash | every sample |
//! | `status/code` | `Scalars`: 0 ok, 1 not settled, 2 diverged | every sample |
//! | `randomisation/<parameter>` | `Scalars`: domain-randomisation parameters | samples that have them |
//!
//! A sample without an image, landmarks, skin or depth (e.g. a diverged one) logs a `Clear` on
//! those entities, so the viewer does not show the previous sample's observation at its time.
//! `<actuator>` is [`facetwin_mjcf::ACTUATORS`]`[i].name`, e.g. `commands/jaw_open`.
//!
//! Call [`RerunLogger::log_static`] once before the first sample that has skin vertices.
//!
//! Imitation runs have a layout of their own: see [`imitation`].
//!
//! # Files
//!
//! This file declares the others and re-exports their public names. Imports flow one way, from the
//! layouts down to the names:
//!
//! * `dataset.rs`: the dataset layout above ([`RerunLogger::log_static`],
//!   [`RerunLogger::log_sample`]); [`imitation`]: the imitation layout. Both use the files below;
//! * [`blueprint`]: the viewer layout of each;
//! * `actuator_series.rs`: the commands and positions series both layouts log;
//! * `logger.rs`: [`RerunLogger`] and [`RerunSink`] (opening and flushing the stream) and the errors;
//! * `names.rs`: the timelines and the entity paths.
//!
//! `logger.rs` and `names.rs` import nothing of `rerun_log`; `blueprint.rs` only them.

mod actuator_series;
pub mod blueprint;
mod dataset;
pub mod imitation;
mod logger;
mod names;

pub use dataset::world_view_coordinates;
pub use imitation::ImitationFrame;
pub use logger::{RerunLogger, RerunSink};
pub use names::{TIMELINE_FRAME, TIMELINE_SAMPLE, TIMELINE_SIM_TIME, paths};
