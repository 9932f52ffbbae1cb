//! Occlusion of landmarks by the skin: does any part of the face lie between the robot camera and
//! a landmark?
//!
//! ## Design
//! [`crate::CameraModel::sees`] decides whether a landmark's surface faces the camera and lies
//! inside the image; that misses a point on a surface that faces the camera but sits behind the
//! nose or a brow (the far eye's outer corner and pupil of a head turned by 1 rad). [`SkinOccluder`]
//! adds the missing test: a ray from the camera centre toward the landmark, cast against the
//! skin's *render* mesh (`FaceSim::skin_vertices` + `FaceSim::skin_faces`, world frame: what
//! the camera images), hides the landmark when it hits the skin before reaching it.
//!
//! - **Geometry, not the depth buffer.** Landmarks are computed without rendering (a dataset
//!   sample may skip the image, and the depth buffer is at pixel resolution and antialiasing
//!   dependent); a ray-cast is deterministic, exact at sub-pixel level and needs no EGL.
//! - **Rebuilt per call.** The skin deforms with every pose, so the triangle mesh and its BVH
//!   ([`parry3d::shape::TriMesh`]) are built afresh from the current vertices in each
//!   `FaceSim::landmarks` call (4424 triangles, 70 rays). Measured: about 2.1 ms per call in
//!   release on the dev machine (`landmarks()` 2.18 ms against 0.05 ms for the skinning alone;
//!   `ray_cast_visibility_costs_little_per_landmarks_call` in `sim/tests/visibility.rs`): small
//!   next to a settle, and paid once per dataset sample.
//! - **Two-sided triangles.** parry's triangle ray-cast hits either side, so the inside of a fold
//!   (the skin seen through the lip slit or the eye opening) hides what lies behind it too.
//! - **What is cast against: the skin only.** The eyes, eyelids, teeth, mouth cavity, cranium and
//!   room are not part of the mesh. The pupils (landmarks 68, 69) sit on the eye bodies behind
//!   the skin's eye openings: their rays pass through the openings, so the skin rim hides a pupil
//!   only when the head turns far enough that the rim really is in the way. Eyelid geoms are not
//!   in the cast: a closing lid does not hide a pupil here (nor did the facing test).
//! - **Precision.** parry3d works in `f32`; at the camera's ~0.5 m the rounding is below a
//!   micrometre, far under the self-hit margin [`SELF_HIT_MARGIN_M`].

use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;

/// How much nearer than the landmark a hit must be to hide it (m). A skin landmark lies *on* the
/// mesh (a barycentric point of one of its triangles), so the ray always meets the landmark's own
/// triangle at the landmark's distance (up to `f32` rounding, ~0.1 µm), and, near a silhouette,
/// may graze the neighbouring triangles of the same surface within a fraction of a millimetre.
/// Those hits must not count. 0.5 mm is far above that and far below any feature that really
/// occludes (the nose stands ~20 mm proud of the cheeks).
pub(crate) const SELF_HIT_MARGIN_M: f64 = 5e-4;

/// The skin's render mesh in the world frame with its BVH, ready for occlusion queries.
pub(crate) struct SkinOccluder {
    /// `None` for a mesh without triangles (nothing can hide anything).
    mesh: Option<TriMesh>,
}

impl SkinOccluder {
    /// Builds the mesh and its BVH from world-frame vertices (m) and triangles.
    pub(crate) fn new(vertices_m: &[[f64; 3]], faces: &[[usize; 3]]) -> Self {
        let vertices: Vec<Vector> = vertices_m
            .iter()
            .map(|v| Vector::new(v[0] as f32, v[1] as f32, v[2] as f32))
            .collect();
        let indices: Option<Vec<[u32; 3]>> = faces
            .iter()
            .map(|f| {
                Some([
                    u32::try_from(f[0]).ok()?,
                    u32::try_from(f[1]).ok()?,
                    u32::try_from(f[2]).ok()?,
                ])
            })
            .collect();
        // Fails only for an empty index buffer (no topology flags are asked for).
        let mesh = indices.and_then(|ix| TriMesh::new(vertices, ix).ok());
        Self { mesh }
    }

    /// True when the skin crosses the segment from `eye_m` (the camera centre) to `point_m` more
    /// than [`SELF_HIT_MARGIN_M`] before the point.
    pub(crate) fn hides(&self, eye_m: [f64; 3], point_m: [f64; 3]) -> bool {
        let Some(mesh) = &self.mesh else {
            return false;
        };
        let d = [0, 1, 2].map(|k| point_m[k] - eye_m[k]);
        let dist_m = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let max_toi_m = dist_m - SELF_HIT_MARGIN_M;
        if max_toi_m.is_nan() || max_toi_m <= 0.0 {
            // The point is (almost) at the camera centre (or not finite): nothing lies in between.
            return false;
        }
        let ray = Ray::new(
            Vector::new(eye_m[0] as f32, eye_m[1] as f32, eye_m[2] as f32),
            Vector::new(
                (d[0] / dist_m) as f32,
                (d[1] / dist_m) as f32,
                (d[2] / dist_m) as f32,
            ),
        );
        mesh.intersects_local_ray(&ray, max_toi_m as f32)
    }
}
