//! The face surface: a parametric silicone shell, meshed twice.
//!
//! The skin is a graph surface over the frontal plane of the head frame (x forward out of the face,
//! y to the robot's left, z up): a point `(u, v) = (y, z)` of the outline lies at depth
//! `x = depth(u, v)`. The depth is a smooth ellipsoidal base plus features (brow ridge, eye sockets,
//! nose, cheeks, lips, chin). The outline is a super-ellipse narrowed toward the chin, with two
//! elliptical eye openings and a mouth slit (a cut whose two edges are separate vertices).
//!
//! Two meshes are made from the same description, both mirror-symmetric by construction (a grid
//! with a column at `u = 0` and mirrored cell diagonals):
//! - the **physics mesh** (coarse, a few hundred vertices) becomes the MuJoCo flex: its vertices
//!   are the skin's degrees of freedom, so its size sets the simulation cost;
//! - the **render mesh** (fine, thousands of vertices, openings snapped to their curves) becomes a
//!   MuJoCo `<skin>` bound to the flex vertex bodies: every fine vertex follows the coarse triangle
//!   it lies on with fixed barycentric weights. Landmarks are barycentric points on this mesh.
//!
//! This decouples what the camera sees (and the landmark resolution) from the number of DOFs.

use crate::description::FaceShape;

/// Which edge of the mouth slit a vertex belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SlitSide {
    None,
    Upper,
    Lower,
}

impl SlitSide {
    fn sign(self) -> f64 {
        match self {
            SlitSide::None => 0.0,
            SlitSide::Upper => 1.0,
            SlitSide::Lower => -1.0,
        }
    }
}

/// A triangle mesh over the face's parameter plane, lifted to 3D (head frame, metres).
#[derive(Clone, Debug)]
pub struct FaceMesh {
    /// Parameter coordinates `(u, v)` = `(y, z)` of each vertex.
    pub uv: Vec<[f64; 2]>,
    /// Rest positions in the head frame.
    pub pos: Vec<[f64; 3]>,
    /// Slit edge of each vertex.
    pub slit: Vec<SlitSide>,
    /// True where the vertex lies on the outer border (keyed to the skull).
    pub border: Vec<bool>,
    /// Triangles, counter-clockwise seen from the front (+x).
    pub tris: Vec<[usize; 3]>,
}

/// A point on a mesh: triangle index and barycentric weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaryPoint {
    pub tri: usize,
    pub weights: [f64; 3],
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn gauss2(du: f64, dv: f64, su: f64, sv: f64) -> f64 {
    (-(du / su).powi(2) - (dv / sv).powi(2)).exp()
}

impl FaceShape {
    fn centre_v(&self) -> f64 {
        0.5 * (self.top_m + self.chin_m)
    }

    fn half_height(&self) -> f64 {
        0.5 * (self.top_m - self.chin_m)
    }

    /// Implicit outline: < 1 inside the face, 1 on the border.
    pub fn outline_level(&self, u: f64, v: f64) -> f64 {
        let v0 = self.centre_v();
        let b = self.half_height();
        let t = ((v0 - v) / b).max(0.0);
        let hw = self.half_width_m * (1.0 - self.chin_narrowing * t * t);
        let p = 2.6;
        (u.abs() / hw).powf(p) + ((v - v0).abs() / b).powf(p)
    }

    /// Implicit eye opening: < 1 inside the opening of the eye on side `u.signum()`.
    pub fn eye_level(&self, u: f64, v: f64) -> f64 {
        let [cu, cv] = self.eye_centre_m;
        let [au, av] = self.eye_half_axes_m;
        let du = u.abs() - cu;
        let dv = v - cv;
        // Almond shape: a little narrower toward the outer corner.
        let av_eff = av * (1.0 - 0.25 * (du / au).clamp(-1.0, 1.0).max(0.0));
        (du / au).powi(2) + (dv / av_eff).powi(2)
    }

