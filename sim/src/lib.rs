//! MuJoCo simulation of the Pengrui face twin.
//!
//! What this crate is for: it is the only crate that links MuJoCo (through `mujoco-rs`). It loads
//! a generated face model, applies normalised actuator commands, steps until the pose has settled
//! (or reports divergence as an error naming the step), reads the skin's render vertices and the
//! 68+2 landmarks in 3D and projected to the robot camera with visibility, and renders RGB and
//! depth offscreen through EGL.
//!
//! What it is not for: it does not generate models (that is `facetwin-mjcf`), does not shape
//! command trajectories or enforce safety limits (that is `facetwin-twin`), and writes no files
//! except the model cache of [`materialise`].
//!
//! ## Settling
//! The twin is quasi-static: a command sets the position actuators (held steppers) and the
//! skin relaxes to equilibrium. The discrete integrator treats stiffness and damping implicitly,
//! so large time steps are stable. The skin rests on an elastic foundation (see `mjcf/README.md`),
//! so each command has one equilibrium, whatever the pose before. A pose has *settled* when no DOF
//! moved more than [`SettleOptions::disp_tol_m`] over the last step (10 µm by default). The step
//! budget bounds the work; a pose that does not settle within it is reported as such.
//!
//! A settle is a fixed-point iteration (the pose one step after resting at a pose), and by default
//! it is Anderson-accelerated (module `anderson`, [`SettleOptions::anderson_memory`]): each step
//! starts at rest from a pose mixed from the last few steps, which finds the slow modes (skin
//! squeezed near a fold) in a few steps instead of creeping along them. The criterion is the same
//! (one step from rest moves no DOF more than the tolerance), so the face is the same within it;
//! 30 % fewer steps on the default face. `anderson_memory: 0` steps plainly.
//!
//! ## Looks and human faces
//! [`FaceSim::set_appearance`] varies lights, skin tint, backdrop and the camera's pose and field of
//! view relative to the model's nominal look (domain randomisation). [`FaceSim::load_human_scene`]
//! loads the same scene with a mesh of the skin's topology in place of the skin, which
//! [`FaceSim::set_human_face`] reshapes to any vertices (the head model's faces), so human and robot
//! images come from one renderer and one camera model. Anti-aliasing is optional
//! ([`FaceSim::set_antialias_samples`]): on llvmpipe the multisample resolve is most of a small frame.
//!
//! ## Visibility
//! A landmark is visible when its surface faces the camera, it lies inside the image, and no skin
//! lies between it and the camera centre: a ray-cast against the current render skin (parry3d,
//! module `visibility`), so the nose and brow hide the far eye of a strongly turned head.
//!
//! ## Layout
//! `face_sim` ([`FaceSim`]: load, state, command, step, settle, skin, landmarks, render) uses the
//! helper modules one way; none of them knows [`FaceSim`] or another helper except `error`:
//! `camera` ([`CameraModel`]), `appearance` ([`Appearance`]), `human` (human-face scenes),
//! `visibility` (occlusion by the skin), `image` ([`RgbImage`], [`encode_png`]), `anderson` (the
//! settle's fixed-point mixing; it sees vectors, not MuJoCo), `error` ([`SimError`]).

mod anderson;
mod appearance;
mod camera;
mod error;
mod face_sim;
mod human;
mod image;
mod visibility;
mod warm_start;

use std::path::{Path, PathBuf};

use facetwin_mjcf::emit::MODEL_NAME;

pub use appearance::Appearance;
pub use camera::{CameraModel, CameraPose};
pub use error::SimError;
pub use face_sim::{FaceSim, Landmarks, SettleOptions, SettleReport, SimState};
pub use human::{HUMAN_MESH, HumanPose, human_scene_xml};
pub use image::{RgbImage, encode_png};
pub use warm_start::EquilibriumPredictor;

