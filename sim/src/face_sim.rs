//! The face twin's simulation: [`FaceSim`] loads a generated model, applies normalised
//! commands, steps and settles, and reads the skin's render vertices and the landmarks (3D,
//! projected, with visibility); it renders the robot camera's view offscreen (EGL).
//!
//! It owns the MuJoCo model and data and calls the helper modules one way: `camera` (the pinhole
//! model), `appearance` (looks), `human` (human-face scenes), `visibility` (occlusion by the skin),
//! `anderson` (the settle's mixing) and `image` (RGB images). None of them knows [`FaceSim`].

use std::path::Path;

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};
use facetwin_mjcf::emit::{CAMERA_NAME, MODEL_NAME};
use facetwin_mjcf::landmarks::{LandmarkAnchor, LandmarkSet};
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use nalgebra::{Quaternion, Rotation3, UnitQuaternion, Vector3};

use crate::anderson::AndersonMixer;
use crate::appearance::{Appearance, NominalLook};
use crate::camera::CameraModel;
use crate::error::SimError;
use crate::human::{HumanMesh, HumanPose, write_human_scene};
use crate::image::RgbImage;
use crate::visibility::SkinOccluder;

/// A saved simulation state ([`FaceSim::save_state`]): everything MuJoCo integrates
/// (`mjSTATE_INTEGRATION`: time, positions, velocities, controls, warm start, ...) and the
/// command. Appearance (lights, materials, camera) is part of the model and not saved.
#[derive(Clone, Debug)]
pub struct SimState {
    values: Box<[f64]>,
    steps_total: usize,
    command: [f64; ACTUATOR_COUNT],
}

/// Settling parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SettleOptions {
    /// Largest number of steps before giving up.
    pub max_steps: usize,
    /// Convergence: the largest change of any DOF position over one step (m for skin vertices and
    /// linkages, rad for hinges) of a settled pose. Displacement per step, not speed: with the
    /// discrete integrator's large steps a slowly creeping skin has a small speed but has not
    /// arrived. The default, 10 µm per 40 ms step, puts every skin vertex within about 0.1 mm of
    /// its equilibrium (measured: the same command settled from two histories differs by 0.095 mm
    /// p90 at the worst vertex).
    pub disp_tol_m: f64,
    /// Differences kept by the Anderson acceleration of the settle (see `anderson.rs`); 0 steps
    /// plainly. With acceleration each step starts at rest from a mixed pose, so the settle is
    /// quasi-static from its first step (a moving pose is stopped); the settled pose meets the same
    /// criterion. Default 3: measured on the default face (`bench_settle`), it takes 6.8 instead
    /// of 9.7 steps from the warm-start prediction and 11.3 instead of 16.7 from neutral.
    pub anderson_memory: usize,
}

impl Default for SettleOptions {
    fn default() -> Self {
        SettleOptions {
            max_steps: 400,
            disp_tol_m: 1e-5,
            anderson_memory: 3,
        }
    }
}

/// What a settle did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SettleReport {
    pub settled: bool,
    pub steps: usize,
    /// Largest DOF speed at the end.
    pub max_speed: f64,
    /// Largest DOF position change over the last step (m or rad).
    pub last_disp_m: f64,
}

/// Landmarks of the current pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Landmarks {
    /// World-frame positions (m).
    pub world_m: Vec<[f64; 3]>,
    /// Pixel coordinates in the robot camera (x right, y down, origin top-left).
    pub pixels: Vec<[f64; 2]>,
    /// True where the point faces the camera, lies inside the image, and no skin hides it.
    pub visible: Vec<bool>,
}

/// One bone of the render skin: a body, its bind pose, and the vertices it moves with their weights.
struct Bone {
    body: usize,
    bind_pos: Vector3<f64>,
    /// Rotation of the bind pose (from the skin's bind quaternion, computed once at load).
    bind_rot: Rotation3<f64>,
    verts: Vec<(usize, f64)>,
}

enum LandmarkSource {
    Skin { face: [usize; 3], weights: [f64; 3] },
    Body { body: usize, pos: [f64; 3] },
}

/// How many renderers of different sizes a [`FaceSim`] keeps. A run that alternates between
/// sizes (an evaluation rendering the twin for its EDM and, larger, for the expression judge)
/// would otherwise make a new EGL context per frame, and llvmpipe compiles its shaders anew for
/// every context, which costs far more than the frame itself.
pub const RENDERERS_KEPT: usize = 4;