    /// Depth (x, metres, head frame) of the skin surface at `(u, v)`.
    pub fn depth(&self, u: f64, v: f64) -> f64 {
        let s = self;
        let a = u.abs();
        let v0 = s.centre_v();
        let base_r = 1.0
            - 0.85 * (a / (s.half_width_m * 1.2)).powi(2)
            - ((v - v0) / (s.half_height() * 1.35)).powi(2);
        let mut x = s.front_m * base_r.max(0.05).sqrt();
        let [ecu, ecv] = s.eye_centre_m;
        let ev = v - ecv;
        // Brow ridge over both eyes.
        x += s.brow_ridge_m * gauss2(a - ecu * 0.8, ev - 0.017, 0.03, 0.008);
        // Eye sockets.
        x -= s.eye_socket_m * gauss2(a - ecu, ev, 0.018, 0.012);
        // Nose: a ridge from the bridge to the tip, then the columella drops back to the lip.
        let tip_v = s.nose_tip_v_m;
        let bridge_v = ecv + 0.004;
        let along = ((bridge_v - v) / (bridge_v - tip_v)).clamp(0.0, 1.0);
        let below_tip = smoothstep(tip_v, tip_v - 0.014, v);
        let height = s.nose_height_m
            * (0.25 + 0.75 * along.powf(1.4))
            * (1.0 - below_tip)
            * smoothstep(bridge_v + 0.012, bridge_v, v);
        let width = 0.006 + 0.01 * along.powi(2);
        x += height * (-(u / width).powi(2)).exp();
        // Nostril wings.
        x += 0.004 * gauss2(a - 0.013, v - (tip_v - 0.006), 0.006, 0.005);
        // Cheeks.
        x += s.cheek_m * gauss2(a - 0.040, v - (ecv - 0.035), 0.02, 0.02);
        // Lips: upper and lower vermilion, a groove at the slit.
        let mv = s.mouth_v_m;
        x += s.lip_m * gauss2(u, v - (mv + 0.005), 0.026, 0.006);
        x += s.lip_m * 0.9 * gauss2(u, v - (mv - 0.006), 0.024, 0.006);
        x -= 0.002 * gauss2(u, v - (mv - 0.017), 0.02, 0.005);
        // Chin.
        x += s.chin_m_height * gauss2(u, v - (s.chin_m + 0.022), 0.02, 0.013);
        x
    }

    /// Position of a parameter point in the head frame.
    pub fn lift(&self, u: f64, v: f64, slit: SlitSide) -> [f64; 3] {
        let gap = 0.5 * self.mouth_gap_m * slit.sign();
        [self.depth(u, v), u, v + gap]
    }

    fn inside_face(&self, u: f64, v: f64, eye_scale: f64) -> bool {
        self.outline_level(u, v) <= 1.0 && self.eye_level(u, v) >= eye_scale
    }

    fn on_slit(&self, u: f64, v: f64) -> bool {
        (v - self.mouth_v_m).abs() < 1e-9 && u.abs() < self.mouth_half_width_m - 1e-9
    }
}