/// The default cache folder of [`materialise`]: `$FACETWIN_CACHE`, or `~/.cache/facetwin/models`
/// (the system's temporary folder where there is no `HOME`).
pub fn default_cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("FACETWIN_CACHE") {
        return PathBuf::from(d);
    }
    let home = std::env::var_os("HOME")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    home.join(".cache").join("facetwin").join("models")
}

/// Writes the model generated from `desc` into `cache_dir/<hash>/` (if not there yet) and returns
/// the path of its XML. The folder name is the model hash, so a changed description never reuses
/// a stale model.
///
/// Generating the face takes about 0.15 s, most of a short command's start-up, so the model
/// hash is also remembered under the description's [`facetwin_mjcf::Description::generation_key`]
/// (`cache_dir/by-description/<key>`): a description met before is served without generating
/// it again. The key covers the generator's sources, so editing the generator misses the index.
pub fn materialise(
    desc: &facetwin_mjcf::Description,
    cache_dir: &Path,
) -> Result<PathBuf, SimError> {
    materialise_hashed(desc, cache_dir).map(|(xml, _)| xml)
}

/// [`materialise`], also returning the model hash (`GeneratedModel::model_hash`), which is
/// remembered in the index so it needs no generation either.
pub fn materialise_hashed(
    desc: &facetwin_mjcf::Description,
    cache_dir: &Path,
) -> Result<(PathBuf, String), SimError> {
    let key = desc.generation_key()?;
    let index = cache_dir.join("by-description").join(&key[..32]);
    if let Some(hit) = std::fs::read_to_string(&index)
        .ok()
        .and_then(|hash| cached_xml(cache_dir, hash.trim()))
    {
        return Ok(hit);
    }
    let generated = facetwin_mjcf::generate(desc)?;
    let dir = cache_dir.join(&generated.model_hash[..16]);
    let xml = dir.join(format!("{MODEL_NAME}.xml"));
    if !xml.exists() {
        let tmp = cache_dir.join(format!(
            ".{}.tmp{}",
            &generated.model_hash[..16],
            writer_id()
        ));
        generated.write_to(&tmp)?;
        match std::fs::rename(&tmp, &dir) {
            Ok(()) => {}
            // Another process won the race: its copy is identical.
            Err(_) if xml.exists() => {
                let _ = std::fs::remove_dir_all(&tmp);
            }
            Err(source) => return Err(SimError::Io { path: dir, source }),
        }
    }
    // The index is an optimisation: failing to write it only costs the next run a generation.
    let _ = write_index(&index, &generated.model_hash);
    Ok((xml, generated.model_hash))
}

/// The XML of the cached model whose hash the index entry holds, with the hash, if the entry is
/// a plain SHA-256 hex digest and the model's folder (its first 16 digits) has the XML.
fn cached_xml(cache_dir: &Path, hash: &str) -> Option<(PathBuf, String)> {
    let plain = hash.len() == 64 && hash.bytes().all(|b| b.is_ascii_hexdigit());
    if !plain {
        return None;
    }
    let xml = cache_dir
        .join(&hash[..16])
        .join(format!("{MODEL_NAME}.xml"));
    xml.is_file().then(|| (xml, hash.to_string()))
}

/// A temporary-file suffix no other writer uses: the process id and a counter, because threads
/// of one process materialise models concurrently (`identify` simulates descriptions in
/// parallel), and with the process id alone two of them would write one temporary file.
fn writer_id() -> String {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    format!("{}-{n}", std::process::id())
}

/// Writes the index entry atomically (a temporary file renamed into place).
fn write_index(index: &Path, hash: &str) -> std::io::Result<()> {
    let Some(parent) = index.parent() else {
        return Ok(());
    };
    std::fs::create_dir_all(parent)?;
    let tmp = parent.join(format!(".tmp{}", writer_id()));
    std::fs::write(&tmp, hash)?;
    std::fs::rename(&tmp, index)
}