/// One renderer of [`FaceSim`]'s cache: its frame size, whether it reads depth back, and which
/// generation of the human mesh it last uploaded.
struct CachedRenderer {
    width: u32,
    height: u32,
    depth: bool,
    mesh_generation: u64,
    renderer: MjRenderer,
}

/// A loaded face twin.
pub struct FaceSim {
    data: MjData<Box<MjModel>>,
    nominal: NominalLook,
    skin_rest: Vec<[f64; 3]>,
    skin_faces: Vec<[usize; 3]>,
    bones: Vec<Bone>,
    landmarks: Vec<LandmarkSource>,
    camera_id: usize,
    /// The EGL renderers made so far, the most recently used last ([`RENDERERS_KEPT`] at most).
    renderers: Vec<CachedRenderer>,
    /// Set when this simulation is a human-face scene ([`FaceSim::load_human_scene`]).
    human: Option<HumanMesh>,
    steps_total: usize,
    warnings_seen: [i32; 8],
    command: [f64; ACTUATOR_COUNT],
    /// Scratch: positions before the last step of a settle (kept to avoid an allocation per settle).
    qpos_prev: Vec<f64>,
    /// Set by [`FaceSim::defer_forward`]: mutators mark the derived quantities stale instead of
    /// recomputing them, until the next step (which recomputes them) or [`FaceSim::sync`].
    deferring: bool,
    /// Derived quantities (body poses, actuator lengths, camera) are older than the state.
    forward_pending: bool,
}

/// The rotation of a MuJoCo quaternion (w, x, y, z), taken as unit (MuJoCo normalises them).
fn rotation_of(q: [f64; 4]) -> Rotation3<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3])).to_rotation_matrix()
}

/// Reads the landmark file beside the model `xml` (`<stem>.landmarks.json`); returns it and its path.
fn read_landmark_set(xml: &Path) -> Result<(LandmarkSet, std::path::PathBuf), SimError> {
    let stem = xml
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or(MODEL_NAME);
    let lm_path = xml.with_file_name(format!("{stem}.landmarks.json"));
    let text = std::fs::read_to_string(&lm_path).map_err(|e| SimError::Landmarks {
        path: lm_path.clone(),
        message: e.to_string(),
    })?;
    let set: LandmarkSet = serde_json::from_str(&text).map_err(|e| SimError::Landmarks {
        path: lm_path.clone(),
        message: e.to_string(),
    })?;
    Ok((set, lm_path))
}

impl FaceSim {
    /// Loads a generated model and the landmark file beside it (`<stem>.landmarks.json`).
    pub fn load(xml: &Path) -> Result<Self, SimError> {
        if !xml.is_file() {
            return Err(SimError::Load {
                path: xml.to_path_buf(),
                message: "no such file".into(),
            });
        }
        let model = MjModel::from_xml(xml).map_err(|e| SimError::Load {
            path: xml.to_path_buf(),
            message: e.to_string(),
        })?;
        let (set, lm_path) = read_landmark_set(xml)?;
        Self::from_model(Box::new(model), &set, &lm_path)
    }

