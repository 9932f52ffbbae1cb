//! Human-face scenes: the twin's scene (room, camera, lights, eyes, teeth) with a mesh of the
//! skin's topology in place of the skin, reshaped to any face (the head model's), so that human
//! and robot images come from one renderer and one camera model.
//!
//! This module knows the MJCF rewrite ([`human_scene_xml`]) and where the mesh lives in a loaded
//! model ([`HumanMesh`]); the simulation that owns the model calls it (`FaceSim::load_human_scene`,
//! `FaceSim::set_human_face`).

use std::path::{Path, PathBuf};

use facetwin_mjcf::emit::MODEL_NAME;
use mujoco_rs::prelude::*;
use nalgebra::{Quaternion, Rotation3, UnitQuaternion, Vector3};

use crate::error::SimError;

/// Name of the head-model mesh in a human-face scene.
pub const HUMAN_MESH: &str = "human_face";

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
    /// Where the morphology moved each eye's fissure (m, head frame; the face's left eye, then
    /// its right): the twin's eyeballs are moved by this much so they stay in the sockets of
    /// another face shape instead of being covered by its lids and cheeks.
    pub eye_offsets_m: [[f64; 3]; 2],
}

/// The MJCF of a human-face scene: the twin's scene (room, camera, lights, eyes, teeth) with a
/// mesh of the skin's topology in the skull, which `FaceSim::set_human_face` reshapes.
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

/// Writes the human-face scene of the twin model `xml` beside it as `<stem>.human.xml` (same
/// folder, so the texture and landmark files are shared; rewritten only when it changed, through
/// a temporary file) and returns its path.
pub(crate) fn write_human_scene(xml: &Path) -> Result<PathBuf, SimError> {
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
    Ok(out)
}

/// The head-model mesh of a human-face scene: where its vertices live in the MuJoCo model.
#[derive(Clone, Debug)]
pub(crate) struct HumanMesh {
    pub(crate) mesh_id: usize,
    vert_adr: usize,
    vert_num: usize,
    faces: Vec<[usize; 3]>,
    normal_adr: usize,
    /// MuJoCo re-centres mesh assets: `stored = Rᵀ (v - p)`.
    pos: Vector3<f64>,
    rot: Rotation3<f64>,
    /// Counts the mesh's changes: a renderer that uploaded an older generation uploads again
    /// before its next frame.
    pub(crate) generation: u64,
    /// Mouth geoms (cavity, teeth) and their nominal positions in their bodies.
    mouth_geoms: Vec<(usize, [f64; 3])>,
    /// The eye bodies (left, right) and their nominal positions in the skull.
    eye_bodies: Vec<(usize, [f64; 3])>,
    /// Normal index of each face corner (fixed by the compiler).
    face_normals: Vec<[usize; 3]>,
    /// qpos addresses of the joints [`HumanPose`] sets, in the order of [`HUMAN_JOINTS`].
    joint_qpos: [usize; 8],
}

