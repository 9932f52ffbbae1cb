//! The robot camera as a pinhole model: projection of world points to pixels and the facing /
//! in-image part of landmark visibility (occlusion by the skin is the `visibility` module's).

use nalgebra::{Matrix3, Vector3};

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
