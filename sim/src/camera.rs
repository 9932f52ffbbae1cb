//! The robot camera as a pinhole model: projection of world points to pixels and the facing /
//! in-image part of landmark visibility (occlusion by the skin is the `visibility` module's), and
//! its pose in the OpenCV/Foxglove convention that datasets store ([`CameraPose`]).

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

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
    /// The camera of a vertical field of view `fovy_deg` (MuJoCo's `cam_fovy`) at a world pose
    /// (MuJoCo's `cam_xpos`, `cam_xmat`), for a `width_px × height_px` image.
    pub(crate) fn from_fovy(
        width_px: u32,
        height_px: u32,
        fovy_deg: f64,
        world_from_camera_pos: [f64; 3],
        world_from_camera_rot: [f64; 9],
    ) -> Self {
        let fovy = fovy_deg.to_radians();
        let focal_px = f64::from(height_px) / 2.0 / (fovy / 2.0).tan();
        CameraModel {
            width_px,
            height_px,
            focal_px,
            world_from_camera_pos,
            world_from_camera_rot,
        }
    }

    /// The pose world ← camera in the OpenCV/Foxglove convention (x right, y down, z forward),
    /// from MuJoCo's (x right, y up, looking along −z): `R_cv = R_mj · diag(1, −1, −1)`.
    pub fn world_from_camera_cv(&self) -> CameraPose {
        let mut r = Matrix3::from_row_slice(&self.world_from_camera_rot);
        // Negating the y and z columns is the product with diag(1, -1, -1), exactly.
        r.column_mut(1).neg_mut();
        r.column_mut(2).neg_mut();
        CameraPose {
            translation_m: Vector3::from(self.world_from_camera_pos),
            rotation: unit_quaternion_of(&Rotation3::from_matrix_unchecked(r)),
        }
    }

    /// Projects a world point to pixels; returns the pixel and the depth along the view axis.
    pub fn project(&self, p: [f64; 3]) -> ([f64; 2], f64) {
        let d = Vector3::from(p) - Vector3::from(self.world_from_camera_pos);
        // camera coords = Rᵀ d
        let c = Matrix3::from_row_slice(&self.world_from_camera_rot).tr_mul(&d);
        let depth = -c.z;
        let cx = f64::from(self.width_px) / 2.0;
        let cy = f64::from(self.height_px) / 2.0;
        (
            [
                cx + self.focal_px * c.x / depth,
                cy - self.focal_px * c.y / depth,
            ],
            depth,
        )
    }

    /// Projects a surface point with outward `normal`; it is visible when it lies in front of the
    /// camera, inside the image, and on a surface facing the camera. Nothing here checks whether
    /// another part of the face hides it: [`crate::FaceSim::landmarks`] adds that.
    pub fn sees(&self, p: [f64; 3], normal: [f64; 3]) -> ([f64; 2], bool) {
        let (px, depth) = self.project(p);
        let to_cam = Vector3::from(self.world_from_camera_pos) - Vector3::from(p);
        let facing = Vector3::from(normal).dot(&to_cam) > 0.0;
        let inside = depth > 0.0
            && px[0] >= 0.0
            && px[1] >= 0.0
            && px[0] < f64::from(self.width_px)
            && px[1] < f64::from(self.height_px);
        (px, facing && inside)
    }
}

/// A camera's pose world ← camera: where its centre is and how it is turned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    pub translation_m: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
}

impl CameraPose {
    /// The translation as stored in a dataset (metres).
    pub fn translation_m_array(&self) -> [f64; 3] {
        self.translation_m.into()
    }

    /// The rotation as stored in a dataset: `[x, y, z, w]`.
    pub fn rotation_xyzw(&self) -> [f64; 4] {
        let q = self.rotation.quaternion();
        [q.i, q.j, q.k, q.w]
    }
}

/// The unit quaternion of a rotation matrix: nalgebra's branch on the trace and the largest
/// diagonal entry (robust near 180 degrees), then normalised summing the squares in the order
/// x, y, z, w, so the stored bits do not depend on how a library happens to group the sum.
fn unit_quaternion_of(r: &Rotation3<f64>) -> UnitQuaternion<f64> {
    let q = UnitQuaternion::from_rotation_matrix(r).into_inner();
    let n = (q.i * q.i + q.j * q.j + q.k * q.k + q.w * q.w).sqrt();
    UnitQuaternion::new_unchecked(Quaternion::new(q.w / n, q.i / n, q.j / n, q.k / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(rot: [f64; 9]) -> CameraModel {
        CameraModel::from_fovy(64, 64, 45.0, [0.1, -0.2, 0.3], rot)
    }

    #[test]
    fn quarter_turn_about_z_in_mujoco_axes() {
        // MuJoCo's camera turned 90 degrees about z; the OpenCV frame flips y and z.
        let pose = camera([0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]).world_from_camera_cv();
        let want = Rotation3::from_matrix_unchecked(Matrix3::new(
            0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0,
        ));
        assert!((pose.rotation.to_rotation_matrix().matrix() - want.matrix()).amax() < 1e-12);
        assert_eq!(pose.translation_m_array(), [0.1, -0.2, 0.3]);
        assert!((pose.rotation.quaternion().norm() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn every_branch_gives_the_rotation_back() {
        // Near-identity (trace > 0) and half turns about x, y and z (each diagonal branch).
        for axis in [
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
            Vector3::new(1.0, 2.0, 3.0),
        ] {
            for angle in [0.3, 3.1, -2.9] {
                let want = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
                let q = unit_quaternion_of(&want);
                let err = (q.to_rotation_matrix().matrix() - want.matrix()).amax();
                assert!(err < 1e-12, "{axis:?} {angle}: {err}");
            }
        }
    }
}