    fn from_model(
        model: Box<MjModel>,
        set: &LandmarkSet,
        lm_path: &Path,
    ) -> Result<Self, SimError> {
        let m = model.ffi();
        if m.nu as usize != ACTUATOR_COUNT {
            return Err(SimError::ModelMismatch {
                message: format!("expected {ACTUATOR_COUNT} actuators, got {}", m.nu),
            });
        }
        for spec in ACTUATORS.iter() {
            let id = model.name_to_id(MjtObjBase::mjOBJ_ACTUATOR, spec.name);
            if id != Some(spec.index) {
                return Err(SimError::ModelMismatch {
                    message: format!(
                        "actuator `{}` should be number {} (got {:?})",
                        spec.name, spec.index, id
                    ),
                });
            }
        }
        let camera_id = model
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, CAMERA_NAME)
            .ok_or(SimError::UnknownName {
                kind: "camera",
                name: CAMERA_NAME.into(),
            })?;
        let skin_id =
            model
                .name_to_id(MjtObjBase::mjOBJ_SKIN, &set.skin)
                .ok_or(SimError::UnknownName {
                    kind: "skin",
                    name: set.skin.clone(),
                })?;
        let vadr = model.skin_vertadr()[skin_id] as usize;
        let vnum = model.skin_vertnum()[skin_id] as usize;
        let fadr = model.skin_faceadr()[skin_id] as usize;
        let fnum = model.skin_facenum()[skin_id] as usize;
        let badr = model.skin_boneadr()[skin_id] as usize;
        let bnum = model.skin_bonenum()[skin_id] as usize;
        let skin_rest: Vec<[f64; 3]> = model.skin_vert()[vadr..vadr + vnum]
            .iter()
            .map(|v| v.map(f64::from))
            .collect();
        let skin_faces: Vec<[usize; 3]> = model.skin_face()[fadr..fadr + fnum]
            .iter()
            .map(|f| f.map(|i| i as usize))
            .collect();
        let mut bones = Vec::with_capacity(bnum);
        for b in badr..badr + bnum {
            let adr = model.skin_bonevertadr()[b] as usize;
            let num = model.skin_bonevertnum()[b] as usize;
            let verts = (adr..adr + num)
                .map(|k| {
                    (
                        model.skin_bonevertid()[k] as usize,
                        f64::from(model.skin_bonevertweight()[k]),
                    )
                })
                .collect();
            bones.push(Bone {
                body: model.skin_bonebodyid()[b] as usize,
                bind_pos: Vector3::from(model.skin_bonebindpos()[b].map(f64::from)),
                bind_rot: rotation_of(model.skin_bonebindquat()[b].map(f64::from)),
                verts,
            });
        }
        let mut landmarks = Vec::with_capacity(set.landmarks.len());
        for l in &set.landmarks {
            landmarks.push(match &l.anchor {
                LandmarkAnchor::Skin { face, weights } => {
                    let f = skin_faces.get(*face).ok_or_else(|| SimError::Landmarks {
                        path: lm_path.to_path_buf(),
                        message: format!(
                            "landmark {} refers to face {face}, the skin has {}",
                            l.index,
                            skin_faces.len()
                        ),
                    })?;
                    LandmarkSource::Skin {
                        face: *f,
                        weights: *weights,
                    }
                }
                LandmarkAnchor::Body { body, pos_m } => LandmarkSource::Body {
                    body: model.name_to_id(MjtObjBase::mjOBJ_BODY, body).ok_or(
                        SimError::UnknownName {
                            kind: "body",
                            name: body.clone(),
                        },
                    )?,
                    pos: *pos_m,
                },
            });
        }
        let nominal = NominalLook::read(&model, camera_id);
        let data = MjData::new(model);
        let mut sim = FaceSim {
            data,
            nominal,
            skin_rest,
            skin_faces,
            bones,
            landmarks,
            camera_id,
            renderers: Vec::new(),
            human: None,
            steps_total: 0,
            warnings_seen: [0; 8],
            command: facetwin_mjcf::actuators::neutral_command(),
            qpos_prev: Vec::new(),
            deferring: false,
            forward_pending: false,
        };
        sim.reset();
        Ok(sim)
    }

    /// Back to the initial state with the neutral command applied (not yet settled).
    pub fn reset(&mut self) {
        self.data.reset();
        self.steps_total = 0;
        self.warnings_seen = [0; 8];
        let neutral = facetwin_mjcf::actuators::neutral_command();
        // The neutral command is valid by construction of the table.
        let _ = self.set_command(&neutral);
        self.deferring = false;
        self.forward_pending = false;
        self.data.forward();
    }

    /// Lets the next state changes skip recomputing the derived quantities (one `mj_forward`,
    /// as long as a physics step, each) when a step follows anyway: [`FaceSim::restore_state`],
    /// [`FaceSim::set_appearance`], [`FaceSim::set_positions_at_rest`] and
    /// [`FaceSim::warm_start`] then only mark them stale. The next [`FaceSim::step`] (and so
    /// [`FaceSim::settle`]) recomputes them as its first stage and ends the deferral, as does
    /// [`FaceSim::sync`]. Until then, body poses, landmarks, the camera and renders are those of
    /// the state before. The state reached is bit-identical either way (`mj_step` begins with
    /// the same `mj_forward`); `generate` uses it between samples, where it saves three of them.
    pub fn defer_forward(&mut self) {
        self.deferring = true;
    }

    /// Ends a [`FaceSim::defer_forward`]: recomputes the derived quantities if they are stale.
    pub fn sync(&mut self) {
        self.deferring = false;
        if std::mem::take(&mut self.forward_pending) {
            self.data.forward();
        }
    }

    /// `mj_forward`, or only a mark while deferred.
    fn forward(&mut self) {
        if self.deferring {
            self.forward_pending = true;
        } else {
            self.data.forward();
        }
    }

    /// The state to come back to with [`FaceSim::restore_state`] (e.g. the settled neutral face,
    /// so every sample of a dataset can start from it without settling it again).
    pub fn save_state(&self) -> SimState {
        SimState {
            values: self.data.state(MjtState::mjSTATE_INTEGRATION as u32),
            steps_total: self.steps_total,
            command: self.command,
        }
    }

    /// Puts back a state saved from this model by [`FaceSim::save_state`]; a state of another
    /// model (another size) is refused.
    pub fn restore_state(&mut self, state: &SimState) -> Result<(), SimError> {
        let spec = MjtState::mjSTATE_INTEGRATION as u32;
        let expected = self.data.model().state_size(spec);
        if state.values.len() != expected {
            return Err(SimError::State {
                message: format!(
                    "a state of {} values, this model's has {expected}",
                    state.values.len()
                ),
            });
        }
        self.data
            .set_state(&state.values, spec)
            .map_err(|e| SimError::State {
                message: e.to_string(),
            })?;
        self.steps_total = state.steps_total;
        self.command = state.command;
        self.forward();
        Ok(())
    }

    /// The MuJoCo model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// Loads a human-face scene next to the twin model `xml` (written as `<stem>.human.xml`, same
    /// folder, so the texture and landmark files are shared): the twin's room, camera, lights,
    /// eyes and teeth with a reshapeable mesh of the skin's topology instead of the skin.
    pub fn load_human_scene(xml: &Path) -> Result<Self, SimError> {
        let out = write_human_scene(xml)?;
        let model = MjModel::from_xml(&out).map_err(|e| SimError::Load {
            path: out.clone(),
            message: e.to_string(),
        })?;
        let (set, lm_path) = read_landmark_set(xml)?;
        let mut sim = Self::from_model(Box::new(model), &set, &lm_path)?;
        let human = HumanMesh::read(sim.model(), sim.skin_rest.len(), sim.skin_faces.len())?;
        sim.human = Some(human);
        Ok(sim)
    }

    /// Reshapes the human face: `vertices_m` in the head (= skull = world) frame, one per skin
    /// vertex; poses the jaw, eyes and neck joints (no physics is stepped).
    pub fn set_human_face(
        &mut self,
        vertices_m: &[[f64; 3]],
        pose: &HumanPose,
    ) -> Result<(), SimError> {
        let Some(h) = self.human.as_mut() else {
            return Err(SimError::ModelMismatch {
                message: "not a human-face scene (use FaceSim::load_human_scene)".into(),
            });
        };
        h.check_vertices(vertices_m)?;
        // SAFETY: only mesh vertex and normal values and geom positions change (same counts); the
        // renderer re-uploads the mesh before the next frame.
        let m = unsafe { self.data.model_mut() };
        h.write_mesh(m, vertices_m, pose);
        let qpos = self.data.qpos_mut();
        for (adr, v) in h.joint_values(pose) {
            qpos[adr] = v;
        }
        self.forward();
        Ok(())
    }

    /// Applies a look (lights, skin tint, backdrop, camera pose and field of view) relative to the
    /// model's nominal one; [`Appearance::default`] restores it. Takes effect at the next render,
    /// [`FaceSim::camera`] and [`FaceSim::landmarks`] (the kinematics are recomputed here).
    pub fn set_appearance(&mut self, look: &Appearance) -> Result<(), SimError> {
        // SAFETY: only rendering-side parameters (lights, materials, camera placement) change, with
        // the same array sizes; MuJoCo reads them afresh in every mj_kinematics / mjv_updateScene.
        let m = unsafe { self.data.model_mut() };
        self.nominal.apply(look, m)?;
        self.forward();
        Ok(())
    }

    /// Simulation time (s).
    pub fn time_secs(&self) -> f64 {
        self.data.ffi().time
    }

    /// Number of DOFs of the model.
    pub fn dof_count(&self) -> usize {
        self.model().ffi().nv as usize
    }

    /// Number of render skin vertices.
    pub fn skin_vertex_count(&self) -> usize {
        self.skin_rest.len()
    }

    /// Skin triangles (render mesh).
    pub fn skin_faces(&self) -> &[[usize; 3]] {
        &self.skin_faces
    }

    /// Sets the normalised command (32 values in [0, 1]).
    pub fn set_command(&mut self, normalised: &[f64; ACTUATOR_COUNT]) -> Result<(), SimError> {
        for (spec, &a) in ACTUATORS.iter().zip(normalised) {
            if !a.is_finite() || !(0.0..=1.0).contains(&a) {
                return Err(SimError::BadCommand {
                    actuator: spec.name.into(),
                    value: a,
                });
            }
        }
        let ctrl = self.data.ctrl_mut();
        for (spec, &a) in ACTUATORS.iter().zip(normalised) {
            ctrl[spec.index] = spec.to_si(a);
        }
        self.command = *normalised;
        Ok(())
    }

    /// The last command set.
    pub fn command(&self) -> &[f64; ACTUATOR_COUNT] {
        &self.command
    }

    /// Sets the command of SI actuator targets directly (used by stepper profiles).
    pub fn set_targets_si(&mut self, si: &[f64; ACTUATOR_COUNT]) -> Result<(), SimError> {
        let mut a = [0.0; ACTUATOR_COUNT];
        for (slot, (spec, &x)) in a.iter_mut().zip(ACTUATORS.iter().zip(si)) {
            *slot = spec.to_normalised(x);
        }
        self.set_command(&a)
    }

    /// Checks MuJoCo's warning counters and the DOF speeds; returns the largest speed.
    fn check_health(&mut self) -> Result<f64, SimError> {
        let step = self.steps_total;
        let time_secs = self.time_secs();
        let d = self.data.ffi();
        for (i, w) in d.warning.iter().enumerate().take(8) {
            // Any change, not only a rise: when MuJoCo resets the data after a bad qacc its counter
            // restarts at 1, which may equal or undercut what was seen before the reset.
            if w.number != self.warnings_seen[i] && w.number > 0 {
                self.warnings_seen[i] = w.number;
                let reason = match i {
                    0 => "inertia matrix too close to singular (effective-metric solve failed)",
                    4 => "bad qpos (NaN or huge); MuJoCo reset the state",
                    5 => "bad qvel (NaN or huge); MuJoCo reset the state",
                    6 => "bad qacc (NaN or huge); MuJoCo reset the state",
                    7 => "bad ctrl",
                    _ => continue,
                };
                return Err(SimError::Diverged {
                    step,
                    time_secs,
                    reason: reason.into(),
                });
            }
        }
        let mut max_speed = 0.0f64;
        for (i, &v) in self.data.qvel().iter().enumerate() {
            if !v.is_finite() || v.abs() > 100.0 {
                return Err(SimError::Diverged {
                    step,
                    time_secs,
                    reason: format!("DOF {i} speed {v}"),
                });
            }
            max_speed = max_speed.max(v.abs());
        }
        Ok(max_speed)
    }

    /// Advances one time step; returns the largest DOF speed after it.
    pub fn step(&mut self) -> Result<f64, SimError> {
        self.data.step();
        self.deferring = false;
        self.forward_pending = false;
        self.steps_total += 1;
        self.check_health()
    }

    /// Simulation steps taken since the last reset.
    pub fn steps_total(&self) -> usize {
        self.steps_total
    }

    /// Every DOF position (MuJoCo's `qpos`: skin vertices and linkages in m, hinges in rad).
    pub fn positions(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Sets every DOF position and stops every DOF (a warm start: the next settle begins there).
    pub fn set_positions_at_rest(&mut self, qpos: &[f64]) -> Result<(), SimError> {
        let n = self.data.qpos().len();
        if qpos.len() != n || qpos.iter().any(|q| !q.is_finite()) {
            return Err(SimError::State {
                message: format!(
                    "expected {n} finite positions, got {} (finite: {})",
                    qpos.len(),
                    qpos.iter().all(|q| q.is_finite())
                ),
            });
        }
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().fill(0.0);
        self.forward();
        Ok(())
    }

    /// A name for every position (`qpos` entry) that stays the same across models generated from
    /// nearby descriptions: the joint's name, or for an unnamed joint its body's name and the
    /// joint's place among the body's joints (`flex_12/0`), with `:k` for the `k`-th coordinate of
    /// a ball or free joint. Two models' positions match by it where their layouts differ, as when
    /// a moved pad holds other skin vertices, so a free vertex's joints come and go
    /// ([`FaceSim::set_positions_at_rest_matched`]).
    pub fn position_names(&self) -> Vec<String> {
        let m = self.model();
        let mut names = vec![String::new(); self.data.qpos().len()];
        let mut ordinal = vec![0usize; m.ffi().nbody as usize];
        for j in 0..m.ffi().njnt as usize {
            let body = m.jnt_bodyid()[j] as usize;
            let place = ordinal.get(body).copied().unwrap_or(0);
            if let Some(o) = ordinal.get_mut(body) {
                *o += 1;
            }
            let base = match m.id_to_name(MjtObjBase::mjOBJ_JOINT, j) {
                Some(n) if !n.is_empty() => n.to_string(),
                _ => format!(
                    "{}/{place}",
                    m.id_to_name(MjtObjBase::mjOBJ_BODY, body)
                        .map_or_else(|| format!("body{body}"), str::to_string)
                ),
            };
            let width = match m.jnt_type()[j] {
                MjtJoint::mjJNT_FREE => 7,
                MjtJoint::mjJNT_BALL => 4,
                _ => 1,
            };
            let adr = m.jnt_qposadr()[j] as usize;
            for c in 0..width {
                if let Some(slot) = names.get_mut(adr + c) {
                    *slot = if width == 1 {
                        base.clone()
                    } else {
                        format!("{base}:{c}")
                    };
                }
            }
        }
        names
    }

    /// [`FaceSim::set_positions_at_rest`] from another model's positions, matched by
    /// [`FaceSim::position_names`] (`names`, one per entry of `qpos`): each position of this model
    /// takes the value of its namesake, one `names` lacks keeps its current value. Every DOF
    /// stops. Returns how many positions matched. A warm start only: the settle after it decides
    /// the pose.
    pub fn set_positions_at_rest_matched(
        &mut self,
        names: &[String],
        qpos: &[f64],
    ) -> Result<usize, SimError> {
        if names.len() != qpos.len() || qpos.iter().any(|q| !q.is_finite()) {
            return Err(SimError::State {
                message: format!(
                    "{} names for {} positions (finite: {})",
                    names.len(),
                    qpos.len(),
                    qpos.iter().all(|q| q.is_finite())
                ),
            });
        }
        let given: std::collections::HashMap<&str, f64> = names
            .iter()
            .map(String::as_str)
            .zip(qpos.iter().copied())
            .collect();
        let own = self.position_names();
        let mut matched = 0;
        for (q, name) in self.data.qpos_mut().iter_mut().zip(own) {
            if let Some(v) = given.get(name.as_str()) {
                *q = *v;
                matched += 1;
            }
        }
        self.data.qvel_mut().fill(0.0);
        self.forward();
        Ok(matched)
    }

    /// Largest DOF speed.
    pub fn max_speed(&self) -> f64 {
        self.data.qvel().iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    /// Steps until converged (no DOF moves more than [`SettleOptions::disp_tol_m`] in a step) or
    /// out of budget; Anderson-accelerated unless [`SettleOptions::anderson_memory`] is 0.
    ///
    /// Accelerated, each step starts at rest from the mixed pose `x`, and the pose has settled when
    /// that step moved no DOF more than the tolerance (the state is then the one after that step).
    /// Where mixing stalls (see `anderson.rs`) the rest of the budget is plain steps, with the plain
    /// criterion.
    pub fn settle(&mut self, opts: &SettleOptions) -> Result<SettleReport, SimError> {
        // Mixing needs positions that add like vectors (no quaternions): nq = nv.
        let mut mixer = (opts.anderson_memory > 0
            && self.data.qpos().len() == self.data.qvel().len())
        .then(|| AndersonMixer::new(opts.anderson_memory));
        // The pose the next step starts from (plain: the pose before it).
        let mut x = std::mem::take(&mut self.qpos_prev);
        x.clear();
        x.extend_from_slice(self.data.qpos());
        let mut report = SettleReport {
            settled: false,
            steps: opts.max_steps,
            max_speed: 0.0,
            last_disp_m: f64::INFINITY,
        };
        for k in 1..=opts.max_steps {
            if mixer.is_some() {
                if k > 1 {
                    self.data.qpos_mut().copy_from_slice(&x);
                }
                self.data.qvel_mut().fill(0.0);
            }
            let v = match self.step() {
                Ok(v) => v,
                Err(e) => {
                    self.qpos_prev = x;
                    return Err(e);
                }
            };
            let g = self.data.qpos();
            let disp = g
                .iter()
                .zip(&x)
                .fold(0.0f64, |m, (g, x)| m.max((g - x).abs()));
            report.max_speed = v;
            report.last_disp_m = disp;
            if disp < opts.disp_tol_m {
                report.settled = true;
                report.steps = k;
                break;
            }
            match &mut mixer {
                Some(m) => {
                    if !m.next(&mut x, g) {
                        mixer = None;
                    }
                }
                None => x.copy_from_slice(g),
            }
        }
        self.qpos_prev = x;
        Ok(report)
    }

    /// [`settle`](Self::settle) with the default options and a budget of `max_steps`, where not
    /// settling is an error ([`SimError::NotSettled`]): for a pose a user asked to see.
    pub fn settle_or_fail(&mut self, max_steps: usize) -> Result<SettleReport, SimError> {
        let r = self.settle(&SettleOptions {
            max_steps,
            ..SettleOptions::default()
        })?;
        if !r.settled {
            return Err(SimError::NotSettled {
                steps: r.steps,
                max_speed: r.max_speed,
            });
        }
        Ok(r)
    }

    /// Actuator positions reached, in SI (m or rad): MuJoCo's actuator lengths.
    pub fn actuator_positions_si(&self) -> [f64; ACTUATOR_COUNT] {
        debug_assert!(!self.forward_pending, "read while a forward is deferred");
        let mut out = [0.0; ACTUATOR_COUNT];
        let len = self.data.actuator_length();
        out.copy_from_slice(&len[..ACTUATOR_COUNT]);
        out
    }

    /// Position (qpos) of a one-DOF joint by name.
    pub fn joint_position(&self, name: &str) -> Result<f64, SimError> {
        let id = self
            .model()
            .name_to_id(MjtObjBase::mjOBJ_JOINT, name)
            .ok_or(SimError::UnknownName {
                kind: "joint",
                name: name.into(),
            })?;
        let adr = self.model().jnt_qposadr()[id] as usize;
        Ok(self.data.qpos()[adr])
    }

    /// World position of a body by name.
    pub fn body_position(&self, name: &str) -> Result<[f64; 3], SimError> {
        debug_assert!(!self.forward_pending, "read while a forward is deferred");
        let id = self
            .model()
            .name_to_id(MjtObjBase::mjOBJ_BODY, name)
            .ok_or(SimError::UnknownName {
                kind: "body",
                name: name.into(),
            })?;
        Ok(self.data.xpos()[id])
    }

    /// Render-skin vertex positions (world frame, m): linear blend skinning of the flex bodies.
    /// One allocation (the result); runs per frame.
    pub fn skin_vertices(&self) -> Vec<[f64; 3]> {
        debug_assert!(!self.forward_pending, "read while a forward is deferred");
        let mut out = vec![[0.0; 3]; self.skin_rest.len()];
        let xpos = self.data.xpos();
        let xquat = self.data.xquat();
        for b in &self.bones {
            let world_from_body = rotation_of(xquat[b.body]);
            let t = Vector3::from(xpos[b.body]);
            for &(vi, w) in &b.verts {
                let local = b
                    .bind_rot
                    .inverse_transform_vector(&(Vector3::from(self.skin_rest[vi]) - b.bind_pos));
                let p = t + world_from_body * local;
                let o = &mut out[vi];
                for d in 0..3 {
                    o[d] += w * p[d];
                }
            }
        }
        out
    }

    /// The robot camera's current intrinsics and pose.
    pub fn camera(&self, width_px: u32, height_px: u32) -> CameraModel {
        debug_assert!(!self.forward_pending, "read while a forward is deferred");
        CameraModel::from_fovy(
            width_px,
            height_px,
            self.model().cam_fovy()[self.camera_id],
            self.data.cam_xpos()[self.camera_id],
            self.data.cam_xmat()[self.camera_id],
        )
    }

    /// Landmarks of the current pose, projected into a `width × height` image of the robot camera.
    /// A landmark is visible when it faces the camera, lies inside the image
    /// ([`CameraModel::sees`]) and no skin lies between it and the camera centre (a ray-cast
    /// against the current render skin, see the `visibility` module; built once per call).
    pub fn landmarks(&self, width_px: u32, height_px: u32) -> Landmarks {
        debug_assert!(!self.forward_pending, "read while a forward is deferred");
        let verts = self.skin_vertices();
        let cam = self.camera(width_px, height_px);
        let xpos = self.data.xpos();
        let xquat = self.data.xquat();
        let mut world_m = Vec::with_capacity(self.landmarks.len());
        let mut pixels = Vec::with_capacity(self.landmarks.len());
        let mut visible = Vec::with_capacity(self.landmarks.len());
        for l in &self.landmarks {
            let (p, normal) = match l {
                LandmarkSource::Skin { face, weights } => {
                    let [a, b, c] = face.map(|i| Vector3::from(verts[i]));
                    let p = a * weights[0] + b * weights[1] + c * weights[2];
                    (p, (b - a).cross(&(c - a)))
                }
                LandmarkSource::Body { body, pos } => {
                    let o = rotation_of(xquat[*body]) * Vector3::from(*pos);
                    (Vector3::from(xpos[*body]) + o, o)
                }
            };
            let p: [f64; 3] = p.into();
            let (px, seen) = cam.sees(p, normal.into());
            world_m.push(p);
            pixels.push(px);
            visible.push(seen);
        }
        // Occlusion, only where the cheaper test passed (the occluder is built only if one did).
        if visible.iter().any(|&v| v) {
            let asked: Vec<[f64; 3]> = world_m
                .iter()
                .zip(&visible)
                .filter_map(|(p, &v)| v.then_some(*p))
                .collect();
            let occluder =
                SkinOccluder::new(cam.world_from_camera_pos, &verts, &self.skin_faces, &asked);
            for (v, p) in visible.iter_mut().zip(&world_m) {
                if *v && occluder.hides(*p) {
                    *v = false;
                }
            }
        }
        Landmarks {
            world_m,
            pixels,
            visible,
        }
    }

    /// Renders the robot camera's view; returns RGB and depth in metres (rows top to bottom).
    /// An EGL renderer is made on first use of a size and depth flag, and kept (up to
    /// [`RENDERERS_KEPT`] of them): alternating between two sizes makes no new one.
    pub fn render(&mut self, width: u32, height: u32) -> Result<(RgbImage, Vec<f32>), SimError> {
        self.sync();
        self.render_with(width, height, true)
    }

    /// Multisample anti-aliasing of the offscreen buffer (MuJoCo's `offsamples`; 0 = off). On
    /// llvmpipe the multisample resolve dominates the cost of a small frame: at 224×224 a frame
    /// takes about 13-17 ms with the model's 4 samples and about 7 ms with none (`facetwin
    /// generate --antialias`). The renderers are rebuilt on the next render.
    pub fn set_antialias_samples(&mut self, samples: u32) {
        let samples = samples.min(16) as i32;
        if self.data.model_vis().quality.offsamples != samples {
            self.data.model_vis_mut().quality.offsamples = samples;
            self.renderers.clear();
        }
    }

    /// Renders RGB only (no depth read back from the GPU: faster).
    pub fn render_rgb(&mut self, width: u32, height: u32) -> Result<RgbImage, SimError> {
        self.sync();
        self.render_with(width, height, false).map(|(img, _)| img)
    }

    fn render_with(
        &mut self,
        width: u32,
        height: u32,
        depth: bool,
    ) -> Result<(RgbImage, Vec<f32>), SimError> {
        let render_err = |e: mujoco_rs::renderer::RendererError| SimError::Render {
            message: e.to_string(),
        };
        let cached = self
            .renderers
            .iter()
            .position(|c| c.width == width && c.height == height && c.depth == depth);
        let mut c = match cached {
            Some(i) => self.renderers.remove(i),
            None => CachedRenderer {
                width,
                height,
                depth,
                mesh_generation: 0,
                renderer: MjRenderer::builder()
                    .width(width)
                    .height(height)
                    .rgb(true)
                    .depth(depth)
                    .camera(MjvCamera::new_fixed(self.camera_id))
                    .build(self.data.model())
                    .map_err(|e| SimError::Render {
                        message: format!(
                            "{e} (offscreen EGL; is libegl-mesa0 installed? run scripts/setup)"
                        ),
                    })?,
            },
        };
        let r = &mut c.renderer;
        if let Some(h) = self.human.as_mut() {
            // The head-model mesh replaces the robot's skin.
            r.opts_mut().flags[mujoco_rs::mujoco_c::mjtVisFlag::mjVIS_SKIN as usize] = 0;
            if c.mesh_generation != h.generation {
                r.update_mesh_from(self.data.model(), h.mesh_id)
                    .map_err(render_err)?;
                c.mesh_generation = h.generation;
            }
        }
        // The renderer needs `&mut data` while it lives in `self`: it is taken out and put back.
        let result = r
            .sync_data(&mut self.data)
            .map_err(render_err)
            .and_then(|()| r.render().map_err(render_err))
            .and_then(|()| {
                let rgb = r
                    .rgb_flat()
                    .ok_or(SimError::Render {
                        message: "no RGB buffer".into(),
                    })?
                    .to_vec();
                let depth = if depth {
                    r.depth_flat().map(|d| d.to_vec()).unwrap_or_default()
                } else {
                    Vec::new()
                };
                Ok((
                    RgbImage {
                        width,
                        height,
                        data: rgb,
                    },
                    depth,
                ))
            });
        if self.renderers.len() >= RENDERERS_KEPT {
            self.renderers.remove(0);
        }
        self.renderers.push(c);
        result
    }
}
