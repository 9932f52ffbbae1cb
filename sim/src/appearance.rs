//! How the scene looks: lights, skin tint, backdrop, and the robot camera's mounting pose and
//! field of view, relative to the look the model was loaded with (domain randomisation).
//!
//! [`NominalLook`] remembers the model's own values once; [`NominalLook::apply`] writes a look
//! onto an [`MjModel`] from them, so looks never compound.

use mujoco_rs::prelude::*;
use nalgebra::{Quaternion, Rotation3, UnitQuaternion, Vector3};

use crate::error::SimError;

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
pub(crate) struct NominalLook {
    /// The robot camera's id.
    camera_id: usize,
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
    /// Reads the look of `model` as loaded; `camera_id` is the camera [`Appearance`] moves.
    pub(crate) fn read(model: &MjModel, camera_id: usize) -> Self {
        let skin_mat = model.name_to_id(MjtObjBase::mjOBJ_MATERIAL, "skin");
        let backdrop_mat = model.name_to_id(MjtObjBase::mjOBJ_MATERIAL, "backdrop");
        Self {
            camera_id,
            light_dir: model.light_dir().to_vec(),
            light_diffuse: model
                .light_diffuse()
                .iter()
                .map(|d| d.map(f64::from))
                .collect(),
            skin_mat,
            backdrop_mat,
            backdrop_rgba: backdrop_mat.map_or([0.0; 4], |b| model.mat_rgba()[b]),
            cam_pos: model.cam_pos()[camera_id],
            cam_quat: model.cam_quat()[camera_id],
            cam_fovy_deg: model.cam_fovy()[camera_id],
        }
    }

    /// Validates `look` and writes it onto `model` (lights, materials, camera placement and field
    /// of view; same array sizes). The kinematics must be recomputed afterwards for the camera's
    /// world pose to follow.
    pub(crate) fn apply(&self, look: &Appearance, model: &mut MjModel) -> Result<(), SimError> {
        look.validate()?;
        for (i, (dir, diffuse)) in self.light_dir.iter().zip(&self.light_diffuse).enumerate() {
            let d = rotate_yaw_pitch(*dir, look.light_yaw_rad, look.light_pitch_rad);
            model.light_dir_mut()[i] = d;
            model.light_diffuse_mut()[i] =
                [0, 1, 2].map(|k| (diffuse[k] * look.light_intensity * look.light_rgb[k]) as f32);
        }
        if let Some(skin) = self.skin_mat {
            model.mat_rgba_mut()[skin] = [
                look.skin_rgb[0] as f32,
                look.skin_rgb[1] as f32,
                look.skin_rgb[2] as f32,
                1.0,
            ];
        }
        if let (Some(bd), Some(rgb)) = (self.backdrop_mat, look.backdrop_rgb) {
            model.mat_rgba_mut()[bd] = [rgb[0] as f32, rgb[1] as f32, rgb[2] as f32, 1.0];
        } else if let Some(bd) = self.backdrop_mat {
            model.mat_rgba_mut()[bd] = self.backdrop_rgba;
        }
        let cam = self.camera_id;
        model.cam_pos_mut()[cam] = [0, 1, 2].map(|k| self.cam_pos[k] + look.camera_offset_m[k]);
        // Jitter in the mounting frame: nominal ⊗ rpy (roll about x, then pitch y, then yaw z).
        let [w, x, y, z] = self.cam_quat;
        let [roll, pitch, yaw] = look.camera_rpy_rad;
        let jitter = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        // Plain (not unit) quaternions: the nominal one is used as stored, not renormalised.
        let q = Quaternion::new(w, x, y, z) * jitter.into_inner();
        model.cam_quat_mut()[cam] = [q.w, q.i, q.j, q.k];
        model.cam_fovy_mut()[cam] = self.cam_fovy_deg * look.fovy_scale;
        Ok(())
    }
}

/// Turns a light direction by `yaw` about the world z axis, then by `pitch` about the world y
/// axis (the camera looks along −x at the face, so y is its right axis).
fn rotate_yaw_pitch(d: [f64; 3], yaw: f64, pitch: f64) -> [f64; 3] {
    let yaw_rot = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
    let pitch_rot = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch);
    (pitch_rot * (yaw_rot * Vector3::from(d))).into()
}
