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
//! - **Rebuilt per call, binned by direction.** The skin deforms with every pose, so the
//!   occluder is built afresh from the current vertices in each `FaceSim::landmarks` call (4424
//!   triangles, 70 rays). Every ray starts at the camera centre, so a triangle can only be hit by
//!   a ray whose direction falls inside the triangle's central projection: the triangles are
//!   binned by their projected bounds on a small grid over the landmarks' directions, and each
//!   ray is tested exactly (parry3d's [`Triangle`] ray-cast) against its bin only. A general
//!   BVH ([`parry3d::shape::TriMesh`], what this used before) gives the same answers but spent
//!   most of its time building the tree, 7 % of `facetwin generate`'s CPU time (`perf`); the
//!   unit tests below check the bins against testing every triangle.
//! - **Two-sided triangles.** parry's triangle ray-cast hits either side, so the inside of a fold
//!   (the skin seen through the lip slit or the eye opening) hides what lies behind it too.
//! - **What is cast against: the skin only.** The eyes, eyelids, teeth, mouth cavity, cranium and
//!   room are not part of the mesh. The pupils (landmarks 68, 69) sit on the eye bodies behind
//!   the skin's eye openings: their rays pass through the openings, so the skin rim hides a pupil
//!   only when the head turns far enough that the rim really is in the way. Eyelid geoms are not
//!   in the cast: a closing lid does not hide a pupil here (nor did the facing test).
//! - **Precision.** parry3d works in `f32`; at the camera's ~0.5 m the rounding is below a
//!   micrometre, far under the self-hit margin [`SELF_HIT_MARGIN_M`].

use facetwin_mjcf::vec3::{add, cross, dot, sub, unit};
use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::Triangle;

/// How much nearer than the landmark a hit must be to hide it (m). A skin landmark lies *on* the
/// mesh (a barycentric point of one of its triangles), so the ray always meets the landmark's own
/// triangle at the landmark's distance (up to `f32` rounding, ~0.1 µm), and, near a silhouette,
/// may graze the neighbouring triangles of the same surface within a fraction of a millimetre.
/// Those hits must not count. 0.5 mm is far above that and far below any feature that really
/// occludes (the nose stands ~20 mm proud of the cheeks).
pub(crate) const SELF_HIT_MARGIN_M: f64 = 5e-4;

/// A triangle closer to the eye plane than this (m, along the view axis) is not projected: it is
/// tested against every ray instead (none of the twin's does; the camera is ~0.5 m away).
const MIN_DEPTH_M: f64 = 1e-6;

/// Padding of a triangle's projected bounds (tangent of the angle from the view axis, so about
/// 5 µm at the camera's 0.5 m): far above the `f32` rounding of parry's exact test (~0.1 µm),
/// so the bins can only keep triangles the test then rejects, never drop one it would hit.
const BOUNDS_PAD: f64 = 1e-5;

/// Bins per axis of the grid over the focus points' projections, at most.
const MAX_BINS: usize = 64;

/// The skin's render mesh in the world frame, binned by direction from one eye point, ready for
/// occlusion queries from that eye.
pub(crate) struct SkinOccluder {
    eye_m: [f64; 3],
    triangles: Vec<Triangle>,
    /// Rows: the view frame's x, y and z (the view axis) in the world frame.
    view_from_world: [[f64; 3]; 3],
    grid: Option<Grid>,
    /// Triangles too near the eye plane to project; tested against every ray.
    unbinned: Vec<u32>,
}

/// A uniform grid over projected view coordinates (`x/z`, `y/z`), in CSR form.
struct Grid {
    min: [f64; 2],
    bins_per_unit: [f64; 2],
    bins: [usize; 2],
    /// `start[b]..start[b + 1]` indexes `items` for bin `b` (row-major, x fastest).
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    /// The bin range `[lo, hi]` per axis that a projected box covers, or `None` when it misses the
    /// grid.
    fn span(&self, lo: [f64; 2], hi: [f64; 2]) -> Option<[[usize; 2]; 2]> {
        let mut out = [[0usize; 2]; 2];
        for k in 0..2 {
            let a = (lo[k] - self.min[k]) * self.bins_per_unit[k];
            let b = (hi[k] - self.min[k]) * self.bins_per_unit[k];
            let n = self.bins[k] as f64;
            if !(b >= 0.0 && a < n) {
                return None;
            }
            out[k] = [a.max(0.0) as usize, (b as usize).min(self.bins[k] - 1)];
        }
        Some(out)
    }

    fn bin_of(&self, p: [f64; 2]) -> Option<usize> {
        let [[x, _], [y, _]] = self.span(p, p)?;
        Some(y * self.bins[0] + x)
    }
}

