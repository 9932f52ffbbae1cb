//! The face surface: a parametric silicone shell, meshed twice.
//!
//! The skin is a graph surface over the frontal plane of the head frame (x forward out of the face,
//! y to the robot's left, z up): a point `(u, v) = (y, z)` of the outline lies at depth
//! `x = depth(u, v)`. The depth is a smooth ellipsoidal base that turns back toward the outline,
//! plus features (glabella and nasion, brow ridge, eye sockets, nose and alae, cheeks and
//! cheekbones, lips, chin). The outline is a human one built from anthropometric widths
//! (forehead, cheekbones, a straight jaw line from the jaw angle to a rounded chin; see
//! [`FaceShape::outline_half_width`] and "Face proportions" in `mjcf/README.md`), with two almond
//! eye openings (the palpebral fissures, whose skin margins are the lid margins at rest) and a
//! mouth slit (a cut whose two edges are separate vertices). The brow line and the vermilion
//! border are curves here too, so the texture and the landmarks use the same ones.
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
pub use crate::face_mesh::{BaryPoint, FaceMesh, SlitSide};

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn gauss2(du: f64, dv: f64, su: f64, sv: f64) -> f64 {
    (-(du / su).powi(2) - (dv / sv).powi(2)).exp()
}

/// Mean of the piecewise-linear function through `nodes` (sorted by abscissa, held constant
/// outside them) over `[x - half, x + half]`: a box filter that rounds the corners of the polyline
/// into arcs about `half` long while keeping its straight runs straight.
fn rounded_polyline(nodes: &[(f64, f64)], x: f64, half: f64) -> f64 {
    let value = |t: f64| -> f64 {
        let (first, last) = (nodes[0], nodes[nodes.len() - 1]);
        if t <= first.0 {
            return first.1;
        }
        if t >= last.0 {
            return last.1;
        }
        for w in nodes.windows(2) {
            if t <= w[1].0 {
                let s = (t - w[0].0) / (w[1].0 - w[0].0);
                return w[0].1 + s * (w[1].1 - w[0].1);
            }
        }
        last.1
    };
    // Exact integral of a piecewise-linear function: trapezoids between its breakpoints (`a`, the
    // nodes inside, `b`), taken pairwise as they come: no list of them, as this runs for every
    // step of the outline's bisection at every grid node of the meshes.
    let (a, b) = (x - half, x + half);
    let mut prev = a;
    let area: f64 = nodes
        .iter()
        .map(|n| n.0)
        .filter(|&t| t > a && t < b)
        .chain(std::iter::once(b))
        .map(|t| {
            let p = std::mem::replace(&mut prev, t);
            0.5 * (t - p) * (value(p) + value(t))
        })
        .sum();
    area / (b - a)
}

impl FaceShape {
    pub(crate) fn centre_v(&self) -> f64 {
        0.5 * (self.top_m + self.chin_m)
    }

    /// Height of the chin's round: below it the outline closes in an elliptical arc.
    fn chin_round_m(&self) -> f64 {
        0.6 * self.chin_half_width_m
    }

    /// Height of the forehead's round at the top of the mask.
    fn top_round_m(&self) -> f64 {
        0.45 * self.forehead_half_width_m
    }

    /// Half width of the outline at height `v` (0 above the top and below the chin).
    ///
    /// A polyline through the anthropometric widths (forehead, cheekbones at zygion, the jaw
    /// angle at gonion, the chin), its corners rounded over 8 mm, so the jaw line from gonion to
    /// the chin is straight; the chin and the forehead close in elliptical arcs.
    pub fn outline_half_width(&self, v: f64) -> f64 {
        if v <= self.chin_m || v >= self.top_m {
            return 0.0;
        }
        let chin_corner = self.chin_m + self.chin_round_m();
        let top_corner = self.top_m - self.top_round_m();
        let nodes = [
            (chin_corner, self.chin_half_width_m),
            (self.jaw_angle_v_m, self.jaw_half_width_m),
            (self.zygion_v_m, self.half_width_m),
            (top_corner, self.forehead_half_width_m),
        ];
        let mut w = rounded_polyline(&nodes, v, 0.008);
        if v < chin_corner {
            let t = (chin_corner - v) / self.chin_round_m();
            w *= (1.0 - t * t).max(0.0).sqrt();
        }
        if v > top_corner {
            let t = (v - top_corner) / self.top_round_m();
            w *= (1.0 - t * t).max(0.0).sqrt();
        }
        w
    }

