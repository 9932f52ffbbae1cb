//! The rig: how the skin is held and driven, as a typed structure (no XML).
//!
//! From the description it decides which physics vertices of the skin are pinned to the skull
//! (the border above the jaw angle and the nose keys), which ride the mandible (the border below the
//! jaw angle and the jaw keys), and which vertex each facial linkage grips. A vertex is gripped by at
//! most one linkage or key: two claims on one vertex are an [`MjcfError::AnchorClash`]. The MJCF
//! writer ([`crate::emit`]) only prints what the rig decided.

use crate::description::{Anchor, Description, Lip};
use crate::error::MjcfError;
use crate::face::{FaceMeshes, SlitSide, build_meshes_with_pads};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::vec3::{dist, triangle_area};

/// The skin's topology of holds, decided from a description.
#[derive(Clone, Debug)]
pub struct Rig {
    /// Every facial anchor (mirrored sides explicit), in the order of the description.
    pub anchors: Vec<Anchor>,
    /// The physics and render meshes of the skin (pads moved onto their anchor points).
    pub meshes: FaceMeshes,
    /// Physics vertices pinned to the skull.
    pub pinned: Vec<bool>,
    /// Physics vertices on the border below the jaw angle (tied to the jaw).
    pub on_mandible: Vec<bool>,
    /// The physics vertex each anchor's linkage grips (index as `anchors`).
    pub anchor_vertex: Vec<usize>,
    /// Physics vertices tied to the jaw: the jaw keys, then the mandible border.
    pub jaw_vertex: Vec<usize>,
    /// The further vertices each anchor's pad holds besides `anchor_vertex` (index as `anchors`):
    /// the free vertices within the pad's radius along the skin, each given to the nearest pad.
    pub pad_vertices: Vec<Vec<usize>>,
    /// Stiffness (N/m) of each free vertex's soft-tissue spring (see [`foundation_stiffness`]).
    pub k_vertex: f64,
}

impl Rig {
    /// Decides the rig of a (validated) description.
    pub fn build(desc: &Description) -> Result<Rig, MjcfError> {
        desc.validate()?;
        let anchors = desc.all_anchors();
        let pads: Vec<[f64; 2]> = anchors
            .iter()
            .filter(|a| a.lip == Lip::None)
            .map(|a| a.uv_m)
            .collect();
        let meshes = build_meshes_with_pads(&desc.face, &pads);
        let phys = &meshes.physics;
        let nphys = phys.uv.len();
        let s = &desc.face;
        let mech = &desc.mechanics;

        // Pins: the border and the nose keys. The border below the jaw angle lies on the mandible:
        // it is tied to the jaw (like the jaw keys), not pinned to the skull, so the chin and the
        // jaw line follow the jaw as a face's do.
        let on_mandible: Vec<bool> = (0..nphys)
            .map(|i| phys.border[i] && phys.uv[i][1] < s.jaw_angle_v_m)
            .collect();
        let mut pinned: Vec<bool> = (0..nphys)
            .map(|i| phys.border[i] && !on_mandible[i])
            .collect();
        for &k in &mech.skull_keys_uv_m {
            if let Some(i) = nearest_vertex(&meshes, k, SlitSide::None, &vec![false; nphys]) {
                pinned[i] = true;
            }
        }
        // Anchors and jaw keys grip distinct free vertices.
        let mut gripped: Vec<Option<String>> = vec![None; nphys];
        let mut grip = |i: usize, who: &str| -> Result<(), MjcfError> {
            if let Some(first) = &gripped[i] {
                return Err(MjcfError::AnchorClash {
                    first: first.clone(),
                    second: who.to_string(),
                    vertex: i,
                });
            }
            gripped[i] = Some(who.to_string());
            Ok(())
        };
        // Vertices a pad may not grip: pinned or tied to the jaw by the border.
        let held: Vec<bool> = (0..nphys).map(|i| pinned[i] || on_mandible[i]).collect();
        let mut anchor_vertex = Vec::new();
        for a in &anchors {
            let side = match a.lip {
                Lip::None => SlitSide::None,
                Lip::Upper => SlitSide::Upper,
                Lip::Lower => SlitSide::Lower,
            };
            let i =
                nearest_vertex(&meshes, a.uv_m, side, &held).ok_or_else(|| MjcfError::Invalid {
                    field: format!("anchor {}", a.actuator),
                    message: "no free skin vertex near the anchor".into(),
                })?;
            grip(i, &a.actuator)?;
            anchor_vertex.push(i);
        }
        let mut jaw_vertex = Vec::new();
        for (k, &uv) in mech.jaw_keys_uv_m.iter().enumerate() {
            let i = nearest_vertex(&meshes, uv, SlitSide::None, &held).ok_or_else(|| {
                MjcfError::Invalid {
                    field: format!("mechanics.jaw_keys_uv_m[{k}]"),
                    message: "no free skin vertex".into(),
                }
            })?;
            grip(i, &format!("jaw key {k}"))?;
            jaw_vertex.push(i);
        }
        for i in (0..nphys).filter(|&i| on_mandible[i]) {
            grip(i, "jaw border")?;
            jaw_vertex.push(i);
        }

        let radii: Vec<f64> = anchors
            .iter()
            .map(|a| a.pad_radius_m.unwrap_or(mech.pad_radius_m))
            .collect();
        let taken: Vec<bool> = (0..nphys)
            .map(|i| held[i] || gripped[i].is_some())
            .collect();
        let pad_vertices = pad_patches(&meshes, &anchor_vertex, &radii, &taken);
        let k_vertex = foundation_stiffness(desc, &meshes, &pinned);
        Ok(Rig {
            anchors,
            meshes,
            pinned,
            on_mandible,
            anchor_vertex,
            jaw_vertex,
            pad_vertices,
            k_vertex,
        })
    }
}