/// Builds a grid mesh with spacing `(du, dv)`, rows aligned with the mouth slit.
/// `snap` moves boundary vertices onto the outline and the eye curves (render mesh).
pub fn grid_mesh(shape: &FaceShape, du: f64, dv: f64, snap: bool, eye_scale: f64) -> FaceMesh {
    let kmax = (shape.half_width_m / du).ceil() as i64 + 1;
    let jmin = ((shape.chin_m - shape.mouth_v_m) / dv).floor() as i64 - 1;
    let jmax = ((shape.top_m - shape.mouth_v_m) / dv).ceil() as i64 + 1;
    let ncol = (2 * kmax + 1) as usize;
    let nrow = (jmax - jmin + 1) as usize;
    let at = |k: i64, j: i64| (k as f64 * du, shape.mouth_v_m + j as f64 * dv);
    let inside = |k: i64, j: i64| {
        let (u, v) = at(k, j);
        shape.inside_face(u, v, eye_scale)
    };
    // Vertex ids per grid node: [main/upper, lower] (lower only on the slit).
    let mut ids = vec![[usize::MAX; 2]; ncol * nrow];
    let cell = |k: i64, j: i64| ((j - jmin) as usize) * ncol + (k + kmax) as usize;
    let mut mesh = FaceMesh {
        uv: vec![],
        pos: vec![],
        slit: vec![],
        border: vec![],
        tris: vec![],
    };
    // A node is kept if it is inside and belongs to at least one fully-inside triangle; decided
    // after triangles are formed, so first collect triangles over candidate nodes.
    let mut tri_nodes: Vec<[(i64, i64, bool); 3]> = Vec::new();
    for j in jmin..jmax {
        for k in -kmax..kmax {
            let c = [(k, j), (k + 1, j), (k + 1, j + 1), (k, j + 1)];
            let inn: Vec<bool> = c.iter().map(|&(a, b)| inside(a, b)).collect();
            let count = inn.iter().filter(|&&b| b).count();
            // Cells above the slit use the upper copies of slit nodes.
            let above = j >= 0;
            let n = |i: usize| (c[i].0, c[i].1, above);
            let right = k >= 0;
            if count == 4 {
                if right {
                    tri_nodes.push([n(0), n(1), n(2)]);
                    tri_nodes.push([n(0), n(2), n(3)]);
                } else {
                    tri_nodes.push([n(0), n(1), n(3)]);
                    tri_nodes.push([n(1), n(2), n(3)]);
                }
            } else if count == 3 {
                let missing = inn.iter().position(|&b| !b).unwrap_or(0);
                let t: Vec<_> = (0..4).filter(|&i| i != missing).map(n).collect();
                tri_nodes.push([t[0], t[1], t[2]]);
            }
        }
    }
    let mut node_id = |k: i64, j: i64, above: bool, mesh: &mut FaceMesh| -> usize {
        let (u, v) = at(k, j);
        let slit_node = shape.on_slit(u, v);
        let which = if slit_node && !above { 1 } else { 0 };
        let slot = &mut ids[cell(k, j)][which];
        if *slot == usize::MAX {
            *slot = mesh.uv.len();
            let side = if !slit_node {
                SlitSide::None
            } else if above {
                SlitSide::Upper
            } else {
                SlitSide::Lower
            };
            mesh.uv.push([u, v]);
            mesh.slit.push(side);
            mesh.border.push(false);
        }
        *slot
    };
    for t in &tri_nodes {
        let ids3 = [
            node_id(t[0].0, t[0].1, t[0].2, &mut mesh),
            node_id(t[1].0, t[1].1, t[1].2, &mut mesh),
            node_id(t[2].0, t[2].1, t[2].2, &mut mesh),
        ];
        mesh.tris.push(ids3);
    }
    // Border: vertices on an edge used by exactly one triangle that is not an eye or slit edge.
    let mut edge_count = std::collections::BTreeMap::new();
    for t in &mesh.tris {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            *edge_count.entry((a.min(b), a.max(b))).or_insert(0usize) += 1;
        }
    }
    let mut boundary = vec![false; mesh.uv.len()];
    for (&(a, b), &n) in &edge_count {
        if n == 1 {
            boundary[a] = true;
            boundary[b] = true;
        }
    }
    for i in 0..mesh.uv.len() {
        if !boundary[i] || mesh.slit[i] != SlitSide::None {
            continue;
        }
        let [u, v] = mesh.uv[i];
        // Nearer the eye curve than the outline: an eye rim vertex.
        // The eye openings lie well inside the outline; border vertices lie within a cell of it.
        let near_eye = shape.outline_level(u, v) < 0.58;
        if near_eye {
            if snap {
                let [cu, cv] = shape.eye_centre_m;
                let c = [cu * u.signum(), cv];
                mesh.uv[i] = snap_radial(c, [u, v], |p| shape.eye_level(p[0], p[1]) - eye_scale);
            }
        } else {
            mesh.border[i] = true;
            if snap {
                let c = [0.0, shape.centre_v()];
                mesh.uv[i] = snap_radial(c, [u, v], |p| shape.outline_level(p[0], p[1]) - 1.0);
            }
        }
    }
    mesh.pos = mesh
        .uv
        .iter()
        .zip(&mesh.slit)
        .map(|(p, &s)| shape.lift(p[0], p[1], s))
        .collect();
    mesh
}

