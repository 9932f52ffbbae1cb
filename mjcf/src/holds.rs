//! Which body carries each skin vertex, and where the soft tissue under a held vertex goes.
//!
//! A pad is moulded into the silicone and its linkage is rigid, so the skin it holds moves with
//! it as one piece. The twin says so directly: a held vertex is a point *of the holder's body*
//! (the pad, the rod when there is no coupler, or the jaw for its keys and its border), not a free
//! vertex tied to it by a stiff `connect` equality. Physically the two are the same thing; the
//! equality only approximated the bond (it let a vertex lag its pad by about 0.07 mm), and it
//! cost three constraint rows per vertex in every step, most of the step's time.
//!
//! What a held vertex keeps is its share of the soft tissue under the skin (the Winkler
//! foundation of [`crate::rig::foundation_stiffness`]: a spring of stiffness `k` from each
//! vertex to its rest place on the skull). A vertex glued to a pad cannot carry its own spring
//! any more, so the springs of a pad's vertices go onto the pad's joints:
//! - a pad translates (rod slide, coupler slide, two lateral slides, all mutually orthogonal), so
//!   its `n` vertices' springs sum to one spring of `n·k` on the pad's absolute displacement along
//!   each of its three axes: a fixed tendon per axis (rod + coupler along the pull, each lateral
//!   slide across it) of stiffness `n·k` and rest length 0. This is exact;
//! - on the jaw, a vertex also moves with the jaw angle θ. Its spring to the skull is carried to
//!   first order in θ: the jaw term enters each pad tendon with the mean moment arm of the pad's
//!   vertices, and the rest (the spread of the arms about their mean, and the vertices keyed to
//!   the jaw itself) becomes a torsional stiffness `k Σ |ω × r|²` on the hinge. The exact energy of
//!   a vertex on the jaw is `k |ω × r|² (1 − cos θ)` against `½ k |ω × r|² θ²` here: the tissue's
//!   torque on the jaw is `sin θ` against `θ`, 1.5 % apart at 0.3 rad.
//!
//! The rest of the skin (the free vertices) is unchanged: each is a body with three slide joints
//! of the `tissue` class, and the pinned border rides the skull.

use crate::description::Mount;
use crate::rig::Rig;
use crate::vec3::{cross, dot, normalise, sub};

/// What carries one physics vertex of the skin.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Holder {
    /// Free: a body of its own with three slide joints (the soft tissue's springs).
    Free,
    /// Pinned to the skull (the border above the jaw angle, the nose keys).
    Skull,
    /// Part of the pad of anchor `index` (into [`Rig::anchors`]).
    Pad(usize),
    /// Part of the jaw (its keys and the border below the jaw angle).
    Jaw,
}

/// One fixed tendon that carries the soft tissue of a pad's vertices along one axis.
#[derive(Clone, Debug, PartialEq)]
pub struct TissueTendon {
    /// Anchor index (into [`Rig::anchors`]).
    pub anchor: usize,
    /// 0: along the pull (rod + coupler); 1, 2: across it (the lateral slides).
    pub axis: usize,
    /// Stiffness (N/m): the pad's vertex count times the foundation stiffness.
    pub stiffness_n_per_m: f64,
    /// Moment arm (m/rad) of the jaw angle along this axis, for a pad on the jaw; 0 on the skull.
    pub jaw_arm_m: f64,
}

/// Where every physics vertex sits, and the soft tissue moved onto pads and jaw.
#[derive(Clone, Debug)]
pub struct Holds {
    /// The holder of each physics vertex (index as the physics mesh).
    pub holder: Vec<Holder>,
    /// Three tendons per pad, in anchor order.
    pub tendons: Vec<TissueTendon>,
    /// Torsional stiffness (N m/rad) on the jaw hinge from the tissue of the vertices it carries.
    pub jaw_stiffness_nm_per_rad: f64,
}

