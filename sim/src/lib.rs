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
//! ## Looks and human faces
//! [`FaceSim::set_appearance`] varies lights, skin tint, backdrop and the camera's pose and field of
//! view relative to the model's nominal look (domain randomisation). [`FaceSim::load_human_scene`]
//! loads the same scene with a mesh of the skin's topology in place of the skin, which
//! [`FaceSim::set_human_face`] reshapes to any vertices (the head model's faces), so human and robot
//! images come from one renderer and one camera model. Anti-aliasing is optional
//! ([`FaceSim::set_antialias_samples`]): on llvmpipe the multisample resolve is most of a small frame.

use std::path::{Path, PathBuf};

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};
use facetwin_mjcf::emit::{CAMERA_NAME, MODEL_NAME};
use facetwin_mjcf::landmarks::{LandmarkAnchor, LandmarkSet};
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;

/// Everything that can go wrong in the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{path}: cannot load model: {message}")]
    Load { path: PathBuf, message: String },
    #[error("{path}: landmark file: {message}")]
    Landmarks { path: PathBuf, message: String },
    #[error("model does not match the actuator map: {message}")]
    ModelMismatch { message: String },
    #[error(
        "command for `{actuator}` is {value}: normalised commands must be finite and in [0, 1]"
    )]
    BadCommand { actuator: String, value: f64 },
    #[error("simulation diverged at step {step} (t = {time_secs:.3} s): {reason}")]
    Diverged {
        step: usize,
        time_secs: f64,
        reason: String,
    },
    #[error(
        "appearance has a non-finite or out-of-range value (intensity >= 0, fovy scale 0.2..5): {message}"
    )]
    BadAppearance { message: String },
    #[error("rendering failed: {message}")]
    Render { message: String },
    #[error("no {kind} named `{name}` in the model")]
    UnknownName { kind: &'static str, name: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot restore the simulation state: {message}")]
    State { message: String },
    #[error(transparent)]
    Mjcf(#[from] facetwin_mjcf::MjcfError),
}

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
}

impl Default for SettleOptions {
    fn default() -> Self {
        SettleOptions {
            max_steps: 400,
            disp_tol_m: 1e-5,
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
    /// True where the point faces the camera and lies inside the image.
    pub visible: Vec<bool>,
}

/// Pinhole intrinsics and pose of the robot camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraModel {
    pub width_px: u32,
    pub height_px: u32,
    /// Focal length in pixels (square pixels).
    pub focal_px: f64,
    /// Camera centre in the world frame.
    pub world_from_camera_pos: [f64; 3],
    /// Rotation world ← camera, row-major; camera looks along its −z, x right, y up (OpenGL).
    pub world_from_camera_rot: [f64; 9],
}

impl CameraModel {
    /// Projects a world point to pixels; returns the pixel and the depth along the view axis.
    pub fn project(&self, p: [f64; 3]) -> ([f64; 2], f64) {
        let d = [
            p[0] - self.world_from_camera_pos[0],
            p[1] - self.world_from_camera_pos[1],
            p[2] - self.world_from_camera_pos[2],
        ];
        let r = &self.world_from_camera_rot;
        // camera coords = R^T d
        let xc = r[0] * d[0] + r[3] * d[1] + r[6] * d[2];
        let yc = r[1] * d[0] + r[4] * d[1] + r[7] * d[2];
        let zc = r[2] * d[0] + r[5] * d[1] + r[8] * d[2];
        let depth = -zc;
        let cx = f64::from(self.width_px) / 2.0;
        let cy = f64::from(self.height_px) / 2.0;
        (
            [
                cx + self.focal_px * xc / depth,
                cy - self.focal_px * yc / depth,
            ],
            depth,
        )
    }