impl HumanMesh {
    /// Finds the head-model mesh of a loaded human-face scene; it must have the skin's vertex and
    /// face counts.
    pub(crate) fn read(
        m: &MjModel,
        skin_vertex_count: usize,
        skin_face_count: usize,
    ) -> Result<Self, SimError> {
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
        if vert_num != skin_vertex_count || face_num != skin_face_count {
            return Err(SimError::ModelMismatch {
                message: format!(
                    "human mesh has {vert_num} vertices / {face_num} faces, the skin {skin_vertex_count} / {skin_face_count}"
                ),
            });
        }
        let faces: Vec<[usize; 3]> = m.mesh_face()[face_adr..face_adr + face_num]
            .iter()
            .map(|f| f.map(|i| i as usize))
            .collect();
        let [w, x, y, z] = m.mesh_quat()[mesh_id];
        let mouth_geoms = ["mouth_cavity", "teeth_upper", "teeth_lower"]
            .iter()
            .filter_map(|g| m.name_to_id(MjtObjBase::mjOBJ_GEOM, g))
            .map(|id| (id, m.geom_pos()[id]))
            .collect();
        let eye_bodies = ["eye_l", "eye_r"]
            .iter()
            .filter_map(|b| m.name_to_id(MjtObjBase::mjOBJ_BODY, b))
            .map(|id| (id, m.body_pos()[id]))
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
        Ok(HumanMesh {
            mouth_geoms,
            eye_bodies,
            face_normals,
            joint_qpos,
            mesh_id,
            vert_adr,
            vert_num,
            faces,
            normal_adr: m.mesh_normaladr()[mesh_id] as usize,
            pos: Vector3::from(m.mesh_pos()[mesh_id]),
            // MuJoCo's mesh_quat is unit (it comes from the compiler's principal axes).
            rot: UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z)).to_rotation_matrix(),
            generation: 1,
        })
    }

    /// Refuses vertices that are not one finite point per mesh vertex.
    pub(crate) fn check_vertices(&self, vertices_m: &[[f64; 3]]) -> Result<(), SimError> {
        if vertices_m.len() != self.vert_num || vertices_m.iter().flatten().any(|x| !x.is_finite())
        {
            return Err(SimError::ModelMismatch {
                message: format!(
                    "human face: expected {} finite vertices, got {}",
                    self.vert_num,
                    vertices_m.len()
                ),
            });
        }
        Ok(())
    }

    /// Writes checked vertices ([`HumanMesh::check_vertices`], head = world frame) and their
    /// area-weighted vertex normals into the mesh of `model`, and moves the mouth geoms and the
    /// eyeballs by the pose's offsets. Marks the mesh for re-upload.
    pub(crate) fn write_mesh(
        &mut self,
        model: &mut MjModel,
        vertices_m: &[[f64; 3]],
        pose: &HumanPose,
    ) {
        // Vertex normals (area weighted) in the head frame.
        let mut normals = vec![Vector3::<f64>::zeros(); self.vert_num];
        for f in &self.faces {
            let [a, b, c] = f.map(|i| Vector3::from(vertices_m[i]));
            let n = (b - a).cross(&(c - a));
            for &i in f {
                normals[i] += n;
            }
        }
        let verts = model.mesh_vert_mut();
        for (i, v) in vertices_m.iter().enumerate() {
            let stored = self
                .rot
                .inverse_transform_vector(&(Vector3::from(*v) - self.pos));
            verts[self.vert_adr + i] = [stored.x as f32, stored.y as f32, stored.z as f32];
        }
        for (id, nominal) in &self.mouth_geoms {
            model.geom_pos_mut()[*id] = [0, 1, 2].map(|d| nominal[d] + pose.mouth_offset_m[d]);
        }
        for ((id, nominal), offset) in self.eye_bodies.iter().zip(&pose.eye_offsets_m) {
            model.body_pos_mut()[*id] = [0, 1, 2].map(|d| nominal[d] + offset[d]);
        }
        let nrm = model.mesh_normal_mut();
        for (f, fnrm) in self.faces.iter().zip(&self.face_normals) {
            for c in 0..3 {
                let n = normals[f[c]];
                let len = n.norm().max(1e-12);
                if let Some(slot) = nrm.get_mut(self.normal_adr + fnrm[c]) {
                    let stored = self.rot.inverse_transform_vector(&(n / len));
                    *slot = [stored.x as f32, stored.y as f32, stored.z as f32];
                }
            }
        }
        self.generation += 1;
    }

    /// The qpos address and value of each joint the pose sets.
    pub(crate) fn joint_values(&self, pose: &HumanPose) -> [(usize, f64); 8] {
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
        let mut out = [(0, 0.0); 8];
        for (slot, (&adr, v)) in out.iter_mut().zip(self.joint_qpos.iter().zip(values)) {
            *slot = (adr, v);
        }
        out
    }
}