/// The ray from `eye_m` toward `point_m` in parry's `f32`, and how far along it a hit hides the
/// point ([`SELF_HIT_MARGIN_M`] short of it); `None` when the point is (almost) at the eye or not
/// finite, so that nothing can lie in between.
fn ray_to(eye_m: [f64; 3], point_m: [f64; 3]) -> Option<(Ray, f32)> {
    let d = sub(point_m, eye_m);
    let dist_m = dot(d, d).sqrt();
    let max_toi_m = dist_m - SELF_HIT_MARGIN_M;
    if max_toi_m.is_nan() || max_toi_m <= 0.0 {
        return None;
    }
    let ray = Ray::new(
        to_f32(eye_m),
        Vector::new(
            (d[0] / dist_m) as f32,
            (d[1] / dist_m) as f32,
            (d[2] / dist_m) as f32,
        ),
    );
    Some((ray, max_toi_m as f32))
}

/// The bounds of projected points, each widened by [`BOUNDS_PAD`].
fn padded_bounds(points: &[[f64; 2]]) -> ([f64; 2], [f64; 2]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k] - BOUNDS_PAD);
            hi[k] = hi[k].max(p[k] + BOUNDS_PAD);
        }
    }
    (lo, hi)
}

fn to_f32(v: [f64; 3]) -> Vector {
    Vector::new(v[0] as f32, v[1] as f32, v[2] as f32)
}