/// Stiffness (N/m) of the soft-tissue spring of one free skin vertex: the layer's `E / h` times
/// the vertex's share of the skin area (a third of each triangle it belongs to), averaged over the
/// free vertices (MuJoCo takes one value for the whole class).
pub fn foundation_stiffness(desc: &Description, meshes: &FaceMeshes, pinned: &[bool]) -> f64 {
    let phys = &meshes.physics;
    let mut lumped = vec![0.0; phys.pos.len()];
    for t in &phys.tris {
        let a = triangle_area(phys.pos[t[0]], phys.pos[t[1]], phys.pos[t[2]]);
        for &i in t {
            lumped[i] += a / 3.0;
        }
    }
    let free: Vec<f64> = lumped
        .iter()
        .zip(pinned)
        .filter(|(_, p)| !**p)
        .map(|(a, _)| *a)
        .collect();
    let mean_area = free.iter().sum::<f64>() / free.len().max(1) as f64;
    desc.tissue.young_pa / desc.tissue.thickness_m * mean_area
}

/// Nearest physics vertex to a parameter point on the given slit side, not pinned.
fn nearest_vertex(
    meshes: &FaceMeshes,
    uv: [f64; 2],
    side: SlitSide,
    pinned: &[bool],
) -> Option<usize> {
    let m = &meshes.physics;
    (0..m.uv.len())
        .filter(|&i| !pinned[i] && (side == SlitSide::None || m.slit[i] == side))
        .min_by(|&a, &b| {
            let da = (m.uv[a][0] - uv[0]).powi(2) + (m.uv[a][1] - uv[1]).powi(2);
            let db = (m.uv[b][0] - uv[0]).powi(2) + (m.uv[b][1] - uv[1]).powi(2);
            da.total_cmp(&db)
        })
}