    /// Implicit outline: < 1 inside the face, 1 on the border, growing outward along every ray
    /// from the face centre: `(r / R)^2.6`, with `r` the distance from the centre and `R` that of
    /// the outline along the same ray (found by bisection on [`Self::outline_half_width`]).
    pub fn outline_level(&self, u: f64, v: f64) -> f64 {
        let v0 = self.centre_v();
        let (du, dv) = (u.abs(), v - v0);
        let r = (du * du + dv * dv).sqrt();
        if r < 1e-12 {
            return 0.0;
        }
        let (eu, ev) = (du / r, dv / r);
        let inside = |t: f64| eu * t < self.outline_half_width(v0 + ev * t);
        let (mut lo, mut hi) = (0.0, self.top_m - self.chin_m + self.half_width_m);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if inside(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        (r / lo.max(1e-9)).powf(2.6)
    }

    /// Centre `(|y|, z)` of the palpebral fissure (below the pupil by the fissure drop).
    pub fn fissure_centre(&self) -> [f64; 2] {
        [
            self.eye_centre_m[0],
            self.eye_centre_m[1] - self.eye_fissure_drop_m,
        ]
    }

    /// Implicit eye opening (the palpebral fissure): < 1 inside the opening of the eye on side
    /// `u.signum()`, 1 on the lid margins.
    ///
    /// An almond: `|dv| = h (1 - t²)^0.7` with `t` the position along the fissure, so the canthi
    /// are pointed; the upper margin peaks medially and the lower one is deepest laterally, as
    /// in a human eye.
    pub fn eye_level(&self, u: f64, v: f64) -> f64 {
        let [cu, cv] = self.fissure_centre();
        let [au, av] = self.eye_half_axes_m;
        let t = (u.abs() - cu) / au;
        let dv = v - cv;
        let tc = t.clamp(-1.0, 1.0);
        let h = if dv >= 0.0 {
            av * (1.0 - 0.2 * tc)
        } else {
            av * (1.0 + 0.15 * tc)
        };
        t * t + (dv.abs() / h).powf(1.0 / 0.7)
    }

    /// The lid margin of the opening at fissure position `t` in `[-1, 1]` (negative medially):
    /// the parameter point on the upper (`upper`) or lower margin of the eye on side `sign`.
    pub fn lid_margin(&self, t: f64, upper: bool, sign: f64) -> [f64; 2] {
        let [cu, cv] = self.fissure_centre();
        let [au, av] = self.eye_half_axes_m;
        let tc = t.clamp(-1.0, 1.0);
        let h = if upper {
            av * (1.0 - 0.2 * tc)
        } else {
            av * (1.0 + 0.15 * tc)
        };
        let dv = h * (1.0 - tc * tc).max(0.0).powf(0.7);
        [sign * (cu + au * tc), cv + if upper { dv } else { -dv }]
    }

    /// Centre line of the brow at `|u|` (None off the brow): the brow runs from over the inner
    /// canthus to past the outer one, arched highest two thirds of the way out.
    pub fn brow_centre_v(&self, a: f64) -> Option<f64> {
        let (inner, outer) = self.brow_span();
        let t = (a - inner) / (outer - inner);
        if !(0.0..=1.0).contains(&t) {
            return None;
        }
        let arch = 0.004 * (1.0 - ((t - 0.62) / 0.62).powi(2)).max(0.0);
        Some(self.eye_centre_m[1] + 0.016 + arch - 0.002 * t)
    }

    /// `(inner, outer)` `|u|` of the brow.
    pub fn brow_span(&self) -> (f64, f64) {
        let [cu, _] = self.eye_centre_m;
        let au = self.eye_half_axes_m[0];
        (cu - 1.05 * au, cu + 1.3 * au)
    }

    /// The vermilion border of the upper lip at `u` (its height `v`), with a Cupid's bow: two
    /// peaks over the philtrum columns and a dip at the midline. Meets the slit at the corners.
    pub fn vermilion_upper_v(&self, u: f64) -> f64 {
        let w = self.mouth_half_width_m;
        let t = (u.abs() / w).min(1.0);
        let body = 0.0085 * (1.0 - t.powf(1.6)).max(0.0).powf(0.6);
        let bow =
            0.0012 * (-((t - 0.2) / 0.1).powi(2)).exp() - 0.0008 * (-(t / 0.08).powi(2)).exp();
        self.mouth_v_m + body + bow * (1.0 - t)
    }

    /// The vermilion border of the lower lip at `u` (its height `v`, below the slit).
    pub fn vermilion_lower_v(&self, u: f64) -> f64 {
        let w = self.mouth_half_width_m;
        let t = (u.abs() / w).min(1.0);
        self.mouth_v_m - 0.0105 * (1.0 - t.powi(2)).max(0.0).powf(0.75)
    }

    /// Depth (x, metres, head frame) of the skin surface at `(u, v)`.
    pub fn depth(&self, u: f64, v: f64) -> f64 {
        let s = self;
        let a = u.abs();
        let v0 = s.centre_v();
        let hh = 0.5 * (s.top_m - s.chin_m);
        let base_r =
            1.0 - 0.85 * (a / (s.half_width_m * 1.2)).powi(2) - ((v - v0) / (hh * 1.35)).powi(2);
        let mut x = s.front_m * base_r.max(0.05).sqrt();
        // The face turns back toward its outline (temples, the sides of the jaw, under the
        // chin), so the jaw line reads as an edge in the shading, not only in the silhouette.
        // More at the sides (temples, cheeks) than under the chin, whose front edge is gnathion.
        let level = s.outline_level(u, v).min(1.0);
        let r = (a * a + (v - v0).powi(2)).sqrt().max(1e-9);
        let sideways = (a / r).powi(2);
        x -= (0.004 + 0.006 * sideways) * smoothstep(0.35, 1.0, level).powi(2);
        let [ecu, ecv] = s.eye_centre_m;
        let ev = v - ecv;
        // Brow ridge over both eyes (supraorbital rims, glabella).
        x += s.brow_ridge_m * gauss2(a - ecu * 0.8, ev - 0.016, 0.03, 0.008);
        // Glabella, then the dip at the root of the nose (soft-tissue nasion), level with the
        // upper lid crease.
        x += 0.0035 * gauss2(u, v - (ecv + 0.02), 0.015, 0.008);
        x -= 0.003 * gauss2(u, v - (ecv + 0.005), 0.014, 0.006);
        // Eye sockets.
        x -= s.eye_socket_m * gauss2(a - ecu, ev, 0.018, 0.012);
        // Nose: a ridge from the bridge to the tip, then the columella drops back to the lip.
        let tip_v = s.nose_tip_v_m;
        let bridge_v = ecv + 0.004;
        let along = ((bridge_v - v) / (bridge_v - tip_v)).clamp(0.0, 1.0);
        let below_tip = smoothstep(tip_v, tip_v - 0.012, v);
        let height = s.nose_height_m
            * (0.12 + 0.88 * along.powf(1.3))
            * (1.0 - below_tip)
            * smoothstep(bridge_v + 0.008, bridge_v, v);
        let width = 0.006 + 0.008 * along.powi(2);
        x += height * (-(u / width).powi(2)).exp();
        // Nostril wings (alae): their outer flank sets the nose width.
        x += 0.0045 * gauss2(a - 0.0138, v - (tip_v - 0.006), 0.0055, 0.0045);
        // Cheeks (malar fat) and cheekbones.
        x += s.cheek_m * gauss2(a - 0.040, v - (ecv - 0.035), 0.02, 0.02);
        x += 0.003 * gauss2(a - 0.052, v - (s.zygion_v_m - 0.004), 0.012, 0.012);
        // Lips: upper and lower vermilion, a groove at the slit.
        let mv = s.mouth_v_m;
        x += s.lip_m * gauss2(u, v - (mv + 0.005), 0.026, 0.006);
        x += s.lip_m * 0.9 * gauss2(u, v - (mv - 0.006), 0.024, 0.006);
        // Mentolabial sulcus, then the chin boss (soft-tissue pogonion).
        x -= 0.002 * gauss2(u, v - (mv - 0.016), 0.02, 0.005);
        x += s.chin_m_height * gauss2(u, v - (s.chin_m + 0.014), 0.018, 0.011);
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
    // Border: the boundary loop that reaches the outline; the eye openings and the mouth slit
    // are the other boundary loops (told apart by their height, the eyes being far above the
    // slit). Loops are the connected components of the edges used by exactly one triangle.
    let mut edge_count = std::collections::BTreeMap::new();
    for t in &mesh.tris {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            *edge_count.entry((a.min(b), a.max(b))).or_insert(0usize) += 1;
        }
    }
    let nv = mesh.uv.len();
    let mut root: Vec<usize> = (0..nv).collect();
    fn find(root: &mut [usize], mut i: usize) -> usize {
        while root[i] != i {
            root[i] = root[root[i]];
            i = root[i];
        }
        i
    }
    let mut boundary = vec![false; nv];
    for (&(a, b), &n) in &edge_count {
        if n == 1 {
            boundary[a] = true;
            boundary[b] = true;
            let (ra, rb) = (find(&mut root, a), find(&mut root, b));
            root[ra] = rb;
        }
    }
    // The outer loop holds the boundary vertex nearest the outline.
    let outer = (0..nv)
        .filter(|&i| boundary[i])
        .max_by(|&a, &b| {
            let la = shape.outline_level(mesh.uv[a][0], mesh.uv[a][1]);
            let lb = shape.outline_level(mesh.uv[b][0], mesh.uv[b][1]);
            la.total_cmp(&lb)
        })
        .map(|i| find(&mut root, i));
    let eye_floor_v = 0.5 * (shape.mouth_v_m + shape.fissure_centre()[1]);
    // `i` indexes five parallel per-vertex arrays and the union-find: a range reads clearest.
    #[allow(clippy::needless_range_loop)]
    for i in 0..nv {
        if !boundary[i] || mesh.slit[i] != SlitSide::None {
            continue;
        }
        let [u, v] = mesh.uv[i];
        if Some(find(&mut root, i)) == outer {
            mesh.border[i] = true;
            if snap {
                let c = [0.0, shape.centre_v()];
                mesh.uv[i] = snap_radial(c, [u, v], |p| shape.outline_level(p[0], p[1]) - 1.0);
            }
        } else if v > eye_floor_v && snap {
            let [cu, cv] = shape.fissure_centre();
            let c = [cu * u.signum(), cv];
            mesh.uv[i] = snap_radial(c, [u, v], |p| shape.eye_level(p[0], p[1]) - eye_scale);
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

/// Barycentric weights of every render vertex in its physics triangle (piecewise linear).
fn linear_binding(physics: &FaceMesh, render: &FaceMesh) -> Vec<Vec<(usize, f64)>> {
    render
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
        .collect()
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
    let binding = if shape.smooth_render {
        crate::smooth_binding::smooth_binding(&physics, &render)
    } else {
        linear_binding(&physics, &render)
    };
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