impl SkinOccluder {
    /// Builds the occluder for rays from `eye_m` (the camera centre) through world-frame
    /// vertices (m) and triangles. The bins cover the directions of `focus_m`, the points that
    /// will be asked about; any other point is still answered, by testing every triangle.
    pub(crate) fn new(
        eye_m: [f64; 3],
        vertices_m: &[[f64; 3]],
        faces: &[[usize; 3]],
        focus_m: &[[f64; 3]],
    ) -> Self {
        let faces: Vec<[usize; 3]> = faces
            .iter()
            .filter(|f| f.iter().all(|&i| i < vertices_m.len()))
            .copied()
            .collect();
        let triangles: Vec<Triangle> = faces
            .iter()
            .map(|f| {
                Triangle::new(
                    to_f32(vertices_m[f[0]]),
                    to_f32(vertices_m[f[1]]),
                    to_f32(vertices_m[f[2]]),
                )
            })
            .collect();
        let mut me = SkinOccluder {
            eye_m,
            view_from_world: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            grid: None,
            unbinned: Vec::new(),
            triangles,
        };
        // The view axis: the mean direction to the focus points.
        let mut axis = [0.0; 3];
        for p in focus_m {
            if let Some(u) = unit(sub(*p, eye_m)) {
                axis = add(axis, u);
            }
        }
        let Some(z) = unit(axis) else {
            return me;
        };
        let helper = if z[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let Some(x) = unit(cross(helper, z)) else {
            return me;
        };
        me.view_from_world = [x, cross(z, x), z];
        let focus: Vec<[f64; 2]> = focus_m.iter().filter_map(|p| me.project(*p)).collect();
        if focus.is_empty() {
            return me;
        }
        let (lo, hi) = padded_bounds(&focus);
        let per_axis = ((focus.len() as f64).sqrt().ceil() as usize * 2).clamp(1, MAX_BINS);
        let mut grid = Grid {
            min: lo,
            bins_per_unit: [0, 1].map(|k| per_axis as f64 / (hi[k] - lo[k])),
            bins: [per_axis; 2],
            start: vec![0; per_axis * per_axis + 1],
            items: Vec::new(),
        };
        // Projected bounds of each triangle, then a counting pass and a filling pass.
        let mut spans = Vec::with_capacity(faces.len());
        for (t, f) in faces.iter().enumerate() {
            let [Some(a), Some(b), Some(c)] = f.map(|i| me.project(vertices_m[i])) else {
                me.unbinned.push(t as u32);
                continue;
            };
            let (tlo, thi) = padded_bounds(&[a, b, c]);
            if let Some(s) = grid.span(tlo, thi) {
                for by in s[1][0]..=s[1][1] {
                    for bx in s[0][0]..=s[0][1] {
                        grid.start[by * per_axis + bx + 1] += 1;
                    }
                }
                spans.push((t as u32, s));
            }
        }
        for b in 0..per_axis * per_axis {
            grid.start[b + 1] += grid.start[b];
        }
        let mut fill = grid.start.clone();
        grid.items = vec![0; grid.start[per_axis * per_axis] as usize];
        for (t, s) in spans {
            for by in s[1][0]..=s[1][1] {
                for bx in s[0][0]..=s[0][1] {
                    let b = by * per_axis + bx;
                    grid.items[fill[b] as usize] = t;
                    fill[b] += 1;
                }
            }
        }
        me.grid = Some(grid);
        me
    }

    /// View coordinates `(x/z, y/z)` of a world point, `None` at or behind the eye plane.
    fn project(&self, p_m: [f64; 3]) -> Option<[f64; 2]> {
        let d = sub(p_m, self.eye_m);
        let [x, y, z] = self.view_from_world.map(|row| dot(row, d));
        (z > MIN_DEPTH_M).then(|| [x / z, y / z])
    }

    /// True when the skin crosses the segment from the eye to `point_m` more than
    /// [`SELF_HIT_MARGIN_M`] before the point.
    pub(crate) fn hides(&self, point_m: [f64; 3]) -> bool {
        let Some((ray, max_toi)) = ray_to(self.eye_m, point_m) else {
            return false;
        };
        let hit = |t: &u32| self.triangles[*t as usize].intersects_local_ray(&ray, max_toi);
        let bin = self
            .grid
            .as_ref()
            .and_then(|g| Some((g, g.bin_of(self.project(point_m)?)?)));
        match bin {
            Some((g, b)) => {
                let items = &g.items[g.start[b] as usize..g.start[b + 1] as usize];
                items.iter().any(hit) || self.unbinned.iter().any(hit)
            }
            // Outside the bins: every triangle.
            None => self
                .triangles
                .iter()
                .any(|t| t.intersects_local_ray(&ray, max_toi)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (no dev-dependency needed).
    struct Lcg(u64);
    impl Lcg {
        fn unit(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// What every triangle says, without bins: the reference the bins must reproduce.
    fn hides_by_every_triangle(
        eye: [f64; 3],
        v: &[[f64; 3]],
        f: &[[usize; 3]],
        p: [f64; 3],
    ) -> bool {
        let Some((ray, max_toi)) = ray_to(eye, p) else {
            return false;
        };
        f.iter().any(|t| {
            Triangle::new(to_f32(v[t[0]]), to_f32(v[t[1]]), to_f32(v[t[2]]))
                .intersects_local_ray(&ray, max_toi)
        })
    }

    /// A bumpy sheet (a face-sized height field) 0.4-0.6 m in front of the eye, plus a few
    /// triangles straddling and behind the eye plane.
    fn scene(rng: &mut Lcg) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
        let n = 24;
        let mut v = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let x = -0.1 + 0.2 * i as f64 / (n - 1) as f64;
                let y = -0.1 + 0.2 * j as f64 / (n - 1) as f64;
                let bump = 0.03 * (9.0 * x).sin() * (7.0 * y).cos() + 0.02 * rng.unit();
                v.push([x, y, 0.5 - bump]);
            }
        }
        let mut f = Vec::new();
        for i in 0..n - 1 {
            for j in 0..n - 1 {
                let a = i * n + j;
                f.push([a, a + 1, a + n]);
                f.push([a + 1, a + n + 1, a + n]);
            }
        }
        for _ in 0..6 {
            let base = v.len();
            for _ in 0..3 {
                v.push([
                    0.4 * rng.unit() - 0.2,
                    0.4 * rng.unit() - 0.2,
                    0.2 * rng.unit() - 0.1,
                ]);
            }
            f.push([base, base + 1, base + 2]);
        }
        (v, f)
    }

    #[test]
    fn binned_occluder_agrees_with_testing_every_triangle() {
        let mut rng = Lcg(7);
        let mut hidden = 0;
        let mut asked = 0;
        for _ in 0..20 {
            let (v, f) = scene(&mut rng);
            let eye = [0.05 * rng.unit(), 0.05 * rng.unit(), 0.0];
            // Points on the sheet (some hidden by its bumps), behind it, and off to the side.
            let mut points: Vec<[f64; 3]> = (0..60)
                .map(|k| {
                    let t = &f[(rng.unit() * (f.len() - 6) as f64) as usize];
                    let w = [rng.unit(), rng.unit()];
                    let (a, b) = if w[0] + w[1] > 1.0 {
                        (1.0 - w[0], 1.0 - w[1])
                    } else {
                        (w[0], w[1])
                    };
                    let p = [0, 1, 2].map(|c| {
                        v[t[0]][c] + a * (v[t[1]][c] - v[t[0]][c]) + b * (v[t[2]][c] - v[t[0]][c])
                    });
                    if k % 3 == 0 {
                        [p[0], p[1], p[2] + 0.05]
                    } else {
                        p
                    }
                })
                .collect();
            let focus = points.clone();
            points.push([0.5, 0.5, 0.5]);
            points.push([0.0, 0.0, -0.3]);
            points.push(eye);
            let occ = SkinOccluder::new(eye, &v, &f, &focus);
            for p in points {
                let want = hides_by_every_triangle(eye, &v, &f, p);
                assert_eq!(occ.hides(p), want, "eye {eye:?} point {p:?}");
                hidden += want as usize;
                asked += 1;
            }
        }
        // The scene must exercise both answers, or the comparison proves nothing.
        assert!(
            hidden > asked / 10 && hidden < asked * 9 / 10,
            "{hidden} of {asked} hidden"
        );
    }

    #[test]
    fn occluder_without_focus_or_triangles_still_answers() {
        let mut rng = Lcg(3);
        let (v, f) = scene(&mut rng);
        let eye = [0.0, 0.0, 0.0];
        let behind = [0.0, 0.0, 0.8];
        assert!(SkinOccluder::new(eye, &v, &f, &[]).hides(behind));
        assert!(!SkinOccluder::new(eye, &v, &[], &[behind]).hides(behind));
    }
}