    /// Projects a surface point with outward `normal`; it is visible when it lies in front of the
    /// camera, inside the image, and on a surface facing the camera.
    pub fn sees(&self, p: [f64; 3], normal: [f64; 3]) -> ([f64; 2], bool) {
        let (px, depth) = self.project(p);
        let to_cam = [
            self.world_from_camera_pos[0] - p[0],
            self.world_from_camera_pos[1] - p[1],
            self.world_from_camera_pos[2] - p[2],
        ];
        let facing = normal[0] * to_cam[0] + normal[1] * to_cam[1] + normal[2] * to_cam[2] > 0.0;
        let inside = depth > 0.0
            && px[0] >= 0.0
            && px[1] >= 0.0
            && px[0] < f64::from(self.width_px)
            && px[1] < f64::from(self.height_px);
        (px, facing && inside)
    }
}

/// An RGB image, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

struct Bone {
    body: usize,
    bind_pos: [f64; 3],
    bind_quat: [f64; 4],
    verts: Vec<(usize, f64)>,
}

enum LandmarkSource {
    Skin { face: [usize; 3], weights: [f64; 3] },
    Body { body: usize, pos: [f64; 3] },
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
    renderer: Option<(u32, u32, bool, MjRenderer)>,
    /// Set when this simulation is a human-face scene ([`FaceSim::load_human_scene`]).
    human: Option<HumanMesh>,
    steps_total: usize,
    warnings_seen: [i32; 8],
    command: [f64; ACTUATOR_COUNT],
    /// Scratch: positions before the last step of a settle (kept to avoid an allocation per settle).
    qpos_prev: Vec<f64>,
}

fn quat_to_mat(q: [f64; 4]) -> [f64; 9] {
    let [w, x, y, z] = q;
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
}

fn mat_vec(m: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    [
        m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
        m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
        m[6] * v[0] + m[7] * v[1] + m[8] * v[2],
    ]
}

fn mat_t_vec(m: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    [
        m[0] * v[0] + m[3] * v[1] + m[6] * v[2],
        m[1] * v[0] + m[4] * v[1] + m[7] * v[2],
        m[2] * v[0] + m[5] * v[1] + m[8] * v[2],
    ]
}

/// Writes the model generated from `desc` into `cache_dir/<hash>/` (if not there yet) and returns
/// the path of its XML. The folder name is the model hash, so a changed description never reuses
/// a stale model.
pub fn materialise(
    desc: &facetwin_mjcf::Description,
    cache_dir: &Path,
) -> Result<PathBuf, SimError> {
    let generated = facetwin_mjcf::generate(desc)?;
    let dir = cache_dir.join(&generated.model_hash[..16]);
    let xml = dir.join(format!("{MODEL_NAME}.xml"));
    if !xml.exists() {
        let tmp = cache_dir.join(format!(
            ".{}.tmp{}",
            &generated.model_hash[..16],
            std::process::id()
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
    Ok(xml)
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
                bind_pos: model.skin_bonebindpos()[b].map(f64::from),
                bind_quat: model.skin_bonebindquat()[b].map(f64::from),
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
            renderer: None,
            human: None,
            steps_total: 0,
            warnings_seen: [0; 8],
            command: facetwin_mjcf::actuators::neutral_command(),
            qpos_prev: Vec::new(),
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
        self.data.forward();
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
        self.data.forward();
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
        let text = std::fs::read_to_string(xml).map_err(|e| SimError::Load {
            path: xml.to_path_buf(),
            message: e.to_string(),
        })?;
        let human = human_scene_xml(&text)?;
        let stem = xml
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or(MODEL_NAME);
        let out = xml.with_file_name(format!("{stem}.human.xml"));
        if std::fs::read_to_string(&out).ok().as_deref() != Some(human.as_str()) {
            let tmp = xml.with_file_name(format!(".{stem}.human.xml.{}", std::process::id()));
            std::fs::write(&tmp, &human).map_err(|e| SimError::Io {
                path: tmp.clone(),
                source: e,
            })?;
            std::fs::rename(&tmp, &out).map_err(|e| SimError::Io {
                path: out.clone(),
                source: e,
            })?;
        }
        let model = MjModel::from_xml(&out).map_err(|e| SimError::Load {
            path: out.clone(),
            message: e.to_string(),
        })?;
        let lm_path = xml.with_file_name(format!("{stem}.landmarks.json"));
        let lm_text = std::fs::read_to_string(&lm_path).map_err(|e| SimError::Landmarks {
            path: lm_path.clone(),
            message: e.to_string(),
        })?;
        let set: LandmarkSet = serde_json::from_str(&lm_text).map_err(|e| SimError::Landmarks {
            path: lm_path.clone(),
            message: e.to_string(),
        })?;
        let mut sim = Self::from_model(Box::new(model), &set, &lm_path)?;
        let m = sim.model();
        let mesh_id =
            m.name_to_id(MjtObjBase::mjOBJ_MESH, HUMAN_MESH)
                .ok_or(SimError::UnknownName {
                    kind: "mesh",
                    name: HUMAN_MESH.into(),
                })?;
        let vert_adr = m.mesh_vertadr()[mesh_id] as usize;
        let vert_num = m.mesh_vertnum()[mesh_id] as usize;
        let face_adr = m.mesh_faceadr()[mesh_id] as usize;
        let face_num = m.mesh_facenum()[mesh_id] as usize;
        if vert_num != sim.skin_rest.len() || face_num != sim.skin_faces.len() {
            return Err(SimError::ModelMismatch {
                message: format!(
                    "human mesh has {vert_num} vertices / {face_num} faces, the skin {} / {}",
                    sim.skin_rest.len(),
                    sim.skin_faces.len()
                ),
            });
        }
        let faces: Vec<[usize; 3]> = m.mesh_face()[face_adr..face_adr + face_num]
            .iter()
            .map(|f| f.map(|i| i as usize))
            .collect();
        let q = m.mesh_quat()[mesh_id];
        let mouth_geoms = ["mouth_cavity", "teeth_upper", "teeth_lower"]
            .iter()
            .filter_map(|g| m.name_to_id(MjtObjBase::mjOBJ_GEOM, g))
            .map(|id| (id, m.geom_pos()[id]))
            .collect();
        let face_normals = m.mesh_facenormal()[face_adr..face_adr + face_num]
            .iter()
            .map(|f| f.map(|i| i as usize))
            .collect();
        let mut joint_qpos = [0usize; 8];
        for (slot, name) in joint_qpos.iter_mut().zip(HUMAN_JOINTS) {
            let id = m
                .name_to_id(MjtObjBase::mjOBJ_JOINT, name)
                .ok_or(SimError::UnknownName {
                    kind: "joint",
                    name: name.into(),
                })?;
            *slot = m.jnt_qposadr()[id] as usize;
        }
        let human = HumanMesh {
            mouth_geoms,
            face_normals,
            joint_qpos,
            mesh_id,
            vert_adr,
            vert_num,
            faces,
            normal_adr: m.mesh_normaladr()[mesh_id] as usize,
            pos: m.mesh_pos()[mesh_id],
            rot: quat_to_mat(q),
            dirty: true,
        };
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
        if vertices_m.len() != h.vert_num || vertices_m.iter().flatten().any(|x| !x.is_finite()) {
            return Err(SimError::ModelMismatch {
                message: format!(
                    "human face: expected {} finite vertices, got {}",
                    h.vert_num,
                    vertices_m.len()
                ),
            });
        }
        // Vertex normals (area weighted) in the head frame.
        let mut normals = vec![[0.0f64; 3]; h.vert_num];
        for f in &h.faces {
            let [a, b, c] = f.map(|i| vertices_m[i]);
            let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            for &i in f {
                for d in 0..3 {
                    normals[i][d] += n[d];
                }
            }
        }
        // SAFETY: only mesh vertex and normal values and geom positions change (same counts); the
        // renderer re-uploads the mesh before the next frame.
        let m = unsafe { self.data.model_mut() };
        let verts = m.mesh_vert_mut();
        for (i, v) in vertices_m.iter().enumerate() {
            let d = [v[0] - h.pos[0], v[1] - h.pos[1], v[2] - h.pos[2]];
            verts[h.vert_adr + i] = mat_t_vec(&h.rot, d).map(|x| x as f32);
        }
        for (id, nominal) in &h.mouth_geoms {
            m.geom_pos_mut()[*id] = [0, 1, 2].map(|d| nominal[d] + pose.mouth_offset_m[d]);
        }
        let nrm = m.mesh_normal_mut();
        for (f, fnrm) in h.faces.iter().zip(&h.face_normals) {
            for c in 0..3 {
                let n = normals[f[c]];
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-12);
                if let Some(slot) = nrm.get_mut(h.normal_adr + fnrm[c]) {
                    *slot =
                        mat_t_vec(&h.rot, [n[0] / len, n[1] / len, n[2] / len]).map(|x| x as f32);
                }
            }
        }
        // The twin's eye pitch axis is -y; the head model's is +y.
        let values = [
            pose.jaw_rad,
            pose.eye_yaw_rad,
            pose.eye_yaw_rad,
            -pose.eye_pitch_rad,
            -pose.eye_pitch_rad,
            pose.neck_ypr_rad[0],
            pose.neck_ypr_rad[1],
            pose.neck_ypr_rad[2],
        ];
        let qpos = self.data.qpos_mut();
        for (&adr, v) in h.joint_qpos.iter().zip(values) {
            qpos[adr] = v;
        }
        h.dirty = true;
        self.data.forward();
        Ok(())
    }

    /// Applies a look (lights, skin tint, backdrop, camera pose and field of view) relative to the
    /// model's nominal one; [`Appearance::default`] restores it. Takes effect at the next render,
    /// [`FaceSim::camera`] and [`FaceSim::landmarks`] (the kinematics are recomputed here).
    pub fn set_appearance(&mut self, look: &Appearance) -> Result<(), SimError> {
        look.validate()?;
        let n = &self.nominal;
        let cam = self.camera_id;
        // SAFETY: only rendering-side parameters (lights, materials, camera placement) change, with
        // the same array sizes; MuJoCo reads them afresh in every mj_kinematics / mjv_updateScene.
        let m = unsafe { self.data.model_mut() };
        for (i, (dir, diffuse)) in n.light_dir.iter().zip(&n.light_diffuse).enumerate() {
            let d = rotate_yaw_pitch(*dir, look.light_yaw_rad, look.light_pitch_rad);
            m.light_dir_mut()[i] = d;
            m.light_diffuse_mut()[i] =
                [0, 1, 2].map(|k| (diffuse[k] * look.light_intensity * look.light_rgb[k]) as f32);
        }
        if let Some(skin) = n.skin_mat {
            m.mat_rgba_mut()[skin] = [
                look.skin_rgb[0] as f32,
                look.skin_rgb[1] as f32,
                look.skin_rgb[2] as f32,
                1.0,
            ];
        }
        if let (Some(bd), Some(rgb)) = (n.backdrop_mat, look.backdrop_rgb) {
            m.mat_rgba_mut()[bd] = [rgb[0] as f32, rgb[1] as f32, rgb[2] as f32, 1.0];
        } else if let Some(bd) = n.backdrop_mat {
            m.mat_rgba_mut()[bd] = n.backdrop_rgba;
        }
        m.cam_pos_mut()[cam] = [0, 1, 2].map(|k| n.cam_pos[k] + look.camera_offset_m[k]);
        m.cam_quat_mut()[cam] = quat_mul(n.cam_quat, quat_from_rpy(look.camera_rpy_rad));
        m.cam_fovy_mut()[cam] = n.cam_fovy_deg * look.fovy_scale;
        self.data.forward();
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
        self.steps_total += 1;
        self.check_health()
    }

    /// Simulation steps taken since the last reset.
    pub fn steps_total(&self) -> usize {
        self.steps_total
    }

    /// Largest DOF speed.
    pub fn max_speed(&self) -> f64 {
        self.data.qvel().iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    /// Steps until converged (no DOF moves more than [`SettleOptions::disp_tol_m`] in a step) or
    /// out of budget.
    pub fn settle(&mut self, opts: &SettleOptions) -> Result<SettleReport, SimError> {
        let mut prev = std::mem::take(&mut self.qpos_prev);
        prev.clear();
        prev.extend_from_slice(self.data.qpos());
        let mut report = SettleReport {
            settled: false,
            steps: opts.max_steps,
            max_speed: 0.0,
            last_disp_m: f64::INFINITY,
        };
        for k in 1..=opts.max_steps {
            let v = match self.step() {
                Ok(v) => v,
                Err(e) => {
                    self.qpos_prev = prev;
                    return Err(e);
                }
            };
            let mut disp = 0.0f64;
            for (p, &q) in prev.iter_mut().zip(self.data.qpos()) {
                disp = disp.max((q - *p).abs());
                *p = q;
            }
            report.max_speed = v;
            report.last_disp_m = disp;
            if disp < opts.disp_tol_m {
                report.settled = true;
                report.steps = k;
                break;
            }
        }
        self.qpos_prev = prev;
        Ok(report)
    }

    /// Actuator positions reached, in SI (m or rad): MuJoCo's actuator lengths.
    pub fn actuator_positions_si(&self) -> [f64; ACTUATOR_COUNT] {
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
    pub fn skin_vertices(&self) -> Vec<[f64; 3]> {
        let mut out = vec![[0.0; 3]; self.skin_rest.len()];
        let xpos = self.data.xpos();
        let xquat = self.data.xquat();
        for b in &self.bones {
            let r = quat_to_mat(xquat[b.body]);
            let rb = quat_to_mat(b.bind_quat);
            let t = xpos[b.body];
            for &(vi, w) in &b.verts {
                let local = mat_t_vec(
                    &rb,
                    [
                        self.skin_rest[vi][0] - b.bind_pos[0],
                        self.skin_rest[vi][1] - b.bind_pos[1],
                        self.skin_rest[vi][2] - b.bind_pos[2],
                    ],
                );
                let p = mat_vec(&r, local);
                for d in 0..3 {
                    out[vi][d] += w * (t[d] + p[d]);
                }
            }
        }
        out
    }

    /// The robot camera's current intrinsics and pose.
    pub fn camera(&self, width_px: u32, height_px: u32) -> CameraModel {
        let fovy = self.model().cam_fovy()[self.camera_id].to_radians();
        let focal_px = f64::from(height_px) / 2.0 / (fovy / 2.0).tan();
        CameraModel {
            width_px,
            height_px,
            focal_px,
            world_from_camera_pos: self.data.cam_xpos()[self.camera_id],
            world_from_camera_rot: self.data.cam_xmat()[self.camera_id],
        }
    }

    /// Landmarks of the current pose, projected into a `width × height` image of the robot camera.
    pub fn landmarks(&self, width_px: u32, height_px: u32) -> Landmarks {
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
                    let [a, b, c] = face.map(|i| verts[i]);
                    let p = [0, 1, 2]
                        .map(|d| weights[0] * a[d] + weights[1] * b[d] + weights[2] * c[d]);
                    let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                    let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
                    (
                        p,
                        [
                            e1[1] * e2[2] - e1[2] * e2[1],
                            e1[2] * e2[0] - e1[0] * e2[2],
                            e1[0] * e2[1] - e1[1] * e2[0],
                        ],
                    )
                }
                LandmarkSource::Body { body, pos } => {
                    let r = quat_to_mat(xquat[*body]);
                    let o = mat_vec(&r, *pos);
                    let t = xpos[*body];
                    ([t[0] + o[0], t[1] + o[1], t[2] + o[2]], o)
                }
            };
            let (px, seen) = cam.sees(p, normal);
            world_m.push(p);
            pixels.push(px);
            visible.push(seen);
        }
        Landmarks {
            world_m,
            pixels,
            visible,
        }
    }

    /// Renders the robot camera's view; returns RGB and depth in metres (rows top to bottom).
    /// The EGL renderer is made on first use and remade only when the size or depth flag changes.
    pub fn render(&mut self, width: u32, height: u32) -> Result<(RgbImage, Vec<f32>), SimError> {
        self.render_with(width, height, true)
    }

    /// Multisample anti-aliasing of the offscreen buffer (MuJoCo's `offsamples`; 0 = off). On
    /// llvmpipe the multisample resolve dominates the cost of a small frame: at 224×224 a frame
    /// takes about 13-17 ms with the model's 4 samples and about 7 ms with none (`facetwin
    /// generate --antialias`). The renderer is rebuilt on the next render.
    pub fn set_antialias_samples(&mut self, samples: u32) {
        let samples = samples.min(16) as i32;
        if self.data.model_vis().quality.offsamples != samples {
            self.data.model_vis_mut().quality.offsamples = samples;
            self.renderer = None;
        }
    }

    /// Renders RGB only (no depth read back from the GPU: faster).
    pub fn render_rgb(&mut self, width: u32, height: u32) -> Result<RgbImage, SimError> {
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
        let mut r = match self.renderer.take() {
            Some((w, h, d, r)) if w == width && h == height && d == depth => r,
            _ => MjRenderer::builder()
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
        };
        if let Some(h) = self.human.as_mut() {
            // The head-model mesh replaces the robot's skin.
            r.opts_mut().flags[mujoco_rs::mujoco_c::mjtVisFlag::mjVIS_SKIN as usize] = 0;
            if std::mem::take(&mut h.dirty) {
                r.update_mesh_from(self.data.model(), h.mesh_id)
                    .map_err(render_err)?;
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
        self.renderer = Some((width, height, depth, r));
        result
    }
}

/// The head-model mesh of a human-face scene: where its vertices live in the MuJoCo model.
#[derive(Clone, Debug)]
struct HumanMesh {
    mesh_id: usize,
    vert_adr: usize,
    vert_num: usize,
    faces: Vec<[usize; 3]>,
    normal_adr: usize,
    /// MuJoCo re-centres mesh assets: `stored = Rᵀ (v - p)`.
    pos: [f64; 3],
    rot: [f64; 9],
    dirty: bool,
    /// Mouth geoms (cavity, teeth) and their nominal positions in their bodies.
    mouth_geoms: Vec<(usize, [f64; 3])>,
    /// Normal index of each face corner (fixed by the compiler).
    face_normals: Vec<[usize; 3]>,
    /// qpos addresses of the joints [`HumanPose`] sets, in the order of [`HUMAN_JOINTS`].
    joint_qpos: [usize; 8],
}

/// The twin joints a [`HumanPose`] drives.
const HUMAN_JOINTS: [&str; 8] = [
    "jaw",
    "eye_l_yaw",
    "eye_r_yaw",
    "eye_l_pitch",
    "eye_r_pitch",
    "neck_yaw",
    "neck_pitch",
    "neck_roll",
];

/// The MJCF of a human-face scene: the twin's scene (room, camera, lights, eyes, teeth) with a
/// mesh of the skin's topology in the skull, which [`FaceSim::set_human_face`] reshapes.
pub fn human_scene_xml(twin_xml: &str) -> Result<String, SimError> {
    let bad = |m: &str| SimError::ModelMismatch {
        message: format!("human scene: {m}"),
    };
    let skin_start = twin_xml
        .find("<skin name=")
        .ok_or_else(|| bad("no <skin> in the twin model"))?;
    let attr = |name: &str| -> Result<&str, SimError> {
        let key = format!("{name}=\"");
        let a = twin_xml[skin_start..]
            .find(&key)
            .ok_or_else(|| bad(&format!("skin has no {name}")))?
            + skin_start
            + key.len();
        let b = twin_xml[a..]
            .find('"')
            .ok_or_else(|| bad("unterminated attribute"))?
            + a;
        Ok(&twin_xml[a..b])
    };
    let mesh = format!(
        "    <mesh name=\"{HUMAN_MESH}\" inertia=\"shell\" vertex=\"{}\" texcoord=\"{}\" face=\"{}\"/>\n",
        attr("vertex")?,
        attr("texcoord")?,
        attr("face")?
    );
    let asset_end = twin_xml
        .find("  </asset>")
        .ok_or_else(|| bad("no </asset>"))?;
    let skull = "<body name=\"skull\" pos=\"0 0 0\">";
    let skull_at = twin_xml.find(skull).ok_or_else(|| bad("no skull body"))? + skull.len();
    let geom = format!(
        "\n      <geom name=\"{HUMAN_MESH}\" type=\"mesh\" mesh=\"{HUMAN_MESH}\" material=\"skin\" contype=\"0\" conaffinity=\"0\" mass=\"0.001\"/>"
    );
    let mut out = String::with_capacity(twin_xml.len() + mesh.len() + geom.len());
    out.push_str(&twin_xml[..asset_end]);
    out.push_str(&mesh);
    out.push_str(&twin_xml[asset_end..skull_at]);
    out.push_str(&geom);
    out.push_str(&twin_xml[skull_at..]);
    Ok(out)
}

/// Name of the head-model mesh in a human-face scene.
pub const HUMAN_MESH: &str = "human_face";

/// Pose of a human face in its scene (radians). The head turns through the twin's neck joints
/// (which carry the camera room: the skull is fixed in the world), so the eyes and teeth follow.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HumanPose {
    pub jaw_rad: f64,
    pub eye_yaw_rad: f64,
    pub eye_pitch_rad: f64,
    /// Neck yaw, pitch, roll of the twin (the head relative to the camera).
    pub neck_ypr_rad: [f64; 3],
    /// Where the morphology moved the mouth (m, head frame): the twin's rigid mouth cavity and
    /// teeth are moved by this much so they stay behind the lips of another face shape.
    pub mouth_offset_m: [f64; 3],
}

/// How the scene looks, relative to the model's nominal look: what domain randomisation varies.
/// The default is the nominal look.
#[derive(Clone, Debug, PartialEq)]
pub struct Appearance {
    /// Rotation of every light's direction about the world z axis (yaw) and the camera-right axis (pitch).
    pub light_yaw_rad: f64,
    pub light_pitch_rad: f64,
    /// Scale of the lights' diffuse intensity, and their colour (per channel, 1 = nominal).
    pub light_intensity: f64,
    pub light_rgb: [f64; 3],
    /// Skin albedo multiplier on the skin texture (per channel, 1 = nominal).
    pub skin_rgb: [f64; 3],
    /// Backdrop colour (`None` = nominal).
    pub backdrop_rgb: Option<[f64; 3]>,
    /// Camera pose jitter in its mounting frame: offset (m) and roll/pitch/yaw (rad).
    pub camera_offset_m: [f64; 3],
    pub camera_rpy_rad: [f64; 3],
    /// Scale of the vertical field of view (intrinsics jitter).
    pub fovy_scale: f64,
}

impl Default for Appearance {
    fn default() -> Self {
        Self {
            light_yaw_rad: 0.0,
            light_pitch_rad: 0.0,
            light_intensity: 1.0,
            light_rgb: [1.0; 3],
            skin_rgb: [1.0; 3],
            backdrop_rgb: None,
            camera_offset_m: [0.0; 3],
            camera_rpy_rad: [0.0; 3],
            fovy_scale: 1.0,
        }
    }
}

impl Appearance {
    fn validate(&self) -> Result<(), SimError> {
        let mut all = vec![
            self.light_yaw_rad,
            self.light_pitch_rad,
            self.light_intensity,
            self.fovy_scale,
        ];
        all.extend(self.light_rgb);
        all.extend(self.skin_rgb);
        all.extend(self.backdrop_rgb.unwrap_or([0.0; 3]));
        all.extend(self.camera_offset_m);
        all.extend(self.camera_rpy_rad);
        if all.iter().any(|x| !x.is_finite())
            || self.light_intensity < 0.0
            || !(0.2..=5.0).contains(&self.fovy_scale)
        {
            return Err(SimError::BadAppearance {
                message: format!("{self:?}"),
            });
        }
        Ok(())
    }
}

/// The model's look as loaded, that [`Appearance`] is relative to.
#[derive(Clone, Debug)]
struct NominalLook {
    light_dir: Vec<[f64; 3]>,
    light_diffuse: Vec<[f64; 3]>,
    skin_mat: Option<usize>,
    backdrop_mat: Option<usize>,
    backdrop_rgba: [f32; 4],
    cam_pos: [f64; 3],
    cam_quat: [f64; 4],
    cam_fovy_deg: f64,
}

impl NominalLook {
    fn read(model: &MjModel, cam: usize) -> Self {
        let skin_mat = model.name_to_id(MjtObjBase::mjOBJ_MATERIAL, "skin");
        let backdrop_mat = model.name_to_id(MjtObjBase::mjOBJ_MATERIAL, "backdrop");
        Self {
            light_dir: model.light_dir().to_vec(),
            light_diffuse: model
                .light_diffuse()
                .iter()
                .map(|d| d.map(f64::from))
                .collect(),
            skin_mat,
            backdrop_mat,
            backdrop_rgba: backdrop_mat.map_or([0.0; 4], |b| model.mat_rgba()[b]),
            cam_pos: model.cam_pos()[cam],
            cam_quat: model.cam_quat()[cam],
            cam_fovy_deg: model.cam_fovy()[cam],
        }
    }
}

fn rotate_yaw_pitch(d: [f64; 3], yaw: f64, pitch: f64) -> [f64; 3] {
    let (sy, cy) = yaw.sin_cos();
    let v = [cy * d[0] - sy * d[1], sy * d[0] + cy * d[1], d[2]];
    // Pitch about the world y axis (the camera looks along -x at the face).
    let (sp, cp) = pitch.sin_cos();
    [cp * v[0] + sp * v[2], v[1], -sp * v[0] + cp * v[2]]
}

/// Quaternion (w, x, y, z) from roll (x), pitch (y), yaw (z), applied in that order.
fn quat_from_rpy(rpy: [f64; 3]) -> [f64; 4] {
    let [r, p, y] = rpy.map(|a| a * 0.5);
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sy, cy) = y.sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Encodes an RGB image as PNG bytes.
pub fn encode_png(img: &RgbImage) -> Result<Vec<u8>, SimError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, img.width, img.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let err = |e: png::EncodingError| SimError::Render {
            message: e.to_string(),
        };
        let mut w = enc.write_header().map_err(err)?;
        w.write_image_data(&img.data).map_err(err)?;
    }
    Ok(out)
}