/// The axes of a pad, in the frame of its mount at rest: the pull and two perpendiculars (the
/// same ones the MJCF writer gives its lateral slides).
pub fn pad_axes(pull: [f64; 3]) -> [[f64; 3]; 3] {
    let d = normalise(pull);
    let helper = if d[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    let t = normalise(cross(d, helper));
    [d, t, cross(d, t)]
}

impl Holds {
    /// Decides the holders of a rig. `jaw_hinge_m` is the hinge point in the head frame (axis +y).
    pub fn of(rig: &Rig, jaw_hinge_m: [f64; 3]) -> Holds {
        let phys = &rig.meshes.physics;
        let n = phys.pos.len();
        let mut holder = vec![Holder::Free; n];
        for (i, h) in holder.iter_mut().enumerate() {
            if rig.pinned[i] {
                *h = Holder::Skull;
            }
        }
        for &v in &rig.jaw_vertex {
            holder[v] = Holder::Jaw;
        }
        for (ai, &c) in rig.anchor_vertex.iter().enumerate() {
            holder[c] = Holder::Pad(ai);
            for &v in &rig.pad_vertices[ai] {
                holder[v] = Holder::Pad(ai);
            }
        }
        let k = rig.k_vertex;
        let omega = [0.0, 1.0, 0.0];
        let arm = |p: [f64; 3]| cross(omega, sub(p, jaw_hinge_m));
        let mut jaw_stiffness = 0.0;
        for &v in &rig.jaw_vertex {
            let r = arm(phys.pos[v]);
            jaw_stiffness += k * dot(r, r);
        }
        let mut tendons = Vec::new();
        for (ai, a) in rig.anchors.iter().enumerate() {
            let members: Vec<usize> = std::iter::once(rig.anchor_vertex[ai])
                .chain(rig.pad_vertices[ai].iter().copied())
                .collect();
            let count = members.len() as f64;
            for (axis, e) in pad_axes(a.pull).iter().enumerate() {
                let jaw_arm_m = if a.mount == Mount::Jaw {
                    let arms: Vec<f64> =
                        members.iter().map(|&v| dot(*e, arm(phys.pos[v]))).collect();
                    let mean = arms.iter().sum::<f64>() / count;
                    // What one tendon of the mean arm leaves out of Σ k (c_i θ + q)²: the spread.
                    jaw_stiffness += k * arms.iter().map(|c| (c - mean).powi(2)).sum::<f64>();
                    mean
                } else {
                    0.0
                };
                tendons.push(TissueTendon {
                    anchor: ai,
                    axis,
                    stiffness_n_per_m: count * k,
                    jaw_arm_m,
                });
            }
        }
        Holds {
            holder,
            tendons,
            jaw_stiffness_nm_per_rad: jaw_stiffness,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::description::Description;

    fn holds() -> (Rig, Holds) {
        let d = Description::embedded();
        let rig = Rig::build(&d).unwrap();
        let h = d.mechanics.jaw_hinge_m;
        let holds = Holds::of(&rig, [h[0], 0.0, h[1]]);
        (rig, holds)
    }

    #[test]
    fn every_held_vertex_keeps_its_tissue_spring_on_its_holder() {
        let (rig, holds) = holds();
        // The tissue of a pad's vertices is on its tendons: n·k on each of its three axes.
        for (ai, patch) in rig.pad_vertices.iter().enumerate() {
            let mine: Vec<&TissueTendon> =
                holds.tendons.iter().filter(|t| t.anchor == ai).collect();
            assert_eq!(mine.len(), 3, "{}", rig.anchors[ai].actuator);
            let held = holds
                .holder
                .iter()
                .filter(|h| **h == Holder::Pad(ai))
                .count();
            assert_eq!(held, patch.len() + 1);
            for t in mine {
                assert!((t.stiffness_n_per_m - held as f64 * rig.k_vertex).abs() < 1e-9);
            }
        }
        // The jaw carries its keys and border, so its hinge gets their springs' torque.
        assert!(holds.jaw_stiffness_nm_per_rad > 0.0);
        let on_jaw = holds.holder.iter().filter(|h| **h == Holder::Jaw).count();
        assert_eq!(on_jaw, rig.jaw_vertex.len());
    }

    #[test]
    fn pad_axes_are_orthonormal_with_the_pull_first() {
        for pull in [[0.0, 0.0, 1.0], [1.0, 0.2, -0.3], [-0.2, 1.0, 0.1]] {
            let ax = pad_axes(pull);
            let d = normalise(pull);
            assert!((dot(ax[0], d) - 1.0).abs() < 1e-12);
            for i in 0..3 {
                for j in 0..3 {
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((dot(ax[i], ax[j]) - want).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn only_pads_on_the_jaw_feel_the_jaw_angle() {
        let (rig, holds) = holds();
        for t in &holds.tendons {
            if rig.anchors[t.anchor].mount == Mount::Skull {
                assert_eq!(t.jaw_arm_m, 0.0);
            }
        }
        assert!(
            holds
                .tendons
                .iter()
                .any(|t| rig.anchors[t.anchor].mount == Mount::Jaw && t.jaw_arm_m.abs() > 1e-3)
        );
    }
}