/// Moves `p` along the ray from `c` until `f` (negative on one side) crosses zero, by bisection.
fn snap_radial(c: [f64; 2], p: [f64; 2], f: impl Fn([f64; 2]) -> f64) -> [f64; 2] {
    let at = |s: f64| [c[0] + s * (p[0] - c[0]), c[1] + s * (p[1] - c[1])];
    let f1 = f(p);
    // Search the scale interval that brackets the crossing.
    let (mut lo, mut hi) = if f1 > 0.0 { (0.5, 1.0) } else { (1.0, 1.6) };
    let flo = f(at(lo));
    let fhi = f(at(hi));
    if flo.signum() == fhi.signum() {
        return p;
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if f(at(mid)).signum() == flo.signum() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    at(0.5 * (lo + hi))
}

fn barycentric(p: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> [f64; 3] {
    let v0 = [b[0] - a[0], b[1] - a[1]];
    let v1 = [c[0] - a[0], c[1] - a[1]];
    let v2 = [p[0] - a[0], p[1] - a[1]];
    let den = v0[0] * v1[1] - v1[0] * v0[1];
    if den.abs() < 1e-18 {
        return [-1.0, -1.0, -1.0];
    }
    let w1 = (v2[0] * v1[1] - v1[0] * v2[1]) / den;
    let w2 = (v0[0] * v2[1] - v2[0] * v0[1]) / den;
    [1.0 - w1 - w2, w1, w2]
}

impl FaceMesh {
    /// Locates a parameter point on the mesh: the triangle that contains it, or the nearest one
    /// (weights clamped to the triangle). `slit` chooses the lip for points on the mouth slit.
    pub fn locate(&self, uv: [f64; 2], slit: SlitSide) -> BaryPoint {
        let p = [uv[0], uv[1] + 1e-7 * slit.sign()];
        let mut best = BaryPoint {
            tri: 0,
            weights: [1.0, 0.0, 0.0],
        };
        let mut best_score = f64::NEG_INFINITY;
        for (ti, t) in self.tris.iter().enumerate() {
            // Triangles on the other lip never take a point from this lip.
            if slit != SlitSide::None
                && t.iter()
                    .any(|&i| self.slit[i] != SlitSide::None && self.slit[i] != slit)
            {
                continue;
            }
            let w = barycentric(p, self.uv[t[0]], self.uv[t[1]], self.uv[t[2]]);
            let score = w[0].min(w[1]).min(w[2]);
            if score > best_score {
                best_score = score;
                best = BaryPoint {
                    tri: ti,
                    weights: w,
                };
            }
        }
        let mut w = best.weights.map(|x| x.max(0.0));
        let sum: f64 = w.iter().sum();
        if sum > 0.0 {
            w = w.map(|x| x / sum);
        }
        BaryPoint {
            tri: best.tri,
            weights: w,
        }
    }

    /// A point's position given vertex positions.
    pub fn eval(&self, p: &BaryPoint, pos: &[[f64; 3]]) -> [f64; 3] {
        let t = self.tris[p.tri];
        let mut out = [0.0; 3];
        for (k, &vi) in t.iter().enumerate() {
            for d in 0..3 {
                out[d] += p.weights[k] * pos[vi][d];
            }
        }
        out
    }
}

/// Both meshes of the face and the binding of the render mesh to the physics mesh.
#[derive(Clone, Debug)]
pub struct FaceMeshes {
    pub physics: FaceMesh,
    pub render: FaceMesh,
    /// For each render vertex: up to three (physics vertex, weight) pairs, weights summing to 1.
    pub binding: Vec<Vec<(usize, f64)>>,
}

/// Builds the physics and render meshes of a face.
pub fn build_meshes(shape: &FaceShape) -> FaceMeshes {
    build_meshes_with_pads(shape, &[])
}

/// Builds the meshes with the physics vertex nearest each pad point moved onto it, so a linkage
/// grips the skin where the description puts its pad, not at the nearest grid node: an anchor
/// offset smaller than the grid spacing then still moves the pad. Only interior vertices off the
/// mouth slit move (slit vertices keep the lips' edges paired), and only by up to half a cell.
pub fn build_meshes_with_pads(shape: &FaceShape, pads: &[[f64; 2]]) -> FaceMeshes {
    let du = shape.physics_spacing_m;
    let dv = shape.physics_spacing_m * 0.85;
    let mut physics = grid_mesh(shape, du, dv, false, 1.25);
    let mut moved = vec![false; physics.uv.len()];
    for &pad in pads {
        let nearest = (0..physics.uv.len())
            .filter(|&i| !physics.border[i] && physics.slit[i] == SlitSide::None && !moved[i])
            .min_by(|&a, &b| {
                let da = (physics.uv[a][0] - pad[0]).powi(2) + (physics.uv[a][1] - pad[1]).powi(2);
                let db = (physics.uv[b][0] - pad[0]).powi(2) + (physics.uv[b][1] - pad[1]).powi(2);
                da.total_cmp(&db)
            });
        if let Some(i) = nearest {
            let [u, v] = physics.uv[i];
            if (u - pad[0]).abs() <= 0.5 * du && (v - pad[1]).abs() <= 0.5 * dv {
                physics.uv[i] = pad;
                physics.pos[i] = shape.lift(pad[0], pad[1], SlitSide::None);
                moved[i] = true;
            }
        }
    }
    let n = f64::from(shape.render_subdivision);
    let render = grid_mesh(shape, du / n, dv / n, true, 1.0);
    let binding = render
        .uv
        .iter()
        .zip(&render.slit)
        .map(|(&uv, &side)| {
            let p = physics.locate(uv, side);
            let t = physics.tris[p.tri];
            let mut pairs: Vec<(usize, f64)> = t
                .iter()
                .zip(p.weights)
                .filter(|(_, w)| *w > 1e-9)
                .map(|(&i, w)| (i, w))
                .collect();
            pairs.sort_by_key(|&(i, _)| i);
            pairs
        })
        .collect();
    FaceMeshes {
        physics,
        render,
        binding,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::description::Description;

    #[test]
    fn meshes_are_mirror_symmetric() {
        let d = Description::default();
        let m = build_meshes(&d.face);
        for mesh in [&m.physics, &m.render] {
            for (i, p) in mesh.uv.iter().enumerate() {
                let found = mesh.uv.iter().zip(&mesh.slit).any(|(q, &s)| {
                    (q[0] + p[0]).abs() < 1e-9 && (q[1] - p[1]).abs() < 1e-9 && s == mesh.slit[i]
                });
                assert!(found, "vertex {i} at {p:?} has no mirror image");
            }
        }
    }

    #[test]
    fn render_mesh_is_dense_and_physics_mesh_is_coarse() {
        let d = Description::default();
        let m = build_meshes(&d.face);
        assert!(
            m.render.uv.len() >= 2000,
            "render vertices {}",
            m.render.uv.len()
        );
        assert!(
            m.physics.uv.len() < 400,
            "physics vertices {}",
            m.physics.uv.len()
        );
        for b in &m.binding {
            let s: f64 = b.iter().map(|p| p.1).sum();
            assert!((s - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn mouth_slit_edges_are_separate_vertices() {
        let d = Description::default();
        let m = build_meshes(&d.face);
        let upper = m
            .render
            .slit
            .iter()
            .filter(|&&s| s == SlitSide::Upper)
            .count();
        let lower = m
            .render
            .slit
            .iter()
            .filter(|&&s| s == SlitSide::Lower)
            .count();
        assert!(upper > 5 && upper == lower);
        // No triangle joins the two lips.
        for t in &m.render.tris {
            let sides: Vec<_> = t.iter().map(|&i| m.render.slit[i]).collect();
            assert!(!(sides.contains(&SlitSide::Upper) && sides.contains(&SlitSide::Lower)));
        }
    }
}