/// The patch of skin each pad holds: a multi-source Dijkstra over the physics mesh's edges from
/// every pad's centre vertex, so a vertex within reach of two pads goes to the nearer (ties to the
/// lower anchor index). Paths do not cross `taken` vertices (pinned, keyed, or another pad's
/// centre), which are never added; a pad's reach is its own radius.
fn pad_patches(
    meshes: &FaceMeshes,
    centres: &[usize],
    radii: &[f64],
    taken: &[bool],
) -> Vec<Vec<usize>> {
    let phys = &meshes.physics;
    let n = phys.pos.len();
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for t in &phys.tris {
        for k in 0..3 {
            let (p, q) = (t[k], t[(k + 1) % 3]);
            adj[p].push(q);
            adj[q].push(p);
        }
    }
    for list in &mut adj {
        list.sort_unstable();
        list.dedup();
    }
    let mut best = vec![f64::INFINITY; n];
    let mut owner: Vec<Option<usize>> = vec![None; n];
    // Distances are non-negative, so their bit patterns order as the numbers do.
    let mut heap = BinaryHeap::new();
    for (ai, &c) in centres.iter().enumerate() {
        best[c] = 0.0;
        owner[c] = Some(ai);
        heap.push(Reverse((0u64, ai, c)));
    }
    while let Some(Reverse((bits, ai, v))) = heap.pop() {
        let d = f64::from_bits(bits);
        if d > best[v] || owner[v] != Some(ai) {
            continue;
        }
        for &w in &adj[v] {
            if taken[w] {
                continue;
            }
            let nd = d + dist(phys.pos[v], phys.pos[w]);
            let better = nd < best[w] || (nd == best[w] && owner[w].is_some_and(|o| ai < o));
            if nd <= radii[ai] && better {
                best[w] = nd;
                owner[w] = Some(ai);
                heap.push(Reverse((nd.to_bits(), ai, w)));
            }
        }
    }
    let mut patches = vec![Vec::new(); centres.len()];
    for (v, o) in owner.iter().enumerate() {
        if let Some(ai) = *o
            && v != centres[ai]
        {
            patches[ai].push(v);
        }
    }
    patches
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig_with_radius(r: f64) -> Rig {
        let mut d = Description::embedded();
        d.mechanics.pad_radius_m = r;
        Rig::build(&d).unwrap()
    }

    #[test]
    fn a_pad_of_radius_zero_grips_one_vertex_and_a_wider_pad_a_patch() {
        let point = rig_with_radius(0.0);
        assert!(point.pad_vertices.iter().all(Vec::is_empty));
        let wide = rig_with_radius(0.010);
        let held: usize = wide.pad_vertices.iter().map(Vec::len).sum();
        assert!(
            held >= wide.anchors.len(),
            "{held} extra vertices on {} pads",
            wide.anchors.len()
        );
        // Wider pads hold more.
        let wider: usize = rig_with_radius(0.014)
            .pad_vertices
            .iter()
            .map(Vec::len)
            .sum();
        assert!(wider > held, "{wider} vs {held}");
    }

    #[test]
    fn patches_are_disjoint_within_reach_and_never_take_held_vertices() {
        let rig = rig_with_radius(0.012);
        let phys = &rig.meshes.physics;
        let mut owner = vec![None; phys.pos.len()];
        for (ai, patch) in rig.pad_vertices.iter().enumerate() {
            for &v in patch {
                assert!(owner[v].is_none(), "vertex {v} on two pads");
                owner[v] = Some(ai);
                assert!(
                    !rig.pinned[v] && !rig.on_mandible[v],
                    "vertex {v} is held by the skull or jaw"
                );
                assert!(!rig.jaw_vertex.contains(&v), "vertex {v} is a jaw key");
                assert!(
                    !rig.anchor_vertex.contains(&v),
                    "vertex {v} is a pad centre"
                );
                // Along the skin, within the radius, so also within it in a straight line.
                let c = rig.anchor_vertex[ai];
                assert!(dist(phys.pos[v], phys.pos[c]) <= 0.012 + 1e-12);
            }
        }
    }

    #[test]
    fn a_vertex_in_reach_of_two_pads_goes_to_the_nearer() {
        let rig = rig_with_radius(0.016);
        let phys = &rig.meshes.physics;
        for (ai, patch) in rig.pad_vertices.iter().enumerate() {
            for &v in patch {
                let mine = dist(phys.pos[v], phys.pos[rig.anchor_vertex[ai]]);
                for (bj, &c) in rig.anchor_vertex.iter().enumerate() {
                    // Straight-line distance bounds the distance along the skin from below, so a
                    // centre much nearer in a straight line than this pad is along the skin
                    // would have won.
                    if bj != ai && rig.anchors[bj].lip == rig.anchors[ai].lip {
                        assert!(
                            dist(phys.pos[v], phys.pos[c]) > 0.5 * mine,
                            "vertex {v}: pad {} at {mine} m, pad {} nearer",
                            rig.anchors[ai].actuator,
                            rig.anchors[bj].actuator
                        );
                    }
                }
            }
        }
    }
}
