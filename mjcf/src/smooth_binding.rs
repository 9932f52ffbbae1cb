//! A smooth binding of the render skin to the physics vertices.
//!
//! The render skin moves by a weighted sum of the physics vertices' displacements (MuJoCo's skin:
//! every physics vertex is a bone that only translates). Linear (barycentric) weights make that
//! displacement field piecewise linear over the physics triangles, so a pulled pad shows as a tent
//! with creases along the physics edges, though the silicone it stands for bends smoothly.
//!
//! This binding interpolates the displacement with a cubic Bézier triangle per physics triangle:
//! its corner values are the vertex displacements, its edge control points come from each
//! vertex's displacement gradient (least squares over the vertex's one-ring, in the parameter
//! plane), and its centre point is the usual quadratic-precision choice. Everything is linear in
//! the displacements, so the result is again a fixed set of weights per render vertex, spread over
//! the containing triangle's vertices and their one-rings. What it keeps:
//! - the weights sum to one, so the rest shape is unchanged and a rigid translation moves the skin
//!   rigidly;
//! - a physics vertex's own render point moves exactly as the vertex does (the field interpolates);
//! - a displacement that is linear over the parameter plane is reproduced exactly;
//! - adjacent triangles share their edge curves (the field is continuous), and their slopes agree
//!   at the vertices, so the creases along physics edges are gone.
//!
//! It changes only how the picture is drawn between physics vertices, never the physics. Some
//! weights are negative (a cubic overshoots a little where the pull changes fastest).

use std::collections::BTreeMap;

use crate::face_mesh::{FaceMesh, SlitSide};

type Combo = BTreeMap<usize, f64>;

fn add(into: &mut Combo, from: &Combo, scale: f64) {
    for (&k, &v) in from {
        *into.entry(k).or_insert(0.0) += scale * v;
    }
}

fn unit(i: usize) -> Combo {
    let mut c = Combo::new();
    c.insert(i, 1.0);
    c
}

/// The lip a triangle belongs to: the side of any of its slit vertices.
fn tri_side(mesh: &FaceMesh, t: &[usize; 3]) -> SlitSide {
    t.iter()
        .map(|&i| mesh.slit[i])
        .find(|&s| s != SlitSide::None)
        .unwrap_or(SlitSide::None)
}

/// The displacement gradient (d/du, d/dv) of each physics vertex as a linear combination of the
/// vertices' displacements: least squares over the one-ring, zero where the ring is degenerate.
/// With `lip` set, only triangles off the other lip count (a mouth corner's slope on one lip must
/// not take the other lip's motion).
fn gradients(mesh: &FaceMesh, lip: SlitSide) -> Vec<[Combo; 2]> {
    let n = mesh.uv.len();
    let mut ring: Vec<Vec<usize>> = vec![Vec::new(); n];
    for t in &mesh.tris {
        let side = tri_side(mesh, t);
        if lip != SlitSide::None && side != SlitSide::None && side != lip {
            continue;
        }
        for k in 0..3 {
            let (p, q) = (t[k], t[(k + 1) % 3]);
            ring[p].push(q);
            ring[q].push(p);
        }
    }
    (0..n)
        .map(|i| {
            let mut nb = ring[i].clone();
            nb.sort_unstable();
            nb.dedup();
            let d: Vec<[f64; 2]> = nb
                .iter()
                .map(|&j| [mesh.uv[j][0] - mesh.uv[i][0], mesh.uv[j][1] - mesh.uv[i][1]])
                .collect();
            let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
            for e in &d {
                a += e[0] * e[0];
                b += e[0] * e[1];
                c += e[1] * e[1];
            }
            let det = a * c - b * b;
            let scale = (a + c).max(f64::MIN_POSITIVE);
            let mut g = [Combo::new(), Combo::new()];
            if det.abs() <= 1e-9 * scale * scale {
                return g;
            }
            // (AᵀA)⁻¹ = [c -b; -b a] / det.
            for (&j, e) in nb.iter().zip(&d) {
                let cu = (c * e[0] - b * e[1]) / det;
                let cv = (-b * e[0] + a * e[1]) / det;
                for (axis, coef) in [(0, cu), (1, cv)] {
                    *g[axis].entry(j).or_insert(0.0) += coef;
                    *g[axis].entry(i).or_insert(0.0) -= coef;
                }
            }
            g
        })
        .collect()
}

/// Smooth binding weights of every render vertex on the physics mesh (sorted by physics vertex).
pub fn smooth_binding(physics: &FaceMesh, render: &FaceMesh) -> Vec<Vec<(usize, f64)>> {
    let grads_any = gradients(physics, SlitSide::None);
    let grads_upper = gradients(physics, SlitSide::Upper);
    let grads_lower = gradients(physics, SlitSide::Lower);
    render
        .uv
        .iter()
        .zip(&render.slit)
        .map(|(&uv, &side)| {
            let p = physics.locate(uv, side);
            let t = physics.tris[p.tri];
            let w = p.weights;
            let grads = match tri_side(physics, &t) {
                SlitSide::Upper => &grads_upper,
                SlitSide::Lower => &grads_lower,
                SlitSide::None => &grads_any,
            };
            // Edge control point next to corner `a` towards corner `b`.
            let edge = |a: usize, b: usize| {
                let (va, vb) = (t[a], t[b]);
                let du = physics.uv[vb][0] - physics.uv[va][0];
                let dv = physics.uv[vb][1] - physics.uv[va][1];
                let mut c = unit(va);
                add(&mut c, &grads[va][0], du / 3.0);
                add(&mut c, &grads[va][1], dv / 3.0);
                c
            };
            let e = [
                edge(0, 1),
                edge(1, 0),
                edge(1, 2),
                edge(2, 1),
                edge(2, 0),
                edge(0, 2),
            ];
            // Centre: E + (E - V) / 2 with E the mean of the edge points, V of the corners.
            let mut centre = Combo::new();
            for c in &e {
                add(&mut centre, c, 1.5 / 6.0);
            }
            for &v in &t {
                *centre.entry(v).or_insert(0.0) -= 0.5 / 3.0;
            }
            let (a, b, c) = (w[0], w[1], w[2]);
            let mut out = Combo::new();
            add(&mut out, &unit(t[0]), a * a * a);
            add(&mut out, &unit(t[1]), b * b * b);
            add(&mut out, &unit(t[2]), c * c * c);
            add(&mut out, &e[0], 3.0 * a * a * b);
            add(&mut out, &e[1], 3.0 * a * b * b);
            add(&mut out, &e[2], 3.0 * b * b * c);
            add(&mut out, &e[3], 3.0 * b * c * c);
            add(&mut out, &e[4], 3.0 * c * c * a);
            add(&mut out, &e[5], 3.0 * c * a * a);
            add(&mut out, &centre, 6.0 * a * b * c);
            out.into_iter().filter(|(_, x)| x.abs() > 1e-9).collect()
        })
        .collect()
}

/// Whether a render vertex may take weight from a physics vertex: not across the mouth slit.
/// (The one-rings never cross it, since no triangle joins the lips; kept as a check for tests.)
pub fn same_lip(a: SlitSide, b: SlitSide) -> bool {
    a == SlitSide::None || b == SlitSide::None || a == b
}
