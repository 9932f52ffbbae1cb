//! The robot description of the Pengrui face twin and its emission as MJCF.
//!
//! What this crate is for: the single source of truth about the robot's body. It holds the
//! 32-actuator map ([`actuators`]), the parametric description of the face read from TOML
//! ([`description`]: skin shape, silicone, anchors and pull directions, linkage ratios and stepper
//! limits, eyes, jaw, neck, camera), the skin meshes built from it ([`face`]), the 68+2 landmark
//! scheme on that skin ([`landmarks`]), the rig that decides how the skin is held and driven
//! ([`rig`]: pins, keys, grips; [`holds`]: which body carries each skin vertex) and the generator that writes MJCF XML plus assets
//! ([`emit`]). The default model is generated into `mjcf/generated/` and checked in.
//!
//! What it is not for: it never links MuJoCo (loading, stepping and rendering live in
//! `facetwin-sim`) and knows nothing about buses or learning.

pub mod actuators;
pub mod description;
pub mod emit;
pub mod error;
pub mod face;
mod face_mesh;
pub mod facs;
pub mod holds;
pub mod landmarks;
pub mod presets;
pub mod rig;
pub mod smooth_binding;
pub mod vec3;

pub use actuators::{ACTUATOR_COUNT, ACTUATORS, ActuatorSpec, FACIAL_COUNT, actuator_by_name};
pub use description::Description;
pub use emit::{GeneratedModel, generate};
pub use error::MjcfError;

/// Folder (relative to the repository root) holding the checked-in generated model.
pub const GENERATED_DIR: &str = "mjcf/generated";
